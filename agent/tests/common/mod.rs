//! The agent's tests talk to a real `explorer-server` process, as a user's agent does: the
//! agent crate depends on the model and the protocol only, never on the server crate.

use explorer_agent::config::AgentConfig;
use explorer_agent::env::EpisodeSpec;
use explorer_agent::train::TrainSettings;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A server process on 127.0.0.1, killed when dropped.
#[derive(Debug)]
pub struct ServerProcess {
    /// Where it listens.
    pub addr: SocketAddr,
    child: Child,
}

/// The server binary: `$EXPLORER_SERVER_BIN`, else the workspace's release build, else its
/// debug build.
fn binary() -> PathBuf {
    if let Some(path) = std::env::var_os("EXPLORER_SERVER_BIN") {
        return PathBuf::from(path);
    }
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"),
        PathBuf::from,
    );
    let found = ["release", "debug"]
        .iter()
        .map(|profile| target.join(profile).join("explorer-server"))
        .find(|path| path.exists());
    found.unwrap_or_else(|| {
        panic!(
            "no explorer-server binary under {}: build it with `cargo build --release -p explorer-server`, or set EXPLORER_SERVER_BIN",
            target.display()
        )
    })
}

impl ServerProcess {
    /// Starts `explorer-server serve` on a free port and waits until it accepts connections
    /// (at most 30 s; a port taken in between is retried).
    pub fn start() -> ServerProcess {
        let binary = binary();
        for _ in 0..3 {
            let port = TcpListener::bind("127.0.0.1:0")
                .and_then(|l| l.local_addr())
                .expect("a free port")
                .port();
            let addr = SocketAddr::from(([127, 0, 0, 1], port));
            let mut child = Command::new(&binary)
                .args(["serve", "--addr", &addr.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap_or_else(|e| panic!("cannot start {}: {e}", binary.display()));
            let deadline = Instant::now() + Duration::from_secs(30);
            while Instant::now() < deadline {
                if TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
                    return ServerProcess { addr, child };
                }
                if child.try_wait().ok().flatten().is_some() {
                    break; // It exited: most likely the port was taken; try another.
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        panic!("{} did not start listening on 127.0.0.1", binary.display());
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A fresh directory under the system's temp dir, unique to this process.
#[allow(dead_code)] // not every test binary uses it
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("explorer-agent-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small but complete tuned configuration, learning from the first few hundred steps.
#[allow(dead_code)] // not every test binary uses it
pub fn small_config() -> AgentConfig {
    let mut c = AgentConfig::tuned();
    c.parallel_episodes = 8;
    c.lstm_hidden = 32;
    c.actor_hidden = 64;
    c.critic_hidden = 64;
    c.generative_hidden = 64;
    c.learning_starts = 256;
    c.belief_learning_starts = 256;
    c.belief_batch = 16;
    c.batch_size = 64;
    c.replay_capacity = 20_000;
    c.sequence_capacity = 20_000;
    // Frozen inside a run of 1 200 steps, so that a run resumed after it goes on frozen.
    c.belief_freeze_steps = Some(800);
    c
}

/// Settings that train `cfg` on `spec` against `server` into `run_dir` from `seed`, with no
/// budget, validation, resume or output: each test sets what it measures.
#[allow(dead_code)] // not every test binary uses it
pub fn quiet_settings(
    server: &ServerProcess,
    spec: EpisodeSpec,
    cfg: AgentConfig,
    run_dir: PathBuf,
    seed: u64,
) -> TrainSettings {
    TrainSettings {
        server: format!("http://{}", server.addr),
        spec,
        cfg,
        run_dir,
        seed,
        max_time: None,
        max_episodes: None,
        max_steps: None,
        checkpoint_every: Duration::from_secs(3600),
        progress_every: Duration::from_secs(3600),
        resume: false,
        verbose: false,
        validation: None,
    }
}
