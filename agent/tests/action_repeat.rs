//! A held action (docs/agent.md, held actions) against a real explorer-server: one decision of k env
//! steps is the same k steps taken one by one, summed for the agent and kept step by step for
//! the metrics, and an episode that ends inside the hold ends the decision there.

mod common;

use explorer_agent::env::{connect, BatchEnv, EpisodeSpec, Sensed};
use explorer_agent::metrics::EpisodeTracker;
use explorer_model::{Level, Outcome, RuleSet};

use common::ServerProcess;

/// One decision of the episode in slot 0.
fn decide(rt: &tokio::runtime::Runtime, env: &BatchEnv, action: [f64; 2]) -> Sensed {
    let pending = {
        let _guard = rt.enter();
        env.start_step(&[0], &[action])
    };
    let mut out = rt.block_on(env.finish_step(pending)).unwrap();
    assert_eq!(out.len(), 1);
    out.remove(0)
}

#[test]
fn a_held_action_is_its_steps_taken_one_by_one() {
    let server = ServerProcess::start();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let client = rt.block_on(connect(&server.addr.to_string())).unwrap();
    // 25 steps of 0.1 s, held 10 at a time: decisions of 10, 10 and 5 steps.
    let spec = EpisodeSpec {
        level: Level::D3,
        rule_set: RuleSet::Paper,
        step_limit: Some(25),
    };
    let seed = [11];
    let (mut held, first_held) = rt
        .block_on(BatchEnv::create(client.clone(), spec, &seed, false))
        .unwrap();
    held.set_action_repeat(10);
    let (plain, first_plain) = rt
        .block_on(BatchEnv::create(client, spec, &seed, false))
        .unwrap();
    assert_eq!(first_held[0].percept.obs, first_plain[0].percept.obs);
    let mut tracker_held = EpisodeTracker::new(25, 11, &first_held[0]);
    let mut tracker_plain = EpisodeTracker::new(25, 11, &first_plain[0]);

    let mut lengths = Vec::new();
    for action in [[0.3, -0.7], [-1.0, 0.2], [0.9, 0.9]] {
        let h = decide(&rt, &held, action);
        let mut singles: Vec<Sensed> = Vec::new();
        while singles.len() < 10 && singles.last().is_none_or(|s| s.outcome.is_none()) {
            singles.push(decide(&rt, &plain, action));
        }
        let last = singles.last().unwrap();
        lengths.push(h.steps.len());
        // The metrics see every env step of the hold, as the plain episode took them.
        let steps: Vec<_> = singles.iter().map(|s| s.steps[0]).collect();
        assert_eq!(h.steps, steps);
        assert!(h.steps.iter().all(|m| m.behaviour_angle.is_some()));
        // The agent sees the last step's observation, the decision's summed reward (its
        // percept the mean per step) and a detection on any of its steps.
        assert_eq!(h.percept.obs, last.percept.obs);
        assert_eq!(h.percept.tracked, last.percept.tracked);
        assert_eq!(h.truth, last.truth);
        let total: f64 = singles.iter().map(|s| s.reward).sum();
        assert_eq!(h.reward, total);
        assert_eq!(h.percept.reward, (total / singles.len() as f64) as f32);
        assert_eq!(h.detected, singles.iter().any(|s| s.detected));
        assert_eq!((h.outcome, h.terminated), (last.outcome, last.terminated));
        for s in &singles {
            tracker_plain.record(s);
        }
        tracker_held.record(&h);
        if h.outcome.is_some() {
            break;
        }
    }
    // The step limit fell inside the third hold: it ended after 5 of its 10 steps.
    assert_eq!(lengths, [10, 10, 5]);
    let (a, b) = (
        tracker_held.finish(Outcome::Timeout),
        tracker_plain.finish(Outcome::Timeout),
    );
    assert_eq!((a.length, a.mar, a.bha), (b.length, b.mar, b.bha));
    assert_eq!(a.length, 25);
}
