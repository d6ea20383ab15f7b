//! The conversion layer's one error.

use explorer_model::SimError;

/// A message that does not convert: a field out of range, or a value the model refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// A field is malformed: `field` is its path in the message (`items[2].action`,
    /// `observation.vector`), `description` says what it is and what is allowed.
    #[error("`{field}`: {description}")]
    Invalid {
        /// Path of the field.
        field: String,
        /// What was wrong and what is allowed.
        description: String,
    },
    /// The model refused the converted value; `field` is the request path it concerns, when
    /// there is one (`overrides`, `custom`).
    #[error("{}{error}", field.as_deref().map(|f| format!("`{f}`: ")).unwrap_or_default())]
    Model {
        /// What the model said.
        error: SimError,
        /// The request field it concerns.
        field: Option<String>,
    },
}

impl WireError {
    /// A malformed field.
    pub fn invalid(field: impl Into<String>, description: impl Into<String>) -> WireError {
        WireError::Invalid {
            field: field.into(),
            description: description.into(),
        }
    }
}

/// `value` if it is finite, else an error naming `field`.
pub(crate) fn finite(value: f64, field: &str) -> Result<f64, WireError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(WireError::invalid(
            field,
            format!("is {value}: allowed a finite number"),
        ))
    }
}
