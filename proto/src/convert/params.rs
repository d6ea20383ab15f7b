//! The model's parameters on the wire (`explorer.v1.Parameters`), and CreateEpisode's request
//! resolved into validated parameters. The 25 parameters are listed once, in
//! [`for_each_parameter!`]; every conversion below is generated from that list.

use explorer_model::{Level, Params, SimError};

use super::{from_wire, WireError};
use crate::v1 as pb;

/// Calls `$apply!` with the list of parameters that map one to one: the protocol field, then
/// the model field's path in [`Params`]. `collision_sampling`, an enum, has its own code.
macro_rules! for_each_parameter {
    ($apply:ident) => {
        $apply! {
            tau: tau,
            step_limit: step_limit,
            v_max: v_max,
            n_f: n_f,
            n_q: n_q,
            g: g,
            xi_min: xi_min,
            rho_max: rho_max,
            tau_r: tau_r,
            zeta_max: zeta_max,
            zeta_min: zeta_min,
            pdps_f: pdps_f,
            pdps_k: pdps_k,
            pdps_psi_std: pdps_psi_std,
            track_max_misses: track_max_misses,
            ucav_body_radius: ucav_body.radius,
            ucav_body_height: ucav_body.height,
            station_body_radius: station_body.radius,
            station_body_height: station_body.height,
            located_after: located_after,
            spawn_half_width: spawn_half_width,
            spawn_h_min: spawn_h_min,
            spawn_h_max: spawn_h_max,
            min_separation: min_separation,
        }
    };
}

macro_rules! parameter_names {
    ($($wire:ident: $($path:ident).+,)*) => {
        /// The protocol names of every parameter, in the order of `explorer.v1.Parameters`.
        pub const PARAMETER_NAMES: &[&str] = &[$(stringify!($wire),)* "collision_sampling"];
    };
}
for_each_parameter!(parameter_names);

/// Every field of `p` except the rule set and the privileged flag (which have fields of
/// their own), as a full `Parameters`.
impl From<&Params> for pb::Parameters {
    fn from(p: &Params) -> pb::Parameters {
        macro_rules! to_wire {
            ($($wire:ident: $($path:ident).+,)*) => {
                pb::Parameters {
                    $($wire: Some(p.$($path).+),)*
                    collision_sampling: Some(pb::CollisionSampling::from(p.collision_sampling) as i32),
                }
            };
        }
        for_each_parameter!(to_wire)
    }
}

/// Writes every field present in `o` into `p`. Ranges are left to [`Params::validate`]; only
/// the enum, whose wire value may be anything, is checked here.
fn apply_overrides(p: &mut Params, o: &pb::Parameters) -> Result<(), WireError> {
    macro_rules! apply {
        ($($wire:ident: $($path:ident).+,)*) => {
            $(if let Some(value) = o.$wire {
                p.$($path).+ = value;
            })*
        };
    }
    for_each_parameter!(apply);
    if let Some(value) = o.collision_sampling {
        p.collision_sampling =
            from_wire::<pb::CollisionSampling>(value, "overrides.collision_sampling")?;
    }
    Ok(())
}

/// Whether `o` sets the protocol field `name`.
fn overridden(o: &pb::Parameters, name: &str) -> bool {
    macro_rules! is_set {
        ($($wire:ident: $($path:ident).+,)*) => {
            match name {
                $(stringify!($wire) => o.$wire.is_some(),)*
                "collision_sampling" => o.collision_sampling.is_some(),
                _ => false,
            }
        };
    }
    for_each_parameter!(is_set)
}

/// A validated CreateEpisode: the parameters and the seed (absent: the server draws one).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRequest {
    /// The resolved, validated parameters.
    pub params: Params,
    /// The seed asked for.
    pub seed: Option<u64>,
}

impl TryFrom<pb::CreateEpisodeRequest> for EpisodeRequest {
    type Error = WireError;

