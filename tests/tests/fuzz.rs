//! A fuzzer over every RPC of explorer.v1, against the real server in-process on 127.0.0.1.
//! Each case is one request, or one short stream of requests, built either from random bytes
//! (sent raw, so the server's own decoder meets them) or from structured mutations: NaN, ±inf
//! and extreme numbers, unknown enum values, empty, huge and aliased ids, huge repeated
//! fields, and snapshots of real episodes with bytes flipped or cut. Every reply must come
//! within a deadline and must not be INTERNAL or UNKNOWN, and the server must still answer
//! GetServerInfo after every case.
//!
//! It runs for `EXPLORER_FUZZ_SECONDS` (default 10; `scripts/test.sh` runs a minute of it
//! in release mode), from `EXPLORER_FUZZ_SEED` (default fixed), and prints how many requests it
//! made. A failing case prints its seed words, so it can be replayed.

use std::time::{Duration, Instant};

use explorer_tests::raw::{raw_stream, raw_unary};
use explorer_tests::*;
use pb::stream_steps_request::Request as In;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use prost::bytes::Bytes;
use prost::Message;
use tonic::transport::Channel;
use tonic::{Code, Status};

/// The server's message limit.
const MAX_MESSAGE: usize = 4 << 20;

/// The longest any one call may take before it counts as a hang.
const DEADLINE: Duration = Duration::from_secs(10);

/// Every method of the service, in the proto's order.
use explorer_server::service::METHODS;

/// Reads a case's seed words as the values of its request.
struct Words<'a> {
    words: &'a [u64],
    at: usize,
}

