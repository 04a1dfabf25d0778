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
    /// A parameter file does not parse.
    #[error("vehicle parameter file does not parse: {0}")]
    ParameterFile(String),
}
