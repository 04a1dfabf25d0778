//! Data-dependent failures. Shape mismatches are programmer errors and panic instead.

/// Errors of the `autodiff` crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// `backward` was called on a tensor with more than one element.
    #[error("backward needs a scalar loss, got shape {shape:?}; reduce it with sum() or mean() first")]
    NotScalar {
        /// Shape of the value passed as the loss.
        shape: Vec<usize>,
    },
    /// The loss itself is NaN or infinite.
    #[error(
        "the loss is {value}; check the inputs and targets for NaN/inf and the learning rate for divergence"
    )]
    NonFiniteLoss {
        /// The offending loss value.
        value: f64,
    },
    /// An op's backward produced a NaN or infinite gradient.
    #[error(
        "the backward of op `{op}` (node {node}) produced a NaN or infinite gradient; its inputs are out of the op's domain or overflow"
    )]
    NonFiniteGradient {
        /// Name of the op.
        op: &'static str,
        /// Node id of the op's output in its graph.
        node: usize,
    },
    /// A gradient check found an entry outside the tolerance.
    #[error(
        "gradient check failed at input {input}, index {index:?}: analytic {analytic:e}, numeric {numeric:e} (tolerance {tolerance:e})"
    )]
    GradientMismatch {
        /// Which input tensor.
        input: usize,
        /// Multi-index of the worst entry.
        index: Vec<usize>,
        /// Backward's value.
        analytic: f64,
        /// Central-difference value.
        numeric: f64,
        /// The allowed |analytic − numeric| at this entry, atol + rtol·|numeric|.
        tolerance: f64,
    },
}
