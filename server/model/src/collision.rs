//! Collision between cylindrical bodies (Sec. III-D, Eq. 11) and the two sampling modes of
//! docs/model.md Sec. 6.

use super::geometry::Vec3;
use super::params::Cylinder;

/// L(n): the distance from a cylinder's centre to its surface along unit direction `n`, with
/// c = |n·axis| and s = sqrt(1 − c²): L = min(r / s, (height/2) / c).
pub fn centre_to_surface(body: &Cylinder, axis: &Vec3, n: &Vec3) -> f64 {
    let c = n.dot(axis).abs().min(1.0);
    let s = (1.0 - c * c).sqrt();
    let half = 0.5 * body.height;
    match (s > 0.0, c > 0.0) {
        (true, true) => (body.radius / s).min(half / c),
        (true, false) => body.radius / s,
        _ => half / c,
    }
}

/// Eq. 11: two bodies at `pa` and `pb` collide iff |pa − pb| < L_a(n) + L_b(−n), n the unit
/// vector from a to b. Coincident centres always collide.
pub fn bodies_collide(
    pa: &Vec3,
    body_a: &Cylinder,
    axis_a: &Vec3,
    pb: &Vec3,
    body_b: &Cylinder,
    axis_b: &Vec3,
) -> bool {
    let delta = pb - pa;
    let d = delta.norm();
    if d == 0.0 {
        return true;
    }
    let n = delta / d;
    d < centre_to_surface(body_a, axis_a, &n) + centre_to_surface(body_b, axis_b, &(-n))
}

/// A bound on L(n) in every direction: r + height/2, at least the half-diagonal
/// sqrt(r² + (height/2)²) that L never exceeds.
fn reach(body: &Cylinder) -> f64 {
    body.radius + 0.5 * body.height
}

/// Whether bodies at `pa` and `pb` are too far apart for Eq. 11 to hold whatever their axes:
/// |pa − pb| beyond the sum of their [`reach`]es (widened by 1e-9 of itself, far more than the
/// rounding of L). Where it is true, [`bodies_collide`] is false for any axes, so a caller may
/// skip the test and the axes it needs; it costs no root or division.
pub fn out_of_reach(pa: &Vec3, body_a: &Cylinder, pb: &Vec3, body_b: &Cylinder) -> bool {
    let bound = (reach(body_a) + reach(body_b)) * (1.0 + 1e-9);
    (pb - pa).norm_squared() > bound * bound
}

/// The point of the segment p0 → p1 closest to `q`.
pub fn closest_point_on_segment(p0: &Vec3, p1: &Vec3, q: &Vec3) -> Vec3 {
    let d = p1 - p0;
    let dd = d.norm_squared();
    if dd == 0.0 {
        return *p0;
    }
    let t = ((q - p0).dot(&d) / dd).clamp(0.0, 1.0);
    p0 + d * t
}

#[cfg(test)]
mod tests {
    use super::*;

    const BODY: Cylinder = Cylinder {
        radius: 0.06,
        height: 0.12,
    };

    #[test]
    fn l_of_n_by_hand() {
        let axis = Vec3::new(0.0, 0.0, 1.0);
        // Across the axis: r / 1 = 0.06. Along it: 0.06 / 1 = 0.06 (height/2).
        assert!((centre_to_surface(&BODY, &axis, &Vec3::new(1.0, 0.0, 0.0)) - 0.06).abs() < 1e-15);
        assert!((centre_to_surface(&BODY, &axis, &Vec3::new(0.0, 0.0, -1.0)) - 0.06).abs() < 1e-15);
        // At 45°: c = s = 1/√2 → min(0.06 √2, 0.06 √2) = 0.084853.
        let n = Vec3::new(1.0, 0.0, 1.0).normalize();
        assert!((centre_to_surface(&BODY, &axis, &n) - 0.06 * 2f64.sqrt()).abs() < 1e-15);
        // The code-derived UCAV, 60° off its axis: c = 0.5, s = √3/2:
        // min(0.15 / 0.866025, 0.15 / 0.5) = min(0.173205, 0.3) = 0.173205.
        let ucav = Cylinder {
            radius: 0.15,
            height: 0.30,
        };
        let n = Vec3::new(3f64.sqrt() / 2.0, 0.0, 0.5);
        assert!((centre_to_surface(&ucav, &axis, &n) - 0.3 / 3f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn eq11_threshold_side_by_side() {
        // Two vertical Table 1 cylinders side by side: threshold 0.06 + 0.06 = 0.12 km.
        let up = Vec3::new(0.0, 0.0, 1.0);
        let a = Vec3::zeros();
        assert!(bodies_collide(
            &a,
            &BODY,
            &up,
            &Vec3::new(0.119, 0.0, 0.0),
            &BODY,
            &up
        ));
        assert!(!bodies_collide(
            &a,
            &BODY,
            &up,
            &Vec3::new(0.121, 0.0, 0.0),
            &BODY,
            &up
        ));
        assert!(bodies_collide(&a, &BODY, &up, &a, &BODY, &up));
    }

    #[test]
    fn out_of_reach_only_where_no_axes_collide() {
        // Reach 0.06 + 0.06 = 0.12 km each: beyond 0.24 km no orientation can collide.
        let a = Vec3::zeros();
        assert!(out_of_reach(&a, &BODY, &Vec3::new(0.25, 0.0, 0.0), &BODY));
        assert!(!out_of_reach(&a, &BODY, &Vec3::new(0.2, 0.0, 0.0), &BODY));
        // Corner to corner along the diagonal: L = 0.06 √2 each, 0.1697 km in all, so at
        // 0.169 km they collide and the bound must not say otherwise.
        let n = Vec3::new(1.0, 0.0, 1.0).normalize();
        let up = Vec3::new(0.0, 0.0, 1.0);
        let b = n * 0.169;
        assert!(bodies_collide(&a, &BODY, &up, &b, &BODY, &up));
        assert!(!out_of_reach(&a, &BODY, &b, &BODY));
        // Wherever the bound says out of reach, Eq. 11 agrees, over directions and axes.
        for i in 0..200 {
            let t = f64::from(i) * 0.031;
            let dir = Vec3::new(t.cos() * t.sin(), (2.0 * t).sin(), t.cos()).normalize();
            let axis = Vec3::new((3.0 * t).cos(), 0.5, (5.0 * t).sin()).normalize();
            for d in [0.1, 0.16, 0.17, 0.2, 0.24, 0.2401, 0.3] {
                let b = dir * d;
                if out_of_reach(&a, &BODY, &b, &BODY) {
                    assert!(!bodies_collide(&a, &BODY, &axis, &b, &BODY, &up), "{i} {d}");
                }
            }
        }
    }

    #[test]
    fn closest_point_by_hand() {
        let p = closest_point_on_segment(
            &Vec3::new(0.0, 0.0, 0.0),
            &Vec3::new(1.0, 0.0, 0.0),
            &Vec3::new(0.3, 0.5, 0.0),
        );
        assert!((p - Vec3::new(0.3, 0.0, 0.0)).norm() < 1e-15);
        let end = closest_point_on_segment(
            &Vec3::new(0.0, 0.0, 0.0),
            &Vec3::new(1.0, 0.0, 0.0),
            &Vec3::new(2.0, 0.5, 0.0),
        );
        assert_eq!(end, Vec3::new(1.0, 0.0, 0.0));
    }
}
