//! Driving a vehicle: the paper's actions, the 100 Hz control loop, and a [`Sim`] that owns a
//! model, a world and a state and reports observations and events.

use crate::control::pi_speed;
use crate::dynamics::Diagnostics;
use crate::events::{Event, EventDetector};
use crate::integrate::{SimConfig, physics_step};
use crate::model::VehicleModel;
use crate::params::Powertrain;
use crate::sensors::{NoiseModel, Observation, Sensors};
use crate::state::VehicleState;
use crate::world::World;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What drives the vehicle for one control period.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Action {
    /// The paper's action u = (δ, v_des): steering-wheel angle δ [rad] (divided by the steering
    /// ratio for the road wheels) and desired speed [m/s] for the PI speed loop.
    SteerSpeed {
        /// Steering-wheel angle [rad].
        steer: f64,
        /// Desired speed [m/s].
        speed: f64,
    },
    /// Direct pedals: steering-wheel angle [rad], throttle and brake ∈ [0, 1].
    SteerPedals {
        /// Steering-wheel angle [rad].
        steer: f64,
        /// Throttle ∈ [0, 1].
        throttle: f64,
        /// Brake ∈ [0, 1].
        brake: f64,
    },
    /// CommonRoad's validation inputs: road-wheel steering rate [rad/s] and longitudinal
    /// acceleration [m/s²] (positive: drive force m·a at the driven wheels, negative: braking).
    CommonRoad {
        /// Road-wheel steering rate [rad/s].
        steer_rate: f64,
        /// Longitudinal acceleration [m/s²].
        accel: f64,
    },
}

/// Applies `action` for one control-loop period (the PI loop's 10 ms) and integrates it.
/// Returns the diagnostics at the start of the last physics step.
pub fn control_step(
    model: &VehicleModel,
    world: &World,
    config: &SimConfig,
    state: &mut VehicleState,
    action: Action,
) -> Diagnostics {
    let p = &model.params;
    let d = &mut state.d;
    d.steer_rate_command = None;
    d.accel_command = None;
    match action {
        Action::SteerSpeed { steer, speed } => {
            d.steer_command = steer / p.steering.ratio;
            let (t, b) = pi_speed(
                &p.speed_control,
                speed,
                state.x.velocity.x,
                &mut d.pi_throttle,
                &mut d.pi_brake,
            );
            d.throttle = t;
            d.brake_pedal = b;
        }
        Action::SteerPedals {
            steer,
            throttle,
            brake,
        } => {
            d.steer_command = steer / p.steering.ratio;
            d.throttle = throttle.clamp(0.0, 1.0);
            d.brake_pedal = brake.clamp(0.0, 1.0);
        }
        Action::CommonRoad { steer_rate, accel } => {
            d.steer_rate_command = Some(steer_rate);
            d.accel_command = Some(commonroad_acceleration(p, state.x.velocity.x, accel));
            d.throttle = 0.0;
            d.brake_pedal = 0.0;
        }
    }
    let n = (p.speed_control.period / p.step).round() as usize;
    let mut diag = Diagnostics::default();
    for _ in 0..n {
        diag = physics_step(model, &world.terrain, config, state);
    }
    diag
}

/// CommonRoad's `acceleration_constraints` on a commanded acceleration at longitudinal speed
/// `v`, with the limits of a [`Powertrain::Direct`] (other powertrains pass `accel` through):
/// none at or beyond the speed range in its direction, at most a_max·v_S/v above the switching
/// speed v_S, and |a| ≤ a_max.
pub fn commonroad_acceleration(p: &crate::VehicleParams, v: f64, accel: f64) -> f64 {
    let Powertrain::Direct {
        max_accel,
        switch_speed,
        speed_range,
        ..
    } = &p.powertrain
    else {
        return accel;
    };
    let positive = match switch_speed {
        Some(vs) if v > *vs => max_accel * vs / v,
        _ => *max_accel,
    };
    if let Some([lo, hi]) = speed_range
        && ((v <= *lo && accel <= 0.0) || (v >= *hi && accel >= 0.0))
    {
        return 0.0;
    }
    accel.clamp(-max_accel, positive)
}

