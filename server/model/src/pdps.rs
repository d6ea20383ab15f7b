//! The parametric data processing system (Sec. III-E, Appendix B, Eq. 26): the quality factor
//! ζ of a radar track and the measurement noise it scales.

use rand::Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

use super::geometry::Vec3;
use super::params::Params;

/// A radar track on one target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Track {
    /// Quality factor ζ (0 = perfect, 1 = useless); ζ = 0.2 means a 20 % ranging error.
    pub zeta: f64,
    /// Index i of consecutive processing in the same radar stage.
    pub index: u32,
    /// Consecutive steps without a detection.
    pub misses: u32,
}

/// The PDPS parameters of a track, copied from [`Params`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdpsParams {
    /// ζ_max.
    pub zeta_max: f64,
    /// ζ_min.
    pub zeta_min: f64,
    /// F.
    pub f: f64,
    /// k.
    pub k: f64,
    /// Standard deviation of ψ, rad.
    pub psi_std: f64,
    /// Misses a track survives.
    pub max_misses: u32,
}

impl From<&Params> for PdpsParams {
    fn from(p: &Params) -> Self {
        PdpsParams {
            zeta_max: p.zeta_max,
            zeta_min: p.zeta_min,
            f: p.pdps_f,
            k: p.pdps_k,
            psi_std: p.pdps_psi_std,
            max_misses: p.track_max_misses,
        }
    }
}

impl PdpsParams {
    /// One-step prediction E = 1 − F (1 − ζ) (Appendix B).
    pub fn predict(&self, zeta: f64) -> f64 {
        1.0 - self.f * (1.0 - zeta)
    }

    /// Eq. 26 for i > 1, given the new index i, the prediction E and the random angle ψ:
    /// χ = atan(sin ψ / (E/ζ_max + cos ψ)), ζ = ζ_min + k^(i−1) (ζ_max cos χ − ζ_min).
    pub fn filter(&self, index: u32, e: f64, psi: f64) -> f64 {
        let chi = (psi.sin() / (e / self.zeta_max + psi.cos())).atan();
        // i − 1 without wrapping: beyond i32::MAX, k^(i−1) is k^i32::MAX (0 for k < 1, 1 for k = 1).
        let exponent = i32::try_from(i64::from(index) - 1).unwrap_or(i32::MAX);
        self.zeta_min + self.k.powi(exponent) * (self.zeta_max * chi.cos() - self.zeta_min)
    }

    /// The lowest ζ a track can reach (docs/model.md Sec. 5): an open track starts at ζ_max, a
    /// prediction never lowers ζ (1 − F (1 − ζ) ≥ ζ for F ≤ 1), and a filtered ζ is a mix
    /// (1 − k^(i−1)) ζ_min + k^(i−1) ζ_max cos χ with cos χ ≥ a / sqrt(1 + a²), a = (1 − F)/ζ_max
    /// (the smallest E/ζ_max, at |ψ| = π/2). So ζ ≥ min(ζ_min, ζ_max a / sqrt(1 + a²)); with the
    /// defaults that is ζ_min. A track's ζ lies in [zeta_floor, 1].
    pub fn zeta_floor(&self) -> f64 {
        let a = (1.0 - self.f) / self.zeta_max;
        self.zeta_min.min(self.zeta_max * a / (1.0 + a * a).sqrt())
    }

    /// Draws ψ ~ N(0, σ) clipped to [−π/2, π/2].
    pub fn sample_psi<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        let psi = match Normal::new(0.0, self.psi_std) {
            Ok(n) => n.sample(rng),
            Err(_) => 0.0,
        };
        psi.clamp(-FRAC_PI_2, FRAC_PI_2)
    }
}

