//! Data-dependent failures of the `penn` crate.

use std::path::PathBuf;

/// Errors of the `penn` crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PennError {
    /// A configuration value is out of range.
    #[error("invalid PENN config: `{field}` {problem}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// Training data contain NaN or infinite values.
    #[error(
        "{what} contain a non-finite value at row {row}, column {column}; clean the recorded episodes before training"
    )]
    NonFiniteData {
        /// Which array ("episode states", "inputs", …).
        what: &'static str,
        /// Row (transition or time step) of the first bad value.
        row: usize,
        /// Column of the first bad value.
        column: usize,
    },
    /// Not enough transitions to train or split.
    #[error("not enough data: {0}")]
    NotEnoughData(String),
    /// The loss or a gradient became NaN/inf during training; the model keeps its last good
    /// weights.
    #[error(
        "training diverged in epoch {epoch} (step {step}): {source}; the model keeps the weights of epoch {kept_epoch}. Lower the learning rate or check the data scale"
    )]
    Diverged {
        /// 1-based epoch in which it happened.
        epoch: usize,
        /// Minibatch step within the epoch.
        step: usize,
        /// The last epoch whose weights are kept (0 = the weights before training).
        kept_epoch: usize,
        /// The autodiff error naming the op.
        #[source]
        source: autodiff::Error,
    },
    /// A model file could not be read or written.
    #[error("model file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A model file is not valid JSON of the expected form.
    #[error("model file {path} is corrupt: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What failed to parse.
        message: String,
    },
    /// A model file has another format version than this build reads.
    #[error(
        "model file {path} has format version {found}, this build reads version {expected}; retrain or convert the model"
    )]
    VersionMismatch {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version this build writes and reads.
        expected: u32,
    },
    /// A tensor in a model file does not have the shape its config implies, or a model does not
    /// match the data it is given.
    #[error("{what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// Which tensor or input.
        what: String,
        /// The expected dimensions.
        expected: String,
        /// The dimensions found.
        found: String,
    },
    /// Weights in a model file are NaN or infinite.
    #[error("model file {path}: tensor `{tensor}` contains NaN or infinite weights")]
    NonFiniteWeights {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
    },
}

impl PennError {
    /// `Err(InvalidConfig)` for `field`, the validators' early return.
    pub(crate) fn invalid<T>(field: &'static str, problem: &str) -> Result<T, PennError> {
        Err(PennError::InvalidConfig {
            field,
            problem: problem.to_string(),
        })
    }
}
