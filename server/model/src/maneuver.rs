//! Maneuvering (Sec. III-B, Eq. 2–8) and state clipping at the region's faces (Sec. V-A-1).

use std::f64::consts::{FRAC_PI_2, PI};

use super::geometry::{direction, MapPoint, Vec3, HALF_WIDTH, H_MAX, H_MIN};
use super::params::Params;

/// Eq. 2–3: the airborne frame of the UCAV: right wing, nose (unit velocity) and the belly-up
/// normal, orthonormal and right-handed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirborneFrame {
    /// X_c = (sin ψ, −cos ψ, 0), the right wing.
    pub x: Vec3,
    /// Y_c = v̂, the nose.
    pub y: Vec3,
    /// Z_c = (−cos ψ sin θ, −sin ψ sin θ, cos θ).
    pub z: Vec3,
    /// sin θ of the flight-path elevation θ = asin(v̂_z).
    pub sin_theta: f64,
    /// cos θ.
    pub cos_theta: f64,
}

impl AirborneFrame {
    /// Eq. 2–3: the frame of unit direction of motion `nose`, with θ = asin(v̂_z) and
    /// ψ = atan2(v̂_y, v̂_x). The sines and cosines are read off v̂ directly
    /// (sin θ = v̂_z, cos θ = |v̂_xy|, cos ψ = v̂_x/|v̂_xy|, sin ψ = v̂_y/|v̂_xy|), which is the same
    /// frame without the cost of asin, atan2 and two sin_cos.
    pub fn from_direction(nose: &Vec3) -> AirborneFrame {
        let st = nose.z.clamp(-1.0, 1.0);
        let horizontal = nose.x.hypot(nose.y);
        let ct = horizontal.min(1.0);
        // Straight up or down the heading is undefined: ψ = atan2(0, 0) = 0.
        let (sp, cp) = if horizontal > 0.0 {
            (nose.y / horizontal, nose.x / horizontal)
        } else {
            (0.0, 1.0)
        };
        AirborneFrame {
            x: Vec3::new(sp, -cp, 0.0),
            y: Vec3::new(ct * cp, ct * sp, st),
            z: Vec3::new(-cp * st, -sp * st, ct),
            sin_theta: st,
            cos_theta: ct,
        }
    }

    /// Flight-path elevation θ = asin(v̂_z), rad.
    pub fn theta(&self) -> f64 {
        self.sin_theta.asin()
    }

    /// Components of `v` along (X_c, Y_c, Z_c).
    pub fn to_local(&self, v: &Vec3) -> Vec3 {
        Vec3::new(self.x.dot(v), self.y.dot(v), self.z.dot(v))
    }

    /// Eq. 4: the overload box a_max = (g sqrt(n_f² − 1), g (n_q − sin θ), g (n_f − cos θ)),
    /// km/s², symmetric about 0 along each axis of the frame.
    pub fn overload_box(&self, p: &Params) -> Vec3 {
        Vec3::new(
            p.g * (p.n_f * p.n_f - 1.0).sqrt(),
            p.g * (p.n_q - self.sin_theta),
            p.g * (p.n_f - self.cos_theta),
        )
    }
}

/// Sec. III-B: the desired acceleration direction d of an action, azimuth φ = π A₀ and
/// elevation ϑ = (π/2) A₁ in the map frame, after clipping A to [−1, 1]².
pub fn action_direction(action: [f64; 2]) -> Vec3 {
    let a0 = action[0].clamp(-1.0, 1.0);
    let a1 = action[1].clamp(-1.0, 1.0);
    direction(PI * a0, FRAC_PI_2 * a1)
}

/// The action whose direction is `d` (non-zero): the inverse of [`action_direction`].
pub fn direction_to_action(d: &Vec3) -> [f64; 2] {
    let n = d.norm();
    let azimuth = d.y.atan2(d.x);
    let elevation = (d.z / n).clamp(-1.0, 1.0).asin();
    [azimuth / PI, elevation / FRAC_PI_2]
}

