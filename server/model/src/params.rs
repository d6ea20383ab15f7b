//! Every tunable of the model in one struct (Table 1 and docs/model.md), with levels, rule sets and
//! validation.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

use super::SimError;

/// Difficulty level D of Sec. VI-C: the operating cycle τ and the step limit (400 s of flight).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Level {
    /// τ = 1 s, 400 steps.
    D0,
    /// τ = 0.5 s, 800 steps.
    D1,
    /// τ = 0.2 s, 2000 steps.
    D2,
    /// τ = 0.1 s, 4000 steps.
    D3,
}

impl Level {
    /// All levels, D0 first.
    pub const ALL: [Level; 4] = [Level::D0, Level::D1, Level::D2, Level::D3];

    /// The level with index 0..=3.
    pub fn from_index(index: i64) -> Result<Level, SimError> {
        match index {
            0 => Ok(Level::D0),
            1 => Ok(Level::D1),
            2 => Ok(Level::D2),
            3 => Ok(Level::D3),
            other => Err(SimError::UnknownLevel(other)),
        }
    }

    /// 0..=3.
    pub fn index(self) -> u32 {
        self as u32
    }

    /// Operating cycle τ of the level, s.
    pub fn tau(self) -> f64 {
        [1.0, 0.5, 0.2, 0.1][self as usize]
    }

    /// Step limit of the level.
    pub fn step_limit(self) -> u32 {
        [400, 800, 2000, 4000][self as usize]
    }
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "D{}", self.index())
    }
}

/// The two named rule sets of docs/model.md Sec. 13.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RuleSet {
    /// Reproduces the published experiments: code-derived bodies, discrete collision sampling.
    #[default]
    Paper,
    /// The paper's physics at its word: Table 1 bodies, swept collision sampling.
    Physical,
}

impl RuleSet {
    /// Both rule sets, the default first.
    pub const ALL: [RuleSet; 2] = [RuleSet::Paper, RuleSet::Physical];

    /// The lower-case name used on command lines and in the protocol.
    pub fn name(self) -> &'static str {
        match self {
            RuleSet::Paper => "paper",
            RuleSet::Physical => "physical",
        }
    }

    /// What the rule set is for, in one line (docs/model.md Sec. 13).
    pub fn description(self) -> &'static str {
        match self {
            RuleSet::Paper => "reproduces the published experiments: code-derived bodies, discrete collision sampling",
            RuleSet::Physical => "the paper's physics at its word: Table 1 bodies, swept collision sampling",
        }
    }
}

impl fmt::Display for RuleSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for RuleSet {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "paper" => Ok(RuleSet::Paper),
            "physical" => Ok(RuleSet::Physical),
            other => Err(SimError::UnknownRuleSet(other.to_owned())),
        }
    }
}

/// How collisions are sampled during a cycle (docs/model.md Sec. 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CollisionSampling {
    /// Test the sampled positions only (the paper and its code).
    Discrete,
    /// Also test the point of closest approach of the straight segment flown in the cycle.
    Swept,
}

impl CollisionSampling {
    /// The lower-case name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            CollisionSampling::Discrete => "discrete",
            CollisionSampling::Swept => "swept",
        }
    }
}

/// A cylindrical body (Sec. III-D, Fig. 5b).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cylinder {
    /// Bottom radius, km.
    pub radius: f64,
    /// Height along the axis, km.
    pub height: f64,
}

