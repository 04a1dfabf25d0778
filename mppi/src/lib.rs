//! Model predictive path integral control (MPPI) and Smooth MPPI for the PENN dynamics of
//! *Bridging Active Exploration and Uncertainty-Aware Deployment Using Probabilistic Ensemble
//! Neural Network Dynamics* (Methods B–C, eq. 10–16, Table I).
//!
//! * [`Dynamics`], [`Cost`], [`Sampler`] — the three concepts; [`Mppi`] is generic over them.
//! * [`GaussianSampler`] (MPPI) and [`SmoothSampler`] (SMPPI: derivative actions + Ω).
//! * [`TaskCost`] — Track, Speed, Stable, information gain, Naive and Hybrid penalties.
//! * [`PennDynamics`] — the PENN adapter; [`KinematicBicycle`] and [`DynamicBicycle`] —
//!   analytic models.
//! * [`strategy`] — Ours, US, JDRX, RN and UN, NP, Hybrid, Conservative as presets.
#![warn(missing_docs)]

mod bicycle;
mod controller;
pub mod costs;
mod dynamic_bicycle;
mod noise;
mod penn_dynamics;
mod sampler;
pub mod strategy;
mod traits;

pub use bicycle::KinematicBicycle;
pub use controller::{Mppi, MppiConfig, StepInfo, StepTimes, softmin_weights};
pub use costs::{CostMap, NoMap, TaskCost, TaskCostConfig, UncertaintyTerm};
pub use dynamic_bicycle::{DynamicBicycle, DynamicBicycleParams};
pub use penn_dynamics::{AdapterError, MemberChoice, PatchSource, PennDynamics, UncertaintyKind};
pub use sampler::{Bounds, GaussianConfig, GaussianSampler, SmoothConfig, SmoothSampler};
pub use traits::{Cost, Dynamics, Sampler, Situated};
