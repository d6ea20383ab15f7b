//! The observation and action specs: shape, bounds and element names of the tensors an agent
//! exchanges with an episode (docs/model.md Sec. 3 and 7). They are the same for every
//! episode: the parameters change the dynamics, not the tensors.

use super::observation::OBSERVATION_LEN;

/// Length of an action: azimuth and elevation of the desired acceleration (Eq. 2–3).
pub const ACTION_LEN: usize = 2;

/// The shape and bounds of a float64 tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorSpec {
    /// Its name.
    pub name: &'static str,
    /// Its shape.
    pub shape: Vec<u32>,
    /// The lowest value of each element (−∞: unbounded).
    pub min: Vec<f64>,
    /// The highest value of each element (+∞: unbounded).
    pub max: Vec<f64>,
    /// The name of each element.
    pub element_names: Vec<&'static str>,
    /// What it holds.
    pub description: &'static str,
}

/// The spec of the Eq. 20 observation vector.
pub fn observation_spec() -> TensorSpec {
    let inf = f64::INFINITY;
    TensorSpec {
        name: "observation",
        shape: vec![OBSERVATION_LEN as u32],
        // Own position is clipped to the task region, so its three elements stay in [0, 1].
        // The estimated displacement carries noise proportional to the distance, so it has
        // no fixed bound. The relative velocity is bounded by V_max because the station is
        // static (its velocity estimate is exactly 0) and |own velocity| <= V_max.
        min: vec![0.0, 0.0, 0.0, -inf, -inf, -inf, -1.0, -1.0, -1.0],
        max: vec![1.0, 1.0, 1.0, inf, inf, inf, 1.0, 1.0, 1.0],
        element_names: vec![
            "x_norm", "y_norm", "h_norm", "dx_norm", "dy_norm", "dh_norm", "dvx_norm", "dvy_norm",
            "dvz_norm",
        ],
        description:
            "Eq. 20: [(x+7.5)/15, (y+7.5)/15, (h-0.5)/7.5, dx/15, dy/15, dh/7.5, dv/V_max x3]; \
                      without a track dx = dy = dh = 0 and dv = -own velocity (see target_tracked)",
    }
}

/// The spec of the action.
pub fn action_spec() -> TensorSpec {
    TensorSpec {
        name: "action",
        shape: vec![ACTION_LEN as u32],
        min: vec![-1.0; ACTION_LEN],
        max: vec![1.0; ACTION_LEN],
        element_names: vec!["azimuth", "elevation"],
        description:
            "direction of the desired acceleration: azimuth pi*a[0], elevation (pi/2)*a[1]; \
                      finite values outside [-1, 1] are clipped, NaN or infinite ones refused",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_element_has_a_name_and_bounds() {
        for spec in [observation_spec(), action_spec()] {
            let n = spec.shape.iter().product::<u32>() as usize;
            assert_eq!(spec.min.len(), n, "{}", spec.name);
            assert_eq!(spec.max.len(), n, "{}", spec.name);
            assert_eq!(spec.element_names.len(), n, "{}", spec.name);
            assert!(spec.min.iter().zip(&spec.max).all(|(lo, hi)| lo < hi));
        }
    }
}
