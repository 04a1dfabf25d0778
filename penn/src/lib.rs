//! The probabilistic ensemble neural network (PENN) of *Bridging Active Exploration and
//! Uncertainty-Aware Deployment Using Probabilistic Ensemble Neural Network Dynamics*
//! (Methods A, B, D).
//!
//! B independently initialized MLPs (eq. 17) each map a history of H (x, u) pairs — and, for the
//! terrain-aware model, an elevation patch through a small convolutional encoder — to a diagonal
//! Gaussian over ẋ (eq. 1); together they form a uniform Gaussian mixture (eq. 3), rolled out by
//! x_{t+1} = x_t + μ_b Δt with a random member b (eq. 4).
//!
//! * [`Penn`], [`PennConfig`], [`EnsembleLinear`] — the model and its layers (eq. 18–19).
//! * [`Episode`], [`TransitionDataset`], [`Normalizer`] — data and standardization.
//! * [`train()`], [`TrainConfig`] — Gaussian NLL training (eq. 2) through `autodiff`; a dense
//!   model's steps run fused (one parallel pass per minibatch, the tape's gradients bit for bit).
//! * [`InferenceEngine`] — tape-free, allocation-free, multi-threaded batched inference of all
//!   members, with the per-sample uncertainty computed in its epilogue.
//! * [`ResidualSpace`] — the paper's space: the fixed state scale s and Δx̃ = ẋ·Δt/s, where
//!   the uncertainty measures and the appendix's RMSEs are taken.
//! * [`uncertainty`] — JRD (eq. 8–9), uncertainty sampling (eq. 5), mixture variance.
//! * [`Penn::save`] / [`Penn::load`] — versioned JSON model files, written atomically.
#![warn(missing_docs)]

mod config;
mod data;
mod error;
mod fused;
pub mod infer;
pub mod interop;
mod layout;
mod model;
mod normalize;
pub mod persist;
pub mod seed;
mod space;
mod train;
pub mod uncertainty;

pub use config::{FirstLayer, MapEncoderConfig, PennConfig, PhysicalScales};
pub use data::{Episode, TransitionDataset};
pub use error::PennError;
pub use infer::lanes::ISA;
pub use infer::{InferenceEngine, Prediction, Uncertainty, Workspace};
pub use layout::InputLayout;
pub use model::{EnsembleLinear, ForwardInput, MapEncoder, ParamVars, Penn, TrainingMeta};
pub use normalize::Normalizer;
pub use space::{PAPER_STATE_SCALE, ResidualSpace};
pub use train::{EpochReport, Loss, TrainConfig, TrainReport, train, train_on_split};
