//! An action from its wire form: exactly [`ACTION_LEN`] finite values (out-of-range ones are
//! clipped by the model, docs/model.md Sec. 3).

use explorer_model::ACTION_LEN;

use super::WireError;

/// A validated action. `field` builds the request path of the action (`action`,
/// `items[4].action`, …) for the error; it is called only on error, so that the path of a
/// valid action costs nothing.
pub fn parse_action(
    values: &[f64],
    field: impl Fn() -> String,
) -> Result<[f64; ACTION_LEN], WireError> {
    let action: [f64; ACTION_LEN] = values.try_into().map_err(|_| {
        WireError::invalid(
            field(),
            format!(
                "has {} values: allowed exactly {ACTION_LEN} (azimuth, elevation), each a finite number in [-1, 1] (out-of-range values are clipped)",
                values.len()
            ),
        )
    })?;
    if let Some(index) = action.iter().position(|v| !v.is_finite()) {
        return Err(WireError::invalid(
            format!("{}[{index}]", field()),
            format!(
                "is {}: allowed a finite number (clipped to [-1, 1])",
                action[index]
            ),
        ));
    }
    Ok(action)
}

/// The actions of StepBatch's packed form: `values` (field `field`) holds [`ACTION_LEN`] per
/// id, each finite.
pub fn parse_packed_actions(
    values: &[f64],
    ids: usize,
    field: &str,
) -> Result<Vec<[f64; ACTION_LEN]>, WireError> {
    if values.len() != ACTION_LEN * ids {
        return Err(WireError::invalid(
            field,
            format!(
                "has {} values: allowed exactly {ACTION_LEN} per entry of episode_ids ({ACTION_LEN} × {ids} = {}), each a finite number in [-1, 1] (out-of-range values are clipped)",
                values.len(),
                ACTION_LEN * ids
            ),
        ));
    }
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        return Err(WireError::invalid(
            format!("{field}[{k}]"),
            format!(
                "is {}: allowed a finite number (clipped to [-1, 1]); it is element {} of the action of episode_ids[{}]",
                values[k],
                k % ACTION_LEN,
                k / ACTION_LEN
            ),
        ));
    }
    Ok(values
        .chunks_exact(ACTION_LEN)
        .map(|pair| [pair[0], pair[1]])
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(e: WireError) -> String {
        match e {
            WireError::Invalid { field, .. } => field,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn actions_need_two_finite_values() {
        assert_eq!(
            parse_action(&[0.5, -2.0], || "action".into()),
            Ok([0.5, -2.0])
        );
        assert_eq!(
            field(parse_action(&[0.5], || "items[2].action".into()).unwrap_err()),
            "items[2].action"
        );
        assert_eq!(
            field(parse_action(&[0.5, f64::INFINITY], || "action".into()).unwrap_err()),
            "action[1]"
        );
    }

    #[test]
    fn packed_actions_are_two_per_id() {
        assert_eq!(
            parse_packed_actions(&[0.1, 0.2, 0.3, 0.4], 2, "actions"),
            Ok(vec![[0.1, 0.2], [0.3, 0.4]])
        );
        assert_eq!(
            field(parse_packed_actions(&[0.1], 1, "actions").unwrap_err()),
            "actions"
        );
        let e = parse_packed_actions(&[0.1, 0.2, f64::NAN, 0.0], 2, "actions").unwrap_err();
        assert!(e.to_string().contains("episode_ids[1]"), "{e}");
        assert_eq!(field(e), "actions[2]");
    }
}
