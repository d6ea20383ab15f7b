//! The search memory of docs/agent.md Sec. 4: which part of the spawn volume the UCAV's own
//! radar has already swept, computed from its own reported positions only (never the station's),
//! with a compass summary of what is left for the actor and critic and the newly swept share as
//! an intrinsic reward.
//!
//! The spawn square is cut into `cells × cells` columns. A column's value c ∈ [0, 1] is the
//! largest share of the spawn band [h_min, h_max] that one radar sphere of radius ρ_max has
//! covered above its centre: from a position at horizontal distance d and altitude h the
//! sphere covers the altitudes h ± √(ρ_max² − d²). A station anywhere in a column of value 1
//! would have been inside radar range (the nose-on RCS and the Earth's hiding aside).

use explorer_model::Params;
use serde::{Deserialize, Serialize};

/// Compass sectors of the features (45° each, the first centred on +x, counter-clockwise).
pub const SECTORS: usize = 8;
/// Horizontal distance, km, that splits a sector into its near and far part.
pub const NEAR_KM: f64 = 4.5;
/// Width of the feature vector: the uncovered share of each sector's near and far part, then
/// the covered share of the whole volume.
pub const FEATURES: usize = 2 * SECTORS + 1;

/// The geometry the coverage is measured in: the task's published defaults (the agent's prior
/// knowledge of its sensor and of where stations spawn).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Half width of the spawn square, km.
    pub half_width: f64,
    /// The spawn band, km.
    pub h_min: f64,
    /// The spawn band, km.
    pub h_max: f64,
    /// Radar range, km.
    pub rho_max: f64,
}

impl Default for Geometry {
    fn default() -> Geometry {
        let p = Params::default();
        Geometry {
            half_width: p.spawn_half_width,
            h_min: p.spawn_h_min,
            h_max: p.spawn_h_max,
            rho_max: p.rho_max,
        }
    }
}

/// Below this uncovered share, [`SearchReward::Conditional`] divides by it instead: the
/// map is an approximation, and a step's reward stays at most 1 / this of its swept share.
pub const MIN_UNCOVERED: f64 = 0.05;

/// How the intrinsic reward values a step's newly swept share ΔC (docs/agent.md Sec. 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SearchReward {
    /// ΔC itself, on every step: the whole episode's rewards sum to the covered share.
    #[default]
    Swept,
    /// ΔC / (1 − C_{t−1}) until the station is first tracked, then 0: under a uniform prior
    /// over the spawn volume, the chance that this step's sweep finds a station that the
    /// episode has not found yet. The last uncovered cells are worth as much as the first.
    Conditional,
}

impl SearchReward {
    /// The value of a step that swept `gain` with `covered_before` already covered, where
    /// `found` says whether the station had been tracked before this step.
    pub fn value(self, gain: f64, covered_before: f64, found: bool) -> f64 {
        match self {
            SearchReward::Swept => gain,
            SearchReward::Conditional if found => 0.0,
            SearchReward::Conditional => gain / (1.0 - covered_before).max(MIN_UNCOVERED),
        }
    }
}

impl std::str::FromStr for SearchReward {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "swept" => Ok(SearchReward::Swept),
            "conditional" => Ok(SearchReward::Conditional),
            other => Err(format!(
                "unknown search reward `{other}`: allowed swept or conditional"
            )),
        }
    }
}

impl std::fmt::Display for SearchReward {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SearchReward::Swept => "swept",
            SearchReward::Conditional => "conditional",
        })
    }
}

/// One episode's coverage.
#[derive(Debug, Clone, PartialEq)]
pub struct CoverageMap {
    geometry: Geometry,
    cells: usize,
    value: Vec<f32>,
    covered: f64,
}

impl CoverageMap {
    /// An empty map of `cells × cells` columns (`cells` ≥ 1).
    pub fn new(geometry: Geometry, cells: usize) -> CoverageMap {
        assert!(cells >= 1, "a coverage map needs at least one cell");
        CoverageMap {
            geometry,
            cells,
            value: vec![0.0; cells * cells],
            covered: 0.0,
        }
    }

    /// Forgets everything (a new episode).
    pub fn clear(&mut self) {
        self.value.fill(0.0);
        self.covered = 0.0;
    }

    fn cell_km(&self) -> f64 {
        2.0 * self.geometry.half_width / self.cells as f64
    }

    /// Centre of cell `i` along one axis, km.
    fn centre(&self, i: usize) -> f64 {
        -self.geometry.half_width + (i as f64 + 0.5) * self.cell_km()
    }

