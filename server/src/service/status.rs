//! The one place where failures become gRPC statuses. Every error the service can return is a
//! [`ServiceError`]; the model's [`SimError`] travels inside it with the path of the request
//! field it concerns, and `From<ServiceError> for Status` picks the code, the message and the
//! google.rpc.BadRequest details. Streams carry the same error as an `explorer.v1.Error`.

use explorer_proto::convert::WireError;
use explorer_proto::v1 as pb;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

use explorer_model::SimError;

/// Everything a call can fail with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// The model refused something; `field` is the request path it concerns (e.g.
    /// `items[3].action`, `overrides`), when there is one.
    #[error("{}{error}", field.as_deref().map(|f| format!("`{f}`: ")).unwrap_or_default())]
    Sim {
        /// What the model said.
        error: SimError,
        /// The request field the error concerns; a parameter's or action index's own name is
        /// appended to it.
        field: Option<String>,
    },
    /// A request field is malformed.
    #[error("`{field}`: {description}")]
    InvalidArgument {
        /// Path of the field, e.g. `action` or `items[2].episode_id`.
        field: String,
        /// What was wrong and what is allowed.
        description: String,
    },
    /// No episode has this id (never issued, closed or evicted).
    #[error("episode `{id}` not found (never created, closed, or evicted after being idle)")]
    NotFound {
        /// The id as sent, at most [`QUOTE_MAX`] characters of it ([`quote`]).
        id: String,
    },
    /// The episode cap is reached.
    #[error("the server holds its maximum of {cap} episodes; close some, or start the server with a larger --max-episodes")]
    EpisodeCap {
        /// The cap.
        cap: usize,
    },
    /// A batch larger than the batch cap.
    #[error("a batch of {len} items exceeds the server's maximum of {cap} (--max-batch)")]
    BatchCap {
        /// Items sent.
        len: usize,
        /// The cap.
        cap: usize,
    },
    /// A reply that would be larger than the message limit.
    #[error("the reply would be {len} bytes, above the server's limit of {limit} (--max-message-bytes): ask for less (fewer items, RESULT_DETAIL_COLUMNS), or start the server with a larger --max-message-bytes")]
    ReplyTooLarge {
        /// Its encoded length, bytes.
        len: usize,
        /// The limit, bytes.
        limit: usize,
    },
    /// GetState on an episode created without privileged info.
    #[error("episode `{id}` was created without privileged_info; GetState is for privileged episodes only")]
    NotPrivileged {
        /// The episode id.
        id: String,
    },
    /// Missing or wrong bearer token.
    #[error("{0}")]
    Unauthenticated(&'static str),
    /// The server is draining after a shutdown signal.
    #[error("the server is shutting down")]
    Draining,
    /// A bug: the model panicked or a worker vanished. The episode concerned is dropped.
    #[error("internal error: {0}")]
    Internal(String),
}

/// The most characters of a client-supplied string that an error quotes: a status travels in
/// HTTP/2 headers, and an echo of a 100 k-character id would exceed the client's header limit
/// and turn a plain NOT_FOUND into a transport error.
pub const QUOTE_MAX: usize = 64;

/// `text` for an error message: whole when short, else its first [`QUOTE_MAX`] characters and
/// how long it was.
pub fn quote(text: &str) -> String {
    match text.char_indices().nth(QUOTE_MAX) {
        None => text.to_owned(),
        Some((end, _)) => format!("{}… ({} bytes in all)", &text[..end], text.len()),
    }
}

impl ServiceError {
    /// No episode has the id `id` (quoted by [`quote`]).
    pub fn not_found(id: &str) -> ServiceError {
        ServiceError::NotFound { id: quote(id) }
    }

    /// A model error that concerns request field `field`.
    pub fn sim(error: SimError, field: impl Into<String>) -> ServiceError {
        ServiceError::Sim {
            error,
            field: Some(field.into()),
        }
    }

    /// A malformed request field.
    pub fn invalid(field: impl Into<String>, description: impl Into<String>) -> ServiceError {
        ServiceError::InvalidArgument {
            field: field.into(),
            description: description.into(),
        }
    }

    /// The gRPC code of this error.
    pub fn code(&self) -> Code {
        match self {
            ServiceError::Sim { error, .. } => match error {
                SimError::InvalidParameter { .. }
                | SimError::TauBelowBound { .. }
                | SimError::UnknownLevel(_)
                | SimError::UnknownRuleSet(_)
                | SimError::NonFiniteAction { .. }
                | SimError::BadSnapshot(_) => Code::InvalidArgument,
                SimError::EpisodeEnded { .. } => Code::FailedPrecondition,
            },
            ServiceError::InvalidArgument { .. } => Code::InvalidArgument,
            ServiceError::NotFound { .. } => Code::NotFound,
            ServiceError::EpisodeCap { .. }
            | ServiceError::BatchCap { .. }
            | ServiceError::ReplyTooLarge { .. } => Code::ResourceExhausted,
            ServiceError::NotPrivileged { .. } => Code::FailedPrecondition,
            ServiceError::Unauthenticated(_) => Code::Unauthenticated,
            ServiceError::Draining => Code::Unavailable,
            ServiceError::Internal(_) => Code::Internal,
        }
    }

