//! The one error type of the core crate.

use thiserror::Error;

/// Every failure the core can report. The Python bindings map each variant to
/// one exception class of `dsmotion.errors`.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// A model parameter is malformed or violates a constraint. `name` is the
    /// parameter (e.g. `"covariances[2]"`), `reason` says what is wrong.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter { name: String, reason: String },

    /// A call argument (a query point, a batch) is malformed.
    #[error("invalid input `{name}`: {reason}")]
    InvalidInput { name: String, reason: String },

    /// A model file or JSON document cannot be used.
    #[error("model file: {reason}")]
    ModelFile { reason: String },

    /// A numerical solve did not reach its tolerance.
    #[error("no convergence in {what}: {reason}")]
    Convergence { what: String, reason: String },
}

impl CoreError {
    pub fn param(name: impl Into<String>, reason: impl Into<String>) -> Self {
        CoreError::InvalidParameter {
            name: name.into(),
            reason: reason.into(),
        }
    }
    pub fn input(name: impl Into<String>, reason: impl Into<String>) -> Self {
        CoreError::InvalidInput {
            name: name.into(),
            reason: reason.into(),
        }
    }
    pub fn file(reason: impl Into<String>) -> Self {
        CoreError::ModelFile {
            reason: reason.into(),
        }
    }
    /// Prefix the parameter name, e.g. `gp` + `length_scales` -> `gp.length_scales`;
    /// used when a component is validated inside a composite model.
    pub fn within(self, prefix: &str) -> Self {
        match self {
            CoreError::InvalidParameter { name, reason } => CoreError::InvalidParameter {
                name: format!("{prefix}.{name}"),
                reason,
            },
            other => other,
        }
    }
}

pub type Result<T> = std::result::Result<T, CoreError>;
