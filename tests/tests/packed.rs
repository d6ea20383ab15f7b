//! StepBatch's packed request form (`episode_ids` and `actions`): the same steps, replies and
//! errors as the per-item form, with fields named in its own terms.

use explorer_tests::*;
use tonic::Code;

/// The reply with its episode ids blanked: the two forms step different (twin) episodes.
fn without_ids(mut reply: pb::StepBatchResponse) -> pb::StepBatchResponse {
    for r in &mut reply.results {
        r.episode_id.clear();
    }
    reply
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_packed_form_steps_and_answers_like_items_in_every_mode() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    for mode in [pb::AutoReset::SameStep, pb::AutoReset::NextStep] {
        for detail in [
            pb::ResultDetail::Full,
            pb::ResultDetail::Vector,
            pb::ResultDetail::Columns,
        ] {
            // Twin episodes (same seeds and staggered step limits), one set per form; 150 of
            // each, so that the batch is also stepped in chunks on two threads.
            let (a, b) =
                twin_episodes(&mut c, (0..150u64).map(|j| (500 + j, 2 + (j % 5) as u32))).await;
            for call in 0..9 {
                let by_items = c
                    .step_batch(items_batch(70, &a, call, mode, detail))
                    .await
                    .unwrap()
                    .into_inner();
                let by_packed = c
                    .step_batch(packed(items_batch(70, &b, call, mode, detail)))
                    .await
                    .unwrap()
                    .into_inner();
                let at = format!("{mode:?} {detail:?} call {call}");
                match detail {
                    pb::ResultDetail::Columns => {
                        let (x, y) = (
                            by_items.columns.as_ref().unwrap(),
                            by_packed.columns.as_ref().unwrap(),
                        );
                        assert_eq!(x.rows, 150, "{at}");
                        // Bit patterns: packed columns keep −0.0.
                        assert_eq!(bits(&x.observations), bits(&y.observations), "{at}");
                        assert_eq!(bits(&x.rewards), bits(&y.rewards), "{at}");
                        assert_eq!(without_ids(by_items), without_ids(by_packed), "{at}");
                    }
                    _ => {
                        assert_eq!(by_items.results.len(), 150, "{at}");
                        for (k, r) in by_packed.results.iter().enumerate() {
                            assert_eq!(r.episode_id, b[k], "{at}: item {k} answers for its own id");
                        }
                        assert_eq!(without_ids(by_items), without_ids(by_packed), "{at}");
                    }
                }
            }
            for id in a.iter().chain(&b) {
                c.close_episode(pb::CloseEpisodeRequest {
                    episode_id: id.clone(),
                })
                .await
                .unwrap();
            }
        }
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn packed_errors_name_the_packed_fields() {
    let server = TestServer::start(capped(16, 3, 1 << 20)).await;
    let mut c = server.client().await;
    let (x, _) = create_episode(&mut c, create(1, 10)).await;
    let (y, _) = create_episode(&mut c, create(2, 10)).await;
    let req = |ids: &[&str], actions: Vec<f64>| pb::StepBatchRequest {
        episode_ids: ids.iter().map(|s| s.to_string()).collect(),
        actions,
        ..Default::default()
    };
    let cases: Vec<(pb::StepBatchRequest, Code, Option<&str>, &str)> = vec![
        (
            req(&[&x, &y], vec![0.0, 0.0, 0.5]),
            Code::InvalidArgument,
            Some("actions"),
            "allowed exactly 2 per entry of episode_ids (2 × 2 = 4)",
        ),
        (
            req(&[], vec![0.0, 0.0]),
            Code::InvalidArgument,
            Some("actions"),
            "(2 × 0 = 0)",
        ),
        (
            req(&[&x, &y], vec![0.0, 0.0, 0.1, f64::NAN]),
            Code::InvalidArgument,
            Some("actions[3]"),
            "element 1 of the action of episode_ids[1]",
        ),
        (
            req(&[&x, &y], vec![f64::INFINITY, 0.0, 0.1, 0.2]),
            Code::InvalidArgument,
            Some("actions[0]"),
            "allowed a finite number",
        ),
        (
            req(&[&x, &x], vec![0.0; 4]),
            Code::InvalidArgument,
            Some("episode_ids[1]"),
            "repeats the episode of episode_ids[0]",
        ),
        (
            req(&[&x, ""], vec![0.0; 4]),
            Code::InvalidArgument,
            Some("episode_ids[1]"),
            "is empty",
        ),
        (
            req(&[&x, "ep-00000000-77"], vec![0.0; 4]),
            Code::NotFound,
            None,
            "ep-00000000-77",
        ),
        (
            req(&[&x, &y, &x, &y], vec![0.0; 8]),
            Code::ResourceExhausted,
            None,
            "3",
        ),
        (
            pb::StepBatchRequest {
                items: vec![pb::StepBatchItem {
                    episode_id: x.clone(),
                    action: vec![0.0, 0.0],
                }],
                ..req(&[&y], vec![0.0, 0.0])
            },
            Code::InvalidArgument,
            Some("items"),
            "allowed one form per request",
        ),
    ];
    for (request, code, field, allowed) in cases {
        let e = c.step_batch(request).await.unwrap_err();
        assert_status(&e, code, field, allowed);
    }
    // All or nothing: none of the refused batches stepped an episode.
    for id in [&x, &y] {
        assert_eq!(observe(&mut c, id).await.info.unwrap().step, 0, "{id}");
    }
    // An ended episode is named by its place in episode_ids.
    let (ended, _) = create_episode(&mut c, create(3, 1)).await;
    c.step(step(&ended, [0.0, 0.0])).await.unwrap();
    let e = c
        .step_batch(req(&[&x, &ended], vec![0.0; 4]))
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::FailedPrecondition,
        None,
        "`episode_ids[1]`: the episode has ended",
    );
    // In a stream the path is prefixed with the request's field.
    use pb::stream_steps_request::Request as In;
    use pb::stream_steps_response::Response as Out;
    let (tx, mut replies) = open_stream(&mut c, 4).await;
    tx.send(pb::StreamStepsRequest {
        tag: 1,
        request: Some(In::StepBatch(req(&[&x], vec![0.0]))),
    })
    .await
    .unwrap();
    tx.send(pb::StreamStepsRequest {
        tag: 2,
        request: Some(In::StepBatch(req(&[&x, &y], vec![0.1, 0.2, 0.3, 0.4]))),
    })
    .await
    .unwrap();
    drop(tx);
    let first = replies.message().await.unwrap().unwrap();
    match first.response {
        Some(Out::Error(e)) => {
            assert_eq!(e.code, Code::InvalidArgument as i32);
            assert_eq!(e.field_violations[0].field, "step_batch.actions");
        }
        other => panic!("expected an error, got {other:?}"),
    }
    let second = replies.message().await.unwrap().unwrap();
    match second.response {
        Some(Out::StepBatch(r)) => assert_eq!(r.results.len(), 2),
        other => panic!("expected a StepBatch reply, got {other:?}"),
    }
    server.stop().await.unwrap();
}
