//! A classical carpet search: boustrophedon legs along x at a fixed altitude, spaced so the
//! 3 km radar covers the spawn band, switching to pursuit of the radar estimate once a track
//! exists and flying to the last estimate when the track is lost.

use super::{steer_towards, Policy};
use crate::observation::{Observation, Truth};

/// Altitude of the legs, km: the centre of the spawn band [2.125, 5.875]. A station at most
/// 1.875 km above or below is seen out to sqrt(3² − 1.875²) = 2.34 km sideways.
const SEARCH_ALTITUDE: f64 = 4.0;
/// y of the legs, km: 3.6 km apart (1.8 km to either side < 2.34 km), the outer ones 1.8 km
/// inside the spawn square's edge at 7.2 km.
const LEG_Y: [f64; 4] = [-5.4, -1.8, 1.8, 5.4];
/// x of the ends of each leg, km.
const LEG_END_X: f64 = 6.6;
/// A waypoint counts as reached within this horizontal distance, km (about the turn radius at
/// full speed, V_max² / a ≈ 1.15 km, so the UCAV does not circle it).
const REACHED: f64 = 1.0;

/// Carpet search, then pursuit of the estimate.
#[derive(Debug, Clone, Default)]
pub struct Lawnmower {
    waypoints: Vec<[f64; 2]>,
    next: usize,
    last_estimate: Option<[f64; 3]>,
}

impl Lawnmower {
    /// The boustrophedon from the corner nearest (x, y), sweeping to the far side.
    fn plan(x: f64, y: f64) -> Vec<[f64; 2]> {
        let mut legs: Vec<f64> = LEG_Y.to_vec();
        if y > 0.0 {
            legs.reverse();
        }
        let mut start_x = if x > 0.0 { LEG_END_X } else { -LEG_END_X };
        let mut points = Vec::with_capacity(2 * legs.len());
        for ly in legs {
            points.push([start_x, ly]);
            points.push([-start_x, ly]);
            start_x = -start_x;
        }
        points
    }
}

impl Policy for Lawnmower {
    fn act(&mut self, o: &Observation, _: Option<&Truth>) -> [f64; 2] {
        let p = o.position;
        if let Some(t) = &o.track {
            self.last_estimate = Some([
                p.x + t.displacement[0],
                p.y + t.displacement[1],
                p.h + t.displacement[2],
            ]);
            return steer_towards(o.velocity, t.displacement, o.v_max);
        }
        if let Some(e) = self.last_estimate {
            let d = [e[0] - p.x, e[1] - p.y, e[2] - p.h];
            if d[0].hypot(d[1]) > REACHED {
                return steer_towards(o.velocity, d, o.v_max);
            }
            self.last_estimate = None;
        }
        if self.waypoints.is_empty() {
            self.waypoints = Self::plan(p.x, p.y);
            self.next = 0;
        }
        let mut w = self.waypoints[self.next];
        // Waypoints in a row are at least 3.6 km apart (> 2 REACHED), so this advances at most
        // twice (the second when the reversal repeats the last one); the bound is a guard.
        for _ in 0..self.waypoints.len() {
            let distance = (w[0] - p.x).hypot(w[1] - p.y);
            if distance.is_nan() || distance >= REACHED {
                break;
            }
            // Sweep back and forth for as long as the episode lasts.
            self.next = (self.next + 1) % self.waypoints.len();
            if self.next == 0 {
                self.waypoints.reverse();
            }
            w = self.waypoints[self.next];
        }
        steer_towards(
            o.velocity,
            [w[0] - p.x, w[1] - p.y, SEARCH_ALTITUDE - p.h],
            o.v_max,
        )
    }

    fn reset(&mut self, _: u64) {
        *self = Lawnmower::default();
    }
}
