//! `RESULT_DETAIL_COLUMNS`: the results of a StepBatch as a struct of arrays
//! ([`pb::BatchColumns`]) instead of one message per item. Every column is a packed repeated
//! field, so a batch of N items costs a handful of allocations on each side of the wire, not
//! several per item, and a client reads a column (the N × 9 observations, say) with one copy.

use crate::v1 as pb;

use explorer_model::{Episode, Observation, StepInfo, StepResult, OBSERVATION_LEN};

/// One row, as the columns hold it: an observation and its info, with the transition's
/// reward and end flags (0 and false for the row of a reset). Compact, since a batch moves
/// its rows from the threads that stepped them into request order.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    vector: [f64; OBSERVATION_LEN],
    velocity: [f64; 3],
    zeta: f64,
    reward: f64,
    reward_terms: [f64; 3],
    seed: u64,
    step: u32,
    detection_steps: u32,
    outcome: i32,
    target_tracked: bool,
    terminated: bool,
    truncated: bool,
    detected: bool,
    collided: bool,
}

impl Row {
    fn new(
        o: &Observation,
        (reward, terminated, truncated): (f64, bool, bool),
        i: &StepInfo,
        seed: u64,
    ) -> Row {
        let t = &i.reward_terms;
        Row {
            vector: o.to_vector(),
            velocity: o.velocity,
            zeta: o.track.map_or(0.0, |t| t.zeta),
            reward,
            reward_terms: [t.boundary, t.tracking, t.sacrifice],
            seed,
            step: i.step,
            detection_steps: i.detection_steps,
            outcome: pb::Outcome::from(i.outcome) as i32,
            target_tracked: o.target_tracked(),
            terminated,
            truncated,
            detected: i.detected,
            collided: i.collided,
        }
    }

    /// The row of a transition.
    pub fn step(r: &StepResult, seed: u64) -> Row {
        Row::new(
            &r.observation,
            (r.reward, r.terminated, r.truncated),
            &r.info,
            seed,
        )
    }

    /// The row of an episode's current state, as after a reset.
    pub fn reset(episode: &Episode) -> Row {
        Row::new(
            &episode.observation(),
            (0.0, false, false),
            &episode.info(),
            episode.seed(),
        )
    }
}

/// Appends rows to a [`pb::BatchColumns`].
#[derive(Debug)]
pub struct ColumnsBuilder(pb::BatchColumns);

impl ColumnsBuilder {
    /// Empty columns with room for `rows` rows.
    pub fn with_capacity(rows: usize) -> ColumnsBuilder {
        ColumnsBuilder(pb::BatchColumns {
            rows: 0,
            observations: Vec::with_capacity(rows * OBSERVATION_LEN),
            target_tracked: Vec::with_capacity(rows),
            velocities: Vec::with_capacity(rows * 3),
            zeta: Vec::with_capacity(rows),
            rewards: Vec::with_capacity(rows),
            terminated: Vec::with_capacity(rows),
            truncated: Vec::with_capacity(rows),
            outcomes: Vec::with_capacity(rows),
            steps: Vec::with_capacity(rows),
            detected: Vec::with_capacity(rows),
            detection_steps: Vec::with_capacity(rows),
            collided: Vec::with_capacity(rows),
            reward_terms: Vec::with_capacity(rows * 3),
            seeds: Vec::with_capacity(rows),
        })
    }

    /// Appends one row.
    pub fn push(&mut self, row: &Row) {
        let c = &mut self.0;
        c.rows += 1;
        c.observations.extend_from_slice(&row.vector);
        c.target_tracked.push(row.target_tracked);
        c.velocities.extend_from_slice(&row.velocity);
        c.zeta.push(row.zeta);
        c.rewards.push(row.reward);
        c.terminated.push(row.terminated);
        c.truncated.push(row.truncated);
        c.outcomes.push(row.outcome);
        c.steps.push(row.step);
        c.detected.push(row.detected);
        c.detection_steps.push(row.detection_steps);
        c.collided.push(row.collided);
        c.reward_terms.extend_from_slice(&row.reward_terms);
        c.seeds.push(row.seed);
    }

    /// The columns.
    pub fn finish(self) -> pb::BatchColumns {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::{step_result, StepDetail};
    use explorer_model::Params;

    /// Every column of a row holds the same values as the per-item message of the same step.
    #[test]
    fn a_row_matches_the_full_message() {
        let mut episode = Episode::new(Params::default(), 7).unwrap();
        let mut columns = ColumnsBuilder::with_capacity(2);
        columns.push(&Row::reset(&episode));
        let r = episode.step([0.3, -0.2]).unwrap();
        columns.push(&Row::step(&r, episode.seed()));
        let c = columns.finish();
        assert_eq!(c.rows, 2);
        let full = step_result(&r, episode.seed(), StepDetail::Full);
        let (o, info) = (full.observation.unwrap(), full.info.unwrap());
        assert_eq!(c.observations[9..], o.vector[..]);
        assert_eq!(c.target_tracked[1], o.target_tracked);
        let v = o.velocity.unwrap();
        assert_eq!(c.velocities[3..], [v.x, v.y, v.z]);
        assert_eq!(c.zeta[1], o.track.map_or(0.0, |t| t.zeta));
        assert_eq!(
            (c.rewards[1], c.terminated[1], c.truncated[1]),
            (full.reward, full.terminated, full.truncated)
        );
        assert_eq!(c.outcomes[1], info.outcome);
        assert_eq!(c.steps, [0, 1]);
        assert_eq!(c.detected[1], info.detected);
        assert_eq!(c.detection_steps[1], info.detection_steps);
        assert_eq!(c.collided[1], info.collided);
        let t = info.reward_terms.unwrap();
        assert_eq!(c.reward_terms[3..], [t.boundary, t.tracking, t.sacrifice]);
        assert_eq!(c.reward_terms[..3], [0.0; 3]);
        assert_eq!(c.seeds, [7, 7]);
        // The reset row: reward 0 and no end.
        assert_eq!(
            (c.rewards[0], c.terminated[0], c.truncated[0]),
            (0.0, false, false)
        );
        assert_eq!(c.observations.len(), 18);
    }
}
