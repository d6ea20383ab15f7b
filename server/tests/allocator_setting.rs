//! The binary runs with jemalloc's settings (`server/src/allocator.rs`): the process that
//! serves, under the pid its parent started, has `_RJEM_MALLOC_CONF` in its environment with
//! the server's value, and a value the user set is kept.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const VARIABLE: &str = "_RJEM_MALLOC_CONF";

/// Starts `serve` on a free loopback port with the variable set to `env` (unset if None),
/// waits until the process's environment names it, and returns its value (None if it never
/// named it within 10 s).
fn setting_of_server(env: Option<&str>) -> Option<String> {
    let mut command = Command::new(env!("CARGO_BIN_EXE_explorer-server"));
    command
        .args(["serve", "--addr", "127.0.0.1:0"])
        .env_remove(VARIABLE)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    if let Some(v) = env {
        command.env(VARIABLE, v);
    }
    let mut child = command.spawn().expect("the binary starts");
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut found = None;
    while Instant::now() < deadline && found.is_none() {
        let environ = std::fs::read(format!("/proc/{}/environ", child.id())).unwrap_or_default();
        found = environ
            .split(|&b| b == 0)
            .filter_map(|kv| std::str::from_utf8(kv).ok())
            .find_map(|kv| kv.strip_prefix(VARIABLE)?.strip_prefix('='))
            .map(str::to_owned);
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    found
}

#[test]
#[cfg(target_os = "linux")]
fn serves_with_a_background_thread_a_short_decay_and_no_huge_pages() {
    assert_eq!(
        setting_of_server(None).as_deref(),
        Some("background_thread:true,dirty_decay_ms:1000,muzzy_decay_ms:0,thp:never")
    );
}

#[test]
#[cfg(target_os = "linux")]
fn a_setting_the_user_made_is_kept() {
    assert_eq!(
        setting_of_server(Some("narenas:2")).as_deref(),
        Some("narenas:2")
    );
}
