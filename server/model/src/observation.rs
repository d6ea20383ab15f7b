//! What the attacker observes (Sec. IV-B, Eq. 15 and 20): itself and its own radar's track,
//! never the truth. The privileged truth travels separately in [`Truth`].

use serde::{Deserialize, Serialize};

use std::f64::consts::PI;

use super::geometry::{angle_between, MapPoint, Vec3, DEPTH, HALF_WIDTH, H_MIN, WIDTH};

/// Length of the normalized observation vector of Eq. 20.
pub const OBSERVATION_LEN: usize = 9;

/// The radar track as the attacker sees it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackObservation {
    /// Estimated displacement target − own (dx, dy, dh), km.
    pub displacement: [f64; 3],
    /// Estimated target velocity − own velocity, km/s (OXYZ).
    pub relative_velocity: [f64; 3],
    /// The track's quality factor ζ.
    pub zeta: f64,
}

/// One observation of the attacker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Own position in map coordinates, km.
    pub position: MapPoint,
    /// Own velocity, km/s (OXYZ).
    pub velocity: [f64; 3],
    /// The radar track, while one exists.
    pub track: Option<TrackObservation>,
    /// V_max, km/s, for the normalization of Eq. 20.
    pub v_max: f64,
}

impl Observation {
    /// Whether the attacker's radar holds a track on the target.
    pub fn target_tracked(&self) -> bool {
        self.track.is_some()
    }

    /// Eq. 20: [(x+7.5)/15, (y+7.5)/15, (h−0.5)/7.5, dx/15, dy/15, dh/7.5, dv/V_max ×3].
    /// With no track the displacement is 0 and the relative velocity is −own velocity.
    pub fn to_vector(&self) -> [f64; OBSERVATION_LEN] {
        let (d, dv) = match &self.track {
            Some(t) => (t.displacement, t.relative_velocity),
            None => (
                [0.0; 3],
                [-self.velocity[0], -self.velocity[1], -self.velocity[2]],
            ),
        };
        [
            (self.position.x + HALF_WIDTH) / WIDTH,
            (self.position.y + HALF_WIDTH) / WIDTH,
            (self.position.h - H_MIN) / DEPTH,
            d[0] / WIDTH,
            d[1] / WIDTH,
            d[2] / DEPTH,
            dv[0] / self.v_max,
            dv[1] / self.v_max,
            dv[2] / self.v_max,
        ]
    }
}

/// Privileged truth about the attacker and its target: for training analysis and metrics,
/// never part of the observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// True displacement station − UCAV (dx, dy, dh), km.
    pub displacement: [f64; 3],
    /// True line of sight station − UCAV, km (OXYZ).
    pub line_of_sight: [f64; 3],
    /// True distance, km.
    pub distance: f64,
    /// Behaviour angle q/π ∈ [0, 1] of the last action against the true line of sight at the
    /// moment it was chosen (Sec. VI-D); NaN before the first step.
    pub behaviour_angle: f64,
}

impl Truth {
    /// This truth with the behaviour angle of `decision` (the last action's direction and the
    /// true line of sight when it was chosen), NaN without one.
    pub(crate) fn with_angle(self, decision: Option<(Vec3, Vec3)>) -> Truth {
        Truth {
            behaviour_angle: decision.map_or(f64::NAN, |(d, los)| angle_between(&d, &los) / PI),
            ..self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq20_vector_by_hand() {
        let o = Observation {
            position: MapPoint {
                x: 0.0,
                y: -7.5,
                h: 4.25,
            },
            velocity: [0.3, 0.0, 0.0],
            track: Some(TrackObservation {
                displacement: [1.5, -3.0, 0.75],
                relative_velocity: [-0.3, 0.0, 0.15],
                zeta: 0.2,
            }),
            v_max: 0.3,
        };
        assert_eq!(
            o.to_vector(),
            [0.5, 0.0, 0.5, 0.1, -0.2, 0.1, -1.0, 0.0, 0.5]
        );
        assert!(o.target_tracked());
    }

    #[test]
    fn eq20_without_a_track_assumes_a_static_target() {
        let o = Observation {
            position: MapPoint {
                x: 7.5,
                y: 0.0,
                h: 0.5,
            },
            velocity: [0.0, 0.15, -0.3],
            track: None,
            v_max: 0.3,
        };
        assert_eq!(
            o.to_vector(),
            [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, -0.5, 1.0]
        );
        assert!(!o.target_tracked());
    }
}