/// Eq. 5, Â: the largest acceleration along unit direction `d` inside the overload box
/// `a_max` of `frame` — `d` scaled so that the component with the largest ratio
/// |d_i| / a_max,i reaches its bound exactly.
pub fn max_acceleration_along(frame: &AirborneFrame, a_max: &Vec3, d: &Vec3) -> Vec3 {
    let local = frame.to_local(d);
    let ratio = (local.x.abs() / a_max.x)
        .max(local.y.abs() / a_max.y)
        .max(local.z.abs() / a_max.z);
    d / ratio
}

/// Eq. 8, the speed bound: the replanned acceleration â_r and the new velocity v' = v + â_r τ,
/// with |v'| ≤ V_max.
pub fn speed_bound(v: &Vec3, a_hat: &Vec3, tau: f64, v_max: f64) -> (Vec3, Vec3) {
    let v_new = v + a_hat * tau;
    let eps = v_new.norm() / v_max;
    if eps > 1.0 {
        let v_new = v_new / eps;
        ((v_new - v) / tau, v_new)
    } else {
        (*a_hat, v_new)
    }
}

/// Eq. 6–7, the constant-acceleration model: p' = p + v τ + ½ a τ².
pub fn integrate_position(p: &Vec3, v: &Vec3, a: &Vec3, tau: f64) -> Vec3 {
    p + v * tau + a * (0.5 * tau * tau)
}

/// Which faces of the region a clipped state touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClippedFaces {
    /// Clipped at x = −7.5 or x = 7.5.
    pub x: bool,
    /// Clipped at y = −7.5 or y = 7.5.
    pub y: bool,
    /// Clipped at h = 0.5 or h = 8.0.
    pub h: bool,
}

/// State clipping (Sec. V-A-1, Fig. 9): clip x, y to [−7.5, 7.5] and h to [0.5, 8.0],
/// recompute the 3-D point from the clipped map point, and remove from the velocity its
/// component along the outward normal of every face that was clipped.
pub fn clip_to_region(p: &Vec3, v: &Vec3) -> (Vec3, Vec3, ClippedFaces) {
    let m = MapPoint::from_world(p);
    let cx = m.x.clamp(-HALF_WIDTH, HALF_WIDTH);
    let cy = m.y.clamp(-HALF_WIDTH, HALF_WIDTH);
    let ch = m.h.clamp(H_MIN, H_MAX);
    let faces = ClippedFaces {
        x: cx != m.x,
        y: cy != m.y,
        h: ch != m.h,
    };
    if faces == ClippedFaces::default() {
        return (*p, *v, faces);
    }
    let p_new = MapPoint {
        x: cx,
        y: cy,
        h: ch,
    }
    .to_world();
    let mut v_new = *v;
    if faces.x {
        v_new.x = 0.0;
    }
    if faces.y {
        v_new.y = 0.0;
    }
    if faces.h {
        let up = p_new.normalize();
        v_new -= up * up.dot(&v_new);
    }
    (p_new, v_new, faces)
}

/// The result of one maneuver of a UCAV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Maneuver {
    /// Position after the cycle (clipped), km.
    pub position: Vec3,
    /// Velocity after the cycle (speed-bounded and clipped), km/s.
    pub velocity: Vec3,
    /// The replanned acceleration â_r that was applied, km/s².
    pub acceleration: Vec3,
    /// The overload box of the cycle, km/s², along the cycle's airborne frame.
    pub overload_box: Vec3,
    /// The airborne frame at the start of the cycle.
    pub frame: AirborneFrame,
    /// The faces at which the state was clipped.
    pub clipped: ClippedFaces,
}