    /// The field violation of an argument error: the field's full path and what is allowed.
    pub fn violation(&self) -> Option<(String, String)> {
        match self {
            ServiceError::InvalidArgument { field, description } => {
                Some((field.clone(), description.clone()))
            }
            ServiceError::Sim { error, field } => {
                let join = |leaf: &str| match field {
                    Some(prefix) if !prefix.is_empty() => format!("{prefix}.{leaf}"),
                    _ => leaf.to_owned(),
                };
                let path = match error {
                    SimError::InvalidParameter { field: leaf, .. } => join(&param_field_name(leaf)),
                    SimError::TauBelowBound { .. } => join("tau"),
                    SimError::NonFiniteAction { index, .. } => match field {
                        Some(prefix) => format!("{prefix}[{index}]"),
                        None => format!("action[{index}]"),
                    },
                    SimError::UnknownLevel(_) => join("level"),
                    SimError::UnknownRuleSet(_) => join("rule_set"),
                    SimError::BadSnapshot(_) => field.clone().unwrap_or_else(|| "snapshot".into()),
                    SimError::EpisodeEnded { .. } => return None,
                };
                Some((path, error.to_string()))
            }
            _ => None,
        }
    }

    /// The stream form of this error.
    pub fn to_proto(&self) -> pb::Error {
        pb::Error {
            code: self.code() as i32,
            message: self.to_string(),
            field_violations: self
                .violation()
                .map(|(field, description)| pb::FieldViolation { field, description })
                .into_iter()
                .collect(),
        }
    }
}

impl From<WireError> for ServiceError {
    fn from(e: WireError) -> ServiceError {
        match e {
            WireError::Invalid { field, description } => {
                ServiceError::InvalidArgument { field, description }
            }
            WireError::Model { error, field } => ServiceError::Sim { error, field },
        }
    }
}

/// The protocol's name of a model parameter: nested body fields are flattened
/// (`ucav_body.radius` → `ucav_body_radius`), as in `explorer.v1.Parameters`.
fn param_field_name(model_field: &str) -> String {
    model_field.replace('.', "_")
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Status {
        let code = e.code();
        let message = e.to_string();
        match e.violation() {
            Some((field, description)) => Status::with_error_details(
                code,
                message,
                ErrorDetails::with_bad_request_violation(field, description),
            ),
            None => Status::new(code, message),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use explorer_model::Outcome;

    #[test]
    fn parameter_errors_name_the_protocol_field() {
        let e = ServiceError::sim(
            SimError::InvalidParameter {
                field: "ucav_body.radius",
                value: "-1".into(),
                allowed: "a finite number > 0".into(),
            },
            "overrides",
        );
        assert_eq!(e.code(), Code::InvalidArgument);
        let (field, description) = e.violation().expect("a violation");
        assert_eq!(field, "overrides.ucav_body_radius");
        assert!(description.contains("> 0"), "{description}");
        let status = Status::from(e);
        let bad = status
            .get_details_bad_request()
            .expect("BadRequest details");
        assert_eq!(bad.field_violations[0].field, "overrides.ucav_body_radius");
    }

    #[test]
    fn action_errors_name_the_component() {
        let e = ServiceError::sim(
            SimError::NonFiniteAction {
                index: 1,
                value: f64::NAN,
            },
            "items[3].action",
        );
        assert_eq!(e.violation().unwrap().0, "items[3].action[1]");
    }

    #[test]
    fn long_ids_are_quoted_in_part() {
        let long = "x".repeat(100_000);
        let e = ServiceError::not_found(&long);
        let message = e.to_string();
        assert!(message.len() < 200, "{} bytes", message.len());
        assert!(message.contains("(100000 bytes in all)"), "{message}");
        assert_eq!(quote("ep-1"), "ep-1");
        // Cut on a character boundary.
        assert_eq!(
            quote(&"é".repeat(70)).chars().filter(|&c| c == 'é').count(),
            QUOTE_MAX
        );
    }

    #[test]
    fn ended_episodes_are_a_failed_precondition_without_violation() {
        let e = ServiceError::Sim {
            error: SimError::EpisodeEnded {
                outcome: Outcome::Timeout,
            },
            field: None,
        };
        assert_eq!(e.code(), Code::FailedPrecondition);
        assert!(e.violation().is_none());
        let p = e.to_proto();
        assert_eq!(p.code, Code::FailedPrecondition as i32);
        assert!(p.field_violations.is_empty());
    }
}