/// Advances the track of one radar by one step of docs/model.md Sec. 5: open, filter, predict or drop.
pub fn update_track<R: Rng + ?Sized>(
    track: Option<Track>,
    detected: bool,
    p: &PdpsParams,
    rng: &mut R,
) -> Option<Track> {
    match (track, detected) {
        (None, true) => Some(Track {
            zeta: p.zeta_max,
            index: 1,
            misses: 0,
        }),
        (None, false) => None,
        (Some(t), true) => {
            let e = p.predict(t.zeta);
            let psi = p.sample_psi(rng);
            let index = t.index.saturating_add(1);
            Some(Track {
                zeta: p.filter(index, e, psi),
                index,
                misses: 0,
            })
        }
        (Some(t), false) => {
            let misses = t.misses.saturating_add(1);
            (misses <= p.max_misses).then(|| Track {
                zeta: p.predict(t.zeta),
                index: t.index,
                misses,
            })
        }
    }
}

/// Tries of [`unit_vector`] before it gives up: a try fails only when three standard normals
/// all fall within about 1e-12 of 0 (probability about 1e-37), so 64 failures in a row mean a
/// generator that no longer draws at random.
pub const UNIT_VECTOR_TRIES: u32 = 64;

/// A unit vector uniform on the sphere (three standard normals, normalized, drawn again while
/// their norm is below 1e-12). After [`UNIT_VECTOR_TRIES`] failed tries it returns +X rather
/// than loop on.
pub fn unit_vector<R: Rng + ?Sized>(rng: &mut R) -> Vec3 {
    for _ in 0..UNIT_VECTOR_TRIES {
        let v = Vec3::new(
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        );
        let n = v.norm();
        if n > 1e-12 {
            return v / n;
        }
    }
    Vec3::x()
}

/// A noisy measurement of a target (docs/model.md Sec. 5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Estimated target position, km (OXYZ).
    pub position: Vec3,
    /// Estimated target velocity, km/s (OXYZ).
    pub velocity: Vec3,
    /// ζ of the track that produced it.
    pub zeta: f64,
}

