//! Lifecycle: idle eviction, forks from snapshots, StepBatch autoreset modes, and the
//! graceful drain.

use std::time::{Duration, Instant};

use explorer_model::{Episode, Params};
use explorer_server::service::{Limits, ServerConfig};
use explorer_tests::*;
use tonic::Code;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_episodes_are_evicted_and_touched_ones_kept() {
    let server = TestServer::start_with_metrics(ServerConfig {
        limits: Limits {
            idle_timeout: Some(Duration::from_millis(300)),
            ..ServerConfig::default().limits
        },
        ..ServerConfig::default()
    })
    .await;
    let mut c = server.client().await;
    let (idle, _) = create_episode(&mut c, create(1, 100_000)).await;
    let (busy, _) = create_episode(&mut c, create(2, 100_000)).await;
    let start = Instant::now();
    // For a while, touch both (Observe counts as use): neither may go.
    while start.elapsed() < Duration::from_millis(600) {
        c.step(step(&busy, [0.0, 0.0])).await.unwrap();
        c.observe(pb::ObserveRequest {
            episode_id: idle.clone(),
        })
        .await
        .expect("a touched episode is kept past the idle timeout");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let evicted = c
        .list_episodes(pb::ListEpisodesRequest {})
        .await
        .unwrap()
        .into_inner();
    // Then touch only `busy` and wait (bounded) for `idle` to go; ListEpisodes touches none.
    assert_eq!(evicted.episodes.len(), 2, "both still held while touched");
    let gone = loop {
        c.step(step(&busy, [0.0, 0.0])).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        let listed = c
            .list_episodes(pb::ListEpisodesRequest {})
            .await
            .unwrap()
            .into_inner();
        if listed.episodes.len() == 1 {
            break listed;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "eviction happens"
        );
    };
    assert_eq!(gone.episodes[0].episode_id, busy);
    let e = c.step(step(&idle, [0.0, 0.0])).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let metrics = scrape(server.metrics_addr.unwrap()).await;
    assert!(
        metrics.contains("explorer_evicted_episodes_total 1"),
        "{metrics}"
    );
    assert!(metrics.contains("explorer_active_episodes 1"), "{metrics}");
    assert!(
        metrics.contains("explorer_rpc_errors_total{method=\"Step\",code=\"NOT_FOUND\"} 1"),
        "{metrics}"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fork_from_a_snapshot_continues_bit_identically() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let mut request = create(21, 400);
    request.privileged_info = true;
    let (id, _) = create_episode(&mut c, request).await;
    for i in 0..30 {
        c.step(step(&id, action(5, i))).await.unwrap();
    }
    let snap = c
        .snapshot(pb::SnapshotRequest {
            episode_id: id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(snap.step, 30);
    let fork = c
        .restore(pb::RestoreRequest {
            snapshot: snap.snapshot.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    let fork_id = fork.episode.as_ref().unwrap().episode_id.clone();
    assert_ne!(fork_id, id);
    assert!(fork.episode.unwrap().privileged_info);
    let current = fork.current.unwrap();
    assert_eq!(current.info.as_ref().unwrap().step, 30);

    // Step the original on, then the fork with the same actions: identical, and the fork's
    // steps do not move the original.
    let mut original = Vec::new();
    for i in 30..80 {
        let r = c.step(step(&id, action(5, i))).await.unwrap().into_inner();
        original.push(r.result.unwrap());
    }
    for (k, i) in (30..80).enumerate() {
        let r = c
            .step(step(&fork_id, action(5, i)))
            .await
            .unwrap()
            .into_inner()
            .result
            .unwrap();
        assert_eq!(
            bits(&r.observation.as_ref().unwrap().vector),
            bits(&original[k].observation.as_ref().unwrap().vector),
            "step {i}"
        );
        assert_eq!(r.reward.to_bits(), original[k].reward.to_bits());
    }
    let o = observe(&mut c, &id).await;
    assert_eq!(o.info.unwrap().step, 80);
    // The bytes are the model's own: an in-process restore agrees.
    let mut local = Episode::restore(&snap.snapshot).unwrap();
    let want = local.step(action(5, 30)).unwrap();
    assert_eq!(
        bits(&original[0].observation.as_ref().unwrap().vector),
        bits(&want.observation.to_vector())
    );
    server.stop().await.unwrap();
}

fn batch_of(id: &str, i: u64, mode: pb::AutoReset) -> pb::StepBatchRequest {
    pb::StepBatchRequest {
        items: vec![pb::StepBatchItem {
            episode_id: id.to_owned(),
            action: action(8, i).to_vec(),
        }],
        auto_reset: mode as i32,
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn same_step_autoreset_keeps_the_final_observation() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(31, 3)).await;
    let p = Params {
        step_limit: 3,
        ..Params::default()
    };
    let mut local = Episode::new(p, 31).unwrap();
    for i in 0..7u64 {
        let r = c
            .step_batch(batch_of(&id, i, pb::AutoReset::SameStep))
            .await
            .unwrap()
            .into_inner();
        let item = &r.results[0];
        let result = item.result.as_ref().expect("always a transition");
        let want = local.step(action(8, i)).unwrap();
        assert_eq!(
            bits(&result.observation.as_ref().unwrap().vector),
            bits(&want.observation.to_vector()),
            "the final observation is not replaced (call {i})"
        );
        if i % 3 == 2 {
            assert!(result.truncated);
            assert_eq!(result.outcome(), pb::Outcome::Timeout);
            let reset = item.reset.as_ref().expect("reset in the same call");
            assert_eq!(reset.info.as_ref().unwrap().step, 0);
            local.reset(None);
            assert_eq!(
                bits(&reset.observation.as_ref().unwrap().vector),
                bits(&local.observation().to_vector())
            );
        } else {
            assert!(item.reset.is_none());
            assert!(!result.truncated);
        }
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn next_step_autoreset_resets_on_the_following_call() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(32, 2)).await;
    let p = Params {
        step_limit: 2,
        ..Params::default()
    };
    let mut local = Episode::new(p, 32).unwrap();
    // Calls 0, 1 step (1 ends it), call 2 resets only, calls 3, 4 step, call 5 resets.
    for i in 0..6u64 {
        let r = c
            .step_batch(batch_of(&id, i, pb::AutoReset::NextStep))
            .await
            .unwrap()
            .into_inner();
        let item = &r.results[0];
        if i % 3 == 2 {
            assert!(item.result.is_none(), "call {i} resets instead of stepping");
            let reset = item.reset.as_ref().unwrap();
            local.reset(None);
            assert_eq!(
                bits(&reset.observation.as_ref().unwrap().vector),
                bits(&local.observation().to_vector())
            );
        } else {
            assert!(item.reset.is_none());
            let want = local.step(action(8, i)).unwrap();
            let got = item.result.as_ref().unwrap();
            assert_eq!(got.truncated, i % 3 == 1);
            assert_eq!(
                bits(&got.observation.as_ref().unwrap().vector),
                bits(&want.observation.to_vector())
            );
        }
    }
    // Without autoreset the ended episode refuses.
    for i in 6..8 {
        c.step_batch(batch_of(&id, i, pb::AutoReset::Off))
            .await
            .unwrap();
    }
    let e = c
        .step_batch(batch_of(&id, 8, pb::AutoReset::Off))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    let e = c
        .step_batch(batch_of(&id, 8, pb::AutoReset::SameStep))
        .await
        .unwrap_err();
    assert_eq!(
        e.code(),
        Code::FailedPrecondition,
        "ended outside the batch"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_drains_open_streams_and_stops() {
    let server = TestServer::start(ServerConfig {
        drain_timeout: Duration::from_secs(5),
        ..ServerConfig::default()
    })
    .await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(1, 100)).await;
    let (tx, mut replies) = open_stream(&mut c, 4).await;
    tx.send(pb::StreamStepsRequest {
        tag: 1,
        request: Some(pb::stream_steps_request::Request::Step(step(
            &id,
            [0.0, 0.0],
        ))),
    })
    .await
    .unwrap();
    assert_eq!(replies.message().await.unwrap().unwrap().tag, 1);
    // The client keeps its side open; the drain must end the stream anyway.
    let start = Instant::now();
    let stopping = tokio::spawn(server.stop());
    let end = replies.message().await;
    match end {
        Err(status) => assert_eq!(status.code(), Code::Unavailable, "{status:?}"),
        Ok(other) => panic!("expected UNAVAILABLE, got {other:?}"),
    }
    stopping.await.unwrap().unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "drained before the deadline"
    );
    drop(tx);
}
