//! Every protocol enum against its model value, in one table per enum: the wire value each
//! model value is sent as (`From<model> for pb`), the model value each accepted wire value
//! means ([`WireEnum::to_model`]), and the text that lists the accepted values in an error.

use explorer_model::{AutoReset, CollisionSampling, EntityKind, Level, Outcome, RuleSet};

use super::WireError;
use crate::v1 as pb;

/// A protocol enum with a model meaning.
pub trait WireEnum: TryFrom<i32> + Copy {
    /// The model's value.
    type Model;
    /// The accepted wire values, for an error message.
    const ALLOWED: &'static str;
    /// The model value of an accepted wire value; `None`: a defined value that is not
    /// accepted (an UNSPECIFIED that has no default).
    fn to_model(self) -> Option<Self::Model>;
}

/// The model value of the wire value `value` of field `field`.
pub fn from_wire<E: WireEnum>(value: i32, field: impl Into<String>) -> Result<E::Model, WireError> {
    E::try_from(value)
        .ok()
        .and_then(E::to_model)
        .ok_or_else(|| WireError::invalid(field, format!("is {value}: allowed {}", E::ALLOWED)))
}

/// How much of each result a StepBatch reply carries (`StepBatchRequest.detail`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detail {
    /// One message per item with every field.
    Full,
    /// One message per item, lean.
    Vector,
    /// No per-item messages: one row per item in [`pb::BatchColumns`].
    Columns,
}

impl WireEnum for pb::Level {
    type Model = Level;
    const ALLOWED: &'static str = "LEVEL_UNSPECIFIED (0, = D0) or LEVEL_D0..LEVEL_D3 (1..4)";
    fn to_model(self) -> Option<Level> {
        Some(match self {
            pb::Level::Unspecified | pb::Level::D0 => Level::D0,
            pb::Level::D1 => Level::D1,
            pb::Level::D2 => Level::D2,
            pb::Level::D3 => Level::D3,
        })
    }
}

impl From<Level> for pb::Level {
    fn from(level: Level) -> pb::Level {
        match level {
            Level::D0 => pb::Level::D0,
            Level::D1 => pb::Level::D1,
            Level::D2 => pb::Level::D2,
            Level::D3 => pb::Level::D3,
        }
    }
}

impl WireEnum for pb::RuleSet {
    type Model = RuleSet;
    const ALLOWED: &'static str =
        "RULE_SET_UNSPECIFIED (0, = paper), RULE_SET_PAPER (1) or RULE_SET_PHYSICAL (2)";
    fn to_model(self) -> Option<RuleSet> {
        Some(match self {
            pb::RuleSet::Unspecified | pb::RuleSet::Paper => RuleSet::Paper,
            pb::RuleSet::Physical => RuleSet::Physical,
        })
    }
}

impl From<RuleSet> for pb::RuleSet {
    fn from(rules: RuleSet) -> pb::RuleSet {
        match rules {
            RuleSet::Paper => pb::RuleSet::Paper,
            RuleSet::Physical => pb::RuleSet::Physical,
        }
    }
}

impl WireEnum for pb::CollisionSampling {
    type Model = CollisionSampling;
    const ALLOWED: &'static str = "COLLISION_SAMPLING_DISCRETE (1) or COLLISION_SAMPLING_SWEPT (2)";
    fn to_model(self) -> Option<CollisionSampling> {
        match self {
            pb::CollisionSampling::Unspecified => None,
            pb::CollisionSampling::Discrete => Some(CollisionSampling::Discrete),
            pb::CollisionSampling::Swept => Some(CollisionSampling::Swept),
        }
    }
}

impl From<CollisionSampling> for pb::CollisionSampling {
    fn from(mode: CollisionSampling) -> pb::CollisionSampling {
        match mode {
            CollisionSampling::Discrete => pb::CollisionSampling::Discrete,
            CollisionSampling::Swept => pb::CollisionSampling::Swept,
        }
    }
}

impl WireEnum for pb::Outcome {
    /// `None`: the episode has not ended.
    type Model = Option<Outcome>;
    const ALLOWED: &'static str = "OUTCOME_UNSPECIFIED (0, not ended), OUTCOME_DESTROYED (1), OUTCOME_LOCATED (2) or OUTCOME_TIMEOUT (3)";
    fn to_model(self) -> Option<Option<Outcome>> {
        Some(match self {
            pb::Outcome::Unspecified => None,
            pb::Outcome::Destroyed => Some(Outcome::Destroyed),
            pb::Outcome::Located => Some(Outcome::Located),
            pb::Outcome::Timeout => Some(Outcome::Timeout),
        })
    }
}

