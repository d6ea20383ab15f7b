//! The model's one error type. Every failure a caller can cause is a variant that names what
//! was wrong and what is allowed, so the gRPC layer can map it to a precise status.

use thiserror::Error;

/// Everything the simulation model can refuse.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// A parameter lies outside its allowed range.
    #[error("parameter `{field}` = {value} is out of range: allowed {allowed}")]
    InvalidParameter {
        /// The parameter's field name in [`crate::Params`].
        field: &'static str,
        /// The rejected value, as text.
        value: String,
        /// The allowed range, as text.
        allowed: String,
    },
    /// τ violates the spherical-detection premise of Appendix A (Eq. 25).
    #[error(
        "parameter `tau` = {tau} s is below the Appendix A bound: allowed tau > (4 rho_max^2 tau_r / V_max^2)^(1/3) = {bound:.6} s"
    )]
    TauBelowBound {
        /// The rejected operating cycle, s.
        tau: f64,
        /// The bound it must exceed, s.
        bound: f64,
    },
    /// A level outside D0..D3.
    #[error("unknown level {0}: allowed 0, 1, 2 or 3 (D0..D3)")]
    UnknownLevel(i64),
    /// A rule-set name that is not `paper` or `physical`.
    #[error("unknown rule set `{0}`: allowed `paper` or `physical`")]
    UnknownRuleSet(String),
    /// An action component is NaN or infinite.
    #[error(
        "action[{index}] = {value} is not finite: allowed a finite number (clipped to [-1, 1])"
    )]
    NonFiniteAction {
        /// Which component (0 = azimuth, 1 = elevation).
        index: usize,
        /// The rejected value.
        value: f64,
    },
    /// The episode has an outcome and must be reset before it can step again.
    #[error("the episode has ended ({outcome}); reset it before stepping")]
    EpisodeEnded {
        /// The outcome it ended with.
        outcome: crate::Outcome,
    },
    /// Snapshot bytes that do not decode into an episode.
    #[error("snapshot cannot be restored: {0}")]
    BadSnapshot(String),
}
