//! A multi-body vehicle simulator on terrain heightmaps, standing in for the commercial
//! simulator of *Bridging Active Exploration and Uncertainty-Aware Deployment Using Probabilistic
//! Ensemble Neural Network Dynamics*: a Land Rover Defender 110 and a 1:5 wheeled robot, the
//! paper's worlds, sensors and events.
//!
//! * Model — a 6-DOF sprung body (quaternion) with beam axles (heave + roll about a roll centre)
//!   or independent corners, four wheel spins, relaxation-length tyre slips, Magic Formula tyres
//!   with combined slip and road-friction scaling, engine map + automated gearbox with shift
//!   logic and torque interruption, open differentials, DC motor, brakes with stop latches,
//!   steering actuator with lag, rate and angle limits, aerodynamic drag; 37 continuous states,
//!   classic RK4 at 1 ms ([`integrate`], [`dynamics`], [`tire`], [`powertrain`]).
//! * Immutable model + mutable state + explicit step: [`VehicleModel`], [`VehicleState`],
//!   [`integrate::physics_step`], [`sim::control_step`]; [`Sim`] bundles them with a world,
//!   sensors and events.
//! * Inputs — the paper's (steering-wheel angle, desired speed) through the 100 Hz PI speed loop
//!   ([`control`]), direct pedals, and CommonRoad's (steering rate, acceleration).
//! * Parameters as data ([`params`]): `defender110`, `autorally`, CommonRoad vehicles 1–3, JSON
//!   with validation.
//! * Terrain ([`terrain`]): planes, bumps, waves, rasters with continuous normals; one-point or
//!   envelope wheel contact; body–ground contact.
//! * Worlds ([`world`]): exploration field, race track, off-road course, appendix track, scaled
//!   versions; map **M**, centrelines, elevation patches.
#![warn(missing_docs)]

pub mod control;
pub mod dynamics;
mod error;
pub mod events;
mod fastmath;
pub mod integrate;
mod lanes;
mod math;
pub mod model;
pub mod obstacles;
pub mod params;
pub mod powertrain;
pub mod sensors;
pub mod sim;
pub mod state;
pub mod terrain;
pub mod tire;
pub mod world;

pub use error::SimError;
pub use events::Event;
pub use integrate::{ContactMode, SimConfig};
pub use math::{Mat3, Quat, Vec3};
pub use model::VehicleModel;
pub use params::VehicleParams;
pub use sensors::{NoiseModel, Observation};
pub use sim::{Action, Sim, StepResult};
pub use state::VehicleState;
pub use world::World;