/// One cycle of Sec. III-B: from position `p`, velocity `v` (direction of motion `nose`, the
/// last heading if the speed is 0) and desired acceleration direction `d`, fly for τ.
///
/// Inlined into `Episode::step`, its one caller in a step: the call and its by-reference
/// arguments cost about 60 of a step's 1 263 instructions (docs/results/benchmarks.md).
#[inline]
pub fn maneuver(p: &Vec3, v: &Vec3, nose: &Vec3, d: &Vec3, params: &Params) -> Maneuver {
    let frame = AirborneFrame::from_direction(nose);
    let a_max = frame.overload_box(params);
    let a_hat = max_acceleration_along(&frame, &a_max, d);
    let (a_r, v_new) = speed_bound(v, &a_hat, params.tau, params.v_max);
    let p_new = integrate_position(p, v, &a_r, params.tau);
    let (position, velocity, clipped) = clip_to_region(&p_new, &v_new);
    Maneuver {
        position,
        velocity,
        acceleration: a_r,
        overload_box: a_max,
        frame,
        clipped,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    #[test]
    fn eq3_frame_of_level_flight_east_by_hand() {
        // v̂ = +X: θ = 0, ψ = 0 → X_c = (0, −1, 0), Y_c = (1, 0, 0), Z_c = (0, 0, 1).
        let f = AirborneFrame::from_direction(&Vec3::new(1.0, 0.0, 0.0));
        assert!((f.x - Vec3::new(0.0, -1.0, 0.0)).norm() < 1e-15);
        assert!((f.y - Vec3::new(1.0, 0.0, 0.0)).norm() < 1e-15);
        assert!((f.z - Vec3::new(0.0, 0.0, 1.0)).norm() < 1e-15);
    }

    #[test]
    fn eq3_frame_climbing_north_by_hand() {
        // θ = 30°, ψ = 90°: X_c = (1, 0, 0), Y_c = (0, √3/2, 1/2), Z_c = (0, −1/2, √3/2).
        let s3 = 3f64.sqrt() / 2.0;
        let f = AirborneFrame::from_direction(&Vec3::new(0.0, s3, 0.5));
        assert!((f.x - Vec3::new(1.0, 0.0, 0.0)).norm() < 1e-15);
        assert!((f.z - Vec3::new(0.0, -0.5, s3)).norm() < 1e-15);
        assert!((f.x.cross(&f.y) - f.z).norm() < 1e-15, "right-handed");
    }

    #[test]
    fn eq4_overload_box_by_hand() {
        let p = Params::default();
        // Level flight: (9.8 sqrt(63), 9.8 * 8, 9.8 * 7) m/s² = (77.7851, 78.4, 68.6) m/s².
        let f = AirborneFrame::from_direction(&Vec3::new(1.0, 0.0, 0.0));
        let b = f.overload_box(&p);
        close(b.x, 0.0098 * 63f64.sqrt(), 1e-15);
        close(b.x, 0.077_785_089, 1e-9);
        close(b.y, 0.0784, 1e-15);
        close(b.z, 0.0686, 1e-15);
        // Climbing at 30°: (…, 9.8 * 7.5, 9.8 * (8 − √3/2)).
        let f = AirborneFrame::from_direction(&Vec3::new(3f64.sqrt() / 2.0, 0.0, 0.5));
        let b = f.overload_box(&p);
        close(b.y, 0.0735, 1e-15);
        close(b.z, 0.0098 * (8.0 - 3f64.sqrt() / 2.0), 1e-15);
    }

    #[test]
    fn action_maps_to_azimuth_and_elevation() {
        // A = (0.5, 0): φ = π/2 → +Y. A = (0, 1): ϑ = π/2 → +Z. A = (1, 0): φ = π → −X.
        assert!((action_direction([0.5, 0.0]) - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-15);
        assert!((action_direction([0.0, 1.0]) - Vec3::new(0.0, 0.0, 1.0)).norm() < 1e-15);
        assert!((action_direction([1.0, 0.0]) - Vec3::new(-1.0, 0.0, 0.0)).norm() < 1e-15);
        // Out-of-range components are clipped: (3, −7) acts as (1, −1).
        assert_eq!(action_direction([3.0, -7.0]), action_direction([1.0, -1.0]));
        let a = direction_to_action(&Vec3::new(0.0, -2.0, 0.0));
        close(a[0], -0.5, 1e-15);
        close(a[1], 0.0, 1e-15);
    }

    #[test]
    fn eq5_a_hat_along_the_nose_reaches_the_radial_bound() {
        let p = Params::default();
        let f = AirborneFrame::from_direction(&Vec3::new(1.0, 0.0, 0.0));
        let b = f.overload_box(&p);
        let a = max_acceleration_along(&f, &b, &Vec3::new(1.0, 0.0, 0.0));
        assert!((a - Vec3::new(0.0784, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn eq5_a_hat_on_a_diagonal_by_hand() {
        // Level flight east, d = (1, 0, 1)/√2 → local (0, 1/√2, 1/√2); ratios 0.7071/0.0784 and
        // 0.7071/0.0686: the normal axis binds, so â = d · 0.0686 √2 = (0.0686, 0, 0.0686).
        let p = Params::default();
        let f = AirborneFrame::from_direction(&Vec3::new(1.0, 0.0, 0.0));
        let b = f.overload_box(&p);
        let d = Vec3::new(1.0, 0.0, 1.0).normalize();
        let a = max_acceleration_along(&f, &b, &d);
        assert!((a - Vec3::new(0.0686, 0.0, 0.0686)).norm() < 1e-15);
    }

    #[test]
    fn eq8_speed_bound_by_hand() {
        // v = (0.3, 0, 0), â = (0, 0.4, 0), τ = 1: v + âτ = (0.3, 0.4, 0), |·| = 0.5, ε = 5/3,
        // v' = (0.18, 0.24, 0), â_r = (−0.12, 0.24, 0).
        let (a_r, v_new) = speed_bound(
            &Vec3::new(0.3, 0.0, 0.0),
            &Vec3::new(0.0, 0.4, 0.0),
            1.0,
            0.3,
        );
        assert!((v_new - Vec3::new(0.18, 0.24, 0.0)).norm() < 1e-15);
        assert!((a_r - Vec3::new(-0.12, 0.24, 0.0)).norm() < 1e-15);
        // Below the bound nothing is replanned.
        let (a_r, v_new) = speed_bound(
            &Vec3::new(0.1, 0.0, 0.0),
            &Vec3::new(0.05, 0.0, 0.0),
            1.0,
            0.3,
        );
        assert_eq!(a_r, Vec3::new(0.05, 0.0, 0.0));
        assert!((v_new - Vec3::new(0.15, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn eq6_constant_acceleration_position_by_hand() {
        // p = (1, 2, 3), v = (0.3, 0, 0), a = (0, 0.1, 0), τ = 0.5:
        // p' = (1 + 0.15, 2 + 0.0125, 3).
        let p = integrate_position(
            &Vec3::new(1.0, 2.0, 3.0),
            &Vec3::new(0.3, 0.0, 0.0),
            &Vec3::new(0.0, 0.1, 0.0),
            0.5,
        );
        assert!((p - Vec3::new(1.15, 2.0125, 3.0)).norm() < 1e-15);
    }

    #[test]
    fn clipping_at_a_side_and_at_the_ceiling() {
        let out = MapPoint {
            x: 7.8,
            y: 1.0,
            h: 8.3,
        }
        .to_world();
        let v = Vec3::new(0.2, 0.1, 0.15);
        let (p, v2, faces) = clip_to_region(&out, &v);
        assert_eq!(
            faces,
            ClippedFaces {
                x: true,
                y: false,
                h: true
            }
        );
        let m = MapPoint::from_world(&p);
        close(m.x, 7.5, 1e-12);
        close(m.y, 1.0, 1e-12);
        close(m.h, 8.0, 1e-9);
        // x component gone, then the radial component removed.
        assert!(v2.dot(&p.normalize()).abs() < 1e-15);
        // x removed, then the radial removal brings back −0.15 · sin(tilt), tilt ≈ 7.5/6379.5.
        assert!((v2.x + 0.15 * 7.5 / 6379.5).abs() < 1e-5, "{}", v2.x);
        // Inside the region nothing changes.
        let inside = MapPoint {
            x: 0.0,
            y: 0.0,
            h: 4.0,
        }
        .to_world();
        assert_eq!(
            clip_to_region(&inside, &v),
            (inside, v, ClippedFaces::default())
        );
    }
}
