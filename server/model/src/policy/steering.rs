//! Steering towards a point: the acceleration direction that turns the velocity into
//! V_max along the wanted direction.

use crate::geometry::Vec3;
use crate::maneuver::direction_to_action;

/// The action that accelerates along V_max·û − v, û the unit of `towards` (map-frame
/// displacement dx, dy, dh, which at the pole is the OXYZ direction to within 0.1°). Braking
/// is part of it, so close turns tighten.
pub fn steer_towards(velocity: [f64; 3], towards: [f64; 3], v_max: f64) -> [f64; 2] {
    let t = Vec3::from(towards);
    let n = t.norm();
    if n == 0.0 {
        return [0.0, 0.0];
    }
    let wanted = t * (v_max / n) - Vec3::from(velocity);
    if wanted.norm() < 1e-9 {
        direction_to_action(&t)
    } else {
        direction_to_action(&wanted)
    }
}