/// Every parameter of an Explorer episode. `Default` is level D0 under the `paper` rule set,
/// with Table 1's values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Rule set the collision defaults came from (reported in every info). Default `paper`.
    pub rules: RuleSet,
    /// Operating (sampling) cycle τ, s. Default 1.0 (D0). Must exceed the Appendix A bound
    /// and be at most 2 s.
    pub tau: f64,
    /// Step limit of an episode (truncation), steps. Default 400 (D0).
    pub step_limit: u32,
    /// Maximum flight speed V_max, km/s. Default 0.3.
    pub v_max: f64,
    /// Maximum normal overload n_f, g. Default 8.
    pub n_f: f64,
    /// Maximum radial overload n_q (Table 1's n_g), g. Default 8.
    pub n_q: f64,
    /// Gravitational acceleration g, km/s². Default 0.0098.
    pub g: f64,
    /// Minimum radar cross section of the UCAV ξ_min, dimensionless. Default 0.004.
    pub xi_min: f64,
    /// Maximum detection range of the search radars ρ_max, km. Default 3.0.
    pub rho_max: f64,
    /// Electric scanning cycle of the radar τ_r, s. Default 1e-6.
    pub tau_r: f64,
    /// Maximum quality factor of the PDPS ζ_max. Default 0.2.
    pub zeta_max: f64,
    /// Minimum quality factor of the PDPS ζ_min. Default 0.05.
    pub zeta_min: f64,
    /// Prediction (inheritance) factor of the PDPS F. Default 0.8.
    pub pdps_f: f64,
    /// Convergence control factor of the PDPS k. Default 0.99.
    pub pdps_k: f64,
    /// Standard deviation of the PDPS angle ψ, rad. Default π/6 (Appendix B: 3σ = π/2).
    pub pdps_psi_std: f64,
    /// Consecutive misses a track survives; one more drops it. Default 3.
    pub track_max_misses: u32,
    /// UCAV body (Vol_c). Default (paper rules) radius 0.15 km, height 0.30 km.
    pub ucav_body: Cylinder,
    /// Station body (Vol_s). Default (paper rules) radius 0.225 km, height 0.45 km.
    pub station_body: Cylinder,
    /// Collision sampling mode. Default (paper rules) `discrete`.
    pub collision_sampling: CollisionSampling,
    /// End the episode `located` after this many detection steps; 0 = off. Default 0.
    pub located_after: u32,
    /// Half-width of the square in which x and y spawn, km. Default 7.2.
    pub spawn_half_width: f64,
    /// Lowest spawn altitude, km. Default 2.125.
    pub spawn_h_min: f64,
    /// Highest spawn altitude, km. Default 5.875.
    pub spawn_h_max: f64,
    /// Minimum spawn distance between UCAV and station, km; 0 = none. Default 0.
    pub min_separation: f64,
    /// Include the privileged truth (true displacement, distance, behaviour angle) in each
    /// step's info. Default false.
    pub privileged_info: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params::for_level(Level::D0, RuleSet::Paper)
    }
}

/// The longest operating cycle accepted, s. Beyond about 2.5 s the speed bound of Eq. 8
/// replans a deceleration larger than the overload box of Eq. 4.
pub const TAU_MAX: f64 = 2.0;

/// The largest V_max (km/s) and g (km/s²) accepted: far beyond any aircraft, and far below
/// the ~1e150 at which the squares of a step's speeds and accelerations overflow.
pub const PHYSICS_MAX: f64 = 1e6;

/// The smallest spawn box diagonal, km, that admits a `min_separation` > 0 (1 mm): far above
/// the resolution of positions (about 1e-12 km at the Earth's radius), so that the sampling of
/// [`Params::spawn_diagonal`] holds in floating point.
pub const MIN_SPAWN_DIAGONAL: f64 = 1e-6;

/// Table 1's bodies (the `physical` rule set).
pub const TABLE1_BODY: Cylinder = Cylinder {
    radius: 0.06,
    height: 0.12,
};
/// The UCAV body of the authors' code (the `paper` rule set).
pub const CODE_UCAV_BODY: Cylinder = Cylinder {
    radius: 0.15,
    height: 0.30,
};
/// The station body of the authors' code (the `paper` rule set).
pub const CODE_STATION_BODY: Cylinder = Cylinder {
    radius: 0.225,
    height: 0.45,
};

