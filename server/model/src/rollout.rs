//! Running whole episodes of a policy in-process: the engine of the `baseline` command and of
//! the benchmarks.

use super::episode::Episode;
use super::paper_metrics::{EpisodeRecorder, EpisodeSummary};
use super::params::Params;
use super::policy::{Policy, PolicyKind};
use super::seed::derive_seed;
use super::SimError;

/// The seed of episode `index` of a run with base seed `seed`.
pub fn episode_seed(seed: u64, index: u64) -> u64 {
    derive_seed(seed, 2 * index)
}

/// The seed of the policy that plays episode `index` of a run with base seed `seed`.
pub fn policy_seed(seed: u64, index: u64) -> u64 {
    derive_seed(seed, 2 * index + 1)
}

/// Plays one episode of `policy` from a fresh episode with `params` and `episode_seed` to
/// its end, and summarizes it. The truth is computed for metrics (BHA) whatever
/// `params.privileged_info` says, and given to the policy only if it asks for it.
pub fn play_episode(
    params: &Params,
    episode_seed: u64,
    policy: &mut dyn Policy,
) -> Result<EpisodeSummary, SimError> {
    play_episode_with(params, episode_seed, policy, |_| {})
}

/// Episode `index` of a run of baseline `kind` with base seed `seed`.
pub fn play_baseline(
    params: &Params,
    kind: PolicyKind,
    seed: u64,
    index: u64,
) -> Result<EpisodeSummary, SimError> {
    play_baseline_with(params, kind, seed, index, |_| {})
}

/// [`play_episode`] with `on_state` called on the episode after the reset and after every
/// step (for recording and display); the episode, and so the summary, are the same as
/// without it.
pub fn play_episode_with(
    params: &Params,
    episode_seed: u64,
    policy: &mut dyn Policy,
    mut on_state: impl FnMut(&Episode),
) -> Result<EpisodeSummary, SimError> {
    let mut params = params.clone();
    params.privileged_info = true;
    let mut episode = Episode::new(params, episode_seed)?;
    on_state(&episode);
    let mut recorder = EpisodeRecorder::new(episode.params().step_limit, episode.info().detected);
    let wants_truth = policy.needs_truth();
    let mut observation = episode.observation();
    loop {
        let truth = wants_truth.then(|| episode.truth());
        let action = policy.act(&observation, truth.as_ref());
        let result = episode.step(action)?;
        on_state(&episode);
        recorder.record(&result);
        observation = result.observation;
        if let Some(outcome) = result.info.outcome {
            return Ok(recorder.finish(outcome));
        }
    }
}

/// [`play_baseline`] with `on_state` as in [`play_episode_with`].
pub fn play_baseline_with(
    params: &Params,
    kind: PolicyKind,
    seed: u64,
    index: u64,
    on_state: impl FnMut(&Episode),
) -> Result<EpisodeSummary, SimError> {
    let mut policy = kind.build(policy_seed(seed, index));
    play_episode_with(params, episode_seed(seed, index), policy.as_mut(), on_state)
}
