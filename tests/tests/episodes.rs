//! Full episodes over the wire to every outcome, and the trajectory over the wire (unary,
//! batched and streamed) equal to the in-process model bit for bit.

use explorer_model::{direction_to_action, Episode, Level, Outcome, Params, RuleSet, Vec3};
use explorer_tests::*;
use tonic::Code;

fn oracle_action(info: &pb::StepInfo) -> [f64; 2] {
    let los = info
        .truth
        .as_ref()
        .and_then(|t| t.line_of_sight.as_ref())
        .expect("privileged truth");
    direction_to_action(&Vec3::new(los.x, los.y, los.z))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn timeout_ends_a_truncated_episode() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(11, 25)).await;
    let mut last = None;
    for i in 0..25 {
        let r = c.step(step(&id, action(1, i))).await.unwrap().into_inner();
        let r = r.result.unwrap();
        let info = r.info.as_ref().unwrap();
        assert_eq!(info.step, i as u32 + 1);
        if i < 24 {
            assert_eq!(r.outcome(), pb::Outcome::Unspecified, "step {i}");
            assert!(!r.truncated && !r.terminated);
        }
        last = Some(r);
    }
    let last = last.unwrap();
    assert!(last.truncated && !last.terminated);
    assert_eq!(last.outcome(), pb::Outcome::Timeout);
    assert_eq!(last.info.unwrap().outcome(), pb::Outcome::Timeout);
    let err = c.step(step(&id, [0.0, 0.0])).await.unwrap_err();
    assert_status(&err, Code::FailedPrecondition, None, "has ended (timeout)");
    // A reset makes it steppable again, from step 0.
    let reset = c
        .reset(pb::ResetRequest {
            episode_id: id.clone(),
            seed: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(reset.reset.unwrap().info.unwrap().step, 0);
    c.step(step(&id, [0.0, 0.0])).await.unwrap();
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oracle_destroys_the_station() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let mut request = create(5, 400);
    request.privileged_info = true;
    request.overrides = Some(pb::Parameters {
        spawn_half_width: Some(2.0),
        ..Default::default()
    });
    let (id, reply) = create_episode(&mut c, request).await;
    let mut info = reply.reset.unwrap().info.unwrap();
    let mut ended = None;
    for _ in 0..400 {
        let r = c
            .step(step(&id, oracle_action(&info)))
            .await
            .unwrap()
            .into_inner()
            .result
            .unwrap();
        info = r.info.unwrap();
        if r.outcome() != pb::Outcome::Unspecified {
            ended = Some(r);
            break;
        }
    }
    let r = ended.expect("the oracle ends the episode");
    assert_eq!(r.outcome(), pb::Outcome::Destroyed);
    assert!(r.terminated && !r.truncated);
    let info = r.info.unwrap();
    assert!(info.collided);
    assert_eq!(info.reward_terms.unwrap().sacrifice, 100.0);
    assert!(r.reward > 90.0, "{}", r.reward);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn enough_detections_locate_the_station() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let mut request = create(9, 400);
    // A radar that sees across the whole map detects on every step.
    request.overrides = Some(pb::Parameters {
        rho_max: Some(40.0),
        located_after: Some(5),
        ..Default::default()
    });
    let (id, reply) = create_episode(&mut c, request).await;
    let first = reply.reset.unwrap();
    assert!(first.observation.as_ref().unwrap().target_tracked);
    let first_detections = first.info.unwrap().detection_steps;
    assert_eq!(first_detections, 1, "the reset's radar pass detects");
    let mut steps = 0;
    let last = loop {
        steps += 1;
        let r = c
            .step(step(&id, action(3, steps)))
            .await
            .unwrap()
            .into_inner()
            .result
            .unwrap();
        if r.outcome() != pb::Outcome::Unspecified {
            break r;
        }
        assert!(steps < 10);
    };
    assert_eq!(last.outcome(), pb::Outcome::Located);
    assert!(last.terminated && !last.truncated);
    let info = last.info.unwrap();
    assert_eq!(info.detection_steps, 5);
    assert_eq!(info.step, 4, "1 detection at the reset + 4 steps");
    assert!(last.observation.unwrap().track.is_some());
    server.stop().await.unwrap();
}

/// Compares a wire transition with an in-process one, bit for bit.
fn assert_same(wire: &pb::StepResult, local: &explorer_model::StepResult, at: &str) {
    let o = wire.observation.as_ref().unwrap();
    assert_eq!(
        bits(&o.vector),
        bits(&local.observation.to_vector()),
        "{at}"
    );
    let p = o.position.unwrap();
    assert_eq!(
        [p.x.to_bits(), p.y.to_bits(), p.h.to_bits()],
        [
            local.observation.position.x.to_bits(),
            local.observation.position.y.to_bits(),
            local.observation.position.h.to_bits()
        ],
        "{at}"
    );
    assert_eq!(o.target_tracked, local.observation.track.is_some(), "{at}");
    if let (Some(t), Some(lt)) = (&o.track, &local.observation.track) {
        assert_eq!(t.zeta.to_bits(), lt.zeta.to_bits(), "{at}");
        let d = t.displacement.unwrap();
        assert_eq!(bits(&[d.dx, d.dy, d.dh]), bits(&lt.displacement), "{at}");
    }
    assert_eq!(wire.reward.to_bits(), local.reward.to_bits(), "{at}");
    assert_eq!(wire.terminated, local.terminated, "{at}");
    assert_eq!(wire.truncated, local.truncated, "{at}");
    let info = wire.info.as_ref().unwrap();
    assert_eq!(info.step, local.info.step, "{at}");
    assert_eq!(info.detection_steps, local.info.detection_steps, "{at}");
    let truth = info.truth.as_ref().unwrap();
    let lt = local.info.truth.unwrap();
    assert_eq!(truth.distance.to_bits(), lt.distance.to_bits(), "{at}");
    assert_eq!(
        truth.behaviour_angle.map(f64::to_bits),
        Some(lt.behaviour_angle.to_bits()),
        "{at}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wire_trajectories_equal_the_model_bit_for_bit() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let seed = 0xDEAD_BEEF_u64;
    let request = pb::CreateEpisodeRequest {
        timing: Some(pb::create_episode_request::Timing::Level(
            pb::Level::D1 as i32,
        )),
        rule_set: pb::RuleSet::Physical as i32,
        seed: Some(seed),
        privileged_info: true,
        ..Default::default()
    };
    let mut params = Params::for_level(Level::D1, RuleSet::Physical);
    params.privileged_info = true;

    // Three episodes with the same seed: stepped by Step, by StepBatch and by the stream.
    let (a, ra) = create_episode(&mut c, request).await;
    let (b, _) = create_episode(&mut c, request).await;
    let (s, _) = create_episode(&mut c, request).await;
    let mut local = Episode::new(params.clone(), seed).unwrap();
    assert_eq!(
        bits(&ra.reset.unwrap().observation.unwrap().vector),
        bits(&local.observation().to_vector())
    );

    let n = 300;
    let (tx, rx) = tokio::sync::mpsc::channel(n);
    for i in 0..n {
        tx.send(pb::StreamStepsRequest {
            tag: i as u64,
            request: Some(pb::stream_steps_request::Request::Step(step(
                &s,
                action(77, i as u64),
            ))),
        })
        .await
        .unwrap();
    }
    drop(tx);
    let mut replies = c
        .stream_steps(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();

    for i in 0..n {
        let act = action(77, i as u64);
        let want = local.step(act).unwrap();
        let unary = c.step(step(&a, act)).await.unwrap().into_inner();
        assert_same(&unary.result.unwrap(), &want, &format!("Step {i}"));
        let batch = c
            .step_batch(pb::StepBatchRequest {
                items: vec![pb::StepBatchItem {
                    episode_id: b.clone(),
                    action: act.to_vec(),
                }],
                auto_reset: pb::AutoReset::Off as i32,
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        assert_same(
            batch.results[0].result.as_ref().unwrap(),
            &want,
            &format!("StepBatch {i}"),
        );
        let reply = replies.message().await.unwrap().expect("a reply");
        assert_eq!(reply.tag, i as u64, "replies in order");
        match reply.response {
            Some(pb::stream_steps_response::Response::Step(r)) => {
                assert_same(&r.result.unwrap(), &want, &format!("stream {i}"))
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert!(replies.message().await.unwrap().is_none(), "stream ends");
    assert_eq!(local.outcome(), None::<Outcome>);

    // Observe draws no noise: it returns the latest observation again.
    let o = observe(&mut c, &a).await;
    assert_eq!(
        bits(&o.observation.unwrap().vector),
        bits(&local.observation().to_vector())
    );

    // Reset with a seed echoes it and equals a fresh model; without one the stream goes on.
    let r = c
        .reset(pb::ResetRequest {
            episode_id: a.clone(),
            seed: Some(42),
        })
        .await
        .unwrap()
        .into_inner();
    assert!(r.reseeded);
    let reset = r.reset.unwrap();
    assert_eq!(reset.info.as_ref().unwrap().seed, 42);
    local.reset(Some(42));
    assert_eq!(
        bits(&reset.observation.unwrap().vector),
        bits(&local.observation().to_vector())
    );
    let r = c
        .reset(pb::ResetRequest {
            episode_id: a.clone(),
            seed: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert!(!r.reseeded);
    assert_eq!(r.reset.as_ref().unwrap().info.as_ref().unwrap().seed, 42);
    local.reset(None);
    assert_eq!(
        bits(&r.reset.unwrap().observation.unwrap().vector),
        bits(&local.observation().to_vector())
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn server_info_and_specs() {
    let server = TestServer::start_default().await;
    let mut c = server.client().await;
    let info = c
        .get_server_info(pb::GetServerInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(info.protocol_version, "explorer.v1");
    assert_eq!(info.build_version, env!("CARGO_PKG_VERSION"));
    for cap in ["step_batch", "stream_steps", "snapshot", "get_state"] {
        assert!(info.capabilities.iter().any(|c| c == cap), "{cap}");
    }
    assert!(!info.capabilities.iter().any(|c| c == "auth"));
    let names: Vec<&str> = info.rule_sets.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(names, ["paper", "physical"]);
    let taus: Vec<f64> = info.levels.iter().map(|l| l.tau).collect();
    assert_eq!(taus, [1.0, 0.5, 0.2, 0.1]);
    let d = info.default_parameters.unwrap();
    assert_eq!(
        (d.tau, d.step_limit, d.v_max),
        (Some(1.0), Some(400), Some(0.3))
    );
    let obs = info.observation_spec.unwrap();
    assert_eq!(obs.shape, [9]);
    assert_eq!(obs.dtype(), pb::DType::DtypeFloat64);
    let act = info.action_spec.unwrap();
    assert_eq!(
        (act.shape, act.min, act.max),
        (vec![2], vec![-1.0, -1.0], vec![1.0, 1.0])
    );

    let (_, reply) = create_episode(&mut c, create(1, 10)).await;
    let e = reply.episode.unwrap();
    assert_eq!(e.spec_hash, info.spec_hash);
    assert_eq!(e.observation_spec.as_ref().unwrap().element_names.len(), 9);
    assert_eq!(e.parameters.as_ref().unwrap().step_limit, Some(10));
    assert_eq!(e.rule_set(), pb::RuleSet::Paper);
    server.stop().await.unwrap();
}