impl Params {
    /// The parameters of a level under a rule set.
    pub fn for_level(level: Level, rules: RuleSet) -> Params {
        let (ucav_body, station_body, collision_sampling) = match rules {
            RuleSet::Paper => (
                CODE_UCAV_BODY,
                CODE_STATION_BODY,
                CollisionSampling::Discrete,
            ),
            RuleSet::Physical => (TABLE1_BODY, TABLE1_BODY, CollisionSampling::Swept),
        };
        Params {
            rules,
            tau: level.tau(),
            step_limit: level.step_limit(),
            v_max: 0.3,
            n_f: 8.0,
            n_q: 8.0,
            g: 0.0098,
            xi_min: 0.004,
            rho_max: 3.0,
            tau_r: 1e-6,
            zeta_max: 0.2,
            zeta_min: 0.05,
            pdps_f: 0.8,
            pdps_k: 0.99,
            pdps_psi_std: std::f64::consts::PI / 6.0,
            track_max_misses: 3,
            ucav_body,
            station_body,
            collision_sampling,
            located_after: 0,
            spawn_half_width: 7.2,
            spawn_h_min: 2.125,
            spawn_h_max: 5.875,
            min_separation: 0.0,
            privileged_info: false,
        }
    }

    /// Appendix A (Eq. 25): the smallest operating cycle for which one cycle scans the whole
    /// detection sphere, (4 ρ_max² τ_r / V_max²)^(1/3), s.
    pub fn tau_bound(&self) -> f64 {
        (4.0 * self.rho_max * self.rho_max * self.tau_r / (self.v_max * self.v_max)).cbrt()
    }

    /// l = V_max τ, the distance flown in one cycle at full speed, km (Eq. 21).
    pub fn cycle_distance(&self) -> f64 {
        self.v_max * self.tau
    }