    /// The share of the spawn band that a sphere at altitude `h` covers at horizontal
    /// distance `d`.
    fn band_share(&self, d: f64, h: f64) -> f64 {
        let g = &self.geometry;
        let r2 = g.rho_max * g.rho_max - d * d;
        if r2 <= 0.0 {
            return 0.0;
        }
        let w = r2.sqrt();
        let overlap = (h + w).min(g.h_max) - (h - w).max(g.h_min);
        (overlap / (g.h_max - g.h_min)).clamp(0.0, 1.0)
    }

    /// Marks what the radar at (x, y, h) km covers and returns the share of the whole spawn
    /// volume newly covered, in [0, 1] (the whole episode's gains sum to at most 1).
    pub fn visit(&mut self, x: f64, y: f64, h: f64) -> f64 {
        let (cell, n) = (self.cell_km(), self.cells);
        let reach = self.geometry.rho_max;
        let index = |v: f64| ((v + self.geometry.half_width) / cell).floor();
        let span = |v: f64| {
            let lo = index(v - reach).max(0.0) as usize;
            let hi = index(v + reach).min(n as f64 - 1.0);
            (lo, hi)
        };
        let ((x0, x1), (y0, y1)) = (span(x), span(y));
        if x1 < 0.0 || y1 < 0.0 {
            return 0.0;
        }
        let mut gained = 0.0;
        for j in y0..=y1 as usize {
            let dy = self.centre(j) - y;
            for i in x0..=x1 as usize {
                let d = (self.centre(i) - x).hypot(dy);
                let share = self.band_share(d, h) as f32;
                let v = &mut self.value[j * n + i];
                if share > *v {
                    gained += f64::from(share - *v);
                    *v = share;
                }
            }
        }
        let gain = gained / (n * n) as f64;
        self.covered += gain;
        gain
    }

    /// The share of the spawn volume covered so far, in [0, 1].
    pub fn covered(&self) -> f64 {
        self.covered
    }

    /// The features at (x, y) km: for each compass sector, the uncovered share of its near
    /// part (within [`NEAR_KM`]) and of its far part, each normalized by that part's area
    /// inside the spawn square seen from the square's centre; then the covered share.
    pub fn features(&self, x: f64, y: f64) -> [f32; FEATURES] {
        let n = self.cells;
        let cell_area = self.cell_km() * self.cell_km();
        let side = 2.0 * self.geometry.half_width;
        let near_area = std::f64::consts::PI * NEAR_KM * NEAR_KM / SECTORS as f64;
        let far_area = (side * side / SECTORS as f64 - near_area).max(cell_area);
        let mut open = [0.0f64; 2 * SECTORS];
        for j in 0..n {
            let dy = self.centre(j) - y;
            for i in 0..n {
                let left = 1.0 - f64::from(self.value[j * n + i]);
                if left <= 0.0 {
                    continue;
                }
                let dx = self.centre(i) - x;
                let turn = dy.atan2(dx) / std::f64::consts::TAU * SECTORS as f64 + 0.5;
                let sector = turn.floor().rem_euclid(SECTORS as f64) as usize;
                let far = usize::from(dx.hypot(dy) > NEAR_KM);
                open[2 * sector + far] += left * cell_area;
            }
        }
        let mut out = [0.0f32; FEATURES];
        for (k, v) in open.iter().enumerate() {
            let area = if k % 2 == 0 { near_area } else { far_area };
            out[k] = (v / area).min(1.0) as f32;
        }
        out[FEATURES - 1] = self.covered as f32;
        out
    }
}