/// The result of one [`Sim::step`].
#[derive(Clone, Debug, PartialEq)]
pub struct StepResult {
    /// The noisy observation of (vx, vy, r) and the other sensors.
    pub observation: Observation,
    /// Events of this period (terminal ones end an episode).
    pub events: Vec<Event>,
}

/// A vehicle in a world: model, state, sensors, event detection, seeded noise.
pub struct Sim {
    model: Arc<VehicleModel>,
    world: Arc<World>,
    config: SimConfig,
    state: VehicleState,
    sensors: Sensors,
    events: EventDetector,
    last: Diagnostics,
    rng: ChaCha8Rng,
}

impl Sim {
    /// A vehicle at the world's spawn pose, at rest (or rolling at `speed`), with observation
    /// noise drawn from a stream seeded by `seed`.
    pub fn new(
        model: Arc<VehicleModel>,
        world: Arc<World>,
        config: SimConfig,
        noise: NoiseModel,
        seed: u64,
        speed: f64,
    ) -> Self {
        let spawn = world.spawn;
        let ground = world.terrain.height(spawn.x, spawn.y);
        let state = VehicleState::at_rest(&model, spawn.x, spawn.y, ground, spawn.yaw, speed);
        let events = EventDetector::new(&world, &state);
        Sim {
            sensors: Sensors::new(noise),
            events,
            last: Diagnostics::default(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            model,
            world,
            config,
            state,
        }
    }

    /// Advances one control period (10 ms at the paper's 100 Hz) under `action`.
    pub fn step(&mut self, action: Action) -> StepResult {
        let before = self.state.x.velocity;
        self.last = control_step(&self.model, &self.world, &self.config, &mut self.state, action);
        let period = self.model.params.speed_control.period;
        let observation = self.sensors.observe(
            &self.model,
            &self.world,
            &self.state,
            &self.last,
            before,
            period,
            &mut self.rng,
        );
        let events = self
            .events
            .update(&self.model, &self.world, &self.state, &self.last, period);
        StepResult { observation, events }
    }

    /// Holds `action` for `duration` seconds of control periods; returns the last observation
    /// and all events (stopping early at a terminal event).
    pub fn run(&mut self, action: Action, duration: f64) -> StepResult {
        let n = (duration / self.model.params.speed_control.period)
            .round()
            .max(1.0) as usize;
        let mut all = Vec::new();
        let mut last = None;
        for _ in 0..n {
            let r = self.step(action);
            let terminal = r.events.iter().any(Event::is_terminal);
            all.extend(r.events.iter().cloned());
            last = Some(r.observation);
            if terminal {
                break;
            }
        }
        StepResult {
            observation: last.expect("at least one period"),
            events: all,
        }
    }

    /// The true state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The true state, mutable (for tests and scripted initial conditions).
    pub fn state_mut(&mut self) -> &mut VehicleState {
        &mut self.state
    }

    /// The model.
    pub fn model(&self) -> &VehicleModel {
        &self.model
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The elevation sensor: the heading-aligned `cells × cells` patch at `spacing` [m] under the
    /// vehicle's centre of gravity (its planar position and yaw), heights relative to the ground
    /// under it, from the world's perception map ([`crate::world::ElevationMap::patch`]).
    /// Returns false (and leaves `out` alone) when the world has no elevation map.
    ///
    /// # Panics
    /// If `out.len() != cells²`.
    pub fn elevation_patch(&self, cells: usize, spacing: f32, out: &mut [f32]) -> bool {
        let Some(map) = &self.world.elevation else {
            return false;
        };
        let x = &self.state.x;
        let (_, _, yaw) = x.orientation.to_euler();
        map.patch(
            x.position.x as f32,
            x.position.y as f32,
            yaw as f32,
            cells,
            spacing,
            out,
        );
        true
    }

    /// Diagnostics of the last physics step.
    pub fn diagnostics(&self) -> &Diagnostics {
        &self.last
    }
}
