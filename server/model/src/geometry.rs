//! The world of Sec. III-A (Eq. 1): an Earth-centred frame OXYZ whose map centre is the North
//! Pole. Positions are 3-D vectors in OXYZ; the map coordinates (x, y, h) are derived from them.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// 3-D vector in OXYZ, km or km/s.
pub type Vec3 = Vector3<f64>;

/// Earth radius R_e, km.
pub const EARTH_RADIUS: f64 = 6371.0;
/// Half the width of the square task region, km (x, y ∈ [−7.5, 7.5]).
pub const HALF_WIDTH: f64 = 7.5;
/// Width of the task region, km (the normalization of Eq. 20).
pub const WIDTH: f64 = 2.0 * HALF_WIDTH;
/// Lowest altitude of the task region, km.
pub const H_MIN: f64 = 0.5;
/// Highest altitude of the task region, km.
pub const H_MAX: f64 = 8.0;
/// Height of the task region, km (the normalization of Eq. 20).
pub const DEPTH: f64 = H_MAX - H_MIN;

/// A point in map coordinates: x, y on the map (km) and altitude h above the sphere (km).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MapPoint {
    /// East-west map coordinate, km.
    pub x: f64,
    /// North-south map coordinate, km.
    pub y: f64,
    /// Altitude above the Earth's sphere, km.
    pub h: f64,
}

impl MapPoint {
    /// Eq. 1: the OXYZ point of map point (x, y) at altitude h,
    /// z = sqrt((R_e + h)² − x² − y²).
    pub fn to_world(self) -> Vec3 {
        let r = EARTH_RADIUS + self.h;
        Vec3::new(
            self.x,
            self.y,
            (r * r - self.x * self.x - self.y * self.y).sqrt(),
        )
    }

    /// Eq. 1 inverted: h = |p| − R_e.
    pub fn from_world(p: &Vec3) -> MapPoint {
        MapPoint {
            x: p.x,
            y: p.y,
            h: p.norm() - EARTH_RADIUS,
        }
    }

    /// The displacement `other − self` in map terms (dx, dy, dh), km.
    pub fn displacement_to(self, other: MapPoint) -> [f64; 3] {
        [other.x - self.x, other.y - self.y, other.h - self.h]
    }
}

/// Altitude of an OXYZ point, km.
pub fn altitude(p: &Vec3) -> f64 {
    p.norm() - EARTH_RADIUS
}

/// The unit direction with azimuth `azimuth` (from +X towards +Y) and elevation `elevation`
/// (towards +Z), in the map frame OXYZ.
pub fn direction(azimuth: f64, elevation: f64) -> Vec3 {
    let (sa, ca) = azimuth.sin_cos();
    let (se, ce) = elevation.sin_cos();
    Vec3::new(ce * ca, ce * sa, se)
}

/// Angle between two non-zero vectors, rad in [0, π]; robust near 0 and π.
pub fn angle_between(a: &Vec3, b: &Vec3) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// True iff the segment from `a` to `b` passes inside the Earth's sphere (line-of-sight
/// hiding, Eq. 10): the segment's closest point to the centre is nearer than R_e.
pub fn segment_hits_earth(a: &Vec3, b: &Vec3) -> bool {
    let d = b - a;
    let dd = d.norm_squared();
    let t = if dd > 0.0 {
        (-a.dot(&d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let closest = a + d * t;
    closest.norm_squared() < EARTH_RADIUS * EARTH_RADIUS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq1_pole_is_the_map_centre() {
        let p = MapPoint {
            x: 0.0,
            y: 0.0,
            h: 4.0,
        }
        .to_world();
        assert_eq!(p, Vec3::new(0.0, 0.0, 6375.0));
    }

    #[test]
    fn eq1_z_from_x_y_h_by_hand() {
        // x = 3, y = 4: z = sqrt(6372^2 - 25) = sqrt(40602384 - 25) = sqrt(40602359).
        let p = MapPoint {
            x: 3.0,
            y: 4.0,
            h: 1.0,
        }
        .to_world();
        assert!((p.z - 40_602_359f64.sqrt()).abs() < 1e-9);
        assert!((p.z - 6_371.998_038_360_2).abs() < 1e-6);
        let back = MapPoint::from_world(&p);
        assert!((back.h - 1.0).abs() < 1e-9);
        assert_eq!((back.x, back.y), (3.0, 4.0));
    }

    #[test]
    fn direction_components_by_hand() {
        let d = direction(std::f64::consts::FRAC_PI_2, 0.0);
        assert!((d - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-15);
        let d = direction(0.0, std::f64::consts::FRAC_PI_6);
        assert!((d - Vec3::new(3f64.sqrt() / 2.0, 0.0, 0.5)).norm() < 1e-15);
    }

    #[test]
    fn segment_above_the_sphere_is_clear_and_through_it_is_hidden() {
        let a = MapPoint {
            x: -7.0,
            y: 0.0,
            h: 0.5,
        }
        .to_world();
        let b = MapPoint {
            x: 7.0,
            y: 0.0,
            h: 0.5,
        }
        .to_world();
        // Sagitta of a 14 km chord on a 6371.5 km circle: 7^2 / (2 * 6371.5) = 3.8 m < 500 m.
        assert!(!segment_hits_earth(&a, &b));
        // Two points 300 km apart at 1 km altitude: sagitta 150^2 / 12744 = 1.77 km > 1 km.
        let a = MapPoint {
            x: -150.0,
            y: 0.0,
            h: 1.0,
        }
        .to_world();
        let b = MapPoint {
            x: 150.0,
            y: 0.0,
            h: 1.0,
        }
        .to_world();
        assert!(segment_hits_earth(&a, &b));
    }

    #[test]
    fn angle_between_by_hand() {
        let a = Vec3::new(1.0, 0.0, 0.0);
        assert!(
            (angle_between(&a, &Vec3::new(1.0, 1.0, 0.0)) - std::f64::consts::FRAC_PI_4).abs()
                < 1e-15
        );
        assert!(
            (angle_between(&a, &Vec3::new(-1.0, 0.0, 0.0)) - std::f64::consts::PI).abs() < 1e-15
        );
    }
}