/// The map position (x, y, h) in km of a normalized observation vector (docs/model.md Sec. 7,
/// Eq. 20: x and y scaled by 15 from −7.5, h by 7.5 from 0.5).
pub fn position_of(obs: &[f32; 9]) -> (f64, f64, f64) {
    (
        f64::from(obs[0]) * 15.0 - 7.5,
        f64::from(obs[1]) * 15.0 - 7.5,
        f64::from(obs[2]) * 7.5 + 0.5,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(cells: usize) -> CoverageMap {
        CoverageMap::new(Geometry::default(), cells)
    }

    #[test]
    fn band_share_by_hand() {
        let m = map(4);
        // At the band's centre (4.0 km) and d = 0 the sphere covers 1 ± 3 km: the whole band.
        assert_eq!(m.band_share(0.0, 4.0), 1.0);
        // d = 2.4: half width √(9 − 5.76) = 1.8, so [2.2, 5.8] of [2.125, 5.875]: 3.6 / 3.75.
        assert!((m.band_share(2.4, 4.0) - 3.6 / 3.75).abs() < 1e-12);
        // From 8 km up at d = 0: [5, 11] ∩ band = [5, 5.875], 0.875 / 3.75.
        assert!((m.band_share(0.0, 8.0) - 0.875 / 3.75).abs() < 1e-12);
        // Out of range.
        assert_eq!(m.band_share(3.0, 4.0), 0.0);
    }

    #[test]
    fn one_visit_by_hand_and_a_second_gains_nothing() {
        // 2 × 2 cells of 7.2 km: centres at ±3.6. From (3.6, 3.6, 4.0) only the own cell
        // (d = 0, share 1) is in range: the others are 7.2 and 10.2 km away.
        let mut m = map(2);
        let g = m.visit(3.6, 3.6, 4.0);
        assert!((g - 0.25).abs() < 1e-12, "{g}");
        assert_eq!(m.visit(3.6, 3.6, 4.0), 0.0);
        assert!((m.covered() - 0.25).abs() < 1e-12);
        m.clear();
        assert_eq!(m.covered(), 0.0);
    }

    #[test]
    fn gains_sum_to_the_covered_share_and_never_exceed_one() {
        let mut m = map(24);
        let mut total = 0.0;
        for k in 0..2000 {
            let t = k as f64 * 0.05;
            let (x, y) = (7.0 * (0.31 * t).sin(), 7.0 * (0.17 * t).cos());
            let g = m.visit(x, y, 4.0 + (0.1 * t).sin());
            assert!(g >= 0.0);
            total += g;
        }
        assert!((total - m.covered()).abs() < 1e-9);
        assert!(
            m.covered() <= 1.0 + 1e-9 && m.covered() > 0.5,
            "{}",
            m.covered()
        );
    }

    #[test]
    fn features_point_at_what_is_left() {
        let mut m = map(24);
        // Sweep x ≤ −2.88 at the band's centre, which covers up to about x = 0, then stand at
        // the centre: the sectors facing +x (7, 0, 1) are open, those facing −x (3, 4, 5)
        // are swept, and the two along ±y (2, 6) are half swept.
        for j in 0..=60 {
            for i in 0..=18 {
                m.visit(-7.2 + 0.24 * i as f64, -7.2 + 0.24 * j as f64, 4.0);
            }
        }
        let f = m.features(0.0, 0.0);
        for s in [7, 0, 1] {
            assert!(f[2 * s] > 0.8 && f[2 * s + 1] > 0.8, "sector {s}: {f:?}");
        }
        for s in [3, 4, 5] {
            assert!(f[2 * s] < 0.05 && f[2 * s + 1] < 0.05, "sector {s}: {f:?}");
        }
        for s in [2, 6] {
            assert!((0.3..0.7).contains(&f[2 * s]), "sector {s}: {f:?}");
        }
        let c = f[FEATURES - 1];
        assert!((0.35..0.6).contains(&c), "{c}");
        // An empty map: every near part is fully open from the centre.
        let e = map(24).features(0.0, 0.0);
        for s in 0..SECTORS {
            assert!(e[2 * s] > 0.9, "{e:?}");
        }
        assert_eq!(e[FEATURES - 1], 0.0);
    }

    #[test]
    fn the_search_reward_by_hand() {
        // 1 % swept with 60 % already covered: 0.01 as it is, 0.01 / 0.4 = 0.025 conditional.
        assert_eq!(SearchReward::Swept.value(0.01, 0.6, true), 0.01);
        let c = SearchReward::Conditional;
        assert!((c.value(0.01, 0.6, false) - 0.025).abs() < 1e-15);
        // Nothing once the station has been tracked.
        assert_eq!(c.value(0.01, 0.6, true), 0.0);
        // With 99 % covered the divisor stops at MIN_UNCOVERED: 0.005 / 0.05 = 0.1.
        assert!((c.value(0.005, 0.99, false) - 0.1).abs() < 1e-15);
        assert_eq!("conditional".parse::<SearchReward>(), Ok(c));
        assert!("coverage"
            .parse::<SearchReward>()
            .unwrap_err()
            .contains("swept or conditional"));
    }

    #[test]
    fn position_of_inverts_eq_20() {
        let obs = [0.5, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(position_of(&obs), (0.0, 7.5, 4.25));
    }
}
