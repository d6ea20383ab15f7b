//! The allocator of the `explorer-server` binary (and of the gRPC bench, which measures it):
//! jemalloc, and the settings the server gives it.
//!
//! Why not the system allocator: a StepBatch decodes, allocates and frees a few small objects
//! per item on the server and on a Rust client; with glibc's malloc that was ~17 % of the CPU
//! of a StepBatch(256) (README, benchmarks).
//!
//! Why jemalloc, with these settings: a server that goes quiet after a burst, such as 32
//! streams of 1 MB requests cancelled at once, must give the burst's memory back. Memory freed
//! by one thread is returned to the system by jemalloc's own background thread once it has been
//! unused for `dirty_decay_ms`, whatever the threads that allocated it do next. mimalloc, which
//! the server used before, returns a page only through the thread that owns it: a tokio worker
//! or a blocking-pool thread that parks after the burst keeps its pages until it allocates
//! again. After 32 streams of 1 MB requests, mimalloc settled at 1.47–1.59 × its start and
//! jemalloc with these settings at 1.16–1.22 ×, and jemalloc was as fast or faster in every
//! StepBatch figure of the gRPC bench (`cargo bench -p explorer-server --bench stream_memory`
//! and `-p explorer-tests --bench grpc`; the figures: docs/results/benchmarks.md, 2026-12-20).
//! `thp:never` keeps transparent huge pages off jemalloc's memory: a fault on a purged huge page
//! zeroes 2 MB, which took 14–36 % of the server's CPU in a StepBatch(256) profile under
//! mimalloc's default.
//!
//! jemalloc reads its options from the environment once, when it initializes at the process's
//! first allocation (which may come before `main`), and this crate forbids `unsafe` (which
//! setting them through `mallctl` would need). So [`exec_with_settings`] starts the binary
//! again, as the same process (`exec`: same pid, same file descriptors, same arguments), with
//! the variable set. A value the user set is kept (an empty `_RJEM_MALLOC_CONF` gives
//! jemalloc's own defaults).

/// jemalloc does not build for MSVC targets: there the server uses the system allocator.
#[cfg(target_env = "msvc")]
pub use std::alloc::System as Allocator;
#[cfg(not(target_env = "msvc"))]
pub use tikv_jemallocator::Jemalloc as Allocator;

/// The variables, and the values the server runs with unless the user set them. The prefix
/// `_RJEM_` is the one tikv-jemallocator builds jemalloc with.
pub const SETTINGS: [(&str, &str); 1] = [(
    "_RJEM_MALLOC_CONF",
    "background_thread:true,dirty_decay_ms:1000,muzzy_decay_ms:0,thp:never",
)];

/// The settings the user has not set, given how to read a variable: those the binary must start
/// again with.
pub fn missing(
    read: impl Fn(&str) -> Option<std::ffi::OsString>,
) -> Vec<(&'static str, &'static str)> {
    SETTINGS
        .into_iter()
        .filter(|(name, _)| read(name).is_none())
        .collect()
}

/// Replaces this process by the same binary, with the same arguments, and [`SETTINGS`] set,
/// unless they are set already. Returns only when nothing was replaced: every variable was
/// set, or the binary cannot be found or started again (then the server runs with jemalloc's
/// defaults, which changes nothing but how soon memory is returned).
#[cfg(unix)]
pub fn exec_with_settings() {
    use std::os::unix::process::CommandExt;
    let missing = missing(|name| std::env::var_os(name));
    if missing.is_empty() {
        return;
    }
    let Ok(exe) = std::env::current_exe() else {
        return;
    };
    let mut args = std::env::args_os();
    let mut command = std::process::Command::new(exe);
    if let Some(arg0) = args.next() {
        command.arg0(arg0);
    }
    // `exec` returns only on failure.
    let _failed = command.args(args).envs(missing).exec();
}

/// Elsewhere there is no `exec`: the server runs with jemalloc's defaults.
#[cfg(not(unix))]
pub fn exec_with_settings() {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_the_user_set_is_kept() {
        assert_eq!(missing(|_| None), SETTINGS.to_vec());
        assert!(missing(|_| Some("narenas:2".into())).is_empty());
        // An empty value is a value: jemalloc's defaults, as the user asked.
        assert!(missing(|_| Some("".into())).is_empty());
    }
}
