//! End-to-end tests, one module per crate.

mod autodiff;
mod penn;
mod vehicle_sim;
