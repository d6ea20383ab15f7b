//! The server's memory under hostile streams, measured on the real binary from outside:
//! 8 connections × 4 StreamSteps streams each, every stream sending large requests as fast as
//! the server takes them (and reading the replies), for a few seconds; then every client
//! goes away. The server's resident memory (VmRSS) is sampled throughout.
//!
//! Two scenarios:
//! - `requests`: 1 MB requests (a packed StepBatch whose `actions` do not match its ids, so
//!   each is decoded, refused and answered with a small error reply);
//! - `replies`: small requests with large replies (a 256-item StepBatch, RESULT_DETAIL_FULL,
//!   about 120 kB), each stream over episodes of its own.
//!
//! Each scenario runs two bursts of load against one server, each followed by 10 s with no
//! client. Prints, per scenario: RSS at the start, the peak, and the RSS 10 s after each
//! burst's clients cancelled. Targets (issue 14): peak < 512 MB, and back within 1.5 × the
//! start within 10 s. The second burst shows whether what the first left grows with each burst
//! or is the warm server's own state. For `replies`, whose 8 192 episodes are held through the
//! bursts and have grown their trails, the settled figures include them; it then closes them
//! and compares the RSS 10 s later with the server's before they were created. The anonymous
//! part of the resident set is printed too: the rest is the binary's own code, paged in from
//! its file as the load reaches code the start did not (about 1 MB), which is not memory the
//! server keeps back.
//!
//! `cargo bench -p explorer-server --bench stream_memory` (add `-- --seconds N` to change the
//! load phase, default 5). `cargo test --benches` runs it briefly.

use std::net::{SocketAddr, TcpListener};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use explorer_proto::v1 as pb;
use pb::explorer_client::ExplorerClient;
use pb::stream_steps_request::Request as In;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::{Channel, Endpoint};

const CONNECTIONS: usize = 8;
const STREAMS: usize = 4;
/// Items of a batch of the `replies` scenario.
const BATCH: usize = 256;
/// Bursts of load per scenario, each followed by 10 s without clients.
const BURSTS: usize = 2;

/// A field of the server's /proc status, MB: `VmRSS` (the resident set) or `RssAnon` (its
/// anonymous part: the heap and stacks, without the binary's code paged in from its file).
fn status_mb(pid: u32, field: &str) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// The server's resident set, MB.
fn rss_mb(pid: u32) -> f64 {
    status_mb(pid, "VmRSS")
}

/// How long the server is left without clients before its memory is read again.
const SETTLE: Duration = Duration::from_secs(10);

/// The server's resident set and its anonymous part, MB.
fn memory_mb(pid: u32) -> (f64, f64) {
    (rss_mb(pid), status_mb(pid, "RssAnon"))
}

/// [`memory_mb`] after `SETTLE` with no client.
fn settled_mb(pid: u32) -> (f64, f64) {
    std::thread::sleep(SETTLE);
    memory_mb(pid)
}

fn start_server() -> (Child, SocketAddr) {
    let port = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let addr = SocketAddr::from(([127, 0, 0, 1], port));
    // EXPLORER_SERVER_BIN measures another build (an earlier one, for a before/after).
    let binary = std::env::var_os("EXPLORER_SERVER_BIN")
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_explorer-server").into());
    let child = Command::new(binary)
        .args(["serve", "--addr", &addr.to_string()])
        .args(["--max-message-bytes", &(8u32 << 20).to_string()])
        .args([
            "--max-episodes",
            &(CONNECTIONS * STREAMS * 1024).to_string(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the server starts");
    (child, addr)
}

async fn connect(addr: SocketAddr) -> ExplorerClient<Channel> {
    let endpoint = Endpoint::from_shared(format!("http://{addr}")).expect("endpoint");
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match endpoint.connect().await {
            Ok(channel) => {
                return ExplorerClient::new(channel)
                    .max_decoding_message_size(64 << 20)
                    .max_encoding_message_size(64 << 20)
            }
            Err(_) if Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(50)).await
            }
            Err(e) => panic!("cannot connect to the server: {e}"),
        }
    }
}

/// The request each stream sends in `scenario`.
async fn request_of(
    scenario: &str,
    client: &mut ExplorerClient<Channel>,
) -> pb::StreamStepsRequest {
    let batch = match scenario {
        "requests" => pb::StepBatchRequest {
            episode_ids: vec!["ep-00000000-1".into()],
            actions: vec![0.0; (1 << 20) / 8],
            ..Default::default()
        },
        _ => {
            let mut ids = Vec::with_capacity(BATCH);
            for seed in 0..BATCH as u64 {
                let reply = client
                    .create_episode(pb::CreateEpisodeRequest {
                        seed: Some(seed),
                        ..Default::default()
                    })
                    .await
                    .expect("create");
                ids.push(reply.into_inner().episode.expect("described").episode_id);
            }
            pb::StepBatchRequest {
                actions: vec![0.1; 2 * ids.len()],
                episode_ids: ids,
                auto_reset: pb::AutoReset::SameStep as i32,
                detail: pb::ResultDetail::Full as i32,
                ..Default::default()
            }
        }
    };
    pb::StreamStepsRequest {
        tag: 0,
        request: Some(In::StepBatch(batch)),
    }
}

/// Memory figures of one scenario, MB: the resident set and its anonymous part at the start
/// and 10 s after each burst's clients went away, and the peak over every burst.
struct Figures {
    start: (f64, f64),
    peak: f64,
    settled: Vec<(f64, f64)>,
    /// `replies` only: the resident set before its episodes were created, and 10 s after they
    /// were closed.
    episodes: Option<(f64, f64)>,
}