impl Words<'_> {
    fn next(&mut self) -> u64 {
        let w = self.words[self.at % self.words.len()];
        self.at += 1;
        // Words read past the end differ from the ones before them.
        w ^ explorer_model::splitmix64((self.at / self.words.len()) as u64)
    }

    fn pick(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    fn chance(&mut self, in_n: u64) -> bool {
        self.pick(in_n) == 0
    }

    fn f64(&mut self) -> f64 {
        match self.pick(14) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 0.0,
            4 => -0.0,
            5 => f64::MAX,
            6 => f64::MIN,
            7 => f64::MIN_POSITIVE,
            8 => 1e-300,
            9 => f64::from_bits(self.next()),
            10 => (self.pick(2001) as f64 - 1000.0) * 1e6,
            _ => (self.pick(4001) as f64 - 2000.0) / 1000.0,
        }
    }

    fn u32(&mut self) -> u32 {
        match self.pick(6) {
            0 => 0,
            1 => u32::MAX,
            2 => self.next() as u32,
            3 => 1,
            _ => self.pick(10_000) as u32,
        }
    }

    fn u64(&mut self) -> u64 {
        match self.pick(4) {
            0 => 0,
            1 => u64::MAX,
            _ => self.next(),
        }
    }

    fn enumeration(&mut self) -> i32 {
        match self.pick(5) {
            0 => self.next() as i32,
            1 => -1,
            _ => self.pick(6) as i32,
        }
    }

    fn values(&mut self, usual: usize) -> Vec<f64> {
        let n = match self.pick(8) {
            0 => 0,
            1 => self.pick(100_000) as usize,
            2 => 1,
            _ => usual,
        };
        (0..n).map(|_| self.f64()).collect()
    }

    fn id(&mut self, known: &[String]) -> String {
        let base = known[self.pick(known.len() as u64) as usize].clone();
        match self.pick(10) {
            0 => String::new(),
            1 => "x".repeat(self.pick(200_000) as usize),
            2 => format!("{base}0"),
            3 => base.to_uppercase(),
            4 => base.replacen('-', "-+", 2),
            5 => format!("ep-{:08x}-{}", self.next() as u32, self.next()),
            6 => String::from_utf8_lossy(&self.next().to_le_bytes()).into_owned(),
            _ => base,
        }
    }

    fn parameters(&mut self) -> pb::Parameters {
        let mut p = pb::Parameters::default();
        macro_rules! maybe {
            ($($f:ident: $v:ident),* $(,)?) => {
                $(if self.chance(4) { p.$f = Some(self.$v()); })*
            };
        }
        maybe!(
            tau: f64, step_limit: u32, v_max: f64, n_f: f64, n_q: f64, g: f64, xi_min: f64,
            rho_max: f64, tau_r: f64, zeta_max: f64, zeta_min: f64, pdps_f: f64, pdps_k: f64,
            pdps_psi_std: f64, track_max_misses: u32, ucav_body_radius: f64,
            ucav_body_height: f64, station_body_radius: f64, station_body_height: f64,
            located_after: u32, spawn_half_width: f64, spawn_h_min: f64, spawn_h_max: f64,
            min_separation: f64,
        );
        if self.chance(4) {
            p.collision_sampling = Some(self.enumeration());
        }
        p
    }

    fn create(&mut self) -> pb::CreateEpisodeRequest {
        pb::CreateEpisodeRequest {
            timing: match self.pick(3) {
                0 => None,
                1 => Some(pb::create_episode_request::Timing::Level(
                    self.enumeration(),
                )),
                _ => Some(pb::create_episode_request::Timing::Custom(
                    pb::CustomTiming {
                        tau: self.f64(),
                        step_limit: self.u32(),
                    },
                )),
            },
            rule_set: self.enumeration(),
            overrides: (!self.chance(3)).then(|| self.parameters()),
            privileged_info: self.chance(2),
            seed: self.chance(2).then(|| self.u64()),
        }
    }

    fn batch(&mut self, known: &[String]) -> pb::StepBatchRequest {
        let n = match self.pick(6) {
            0 => self.pick(3000) as usize,
            _ => self.pick(5) as usize,
        };
        let mut r = pb::StepBatchRequest {
            auto_reset: self.enumeration(),
            detail: self.enumeration(),
            ..Default::default()
        };
        if self.chance(2) {
            r.episode_ids = (0..n).map(|_| self.id(known)).collect();
            r.actions = self.values(2 * n);
        } else {
            r.items = (0..n)
                .map(|_| pb::StepBatchItem {
                    episode_id: self.id(known),
                    action: self.values(2),
                })
                .collect();
        }
        if self.chance(10) {
            r.actions.push(0.0);
        }
        // Requests above the server's message limit are refused before they are decoded
        // (RESOURCE_EXHAUSTED, tested in errors.rs), and the client may see that refusal as a
        // transport reset: keep the fuzzed ones under it, so every reply is the server's.
        while r.encoded_len() > MAX_MESSAGE / 2 {
            let keep = r.items.len().max(r.episode_ids.len()) / 2;
            r.items.truncate(keep);
            r.episode_ids.truncate(keep);
            r.actions.truncate(2 * keep);
        }
        r
    }

    /// A snapshot of a real episode, forged: bytes flipped, cut or appended.
    fn forged(&mut self, snapshot: &[u8]) -> Vec<u8> {
        let mut bytes = snapshot.to_vec();
        for _ in 0..1 + self.pick(4) {
            match self.pick(4) {
                0 if !bytes.is_empty() => {
                    let at = self.pick(bytes.len() as u64) as usize;
                    bytes[at] ^= 1 << self.pick(8);
                }
                1 if !bytes.is_empty() => {
                    let at = self.pick(bytes.len() as u64) as usize;
                    bytes[at] = self.next() as u8;
                }
                2 => bytes.truncate(self.pick(bytes.len() as u64 + 1) as usize),
                _ => bytes.extend(self.next().to_le_bytes()),
            }
        }
        bytes
    }
}

/// Everything a case may refer to: real episode ids and a real snapshot.
struct Pool {
    ids: Vec<String>,
    snapshot: Vec<u8>,
}

/// A case failed: what went wrong.
fn check<T>(
    what: &str,
    reply: Result<Result<T, Status>, tokio::time::error::Elapsed>,
) -> Result<(), String> {
    match reply {
        Err(_) => Err(format!("{what}: no reply within {DEADLINE:?}")),
        Ok(Err(s)) if matches!(s.code(), Code::Internal | Code::Unknown) => {
            Err(format!("{what}: {:?} {}", s.code(), s.message()))
        }
        Ok(_) => Ok(()),
    }
}