/// docs/model.md Sec. 5: estimated position = true + (d ζ) u, estimated velocity = true + (|v| ζ) u', with
/// d the true distance and u, u' independent unit vectors uniform on the sphere.
pub fn measure<R: Rng + ?Sized>(
    observer: &Vec3,
    target_position: &Vec3,
    target_velocity: &Vec3,
    zeta: f64,
    rng: &mut R,
) -> Measurement {
    let u = unit_vector(rng);
    let u2 = unit_vector(rng);
    let d = (target_position - observer).norm();
    Measurement {
        position: target_position + u * (d * zeta),
        velocity: target_velocity + u2 * (target_velocity.norm() * zeta),
        zeta,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    fn pdps() -> PdpsParams {
        PdpsParams::from(&Params::default())
    }

    #[test]
    fn first_detection_opens_at_zeta_max() {
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let t = update_track(None, true, &pdps(), &mut rng).unwrap();
        assert_eq!(
            t,
            Track {
                zeta: 0.2,
                index: 1,
                misses: 0
            }
        );
        assert_eq!(update_track(None, false, &pdps(), &mut rng), None);
    }

    #[test]
    fn prediction_by_hand() {
        // E = 1 − 0.8 (1 − 0.2) = 0.36.
        assert!((pdps().predict(0.2) - 0.36).abs() < 1e-15);
    }

    #[test]
    fn eq26_filter_by_hand() {
        let p = pdps();
        // ψ = 0: χ = 0, ζ = 0.05 + 0.99^(2−1) (0.2 − 0.05) = 0.05 + 0.1485 = 0.1985.
        assert!((p.filter(2, 0.36, 0.0) - 0.1985).abs() < 1e-15);
        // ψ = π/2, E = 0.36: χ = atan(1 / (0.36/0.2 + 0)) = atan(1/1.8);
        // cos χ = 1.8 / sqrt(1 + 3.24) = 1.8 / 2.059126 = 0.874157; i = 3: k² = 0.9801;
        // ζ = 0.05 + 0.9801 (0.174831 − 0.05) = 0.172347.
        let cos_chi = 1.8 / 4.24f64.sqrt();
        let expected = 0.05 + 0.9801 * (0.2 * cos_chi - 0.05);
        assert!((p.filter(3, 0.36, FRAC_PI_2) - expected).abs() < 1e-15);
        assert!((expected - 0.172_347).abs() < 1e-6);
    }

    #[test]
    fn misses_predict_then_drop_after_three() {
        let p = pdps();
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let mut t = Some(Track {
            zeta: 0.2,
            index: 5,
            misses: 0,
        });
        let mut zetas = vec![];
        for _ in 0..3 {
            t = update_track(t, false, &p, &mut rng);
            zetas.push(t.unwrap().zeta);
        }
        // 0.2 → 0.36 → 0.488 → 0.5904 (ζ ← 1 − 0.8 (1 − ζ)).
        for (z, want) in zetas.iter().zip([0.36, 0.488, 0.5904]) {
            assert!((z - want).abs() < 1e-12, "{z} vs {want}");
        }
        assert_eq!(t.unwrap().misses, 3);
        assert_eq!(
            update_track(t, false, &p, &mut rng),
            None,
            "the 4th miss drops it"
        );
    }

    /// ζ_floor by hand: the defaults give ζ_min; ζ_min = ζ_max = 0.2 gives
    /// 0.2 · 1 / √2 = 0.141421 (a = 0.2 / 0.2 = 1), which a filtered step can approach.
    #[test]
    fn zeta_floor_by_hand() {
        assert_eq!(pdps().zeta_floor(), 0.05);
        let p = PdpsParams {
            zeta_min: 0.2,
            ..pdps()
        };
        assert!((p.zeta_floor() - 0.2 / 2f64.sqrt()).abs() < 1e-15);
        // ψ = π/2 from ζ = 0.2 (E = 0.36): ζ = 0.2 + 0.99 (0.2 cos χ − 0.2) < ζ_min, ≥ the floor.
        let z = p.filter(2, p.predict(0.2), FRAC_PI_2);
        assert!(z < p.zeta_min && z >= p.zeta_floor(), "{z}");
        let f1 = PdpsParams { f: 1.0, ..pdps() };
        assert_eq!(f1.zeta_floor(), 0.0);
    }

    /// Counters at their limits neither wrap nor panic, and k^(i−1) stays monotone.
    #[test]
    fn counters_saturate() {
        let p = PdpsParams {
            max_misses: u32::MAX,
            ..pdps()
        };
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let t = Track {
            zeta: 0.2,
            index: u32::MAX,
            misses: u32::MAX,
        };
        let kept = update_track(Some(t), false, &p, &mut rng).unwrap();
        assert_eq!(kept.misses, u32::MAX);
        let filtered = update_track(Some(t), true, &p, &mut rng).unwrap();
        assert_eq!(filtered.index, u32::MAX);
        // k^(i−1) → 0: ζ → ζ_min.
        assert!((filtered.zeta - p.zeta_min).abs() < 1e-15);
        assert_eq!(p.filter(1, 0.36, 0.0), 0.2, "k^0 = 1");
        assert_eq!(
            p.filter(2_147_483_649, 0.36, 0.0),
            p.filter(2_147_483_648, 0.36, 0.0)
        );
    }

    /// A generator whose standard normals are all exactly 0 cannot hold `unit_vector`.
    #[test]
    fn unit_vector_is_bounded() {
        struct Zeros;
        impl rand::RngCore for Zeros {
            fn next_u32(&mut self) -> u32 {
                0x8000_0001
            }
            fn next_u64(&mut self) -> u64 {
                // i = 1, u = 0: every standard normal is exactly 0.
                0x8000_0000_0000_0001
            }
            fn fill_bytes(&mut self, dst: &mut [u8]) {
                dst.fill(0);
            }
        }
        assert_eq!(unit_vector(&mut Zeros), Vec3::x());
    }

    #[test]
    fn measurement_error_is_d_zeta() {
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        let obs = Vec3::new(0.0, 0.0, 6375.0);
        let tgt = Vec3::new(2.0, 0.0, 6375.0);
        let m = measure(&obs, &tgt, &Vec3::zeros(), 0.2, &mut rng);
        // |error| = d ζ = 2 · 0.2 = 0.4 km; a static target's velocity is exact.
        assert!(((m.position - tgt).norm() - 0.4).abs() < 1e-12);
        assert_eq!(m.velocity, Vec3::zeros());
    }
}
