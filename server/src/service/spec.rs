//! The observation and action specs (shape, dtype, bounds) and their hash. They are the same
//! for every episode of `explorer.v1`: the parameters change the dynamics, not the tensors.

use explorer_proto::v1 as pb;
use prost::Message;

use super::convert::ACTION_LEN;
use crate::sim::OBSERVATION_LEN;

/// The spec of the Eq. 20 observation vector.
pub fn observation_spec() -> pb::TensorSpec {
    let inf = f64::INFINITY;
    pb::TensorSpec {
        name: "observation".into(),
        shape: vec![OBSERVATION_LEN as u32],
        dtype: pb::DType::DtypeFloat64 as i32,
        // Own position is clipped to the task region, so its three elements stay in [0, 1].
        // The estimated displacement carries noise proportional to the distance, so it has
        // no fixed bound. The relative velocity is bounded by V_max because the station is
        // static (its velocity estimate is exactly 0) and |own velocity| <= V_max.
        min: vec![0.0, 0.0, 0.0, -inf, -inf, -inf, -1.0, -1.0, -1.0],
        max: vec![1.0, 1.0, 1.0, inf, inf, inf, 1.0, 1.0, 1.0],
        element_names: [
            "x_norm", "y_norm", "h_norm", "dx_norm", "dy_norm", "dh_norm", "dvx_norm", "dvy_norm",
            "dvz_norm",
        ]
        .map(String::from)
        .to_vec(),
        description:
            "Eq. 20: [(x+7.5)/15, (y+7.5)/15, (h-0.5)/7.5, dx/15, dy/15, dh/7.5, dv/V_max x3]; \
                      without a track dx = dy = dh = 0 and dv = -own velocity (see target_tracked)"
                .into(),
    }
}

/// The spec of the action.
pub fn action_spec() -> pb::TensorSpec {
    pb::TensorSpec {
        name: "action".into(),
        shape: vec![ACTION_LEN as u32],
        dtype: pb::DType::DtypeFloat64 as i32,
        min: vec![-1.0; ACTION_LEN],
        max: vec![1.0; ACTION_LEN],
        element_names: vec!["azimuth".into(), "elevation".into()],
        description:
            "direction of the desired acceleration: azimuth pi*a[0], elevation (pi/2)*a[1]; \
                      finite values outside [-1, 1] are clipped, NaN or infinite ones refused"
                .into(),
    }
}

/// 64-bit FNV-1a of the encoded observation and action specs, as 16 hex digits.
pub fn spec_hash(observation: &pb::TensorSpec, action: &pb::TensorSpec) -> String {
    let mut bytes = observation.encode_to_vec();
    bytes.extend(action.encode_to_vec());
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("{hash:016x}")
}

/// The two specs and their hash, computed once.
#[derive(Debug, Clone)]
pub struct Specs {
    /// The observation spec.
    pub observation: pb::TensorSpec,
    /// The action spec.
    pub action: pb::TensorSpec,
    /// Their hash.
    pub hash: String,
}

impl Default for Specs {
    fn default() -> Self {
        let observation = observation_spec();
        let action = action_spec();
        let hash = spec_hash(&observation, &action);
        Specs {
            observation,
            action,
            hash,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_is_stable_and_sensitive() {
        let s = Specs::default();
        assert_eq!(s.hash, Specs::default().hash);
        assert_eq!(s.hash.len(), 16);
        let mut other = action_spec();
        other.max[0] = 2.0;
        assert_ne!(s.hash, spec_hash(&s.observation, &other));
    }
}
