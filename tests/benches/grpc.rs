//! The gRPC benchmark: client and server on this machine (the server in-process on its own
//! runtime, the client on another, over loopback TCP). Prints unary Step latency p50/p99 and
//! that of Steps sent in lockstep on one stream, StepBatch env-steps/s at batch 1, 16, 256 and
//! 1024 as unary calls and as stream requests, pipelined stream steps/s, and the in-process
//! model's steps/s in the same run, with each figure's ratio to the model and the
//! targets of the served path (unary p50 <= 60 µs and p99 <= 150 µs; StepBatch(256) >= 1 M
//! env-steps/s and >= 20 % of the model; StepBatch(1024) >= 1.5 M).
//!
//! Run: `cargo bench -p explorer-tests --bench grpc` (optionally `-- --quick`, or
//! `-- --only PART` for a profile of one part: model, unary, batch, packed (the packed
//! COLUMNS batches only), packed256, packed1024, streambatch (packed StepBatches as
//! StreamSteps requests), pipelined, stream).

use std::time::{Duration, Instant};

// The allocator of the explorer-server binary, so that the bench measures the server as shipped.
#[global_allocator]
static ALLOCATOR: explorer_server::Allocator = explorer_server::Allocator;

use explorer_model::{Cylinder, Episode, Params};
use explorer_server::service::{Limits, ServerConfig};
use explorer_tests::*;
use pb::stream_steps_request::Request as In;

/// Episodes never end during the bench: a step limit far beyond any run, and bodies too
/// small to collide.
const LIMIT: u32 = u32::MAX;
const TINY: f64 = 1e-9;

fn params() -> Params {
    let tiny = Cylinder {
        radius: TINY,
        height: TINY,
    };
    Params {
        step_limit: LIMIT,
        ucav_body: tiny,
        station_body: tiny,
        ..Params::default()
    }
}

fn request(seed: u64) -> pb::CreateEpisodeRequest {
    let mut r = create(seed, LIMIT);
    r.overrides = Some(pb::Parameters {
        ucav_body_radius: Some(TINY),
        ucav_body_height: Some(TINY),
        station_body_radius: Some(TINY),
        station_body_height: Some(TINY),
        ..Default::default()
    });
    r
}

/// CPU time of this process (client, server and model threads together) so far, from
/// /proc/self/stat (utime + stime, in clock ticks of 10 ms); `None` off Linux.
fn cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

/// CPU µs per step between two `cpu_time` readings.
fn cpu_per_step(before: Option<Duration>, steps: u64) -> String {
    match (before, cpu_time()) {
        (Some(a), Some(b)) if steps > 0 => {
            format!(
                "{:.2} CPU-µs/step",
                (b - a).as_secs_f64() * 1e6 / steps as f64
            )
        }
        _ => "CPU n/a".into(),
    }
}

/// The floor under any round trip on this machine: `count` round trips of 64 bytes over a
/// loopback TCP connection between two threads with blocking reads (no gRPC, no HTTP/2, no
/// async runtime), as (p50, p99). Each side sleeps in `read` until the other's bytes arrive,
/// so this is what waking a thread on the other CPU costs here.
fn tcp_ping_pong(count: usize) -> (Duration, Duration) {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let echo = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        s.set_nodelay(true).unwrap();
        let mut buf = [0u8; 64];
        while s.read_exact(&mut buf).is_ok() {
            if s.write_all(&buf).is_err() {
                break;
            }
        }
    });
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_nodelay(true).unwrap();
    let mut buf = [7u8; 64];
    let mut lat = Vec::with_capacity(count);
    for _ in 0..count {
        let t = Instant::now();
        s.write_all(&buf).unwrap();
        s.read_exact(&mut buf).unwrap();
        lat.push(t.elapsed());
    }
    drop(s);
    echo.join().unwrap();
    p50_p99(lat)
}