    fn try_from(r: pb::CreateEpisodeRequest) -> Result<Self, WireError> {
        let rules = from_wire::<pb::RuleSet>(r.rule_set, "rule_set")?;
        let mut params = match &r.timing {
            None => Params::for_level(Level::D0, rules),
            Some(pb::create_episode_request::Timing::Level(level)) => {
                Params::for_level(from_wire::<pb::Level>(*level, "level")?, rules)
            }
            Some(pb::create_episode_request::Timing::Custom(custom)) => {
                let mut p = Params::for_level(Level::D0, rules);
                p.tau = custom.tau;
                p.step_limit = custom.step_limit;
                p
            }
        };
        params.privileged_info = r.privileged_info;
        let overrides = r.overrides.unwrap_or_default();
        apply_overrides(&mut params, &overrides)?;
        if let Err(error) = params.validate() {
            let field = validation_path(&error, &overrides, r.timing.as_ref());
            return Err(WireError::Model { error, field });
        }
        Ok(EpisodeRequest {
            params,
            seed: r.seed,
        })
    }
}

/// The request path under which a parameter error is reported: `overrides` when the client
/// overrode the field, `custom` for a custom τ or step limit, otherwise the bare name (a
/// default that conflicts with another override, e.g. `zeta_min` above an overridden
/// `zeta_max`).
fn validation_path(
    error: &SimError,
    overrides: &pb::Parameters,
    timing: Option<&pb::create_episode_request::Timing>,
) -> Option<String> {
    let leaf = match error {
        SimError::InvalidParameter { field, .. } => field.replace('.', "_"),
        SimError::TauBelowBound { .. } => "tau".to_owned(),
        _ => return None,
    };
    if overridden(overrides, &leaf) {
        Some("overrides".into())
    } else if matches!(timing, Some(pb::create_episode_request::Timing::Custom(_)))
        && (leaf == "tau" || leaf == "step_limit")
    {
        Some("custom".into())
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use explorer_model::RuleSet;

    fn model_error(e: WireError) -> (SimError, Option<String>) {
        match e {
            WireError::Model { error, field } => (error, field),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn defaults_are_d0_paper() {
        let r = EpisodeRequest::try_from(pb::CreateEpisodeRequest::default()).unwrap();
        assert_eq!(r.params, Params::default());
        assert_eq!(r.seed, None);
    }

    #[test]
    fn overrides_win_and_errors_name_their_origin() {
        let r = EpisodeRequest::try_from(pb::CreateEpisodeRequest {
            timing: Some(pb::create_episode_request::Timing::Level(
                pb::Level::D2 as i32,
            )),
            rule_set: pb::RuleSet::Physical as i32,
            overrides: Some(pb::Parameters {
                located_after: Some(50),
                ..Default::default()
            }),
            privileged_info: true,
            seed: Some(7),
        })
        .unwrap();
        let mut want = Params::for_level(Level::D2, RuleSet::Physical);
        want.located_after = 50;
        want.privileged_info = true;
        assert_eq!(r.params, want);

        let e = EpisodeRequest::try_from(pb::CreateEpisodeRequest {
            timing: Some(pb::create_episode_request::Timing::Custom(
                pb::CustomTiming {
                    tau: 0.05,
                    step_limit: 10,
                },
            )),
            ..Default::default()
        })
        .unwrap_err();
        let (error, field) = model_error(e);
        assert!(matches!(error, SimError::TauBelowBound { .. }));
        assert_eq!(field.as_deref(), Some("custom"));

        let e = EpisodeRequest::try_from(pb::CreateEpisodeRequest {
            overrides: Some(pb::Parameters {
                station_body_height: Some(f64::NAN),
                ..Default::default()
            }),
            ..Default::default()
        })
        .unwrap_err();
        let (error, field) = model_error(e);
        assert!(
            matches!(
                error,
                SimError::InvalidParameter {
                    field: "station_body.height",
                    ..
                }
            ),
            "{error}"
        );
        assert_eq!(field.as_deref(), Some("overrides"));
    }

    #[test]
    fn parameters_round_trip() {
        let p = Params::for_level(Level::D3, RuleSet::Physical);
        let mut q = Params::for_level(Level::D0, RuleSet::Paper);
        apply_overrides(&mut q, &pb::Parameters::from(&p)).unwrap();
        q.rules = p.rules;
        assert_eq!(p, q);
    }

    #[test]
    fn every_parameter_is_listed_and_recognised() {
        assert_eq!(PARAMETER_NAMES.len(), 25);
        let all = pb::Parameters::from(&Params::default());
        for name in PARAMETER_NAMES {
            assert!(overridden(&all, name), "{name}");
            assert!(!overridden(&pb::Parameters::default(), name), "{name}");
        }
    }
}
