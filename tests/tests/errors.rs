//! The error model: every status code the service returns, each naming the field and the
//! allowed range; a failed call changes nothing; no input wedges the server.

use explorer_tests::*;
use tonic::Code;

fn item(id: &str, action: Vec<f64>) -> pb::StepBatchItem {
    pb::StepBatchItem {
        episode_id: id.to_owned(),
        action,
    }
}

fn batch(items: Vec<pb::StepBatchItem>) -> pb::StepBatchRequest {
    pb::StepBatchRequest {
        items,
        auto_reset: pb::AutoReset::Off as i32,
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_ids_are_not_found() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let ghost = "ep-00000000-99";
    let e = c.step(step(ghost, [0.0, 0.0])).await.unwrap_err();
    assert_status(&e, Code::NotFound, None, ghost);
    let e = c
        .reset(pb::ResetRequest {
            episode_id: ghost.into(),
            seed: None,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = c
        .observe(pb::ObserveRequest {
            episode_id: "nonsense".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    for e in [
        c.snapshot(pb::SnapshotRequest {
            episode_id: ghost.into(),
        })
        .await
        .unwrap_err(),
        c.get_state(pb::GetStateRequest {
            episode_id: ghost.into(),
        })
        .await
        .unwrap_err(),
    ] {
        assert_eq!(e.code(), Code::NotFound);
    }
    let (id, _) = create_episode(&mut c, create(1, 10)).await;
    c.close_episode(pb::CloseEpisodeRequest {
        episode_id: id.clone(),
    })
    .await
    .unwrap();
    let e = c
        .close_episode(pb::CloseEpisodeRequest {
            episode_id: id.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = c.step(step(&id, [0.0, 0.0])).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "a closed id is gone");
    let e = c
        .step_batch(batch(vec![item(ghost, vec![0.0, 0.0])]))
        .await
        .unwrap_err();
    assert_status(&e, Code::NotFound, None, ghost);
    // An empty id is malformed rather than unknown.
    let e = c.step(step("", [0.0, 0.0])).await.unwrap_err();
    assert_status(&e, Code::InvalidArgument, Some("episode_id"), "is empty");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_actions_are_invalid_arguments() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(1, 10)).await;
    for (action, field, allowed) in [
        (vec![], "action", "has 0 values: allowed exactly 2"),
        (vec![0.1], "action", "has 1 values: allowed exactly 2"),
        (
            vec![0.1, 0.2, 0.3],
            "action",
            "has 3 values: allowed exactly 2",
        ),
        (vec![f64::NAN, 0.0], "action[0]", "allowed a finite number"),
        (
            vec![0.0, f64::INFINITY],
            "action[1]",
            "allowed a finite number",
        ),
        (
            vec![0.0, f64::NEG_INFINITY],
            "action[1]",
            "allowed a finite number",
        ),
    ] {
        let e = c
            .step(pb::StepRequest {
                episode_id: id.clone(),
                action,
            })
            .await
            .unwrap_err();
        assert_status(&e, Code::InvalidArgument, Some(field), allowed);
    }
    // Nothing was stepped; finite out-of-range values are clipped, not refused.
    let r = c.step(step(&id, [5.0, -1e300])).await.unwrap().into_inner();
    assert_eq!(r.result.unwrap().info.unwrap().step, 1);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_parameters_name_the_field_and_range() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let with = |o: pb::Parameters| pb::CreateEpisodeRequest {
        overrides: Some(o),
        ..Default::default()
    };
    let cases: Vec<(pb::CreateEpisodeRequest, &str, &str)> = vec![
        (
            with(pb::Parameters {
                tau: Some(0.05),
                ..Default::default()
            }),
            "overrides.tau",
            "Appendix A bound",
        ),
        (
            with(pb::Parameters {
                v_max: Some(f64::NAN),
                ..Default::default()
            }),
            "overrides.v_max",
            "a finite number > 0",
        ),
        (
            with(pb::Parameters {
                n_f: Some(0.5),
                ..Default::default()
            }),
            "overrides.n_f",
            "[1, 100]",
        ),
        (
            with(pb::Parameters {
                station_body_radius: Some(-1.0),
                ..Default::default()
            }),
            "overrides.station_body_radius",
            "> 0",
        ),
        (
            with(pb::Parameters {
                step_limit: Some(0),
                ..Default::default()
            }),
            "overrides.step_limit",
            ">= 1",
        ),
        (
            with(pb::Parameters {
                spawn_half_width: Some(9.0),
                ..Default::default()
            }),
            "overrides.spawn_half_width",
            "[0, 7.5] km",
        ),
        (
            with(pb::Parameters {
                collision_sampling: Some(7),
                ..Default::default()
            }),
            "overrides.collision_sampling",
            "COLLISION_SAMPLING_SWEPT",
        ),
        (
            pb::CreateEpisodeRequest {
                timing: Some(pb::create_episode_request::Timing::Custom(
                    pb::CustomTiming {
                        tau: f64::INFINITY,
                        step_limit: 10,
                    },
                )),
                ..Default::default()
            },
            "custom.tau",
            "(Appendix A bound, 2] s",
        ),
        (
            pb::CreateEpisodeRequest {
                timing: Some(pb::create_episode_request::Timing::Level(9)),
                ..Default::default()
            },
            "level",
            "LEVEL_D0..LEVEL_D3",
        ),
        (
            pb::CreateEpisodeRequest {
                rule_set: 5,
                ..Default::default()
            },
            "rule_set",
            "RULE_SET_PHYSICAL",
        ),
        // A default that an override makes invalid is reported under its own name.
        (
            with(pb::Parameters {
                zeta_max: Some(0.01),
                ..Default::default()
            }),
            "zeta_min",
            "[0, zeta_max]",
        ),
    ];
    for (request, field, allowed) in cases {
        let e = c.create_episode(request).await.unwrap_err();
        assert_status(&e, Code::InvalidArgument, Some(field), allowed);
    }
    let listed = c
        .list_episodes(pb::ListEpisodesRequest {})
        .await
        .unwrap()
        .into_inner();
    assert!(
        listed.episodes.is_empty(),
        "no failed call created anything"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batches_are_all_or_nothing() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (a, _) = create_episode(&mut c, create(1, 2)).await;
    let (b, _) = create_episode(&mut c, create(2, 100)).await;
    let steps_of = |r: pb::ObserveResponse| r.info.unwrap().step;

    let e = c
        .step_batch(batch(vec![
            item(&a, vec![0.0, 0.0]),
            item(&b, vec![0.0, f64::NAN]),
        ]))
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::InvalidArgument,
        Some("items[1].action[1]"),
        "finite",
    );
    let e = c
        .step_batch(batch(vec![item(&a, vec![0.0, 0.0]), item(&b, vec![0.0])]))
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::InvalidArgument,
        Some("items[1].action"),
        "exactly 2",
    );
    let e = c
        .step_batch(batch(vec![
            item(&a, vec![0.0, 0.0]),
            item(&b, vec![0.0, 0.0]),
            item(&a, vec![0.0, 0.0]),
        ]))
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::InvalidArgument,
        Some("items[2].episode_id"),
        "repeats the episode of items[0]",
    );
    let e = c
        .step_batch(pb::StepBatchRequest {
            items: vec![],
            auto_reset: 9,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::InvalidArgument,
        Some("auto_reset"),
        "AUTO_RESET_NEXT_STEP",
    );
    for id in [&a, &b] {
        assert_eq!(
            steps_of(observe(&mut c, id).await),
            0,
            "a refused batch steps nothing"
        );
    }

    // End `a` (step limit 2), then a batch that holds it fails without stepping `b`.
    for _ in 0..2 {
        c.step(step(&a, [0.0, 0.0])).await.unwrap();
    }
    let e = c
        .step_batch(batch(vec![
            item(&b, vec![0.0, 0.0]),
            item(&a, vec![0.0, 0.0]),
        ]))
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::FailedPrecondition,
        None,
        "`items[1]`: the episode has ended",
    );
    assert_eq!(steps_of(observe(&mut c, &b).await), 0);
    // An empty batch is a valid no-op.
    let r = c.step_batch(batch(vec![])).await.unwrap().into_inner();
    assert!(r.results.is_empty());
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn caps_are_resource_exhausted() {
    let server = TestServer::start(capped(3, 2, 1 << 16)).await;
    let mut c = server.client().await;
    let mut ids = Vec::new();
    for seed in 0..3 {
        ids.push(create_episode(&mut c, create(seed, 10)).await.0);
    }
    let e = c.create_episode(create(9, 10)).await.unwrap_err();
    assert_status(&e, Code::ResourceExhausted, None, "maximum of 3 episodes");
    let snap = c
        .snapshot(pb::SnapshotRequest {
            episode_id: ids[0].clone(),
        })
        .await
        .unwrap()
        .into_inner();
    let e = c
        .restore(pb::RestoreRequest {
            snapshot: snap.snapshot.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);

    let e = c
        .step_batch(batch(
            ids.iter().map(|id| item(id, vec![0.0, 0.0])).collect(),
        ))
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::ResourceExhausted,
        None,
        "a batch of 3 items exceeds the server's maximum of 2",
    );

    // A message above the size limit is refused, and the server lives on.
    let huge = pb::StepRequest {
        episode_id: ids[0].clone(),
        action: vec![0.0; 20_000],
    };
    let e = c.step(huge).await.unwrap_err();
    assert_status(
        &e,
        Code::ResourceExhausted,
        None,
        "the limit is: 65536 bytes",
    );
    // In a stream, an oversized request ends the stream with the same status.
    let oversized = pb::StreamStepsRequest {
        tag: 1,
        request: Some(pb::stream_steps_request::Request::Step(pb::StepRequest {
            episode_id: ids[0].clone(),
            action: vec![0.0; 20_000],
        })),
    };
    let mut replies = c
        .stream_steps(tokio_stream::iter(vec![oversized]))
        .await
        .unwrap()
        .into_inner();
    let e = replies.message().await.unwrap_err();
    assert_status(
        &e,
        Code::ResourceExhausted,
        None,
        "the limit is: 65536 bytes",
    );

    // Closing one makes room.
    c.close_episode(pb::CloseEpisodeRequest {
        episode_id: ids[2].clone(),
    })
    .await
    .unwrap();
    c.restore(pb::RestoreRequest {
        snapshot: snap.snapshot,
    })
    .await
    .unwrap();
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn privileged_state_needs_a_privileged_episode() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (plain, reply) = create_episode(&mut c, create(1, 10)).await;
    assert!(reply.reset.unwrap().info.unwrap().truth.is_none());
    let e = c
        .get_state(pb::GetStateRequest {
            episode_id: plain.clone(),
        })
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::FailedPrecondition,
        None,
        "without privileged_info",
    );
    let r = c.step(step(&plain, [0.0, 0.0])).await.unwrap().into_inner();
    assert!(r.result.unwrap().info.unwrap().truth.is_none());

    let mut request = create(1, 10);
    request.privileged_info = true;
    let (privileged, reply) = create_episode(&mut c, request).await;
    let truth = reply.reset.unwrap().info.unwrap().truth.unwrap();
    assert!(truth.behaviour_angle.is_none(), "no action yet");
    let state = c
        .get_state(pb::GetStateRequest {
            episode_id: privileged,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(state.entities.len(), 2);
    assert_eq!(state.entities[0].kind(), pb::EntityKind::Ucav);
    assert_eq!(state.entities[1].kind(), pb::EntityKind::Station);
    let (u, s) = (
        state.entities[0].world_position.unwrap(),
        state.entities[1].world_position.unwrap(),
    );
    let d = ((s.x - u.x).powi(2) + (s.y - u.y).powi(2) + (s.z - u.z).powi(2)).sqrt();
    assert_eq!(d.to_bits(), truth.distance.to_bits());
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stream_errors_are_replies_and_the_stream_goes_on() {
    use pb::stream_steps_request::Request as In;
    use pb::stream_steps_response::Response as Out;
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(1, 10)).await;
    let requests = vec![
        pb::StreamStepsRequest {
            tag: 1,
            request: Some(In::Step(step(&id, [0.0, 0.0]))),
        },
        pb::StreamStepsRequest {
            tag: 2,
            request: Some(In::Step(pb::StepRequest {
                episode_id: id.clone(),
                action: vec![f64::NAN, 0.0],
            })),
        },
        pb::StreamStepsRequest {
            tag: 3,
            request: None,
        },
        pb::StreamStepsRequest {
            tag: 4,
            request: Some(In::Observe(pb::ObserveRequest {
                episode_id: "ep-nope".into(),
            })),
        },
        pb::StreamStepsRequest {
            tag: 5,
            request: Some(In::StepBatch(pb::StepBatchRequest {
                items: vec![item(&id, vec![1.0])],
                auto_reset: 0,
                ..Default::default()
            })),
        },
        pb::StreamStepsRequest {
            tag: 6,
            request: Some(In::Step(step(&id, [0.0, 0.0]))),
        },
    ];
    let mut replies = c
        .stream_steps(tokio_stream::iter(requests))
        .await
        .unwrap()
        .into_inner();
    let mut got = Vec::new();
    while let Some(r) = replies.message().await.unwrap() {
        got.push(r);
    }
    let tags: Vec<u64> = got.iter().map(|r| r.tag).collect();
    assert_eq!(tags, [1, 2, 3, 4, 5, 6]);
    let error = |r: &pb::StreamStepsResponse| match &r.response {
        Some(Out::Error(e)) => e.clone(),
        other => panic!("expected an error, got {other:?}"),
    };
    let e = error(&got[1]);
    assert_eq!(e.code, Code::InvalidArgument as i32);
    assert_eq!(e.field_violations[0].field, "step.action[0]");
    assert_eq!(error(&got[2]).code, Code::InvalidArgument as i32);
    assert_eq!(error(&got[3]).code, Code::NotFound as i32);
    let e = error(&got[4]);
    assert_eq!(e.field_violations[0].field, "step_batch.items[0].action");
    match &got[5].response {
        Some(Out::Step(r)) => assert_eq!(r.result.as_ref().unwrap().info.as_ref().unwrap().step, 2),
        other => panic!("{other:?}"),
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_snapshots_and_extreme_parameters_do_not_hurt_the_server() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(1, 10)).await;
    let good = c
        .snapshot(pb::SnapshotRequest {
            episode_id: id.clone(),
        })
        .await
        .unwrap()
        .into_inner()
        .snapshot;
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0xff;
    let truncated = good[..good.len() / 2].to_vec();
    for bytes in [
        vec![],
        b"EXP1".to_vec(),
        b"garbage!".to_vec(),
        truncated,
        flipped,
    ] {
        match c.restore(pb::RestoreRequest { snapshot: bytes }).await {
            Err(e) => assert_status(&e, Code::InvalidArgument, Some("snapshot"), ""),
            // A flipped byte may still decode into a valid world; it must then step.
            Ok(r) => {
                let fork = r.into_inner().episode.unwrap().episode_id;
                let r = c.step(step(&fork, [0.0, 0.0])).await;
                assert!(
                    r.is_ok() || r.as_ref().unwrap_err().code() == Code::FailedPrecondition,
                    "{r:?}"
                );
            }
        }
    }
    // Extreme but valid parameters step without panicking.
    let request = pb::CreateEpisodeRequest {
        timing: Some(pb::create_episode_request::Timing::Custom(
            pb::CustomTiming {
                tau: 2.0,
                step_limit: 5,
            },
        )),
        overrides: Some(pb::Parameters {
            v_max: Some(1e6),
            g: Some(1e3),
            rho_max: Some(1e4),
            ..Default::default()
        }),
        seed: Some(3),
        ..Default::default()
    };
    let (extreme, _) = create_episode(&mut c, request).await;
    for _ in 0..5 {
        c.step(step(&extreme, [1.0, 1.0])).await.unwrap();
    }
    // The server still serves.
    c.get_server_info(pb::GetServerInfoRequest {})
        .await
        .unwrap();
    server.stop().await.unwrap();
}
