//! The ops, one module per family; each op's forward and backward sit side by side.
//!
//! | family | ops |
//! |---|---|
//! | [`elementwise`] | add, sub, mul, div (broadcasting), neg, add_scalar, mul_scalar, relu, sigmoid, tanh, exp, log, softplus, square, sqrt |
//! | [`reduce`] | sum, mean, sum_axis, mean_axis |
//! | [`shape`] | reshape, concat, slice_last, stack, gather_rows |
//! | [`matmul`] | matmul, ensemble_matmul (eq. 19) |
//! | [`linear`] | ensemble_linear: fused product + per-member bias + activation (eq. 18–19) |
//! | [`recurrent`] | gru_cell, lstm_cell (composed from ensemble_linear and element-wise ops) |
//! | [`conv`] | conv2d |
//! | [`loss`] | mse, gaussian_nll (eq. 2, PETS bounds) |

mod blocks;
mod broadcast;
pub mod conv;
pub mod elementwise;
pub mod linear;
pub mod loss;
pub mod matmul;
pub mod recurrent;
pub mod reduce;
pub mod shape;
