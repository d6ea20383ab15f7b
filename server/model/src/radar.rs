//! Radar detection (Sec. III-C, Eq. 9–10): radar cross section, detection range and
//! line-of-sight hiding by the Earth's sphere.

use std::f64::consts::FRAC_PI_2;

use super::entity::Signature;
use super::geometry::{angle_between, segment_hits_earth, Vec3};

/// Eq. 9 (corrected, docs/model.md Sec. 4): the RCS seen along the line of sight `los` (from the
/// target to the observer) of a target moving along `heading`.
/// ξ = ξ_min + (1 − ξ_min)·(2θ/π) for θ ≤ π/2, 1 in the tail hemisphere.
pub fn radar_cross_section(signature: &Signature, heading: &Vec3, los: &Vec3) -> f64 {
    match *signature {
        Signature::Isotropic => 1.0,
        Signature::Stealth { xi_min } => {
            let theta = angle_between(heading, los);
            if theta <= FRAC_PI_2 {
                xi_min + (1.0 - xi_min) * (theta / FRAC_PI_2)
            } else {
                1.0
            }
        }
    }
}

/// Sec. III-C-1: a radar of maximum range ρ_max sees an RCS ξ out to ρ_max·ξ^¼, km.
pub fn detection_range(rho_max: f64, rcs: f64) -> f64 {
    rho_max * rcs.sqrt().sqrt()
}

/// Eq. 10: a radar at `observer` sees a target at `target` with RCS `rcs` iff the distance
/// is below ρ_max ξ^¼ and the segment between them stays outside the Earth's sphere.
pub fn detects(observer: &Vec3, target: &Vec3, rho_max: f64, rcs: f64) -> bool {
    let distance = (target - observer).norm();
    distance < detection_range(rho_max, rcs) && !segment_hits_earth(observer, target)
}

/// Eq. 9–10 for a target with `signature` moving along `heading()`: the RCS (and the heading
/// under it) is computed only when the target is within ρ_max at all (ξ ≤ 1 never sees
/// further), which spares the angle and the heading's norm on most steps of a search.
/// Inlined into the radar pass, where the range test is the whole call on most steps.
#[inline]
pub fn sees(
    observer: &Vec3,
    target: &Vec3,
    signature: &Signature,
    heading: impl FnOnce() -> Vec3,
    rho_max: f64,
) -> bool {
    let los = observer - target;
    if los.norm_squared() >= rho_max * rho_max {
        return false;
    }
    detects(
        observer,
        target,
        rho_max,
        radar_cross_section(signature, &heading(), &los),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::MapPoint;

    const STEALTH: Signature = Signature::Stealth { xi_min: 0.004 };

    fn at(x: f64, y: f64, h: f64) -> Vec3 {
        MapPoint { x, y, h }.to_world()
    }

    #[test]
    fn eq9_rcs_nose_on_beam_and_tail() {
        let heading = Vec3::new(1.0, 0.0, 0.0);
        assert_eq!(
            radar_cross_section(&STEALTH, &heading, &Vec3::new(5.0, 0.0, 0.0)),
            0.004
        );
        // θ = 90°: ξ_min + (1 − ξ_min) = 1.
        let beam = radar_cross_section(&STEALTH, &heading, &Vec3::new(0.0, 2.0, 0.0));
        assert!((beam - 1.0).abs() < 1e-15);
        // θ = 45°: 0.004 + 0.996 / 2 = 0.502.
        let half = radar_cross_section(&STEALTH, &heading, &Vec3::new(1.0, 1.0, 0.0));
        assert!((half - 0.502).abs() < 1e-15);
        // Tail hemisphere.
        assert_eq!(
            radar_cross_section(&STEALTH, &heading, &Vec3::new(-1.0, 0.1, 0.0)),
            1.0
        );
        assert_eq!(
            radar_cross_section(&Signature::Isotropic, &heading, &heading),
            1.0
        );
    }

    #[test]
    fn detection_range_by_hand() {
        // 3 · 0.0016^(1/4) = 3 · 0.2 = 0.6 km; RCS 1 → 3 km.
        assert!((detection_range(3.0, 0.0016) - 0.6).abs() < 1e-15);
        assert_eq!(detection_range(3.0, 1.0), 3.0);
    }

    #[test]
    fn sees_applies_the_rcs_of_the_aspect() {
        let ucav = at(0.0, 0.0, 4.0);
        let heading = Vec3::new(1.0, 0.0, 0.0);
        // Nose-on the range is 3 · 0.004^¼ = 3 · 0.251487 = 0.754460 km; from behind it is 3 km.
        let ahead = at(0.8, 0.0, 4.0);
        let behind = at(-2.9, 0.0, 4.0);
        assert!((detection_range(3.0, 0.004) - 0.754_460).abs() < 1e-6);
        assert!(!sees(&ahead, &ucav, &STEALTH, || heading, 3.0));
        assert!(sees(&behind, &ucav, &STEALTH, || heading, 3.0));
        let close_ahead = at(0.7, 0.0, 4.0);
        assert!(sees(&close_ahead, &ucav, &STEALTH, || heading, 3.0));
    }

    #[test]
    fn eq10_range_and_line_of_sight() {
        let a = at(0.0, 0.0, 4.0);
        let near = at(2.9, 0.0, 4.0);
        let far = at(3.1, 0.0, 4.0);
        assert!(detects(&a, &near, 3.0, 1.0));
        assert!(!detects(&a, &far, 3.0, 1.0));
        // A huge radar still cannot see through the Earth.
        let hidden = at(300.0, 0.0, 1.0);
        let low = at(-300.0, 0.0, 1.0);
        assert!(!detects(&low, &hidden, 1e6, 1.0));
    }
}