impl From<Option<Outcome>> for pb::Outcome {
    fn from(outcome: Option<Outcome>) -> pb::Outcome {
        match outcome {
            None => pb::Outcome::Unspecified,
            Some(Outcome::Destroyed) => pb::Outcome::Destroyed,
            Some(Outcome::Located) => pb::Outcome::Located,
            Some(Outcome::Timeout) => pb::Outcome::Timeout,
        }
    }
}

impl WireEnum for pb::AutoReset {
    type Model = AutoReset;
    const ALLOWED: &'static str =
        "AUTO_RESET_OFF (0), AUTO_RESET_SAME_STEP (1) or AUTO_RESET_NEXT_STEP (2)";
    fn to_model(self) -> Option<AutoReset> {
        Some(match self {
            pb::AutoReset::Off => AutoReset::Off,
            pb::AutoReset::SameStep => AutoReset::SameStep,
            pb::AutoReset::NextStep => AutoReset::NextStep,
        })
    }
}

impl From<AutoReset> for pb::AutoReset {
    fn from(mode: AutoReset) -> pb::AutoReset {
        match mode {
            AutoReset::Off => pb::AutoReset::Off,
            AutoReset::SameStep => pb::AutoReset::SameStep,
            AutoReset::NextStep => pb::AutoReset::NextStep,
        }
    }
}

impl WireEnum for pb::ResultDetail {
    type Model = Detail;
    const ALLOWED: &'static str =
        "RESULT_DETAIL_FULL (0), RESULT_DETAIL_VECTOR (1) or RESULT_DETAIL_COLUMNS (2)";
    fn to_model(self) -> Option<Detail> {
        Some(match self {
            pb::ResultDetail::Full => Detail::Full,
            pb::ResultDetail::Vector => Detail::Vector,
            pb::ResultDetail::Columns => Detail::Columns,
        })
    }
}

impl From<EntityKind> for pb::EntityKind {
    fn from(kind: EntityKind) -> pb::EntityKind {
        match kind {
            EntityKind::Ucav => pb::EntityKind::Ucav,
            EntityKind::Station => pb::EntityKind::Station,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_model_value_comes_back() {
        for level in Level::ALL {
            assert_eq!(
                from_wire::<pb::Level>(pb::Level::from(level) as i32, "level"),
                Ok(level)
            );
        }
        for rules in RuleSet::ALL {
            let wire = pb::RuleSet::from(rules) as i32;
            assert_eq!(from_wire::<pb::RuleSet>(wire, "rule_set"), Ok(rules));
        }
        for mode in [CollisionSampling::Discrete, CollisionSampling::Swept] {
            let wire = pb::CollisionSampling::from(mode) as i32;
            assert_eq!(from_wire::<pb::CollisionSampling>(wire, "c"), Ok(mode));
        }
        for outcome in [
            None,
            Some(Outcome::Destroyed),
            Some(Outcome::Located),
            Some(Outcome::Timeout),
        ] {
            let wire = pb::Outcome::from(outcome) as i32;
            assert_eq!(from_wire::<pb::Outcome>(wire, "outcome"), Ok(outcome));
        }
        for mode in [AutoReset::Off, AutoReset::SameStep, AutoReset::NextStep] {
            let wire = pb::AutoReset::from(mode) as i32;
            assert_eq!(from_wire::<pb::AutoReset>(wire, "auto_reset"), Ok(mode));
        }
    }

    #[test]
    fn unknown_values_name_the_field_and_the_allowed_values() {
        assert_eq!(from_wire::<pb::Level>(0, "level"), Ok(Level::D0));
        let e = from_wire::<pb::Level>(9, "level").unwrap_err();
        assert_eq!(
            e,
            WireError::invalid(
                "level",
                "is 9: allowed LEVEL_UNSPECIFIED (0, = D0) or LEVEL_D0..LEVEL_D3 (1..4)"
            )
        );
        let e = from_wire::<pb::CollisionSampling>(0, "overrides.collision_sampling").unwrap_err();
        assert!(
            e.to_string().contains("overrides.collision_sampling"),
            "{e}"
        );
        assert!(from_wire::<pb::ResultDetail>(3, "detail").is_err());
    }
}
