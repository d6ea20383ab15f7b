//! The reward of Sec. V-B (Eq. 21–23), computed from true positions after the move.

use serde::{Deserialize, Serialize};

use super::geometry::{MapPoint, DEPTH, HALF_WIDTH, H_MAX, H_MIN, WIDTH};

/// The three terms of R_t.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RewardTerms {
    /// esR, the boundary penalty, in [−6, 0] (in [−3, 0] when 2 V_max τ < 7.5 km).
    pub boundary: f64,
    /// trR, the tracking term, in [−√3, 1].
    pub tracking: f64,
    /// saR, the sacrifice attack: 100 on collision, else 0.
    pub sacrifice: f64,
}

impl RewardTerms {
    /// R_t = esR + trR + saR.
    pub fn total(&self) -> f64 {
        self.boundary + self.tracking + self.sacrifice
    }
}

/// Reward of a collision (saR).
pub const SACRIFICE_REWARD: f64 = 100.0;

/// Eq. 21 (as the authors' code has it): for each of the six faces,
/// −clip(1 − dist_to_face / l, 0, 1), summed; l = V_max τ.
pub fn boundary_penalty(p: MapPoint, l: f64) -> f64 {
    let faces = [
        p.x + HALF_WIDTH,
        HALF_WIDTH - p.x,
        p.y + HALF_WIDTH,
        HALF_WIDTH - p.y,
        p.h - H_MIN,
        H_MAX - p.h,
    ];
    faces
        .iter()
        .map(|dist| -(1.0 - dist / l).clamp(0.0, 1.0))
        .sum()
}

/// Eq. 22: with D = |(Δx/15, Δy/15, Δh/7.5)|, trR = 1 − D within radar range, else −D.
pub fn tracking_reward(displacement: [f64; 3], distance: f64, rho_max: f64) -> f64 {
    let d = ((displacement[0] / WIDTH).powi(2)
        + (displacement[1] / WIDTH).powi(2)
        + (displacement[2] / DEPTH).powi(2))
    .sqrt();
    if distance < rho_max {
        1.0 - d
    } else {
        -d
    }
}

/// Eq. 21–23 together.
pub fn reward(
    ucav: MapPoint,
    displacement: [f64; 3],
    distance: f64,
    collided: bool,
    l: f64,
    rho_max: f64,
) -> RewardTerms {
    RewardTerms {
        boundary: boundary_penalty(ucav, l),
        tracking: tracking_reward(displacement, distance, rho_max),
        sacrifice: if collided { SACRIFICE_REWARD } else { 0.0 },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq21_boundary_penalty_by_hand() {
        let centre = MapPoint {
            x: 0.0,
            y: 0.0,
            h: 4.25,
        };
        assert_eq!(boundary_penalty(centre, 0.3), 0.0);
        // 0.1 km from x = 7.5 with l = 0.3: −(1 − 1/3) = −2/3.
        let near = MapPoint {
            x: 7.4,
            y: 0.0,
            h: 4.25,
        };
        assert!((boundary_penalty(near, 0.3) + 2.0 / 3.0).abs() < 1e-12);
        // On the corner x = −7.5, y = 7.5, h = 0.5: three faces at −1 each.
        let corner = MapPoint {
            x: -7.5,
            y: 7.5,
            h: 0.5,
        };
        assert_eq!(boundary_penalty(corner, 0.3), -3.0);
    }

    #[test]
    fn eq22_tracking_by_hand() {
        // Δ = (3, 0, 0), distance 3 (not < 3): D = 0.2, trR = −0.2.
        assert!((tracking_reward([3.0, 0.0, 0.0], 3.0, 3.0) + 0.2).abs() < 1e-15);
        // Δ = (1.5, 0, 0.75), distance 1.677: D = sqrt(0.01 + 0.01) = 0.141421, trR = 0.858579.
        let r = tracking_reward([1.5, 0.0, 0.75], 1.677, 3.0);
        assert!((r - (1.0 - 0.02f64.sqrt())).abs() < 1e-15);
    }

    #[test]
    fn eq23_total_with_collision() {
        let r = reward(
            MapPoint {
                x: 0.0,
                y: 0.0,
                h: 4.0,
            },
            [0.0; 3],
            0.0,
            true,
            0.3,
            3.0,
        );
        assert_eq!(r.sacrifice, 100.0);
        assert_eq!(r.total(), 101.0);
    }
}
