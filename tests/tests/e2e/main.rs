//! End-to-end tests, one module per crate.

mod autodiff;
mod mppi;
mod penn;
mod vehicle_sim;
