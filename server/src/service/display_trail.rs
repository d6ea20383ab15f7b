//! What the display keeps of each served episode: its trajectory, for the web view and the
//! Render call. It is a subscriber of the episode's changes: [`ServedEpisode`] calls
//! [`DisplayTrail::on_change`] after each change it makes, at one named place.
//!
//! [`ServedEpisode`]: super::ServedEpisode

use explorer_model::Episode;

use crate::render::TrajectoryRecorder;

/// Most samples recorded of one episode between resets (a D3 episode has 4001; a sample is
/// 72 bytes, so at most 590 kB an episode): a client that sets a huge step limit cannot grow
/// the server's memory without bound. Past it the trajectory stops growing until the next
/// reset; the current state is always shown.
pub const TRAIL_CAP: usize = 1 << 13;

/// Samples allocated for a new episode's trajectory (a D0 episode has 401).
const TRAIL_ROOM: u32 = 512;

/// The recorded trajectory of one episode, and a count of its changes.
#[derive(Debug)]
pub struct DisplayTrail {
    trail: TrajectoryRecorder,
    /// Counts the recordings, so that a watcher sees any change (a reset included).
    version: u64,
}

impl DisplayTrail {
    /// The trail of a new episode, with its first state recorded.
    pub fn new(episode: &Episode) -> DisplayTrail {
        // Room for an ordinary episode up front (a D0 one whole), so that most never copy
        // their trajectory as it grows; a longer one grows by doubling up to the cap. Not the
        // cap itself: the allocator touches what it hands out, and a table of episodes with
        // huge step limits would hold 590 kB each before taking a step.
        let room = episode.params().step_limit.min(TRAIL_ROOM);
        let mut trail = DisplayTrail {
            trail: TrajectoryRecorder::with_capacity(room),
            version: 0,
        };
        trail.on_change(episode);
        trail
    }

    /// Records the episode's current state: a push of one sample (or a truncation after a
    /// reset or a restore), up to [`TRAIL_CAP`] samples.
    pub fn on_change(&mut self, episode: &Episode) {
        let full = self.trail.samples().len() >= TRAIL_CAP
            && self
                .trail
                .latest()
                .is_some_and(|s| s.step < episode.steps());
        if !full {
            self.trail.record(episode);
        }
        self.version += 1;
    }

    /// The trajectory recorded so far.
    pub fn trajectory(&self) -> &TrajectoryRecorder {
        &self.trail
    }

    /// Counts the recordings of this episode; it changes whenever the episode does.
    pub fn version(&self) -> u64 {
        self.version
    }
}
