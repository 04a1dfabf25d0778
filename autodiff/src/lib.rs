//! Reverse-mode automatic differentiation over dense row-major tensors, written for the
//! probabilistic ensemble networks (PENN) of *Bridging Active Exploration and Uncertainty-Aware
//! Deployment Using Probabilistic Ensemble Neural Network Dynamics*.
//!
//! * [`Tensor`] — rank 0–4, row-major, `f32` or `f64` ([`Float`]).
//! * [`Graph`] — the tape: leaves ([`Graph::param`], [`Graph::constant`]), ops that record their
//!   backward only when an input needs a gradient, [`Graph::backward`], and an untracked mode
//!   ([`Graph::untracked`]) that records nothing.
//! * [`ops`] — one module per op family, forward and backward side by side; every matrix product
//!   runs through faer on views of the row-major storage.
//! * [`Adam`], [`Sgd`] — optimizers; [`init::uniform_fan_in`] — eq. (17).
//! * [`gradcheck`] — central differences in `f64`, for our tests and yours.
//!
//! ```
//! use autodiff::{Graph, Tensor};
//! // L = mean((x·w − y)²); ∂L/∂w = 2/n · xᵀ(x·w − y)
//! let mut g = Graph::<f64>::new();
//! let x = g.constant(Tensor::from_vec(&[2, 1], vec![1.0, 2.0]));
//! let y = g.constant(Tensor::from_vec(&[2, 1], vec![1.0, 1.0]));
//! let w = g.param(Tensor::from_vec(&[1, 1], vec![0.5]));
//! let p = g.matmul(x, w);
//! let loss = g.mse(p, y);
//! let grads = g.backward(loss).unwrap();
//! // residuals (−0.5, 0): ∂L/∂w = 2/2 · (1·−0.5 + 2·0) = −0.5
//! assert!((grads.get(w).unwrap().item() + 0.5).abs() < 1e-12);
//! ```
#![warn(missing_docs)]

mod error;
mod gradcheck;
pub mod init;
pub mod ops;
mod optim;
mod pool;
mod scalar;
mod tape;
mod tensor;
#[cfg(test)]
mod testing;

pub use error::Error;
pub use gradcheck::{GradcheckOptions, GradcheckReport, gradcheck};
pub use ops::linear::Activation;
pub use ops::loss::{
    GaussianNllOptions, bounded_log_variance, mse_grad_scale, mse_value, nll_element, nll_element_grad,
    nll_penalty_grad, nll_total,
};
pub use ops::recurrent::CellWeights;
pub use optim::{Adam, AdamConfig, Sgd};
pub use scalar::{Float, sigmoid, softplus};
pub use tape::{Backward, BackwardCtx, Gradients, Graph, Var};
pub use tensor::{MAX_RANK, Shape, Tensor};