    /// Checks every field; the first violation is returned, naming the field and its range.
    pub fn validate(&self) -> Result<(), SimError> {
        use super::geometry::{HALF_WIDTH, H_MAX, H_MIN};
        fn range(
            field: &'static str,
            v: f64,
            lo: f64,
            hi: f64,
            allowed: &str,
        ) -> Result<(), SimError> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(SimError::InvalidParameter {
                    field,
                    value: v.to_string(),
                    allowed: allowed.to_owned(),
                })
            }
        }
        fn positive(field: &'static str, v: f64) -> Result<(), SimError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SimError::InvalidParameter {
                    field,
                    value: v.to_string(),
                    allowed: "a finite number > 0".to_owned(),
                })
            }
        }
        // Above ~2.5 s the replanned acceleration of Eq. 8 needs more braking along the nose
        // than the overload box allows (measured); 2 s keeps a margin.
        range("tau", self.tau, 0.0, TAU_MAX, "(Appendix A bound, 2] s")?;
        if self.step_limit == 0 {
            return Err(SimError::InvalidParameter {
                field: "step_limit",
                value: "0".into(),
                allowed: "an integer >= 1".into(),
            });
        }
        // Bounded so that no square of a speed or an acceleration of a step can overflow (from
        // about 1e150 on, |v| and the speed bound of Eq. 8 turn into inf and NaN).
        range(
            "v_max",
            self.v_max,
            f64::MIN_POSITIVE,
            PHYSICS_MAX,
            "a finite number > 0 and <= 1e6 km/s",
        )?;
        range(
            "n_f",
            self.n_f,
            1.0,
            100.0,
            "[1, 100] g (sqrt(n_f^2 - 1) must be real)",
        )?;
        range(
            "n_q",
            self.n_q,
            1.0,
            100.0,
            "[1, 100] g (n_q - sin(theta) must stay >= 0)",
        )?;
        range(
            "g",
            self.g,
            f64::MIN_POSITIVE,
            PHYSICS_MAX,
            "a finite number > 0 and <= 1e6 km/s^2",
        )?;
        range("xi_min", self.xi_min, f64::MIN_POSITIVE, 1.0, "(0, 1]")?;
        positive("rho_max", self.rho_max)?;
        positive("tau_r", self.tau_r)?;
        let bound = self.tau_bound();
        if self.tau <= bound {
            return Err(SimError::TauBelowBound {
                tau: self.tau,
                bound,
            });
        }
        range("zeta_max", self.zeta_max, f64::MIN_POSITIVE, 1.0, "(0, 1]")?;
        range(
            "zeta_min",
            self.zeta_min,
            0.0,
            self.zeta_max,
            "[0, zeta_max]",
        )?;
        range("pdps_f", self.pdps_f, 0.0, 1.0, "[0, 1]")?;
        range("pdps_k", self.pdps_k, f64::MIN_POSITIVE, 1.0, "(0, 1]")?;
        range("pdps_psi_std", self.pdps_psi_std, 0.0, 10.0, "[0, 10] rad")?;
        for (field, body) in [
            ("ucav_body.radius", self.ucav_body.radius),
            ("ucav_body.height", self.ucav_body.height),
            ("station_body.radius", self.station_body.radius),
            ("station_body.height", self.station_body.height),
        ] {
            positive(field, body)?;
        }
        range(
            "spawn_half_width",
            self.spawn_half_width,
            0.0,
            HALF_WIDTH,
            "[0, 7.5] km",
        )?;
        range(
            "spawn_h_min",
            self.spawn_h_min,
            H_MIN,
            H_MAX,
            "[0.5, 8.0] km",
        )?;
        range(
            "spawn_h_max",
            self.spawn_h_max,
            self.spawn_h_min,
            H_MAX,
            "[spawn_h_min, 8.0] km",
        )?;
        // Half the spawn box's diagonal keeps rejection sampling of the spawn quick: each draw
        // of two positions is accepted with probability at least 0.2025³ ≈ 0.0083 (see
        // `spawn_diagonal`), so SPAWN_TRIES = 10 000 draws all fail with probability below 1e-36.
        let diagonal = self.spawn_diagonal();
        let max_sep = 0.5 * diagonal;
        range(
            "min_separation",
            self.min_separation,
            0.0,
            max_sep,
            &if max_sep >= 1e-3 {
                format!("[0, {max_sep:.3}] km (half the spawn box's diagonal)")
            } else {
                format!("[0, {max_sep:e}] km (half the spawn box's diagonal)")
            },
        )?;
        // A box below the resolution of positions (about 1e-12 km at the Earth's radius, where
        // z lives) cannot be sampled to any separation: its positions round to a few points.
        if self.min_separation > 0.0 && diagonal < MIN_SPAWN_DIAGONAL {
            return Err(SimError::InvalidParameter {
                field: "min_separation",
                value: self.min_separation.to_string(),
                allowed: format!(
                    "0 when the spawn box's diagonal ({diagonal:e} km) is below {MIN_SPAWN_DIAGONAL:e} km \
                     (positions round to about 1e-12 km, so a smaller box cannot be sampled to a separation)"
                ),
            });
        }
        Ok(())
    }

    /// The diagonal of the spawn box, km: sqrt((2 w)² + (2 w)² + (h_max − h_min)²) with
    /// w = `spawn_half_width`. Two independent uniform points of the box are at least half of it
    /// apart with probability at least 0.2025³: along each axis of extent a, |Δ| ≥ 0.55 a with
    /// probability (1 − 0.55)² = 0.2025, independently, and then |Δ| ≥ 0.55 · diagonal (the
    /// Earth's curvature shortens the vertical difference by at most 6e-4 of the horizontal
    /// extent, which the 10 % margin covers).
    pub fn spawn_diagonal(&self) -> f64 {
        let w = self.spawn_half_width;
        let dh = self.spawn_h_max - self.spawn_h_min;
        (8.0 * w * w + dh * dh).sqrt()
    }
}