/// The median and 99th percentile of `lat` (non-empty).
fn p50_p99(mut lat: Vec<Duration>) -> (Duration, Duration) {
    lat.sort_unstable();
    let at = |q: f64| lat[((lat.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

/// One latency line: `label`, p50 and p99 in µs, then `note` in brackets.
fn print_latency(label: &str, (p50, p99): (Duration, Duration), note: &str) {
    println!(
        "{label:<25}p50 {:>6.1} µs   p99 {:>6.1} µs   ({note})",
        p50.as_secs_f64() * 1e6,
        p99.as_secs_f64() * 1e6,
    );
}

fn main() {
    // The allocator settings of the explorer-server binary (this may start the bench again).
    explorer_server::allocator::exec_with_settings();
    // `cargo bench` passes `--bench`; `cargo test --all-targets` passes nothing and gets a
    // smoke run that only proves the bench still works.
    let args: Vec<String> = std::env::args().collect();
    let scale = if !args.iter().any(|a| a == "--bench") {
        0.02
    } else if args.iter().any(|a| a == "--quick") {
        0.2
    } else {
        1.0
    };
    let budget = Duration::from_secs_f64(2.0 * scale);
    // `--only PART` runs one part (for a profile of it); the model runs always, for the ratios.
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1).cloned());
    let part = |name: &str| only.as_deref().is_none_or(|o| o == name);
    // A StepBatch form runs under `batch`, or, packed, under `packed` or `packed{size}`.
    let form_runs = |size: usize, packed: bool| {
        part("batch") || packed && (part("packed") || part(&format!("packed{size}")))
    };
    let any_batch = form_runs(256, true) || form_runs(1024, true);

    // The in-process model.
    let mut ep = Episode::new(params(), 1).unwrap();
    let cpu = cpu_time();
    let start = Instant::now();
    let mut n = 0u64;
    let model_budget = if only.is_some() && !part("model") {
        budget / 10
    } else {
        budget
    };
    while start.elapsed() < model_budget {
        for _ in 0..1000 {
            ep.step(action(1, n)).unwrap();
            n += 1;
        }
    }
    let model_rate = n as f64 / start.elapsed().as_secs_f64();
    let model_cpu = cpu_per_step(cpu, n);

    // The server on its own runtime (2 workers: this machine's cores).
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let server = server_rt.block_on(TestServer::start(ServerConfig {
        limits: Limits {
            max_episodes: 4096,
            max_batch: 4096,
            idle_timeout: None,
            max_message_bytes: 64 << 20,
        },
        ..ServerConfig::default()
    }));
    let client_rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();

    client_rt.block_on(async {
        let mut c = server.client().await;
        println!("explorer.v1 gRPC bench (client and server on this machine, loopback TCP)");
        println!("in-process model:        {:>12.0} steps/s  ({model_cpu})", model_rate);
        let ratio = |rate: f64| rate / model_rate;

        // Unary Step latency.
        let (id, _) = create_episode(&mut c, request(1)).await;
        let mut unary = None;
        if part("unary") {
            for i in 0..500 {
                c.step(step(&id, action(2, i))).await.unwrap();
            }
            let count = (20_000.0 * scale) as u64;
            let mut lat = Vec::with_capacity(count as usize);
            let cpu = cpu_time();
            let t = Instant::now();
            for i in 0..count {
                let s = Instant::now();
                c.step(step(&id, action(2, i))).await.unwrap();
                lat.push(s.elapsed());
            }
            let rate = count as f64 / t.elapsed().as_secs_f64();
            let unary_cpu = cpu_per_step(cpu, count);
            let (p50, p99) = p50_p99(lat);
            print_latency(
                "unary Step:",
                (p50, p99),
                &format!(
                    "{rate:.0} steps/s, {count} calls, {unary_cpu}; {:.4} of the model",
                    ratio(rate)
                ),
            );
            unary = Some((p50, p99));
            // The same steps as StreamSteps requests in lockstep: what a single env client
            // (the Python ExplorerEnv) does, with no HTTP/2 stream per call.
            let (tx, mut replies) = open_stream(&mut c, 2).await;
            let mut lat = Vec::with_capacity(count as usize);
            let cpu = cpu_time();
            for tag in 0..count {
                let s = Instant::now();
                tx.send(pb::StreamStepsRequest {
                    tag,
                    request: Some(In::Step(step(&id, action(4, tag)))),
                })
                .await
                .unwrap();
                let reply = replies.message().await.unwrap().expect("a reply");
                assert_eq!(reply.tag, tag);
                lat.push(s.elapsed());
            }
            drop(tx);
            let stream_cpu = cpu_per_step(cpu, count);
            print_latency(
                "Step on a stream:",
                p50_p99(lat),
                &format!("lockstep StreamSteps requests, {count} calls, {stream_cpu}"),
            );
            print_latency(
                "loopback TCP ping-pong:",
                tcp_ping_pong(count as usize),
                "64 bytes each way, two threads, blocking reads: the floor under a round trip here",
            );
        }

        // StepBatch.
        let mut ids = Vec::new();
        if any_batch || part("pipelined") || part("streambatch") {
            let t = Instant::now();
            for k in 0..1024 {
                ids.push(create_episode(&mut c, request(10 + k)).await.0);
            }
            println!(
                "CreateEpisode:           {:>9.1} µs each (1024 calls)",
                t.elapsed().as_secs_f64() * 1e6 / 1024.0
            );
        }
        // A request in either form: one StepBatchItem per item, or packed (ids and actions).
        let batch = |size: usize, calls: u64, detail: pb::ResultDetail, ids: &[String], packed| {
            let mut r = pb::StepBatchRequest {
                auto_reset: pb::AutoReset::Off as i32,
                detail: detail as i32,
                ..Default::default()
            };
            for (j, id) in ids[..size].iter().enumerate() {
                let a = action(j as u64, calls);
                if packed {
                    r.episode_ids.push(id.clone());
                    r.actions.extend_from_slice(&a);
                } else {
                    r.items.push(pb::StepBatchItem {
                        episode_id: id.clone(),
                        action: a.to_vec(),
                    });
                }
            }
            r
        };
        let form = |detail: pb::ResultDetail, packed: bool| {
            let detail = match detail {
                pb::ResultDetail::Full => "",
                pb::ResultDetail::Vector => ", VECTOR",
                pb::ResultDetail::Columns => ", COLUMNS",
            };
            format!("{detail}{}", if packed { ", packed" } else { "" })
        };
        // The best StepBatch(256) and StepBatch(1024) rates, over forms.
        let (mut best256, mut best1024) = (None::<f64>, None::<f64>);
        let best = |slot: &mut Option<f64>, rate: f64| *slot = Some(slot.unwrap_or(0.0).max(rate));
        if any_batch {
            for (size, detail, packed) in [
                (1usize, pb::ResultDetail::Full, false),
                (16, pb::ResultDetail::Full, false),
                (256, pb::ResultDetail::Full, false),
                (256, pb::ResultDetail::Vector, false),
                (256, pb::ResultDetail::Columns, false),
                (256, pb::ResultDetail::Columns, true),
                (1024, pb::ResultDetail::Columns, true),
            ] {
                if !form_runs(size, packed) {
                    continue;
                }
                let mut calls = 0u64;
                let cpu = cpu_time();
                let t = Instant::now();
                while t.elapsed() < budget {
                    c.step_batch(batch(size, calls, detail, &ids, packed))
                        .await
                        .unwrap();
                    calls += 1;
                }
                let elapsed = t.elapsed();
                let rate = (calls * size as u64) as f64 / elapsed.as_secs_f64();
                match size {
                    256 => best(&mut best256, rate),
                    1024 => best(&mut best1024, rate),
                    _ => {}
                }
                let name = form(detail, packed);
                println!(
                    "StepBatch({size:>4}{name}):{:>pad$}{:>12.0} env-steps/s  ({} calls, {:.1} µs/call, {}; {:.3} of the model)",
                    "",
                    rate,
                    calls,
                    elapsed.as_secs_f64() * 1e6 / calls as f64,
                    cpu_per_step(cpu, calls * size as u64),
                    ratio(rate),
                    pad = 18usize.saturating_sub(name.len()),
                );
            }
        }
        // Two StepBatch(128) calls in flight on the connection (two disjoint episode sets),
        // so that the client's encoding and decoding overlap the server's stepping.
        if part("pipelined") {
            let (first, second) = ids[..256].split_at(128);
            let (first, second) = (first.to_vec(), second.to_vec());
            let mut c2 = c.clone();
            for (detail, packed) in [
                (pb::ResultDetail::Full, false),
                (pb::ResultDetail::Columns, false),
                (pb::ResultDetail::Columns, true),
            ] {
                let name = form(detail, packed);
                let mut calls = 0u64;
                let cpu = cpu_time();
                let t = Instant::now();
                while t.elapsed() < budget {
                    let a = c.step_batch(batch(128, calls, detail, &first, packed));
                    let b = c2.step_batch(batch(128, calls, detail, &second, packed));
                    let (a, b) = tokio::join!(a, b);
                    a.unwrap();
                    b.unwrap();
                    calls += 2;
                }
                let elapsed = t.elapsed();
                let rate = (calls * 128) as f64 / elapsed.as_secs_f64();
                best(&mut best256, rate);
                println!(
                    "StepBatch(2 x 128 in flight{name}):{:>pad$}{:>8.0} env-steps/s  ({}; {:.3} of the model)",
                    "",
                    rate,
                    cpu_per_step(cpu, calls * 128),
                    ratio(rate),
                    pad = 18usize.saturating_sub(name.len()),
                );
            }
        }

        // StepBatch COLUMNS, packed, as StreamSteps requests: calls without an HTTP/2 stream
        // of their own. `in_flight` disjoint episode sets of `size` items each, each set
        // stepped again as soon as its reply is back (1: lockstep, as a vector env steps).
        if part("streambatch") {
            for (size, in_flight) in [(256usize, 1u64), (128, 2), (1024, 1)] {
                let (tx, mut replies) = open_stream(&mut c, 4).await;
                let set = |tag: u64| {
                    let k = (tag % in_flight) as usize;
                    &ids[k * size..(k + 1) * size]
                };
                let request = |tag: u64| pb::StreamStepsRequest {
                    tag,
                    request: Some(In::StepBatch(batch(
                        size,
                        tag,
                        pb::ResultDetail::Columns,
                        set(tag),
                        true,
                    ))),
                };
                let cpu = cpu_time();
                let t = Instant::now();
                for tag in 0..in_flight {
                    tx.send(request(tag)).await.unwrap();
                }
                let (mut sent, mut got) = (in_flight, 0u64);
                while let Some(reply) = replies.message().await.unwrap() {
                    assert_eq!(reply.tag, got, "replies come in request order");
                    got += 1;
                    if t.elapsed() < budget {
                        tx.send(request(sent)).await.unwrap();
                        sent += 1;
                    } else if got == sent {
                        break;
                    }
                }
                drop(tx);
                let elapsed = t.elapsed();
                let rate = (got * size as u64) as f64 / elapsed.as_secs_f64();
                best(if size == 1024 { &mut best1024 } else { &mut best256 }, rate);
                let name = format!("{in_flight} x {size} in flight on a stream");
                println!(
                    "StepBatch({name}):{:>pad$}{:>8.0} env-steps/s  ({} calls, {}; {:.3} of the model)",
                    "",
                    rate,
                    got,
                    cpu_per_step(cpu, got * size as u64),
                    ratio(rate),
                    pad = 36usize.saturating_sub(name.len()),
                );
            }
        }

        // Stream: requests pipelined (a window of 128 in flight) on one stream.
        if part("stream") {
            let (tx, mut replies) = open_stream(&mut c, 128).await;
            let total = (200_000.0 * scale) as u64;
            let sender_id = id.clone();
            let sender = tokio::spawn(async move {
                for i in 0..total {
                    tx.send(pb::StreamStepsRequest {
                        tag: i,
                        request: Some(In::Step(step(&sender_id, action(3, i)))),
                    })
                    .await
                    .unwrap();
                }
            });
            let cpu = cpu_time();
            let t = Instant::now();
            let mut got = 0u64;
            while let Some(r) = replies.message().await.unwrap() {
                assert_eq!(r.tag, got);
                got += 1;
                if got == total {
                    break;
                }
            }
            sender.await.unwrap();
            let rate = got as f64 / t.elapsed().as_secs_f64();
            println!(
                "StreamSteps (pipelined): {:>12.0} steps/s  ({}; {:.3} of the model)",
                rate,
                cpu_per_step(cpu, got),
                ratio(rate),
            );
        }

        let met = |ok: bool| if ok { "met" } else { "NOT met" };
        if let Some((p50, p99)) = unary {
            println!(
                "target unary:            p50 <= 60 µs: {}; p99 <= 150 µs: {}",
                met(p50 <= Duration::from_micros(60)),
                met(p99 <= Duration::from_micros(150)),
            );
        }
        if let (Some(b256), Some(b1024)) = (best256, best1024) {
            println!(
                "target StepBatch:        (256, best form) {b256:.0} >= 1 M: {}, {:.3} of the model >= 0.2: {}; (1024) {b1024:.0} >= 1.5 M: {}",
                met(b256 >= 1e6),
                ratio(b256),
                met(ratio(b256) >= 0.2),
                met(b1024 >= 1.5e6),
            );
        }
    });
    // The client's connection goes first, so that the server's drain does not wait for it.
    drop(client_rt);
    server_rt.block_on(server.stop()).unwrap();
}