/// Runs every stream of `requests` against the server for `load`, then drops every client and
/// connection; returns the peak RSS seen meanwhile.
fn burst(pid: u32, addr: SocketAddr, requests: &[pb::StreamStepsRequest], load: Duration) -> f64 {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a runtime");
    let peak = runtime.block_on(async {
        let mut clients = Vec::new();
        for _ in 0..CONNECTIONS {
            clients.push(connect(addr).await);
        }
        let stop = Instant::now() + load;
        let mut tasks = Vec::new();
        for (k, request) in
            (0..CONNECTIONS * STREAMS).map(|k| (k, requests[k % requests.len()].clone()))
        {
            let mut client = clients[k % CONNECTIONS].clone();
            tasks.push(tokio::spawn(async move {
                let (tx, rx) = tokio::sync::mpsc::channel(4);
                let sender = tokio::spawn(async move {
                    let mut tag = 0;
                    while Instant::now() < stop {
                        let mut r = request.clone();
                        r.tag = tag;
                        tag += 1;
                        if tx.send(r).await.is_err() {
                            return;
                        }
                    }
                });
                if let Ok(replies) = client.stream_steps(ReceiverStream::new(rx)).await {
                    let mut replies = replies.into_inner();
                    while Instant::now() < stop {
                        match tokio::time::timeout(Duration::from_millis(200), replies.message())
                            .await
                        {
                            Ok(Ok(Some(_))) | Err(_) => {}
                            _ => break,
                        }
                    }
                }
                sender.abort();
            }));
        }
        let mut peak = 0.0f64;
        while Instant::now() < stop {
            tokio::time::sleep(Duration::from_millis(100)).await;
            peak = peak.max(rss_mb(pid));
        }
        for task in tasks {
            task.abort();
        }
        peak
    });
    // Every client and connection goes away with the runtime.
    runtime.shutdown_timeout(Duration::from_secs(1));
    peak
}

/// Runs one scenario against a fresh server: `BURSTS` bursts of load, each followed by 10 s
/// with no client. A second burst that settles where the first did shows that what the first
/// left is the warm server's own state, not memory that grows with each burst.
fn scenario(name: &str, load: Duration) -> Figures {
    let (mut child, addr) = start_server();
    let pid = child.id();
    // The set-up's and the closing's clients live on runtimes of their own, dropped with
    // their connections before the bursts and after the closing.
    let single = || {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("a runtime")
    };
    let (requests, before_episodes) = single().block_on(async {
        let mut client = connect(addr).await;
        tokio::time::sleep(Duration::from_millis(300)).await;
        let before = rss_mb(pid);
        let mut requests = Vec::new();
        for _ in 0..CONNECTIONS * STREAMS {
            requests.push(request_of(name, &mut client).await);
            if name == "requests" {
                break;
            }
        }
        (requests, before)
    });
    std::thread::sleep(Duration::from_millis(300));
    let start = memory_mb(pid);
    let mut figures = Figures {
        start,
        peak: start.0,
        settled: Vec::new(),
        episodes: None,
    };
    for _ in 0..BURSTS {
        figures.peak = figures.peak.max(burst(pid, addr, &requests, load));
        figures.settled.push(settled_mb(pid));
    }
    if name == "replies" {
        single().block_on(async {
            let mut client = connect(addr).await;
            for request in &requests {
                let Some(In::StepBatch(batch)) = &request.request else {
                    continue;
                };
                for id in &batch.episode_ids {
                    client
                        .close_episode(pb::CloseEpisodeRequest {
                            episode_id: id.clone(),
                        })
                        .await
                        .expect("close");
                }
            }
        });
        figures.episodes = Some((before_episodes, settled_mb(pid).0));
    }
    let _ = child.kill();
    let _ = child.wait();
    figures
}

fn main() {
    let quick = !std::env::args().any(|a| a == "--bench");
    let args: Vec<String> = std::env::args().collect();
    let seconds = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(5.0);
    if quick {
        println!("stream memory bench: skipped without --bench (it takes ~80 s)");
        return;
    }
    println!(
        "stream memory bench: {CONNECTIONS} connections x {STREAMS} streams, {BURSTS} bursts of {seconds} s of load, each then 10 s without clients"
    );
    for name in ["requests", "replies"] {
        let f = scenario(name, Duration::from_secs_f64(seconds));
        let list = |part: fn(&(f64, f64)) -> f64| {
            f.settled
                .iter()
                .map(|x| format!("{:.1}", part(x)))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "{name:<9} RSS start {:7.1} MB  peak {:7.1} MB  10 s after each burst {} MB  (peak < 512: {}, settled <= 1.5 x start: {})\n          of which anonymous: start {:7.1} MB, 10 s after each burst {} MB",
            f.start.0,
            f.peak,
            list(|x| x.0),
            f.peak < 512.0,
            f.settled.iter().all(|x| x.0 <= 1.5 * f.start.0),
            f.start.1,
            list(|x| x.1),
        );
        // The `replies` scenario's episodes are held through the bursts: their trails (the
        // actions stepped, 16 bytes a step) are live memory, so its figure to compare is the
        // one after they are closed, against the server before they were created.
        if let Some((before, closed)) = f.episodes {
            println!(
                "          its {} episodes closed: {closed:.1} MB 10 s later, against {before:.1} MB before they were created (<= 1.5 x: {})",
                CONNECTIONS * STREAMS * BATCH,
                closed <= 1.5 * before,
            );
        }
    }
}