/// One structured request of method `m`.
async fn structured(
    c: &mut pb::explorer_client::ExplorerClient<Channel>,
    m: usize,
    w: &mut Words<'_>,
    pool: &Pool,
) -> Result<(), String> {
    let ids = &pool.ids;
    let name = METHODS[m];
    match m {
        0 => check(
            name,
            tokio::time::timeout(DEADLINE, c.get_server_info(pb::GetServerInfoRequest {})).await,
        ),
        1 => check(
            name,
            tokio::time::timeout(DEADLINE, c.create_episode(w.create())).await,
        ),
        2 => {
            let r = pb::ResetRequest {
                episode_id: w.id(ids),
                seed: w.chance(2).then(|| w.u64()),
            };
            check(name, tokio::time::timeout(DEADLINE, c.reset(r)).await)
        }
        3 => {
            let r = pb::StepRequest {
                episode_id: w.id(ids),
                action: w.values(2),
            };
            check(name, tokio::time::timeout(DEADLINE, c.step(r)).await)
        }
        4 => check(
            name,
            tokio::time::timeout(
                DEADLINE,
                c.observe(pb::ObserveRequest {
                    episode_id: w.id(ids),
                }),
            )
            .await,
        ),
        5 => check(
            name,
            tokio::time::timeout(DEADLINE, c.step_batch(w.batch(ids))).await,
        ),
        6 => {
            let n = 1 + w.pick(4);
            let mut requests = Vec::new();
            for tag in 0..n {
                let request = match w.pick(5) {
                    0 => None,
                    1 => Some(In::Step(pb::StepRequest {
                        episode_id: w.id(ids),
                        action: w.values(2),
                    })),
                    2 => Some(In::Reset(pb::ResetRequest {
                        episode_id: w.id(ids),
                        seed: w.chance(2).then(|| w.u64()),
                    })),
                    3 => Some(In::Observe(pb::ObserveRequest {
                        episode_id: w.id(ids),
                    })),
                    _ => Some(In::StepBatch(w.batch(ids))),
                };
                requests.push(pb::StreamStepsRequest { tag, request });
            }
            let call = async {
                let mut replies = c
                    .stream_steps(tokio_stream::iter(requests))
                    .await?
                    .into_inner();
                while let Some(reply) = replies.message().await? {
                    if let Some(pb::stream_steps_response::Response::Error(e)) = reply.response {
                        if matches!(Code::from(e.code), Code::Internal | Code::Unknown) {
                            return Err(Status::new(Code::from(e.code), e.message));
                        }
                    }
                }
                Ok(())
            };
            check(name, tokio::time::timeout(DEADLINE, call).await)
        }
        7 => check(
            name,
            tokio::time::timeout(
                DEADLINE,
                c.snapshot(pb::SnapshotRequest {
                    episode_id: w.id(ids),
                }),
            )
            .await,
        ),
        8 => {
            let snapshot = if w.chance(8) {
                w.values(8).iter().flat_map(|v| v.to_le_bytes()).collect()
            } else {
                w.forged(&pool.snapshot)
            };
            check(
                name,
                tokio::time::timeout(DEADLINE, c.restore(pb::RestoreRequest { snapshot })).await,
            )
        }
        9 => check(
            name,
            tokio::time::timeout(
                DEADLINE,
                c.get_state(pb::GetStateRequest {
                    episode_id: w.id(ids),
                }),
            )
            .await,
        ),
        10 => {
            // Closing a pool episode would empty the pool: close only the others.
            let id = w.id(ids);
            if ids.contains(&id) {
                return Ok(());
            }
            check(
                name,
                tokio::time::timeout(
                    DEADLINE,
                    c.close_episode(pb::CloseEpisodeRequest { episode_id: id }),
                )
                .await,
            )
        }
        11 => check(
            name,
            tokio::time::timeout(DEADLINE, c.list_episodes(pb::ListEpisodesRequest {})).await,
        ),
        _ => check(
            name,
            tokio::time::timeout(
                DEADLINE,
                c.render(pb::RenderRequest {
                    episode_id: w.id(ids),
                }),
            )
            .await,
        ),
    }
}

