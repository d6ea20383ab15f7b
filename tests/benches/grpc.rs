//! The gRPC benchmark: client and server on this machine (the server in-process on its own
//! runtime, the client on another, over loopback TCP). Prints unary Step latency p50/p99,
//! StepBatch env-steps/s at batch 1, 16 and 256, pipelined stream steps/s, and the
//! in-process model's steps/s in the same run for the ratio.
//!
//! Run: `cargo bench -p explorer-tests --bench grpc` (optionally `-- --quick`).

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

fn percentile(sorted: &[Duration], q: f64) -> Duration {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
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

    // The in-process model.
    let mut ep = Episode::new(params(), 1).unwrap();
    let cpu = cpu_time();
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < budget {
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

        // Unary Step latency.
        let (id, _) = create_episode(&mut c, request(1)).await;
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
        let unary_rate = count as f64 / t.elapsed().as_secs_f64();
        let unary_cpu = cpu_per_step(cpu, count);
        lat.sort_unstable();
        println!(
            "unary Step:              p50 {:>6.1} µs   p99 {:>6.1} µs   ({:.0} steps/s, {} calls, {unary_cpu})",
            percentile(&lat, 0.5).as_secs_f64() * 1e6,
            percentile(&lat, 0.99).as_secs_f64() * 1e6,
            unary_rate,
            count
        );

        // StepBatch.
        let mut ids = Vec::new();
        for k in 0..256 {
            ids.push(create_episode(&mut c, request(10 + k)).await.0);
        }
        let mut batch_rates = Vec::new();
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
        for (size, detail, packed) in [
            (1usize, pb::ResultDetail::Full, false),
            (16, pb::ResultDetail::Full, false),
            (256, pb::ResultDetail::Full, false),
            (256, pb::ResultDetail::Vector, false),
            (256, pb::ResultDetail::Columns, false),
            (256, pb::ResultDetail::Columns, true),
        ] {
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
            batch_rates.push(rate);
            let name = form(detail, packed);
            println!(
                "StepBatch({size:>3}{name}):{:>pad$}{:>12.0} env-steps/s  ({} calls, {:.1} µs/call, {})",
                "",
                rate,
                calls,
                elapsed.as_secs_f64() * 1e6 / calls as f64,
                cpu_per_step(cpu, calls * size as u64),
                pad = 18usize.saturating_sub(name.len()),
            );
        }
        // Two StepBatch(256) calls in flight on the connection (two disjoint episode sets),
        // so that the client's encoding and decoding overlap the server's stepping.
        let (first, second) = ids.split_at(128);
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
            let pipelined = (calls * 128) as f64 / elapsed.as_secs_f64();
            batch_rates.push(pipelined);
            println!(
                "StepBatch(2 x 128 in flight{name}):{:>pad$}{:>8.0} env-steps/s  ({})",
                "",
                pipelined,
                cpu_per_step(cpu, calls * 128),
                pad = 18usize.saturating_sub(name.len()),
            );
        }

        // Stream: requests pipelined (a window of 128 in flight) on one stream.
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
        let stream_rate = got as f64 / t.elapsed().as_secs_f64();
        println!(
            "StreamSteps (pipelined): {:>12.0} steps/s  ({})",
            stream_rate,
            cpu_per_step(cpu, got)
        );
        // The best of the StepBatch(256) forms (FULL, VECTOR, COLUMNS; one call of 256 or two
        // of 128 in flight) for the target.
        let best = batch_rates[2..].iter().copied().fold(0.0, f64::max);
        println!(
            "ratios to the model:     unary {:.3}, StepBatch(256) {:.3} (best form {:.3}), stream {:.3}",
            unary_rate / model_rate,
            batch_rates[2] / model_rate,
            best / model_rate,
            stream_rate / model_rate
        );
        println!(
            "targets:                 unary p50 <= 100 µs: {}; StepBatch(256) >= 500k env-steps/s: {} (best form {best:.0})",
            if percentile(&lat, 0.5) <= Duration::from_micros(100) { "met" } else { "NOT met" },
            if best >= 500_000.0 { "met" } else { "NOT met" }
        );
    });
    server_rt.block_on(server.stop()).unwrap();
}
