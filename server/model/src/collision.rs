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