/// One case of raw bytes to method `m`.
async fn raw(channel: Channel, m: usize, bytes: Vec<u8>) -> Result<(), String> {
    let name = METHODS[m];
    if name == "StreamSteps" {
        let messages = bytes.chunks(97).map(Bytes::copy_from_slice).collect();
        let (replies, status) = tokio::time::timeout(DEADLINE, raw_stream(channel, messages))
            .await
            .map_err(|_| format!("{name} (raw): no reply within {DEADLINE:?}"))?;
        if let Some(s) = status {
            check(
                &format!("{name} (raw)"),
                Ok::<_, tokio::time::error::Elapsed>(Err::<(), _>(s)),
            )?;
        }
        for reply in replies {
            let reply = pb::StreamStepsResponse::decode(reply)
                .map_err(|e| format!("{name} (raw): an undecodable reply: {e}"))?;
            if let Some(pb::stream_steps_response::Response::Error(e)) = reply.response {
                if matches!(Code::from(e.code), Code::Internal | Code::Unknown) {
                    return Err(format!("{name} (raw): {} {}", e.code, e.message));
                }
            }
        }
        return Ok(());
    }
    let reply = tokio::time::timeout(DEADLINE, raw_unary(channel, name, Bytes::from(bytes))).await;
    check(&format!("{name} (raw)"), reply)
}

#[test]
fn no_request_panics_hangs_or_fails_inside_the_server() {
    let seconds: f64 = std::env::var("EXPLORER_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let seed: u64 = std::env::var("EXPLORER_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes),
    );
    let case = (
        0..METHODS.len(),
        any::<bool>(),
        prop::collection::vec(any::<u64>(), 1..48),
        prop::collection::vec(any::<u8>(), 0..600),
    );
    let (executions, failures) = rt.block_on(async {
        let server = TestServer::start(capped(256, 4096, MAX_MESSAGE)).await;
        let channel = server.channel().await;
        let mut c = pb::explorer_client::ExplorerClient::new(channel.clone())
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20);
        let mut ids = Vec::new();
        for seed in 0..4 {
            let mut r = create(seed, 50);
            r.privileged_info = seed % 2 == 0;
            ids.push(create_episode(&mut c, r).await.0);
        }
        let snapshot = c
            .snapshot(pb::SnapshotRequest {
                episode_id: ids[0].clone(),
            })
            .await
            .unwrap()
            .into_inner()
            .snapshot;
        let pool = Pool { ids, snapshot };
        let start = Instant::now();
        let (mut executions, mut failures) = (0u64, Vec::new());
        while start.elapsed().as_secs_f64() < seconds && failures.is_empty() {
            let (m, use_raw, words, bytes) = case.new_tree(&mut runner).unwrap().current();
            let outcome = if use_raw {
                raw(channel.clone(), m, bytes.clone()).await
            } else {
                structured(
                    &mut c,
                    m,
                    &mut Words {
                        words: &words,
                        at: 0,
                    },
                    &pool,
                )
                .await
            };
            executions += 1;
            // The pool's episodes may have been reset or ended; keep them steppable.
            let alive =
                tokio::time::timeout(DEADLINE, c.get_server_info(pb::GetServerInfoRequest {}))
                    .await;
            let outcome = outcome.and_then(|()| match alive {
                Ok(Ok(_)) => Ok(()),
                other => Err(format!("the server stopped answering: {other:?}")),
            });
            if let Err(e) = outcome {
                failures.push(format!(
                    "{e}\n  case: method {}, raw {use_raw}, words {words:?}, bytes {bytes:?}",
                    METHODS[m]
                ));
            }
            // The episode cap is part of the surface, but a full table would make every
            // later create a RESOURCE_EXHAUSTED: close what the cases created.
            if executions % 200 == 0 {
                let listed = c.list_episodes(pb::ListEpisodesRequest {}).await.unwrap();
                for e in listed.into_inner().episodes {
                    if !pool.ids.contains(&e.episode_id) {
                        let _ = c
                            .close_episode(pb::CloseEpisodeRequest {
                                episode_id: e.episode_id,
                            })
                            .await;
                    }
                }
            }
        }
        server.stop().await.unwrap();
        (executions, failures)
    });
    println!(
        "fuzz: {executions} requests in {seconds} s (seed {seed}), {} failures",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(executions > 0);
}
