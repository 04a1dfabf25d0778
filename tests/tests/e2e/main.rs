//! End-to-end tests, one module per crate.

mod autodiff;
mod experiments;
mod mppi;
mod penn;
mod vehicle_sim;
