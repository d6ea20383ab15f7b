//! The protobuf cost of a StepBatch, without a transport: building and encoding a packed
//! request of N ids and actions, decoding it (the server's side), and encoding and decoding its
//! RESULT_DETAIL_COLUMNS reply, µs per message on one thread, at N = 256 and 1024.
//!
//! Run: `cargo bench -p explorer-proto --bench codec`. `cargo test --all-targets` runs it
//! briefly, to prove that it still works.

use std::hint::black_box;
use std::time::{Duration, Instant};

use explorer_model::{Episode, Params};
use explorer_proto::convert::{ColumnsBuilder, Row};
use explorer_proto::v1 as pb;
use prost::Message;

/// µs per call of `f`, over at least `budget`.
fn per_call(budget: Duration, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut n = 0u64;
    while n == 0 || start.elapsed() < budget {
        f();
        n += 1;
    }
    start.elapsed().as_secs_f64() * 1e6 / n as f64
}

/// The reply of one step of `rows` fresh episodes.
fn reply(rows: usize) -> pb::StepBatchResponse {
    let mut columns = ColumnsBuilder::with_capacity(rows);
    for seed in 0..rows as u64 {
        let mut episode = Episode::new(Params::default(), seed).expect("default params");
        let r = episode.step([0.3, 0.1]).expect("a live episode");
        columns.push(&Row::step(&r, seed));
    }
    pb::StepBatchResponse {
        columns: Some(columns.finish()),
        stepped: vec![true; rows],
        ..Default::default()
    }
}

fn main() {
    let quick = !std::env::args().any(|a| a == "--bench");
    let budget = Duration::from_millis(if quick { 5 } else { 1000 });
    println!("explorer.v1 codec bench (prost, one thread, µs per message)");
    for rows in [256usize, 1024] {
        let ids: Vec<String> = (1..=rows).map(|n| format!("ep-1a2b3c4d-{n}")).collect();
        let request = |ids: &[String]| pb::StepBatchRequest {
            episode_ids: ids.to_vec(),
            actions: vec![0.1; 2 * rows],
            detail: pb::ResultDetail::Columns as i32,
            ..Default::default()
        };
        let mut buf = Vec::new();
        let build = per_call(budget, || {
            buf.clear();
            request(&ids).encode(&mut buf).expect("a Vec grows");
        });
        let request_bytes = request(&ids).encode_to_vec();
        let decode_request = per_call(budget, || {
            black_box(pb::StepBatchRequest::decode(&request_bytes[..]).expect("valid"));
        });
        let reply = reply(rows);
        let reply_bytes = reply.encode_to_vec();
        let encode_reply = per_call(budget, || {
            buf.clear();
            reply.encode(&mut buf).expect("a Vec grows");
        });
        let decode_reply = per_call(budget, || {
            black_box(pb::StepBatchResponse::decode(&reply_bytes[..]).expect("valid"));
        });
        println!(
            "StepBatch({rows:>4}): request {:>6} B, built and encoded {build:>6.1}, decoded {decode_request:>6.1}; COLUMNS reply {:>6} B, encoded {encode_reply:>6.1}, decoded {decode_reply:>6.1}; {:.3} µs per item in all",
            request_bytes.len(),
            reply_bytes.len(),
            (build + decode_request + encode_reply + decode_reply) / rows as f64,
        );
    }
}
