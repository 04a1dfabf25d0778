//! Errors of the simulator.

/// Errors of `vehicle_sim`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A parameter is out of range or inconsistent with another.
    #[error("invalid vehicle parameter `{field}`: {problem}")]
    InvalidParameter {
        /// The offending field (dotted path).
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A world's settings are out of range, or the world cannot be built from them.
    #[error("invalid world setting `{field}`: {problem}")]
    InvalidWorld {
        /// The offending field.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A parameter file does not parse.
    #[error("vehicle parameter file does not parse: {0}")]
    ParameterFile(String),
}

impl SimError {
    /// `Err(InvalidParameter)` for `field`, the validators' early return.
    pub(crate) fn invalid<T>(field: &str, problem: &str) -> Result<T, SimError> {
        Err(SimError::InvalidParameter {
            field: field.to_string(),
            problem: problem.to_string(),
        })
    }
}
