//! The mutable vehicle state: 37 continuous states integrated by RK4, and the discrete states
//! updated between steps (gear, shift timer, brake stop latches, controller integrators).

use crate::math::{Quat, Vec3};
use crate::model::{VehicleModel, WHEELS};
use crate::params::Powertrain;
use serde::{Deserialize, Serialize};

/// The continuous state, and (with the same layout) its time derivative.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Continuous {
    /// Sprung-mass CG position, world frame [m].
    pub position: Vec3,
    /// Orientation, world ← body.
    pub orientation: Quat,
    /// Sprung-mass CG velocity, body frame (vx, vy, vz) [m/s].
    pub velocity: Vec3,
    /// Angular velocity, body frame (p, q, r) [rad/s].
    pub angular_velocity: Vec3,
    /// Suspension coordinates: beam axles (z_f, φ_f, z_r, φ_r) [m, rad] relative to the design
    /// position; independent corners their travel (FL, FR, RL, RR) [m], positive up.
    pub suspension: [f64; 4],
    /// Their rates.
    pub suspension_rate: [f64; 4],
    /// Wheel spin rates ω [rad/s] (FL, FR, RL, RR).
    pub wheel_speed: [f64; WHEELS],
    /// Relaxed longitudinal slips κ'.
    pub slip: [f64; WHEELS],
    /// Relaxed lateral slip tangents α'.
    pub slip_angle: [f64; WHEELS],
    /// Mean road-wheel steering angle δ [rad].
    pub steer: f64,
    /// Brake circuit activations (front, rear) ∈ [0, 1], lagged.
    pub brake: [f64; 2],
    /// Engine (or motor) torque [N m], lagged.
    pub engine_torque: f64,
}

impl Continuous {
    /// self += h·d, field by field (d a derivative).
    #[inline]
    pub(crate) fn add_scaled(&mut self, h: f64, d: &Continuous) {
        self.position += d.position * h;
        let (q, dq) = (&mut self.orientation, &d.orientation);
        q.w += h * dq.w;
        q.x += h * dq.x;
        q.y += h * dq.y;
        q.z += h * dq.z;
        self.velocity += d.velocity * h;
        self.angular_velocity += d.angular_velocity * h;
        for i in 0..4 {
            self.suspension[i] += h * d.suspension[i];
            self.suspension_rate[i] += h * d.suspension_rate[i];
            self.wheel_speed[i] += h * d.wheel_speed[i];
            self.slip[i] += h * d.slip[i];
            self.slip_angle[i] += h * d.slip_angle[i];
        }
        self.steer += h * d.steer;
        self.brake[0] += h * d.brake[0];
        self.brake[1] += h * d.brake[1];
        self.engine_torque += h * d.engine_torque;
    }

    /// The zero derivative.
    pub(crate) fn zero_rate() -> Continuous {
        Continuous {
            orientation: Quat {
                w: 0.0,
                x: 0.0,
                y: 0.0,
                z: 0.0,
            },
            ..Default::default()
        }
    }
}

/// Discrete states, changed only between integration steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Discrete {
    /// Engaged gear, 0-based.
    pub gear: usize,
    /// Remaining torque interruption of a shift in progress [s].
    pub shift_remaining: f64,
    /// Time since the last shift [s].
    pub time_in_gear: f64,
    /// Wheels held at standstill by their brakes (stop latch).
    pub brake_held: [bool; WHEELS],
    /// Throttle command ∈ [0, 1] (from the PI loop or the pedal input).
    pub throttle: f64,
    /// Brake command ∈ [0, 1].
    pub brake_pedal: f64,
    /// Road-wheel steering command [rad] (angle mode).
    pub steer_command: f64,
    /// Road-wheel steering rate command [rad/s] (CommonRoad validation mode), when set.
    pub steer_rate_command: Option<f64>,
    /// Direct longitudinal acceleration command [m/s²] (CommonRoad validation mode), when set.
    pub accel_command: Option<f64>,
    /// PI integrator of the throttle branch [m].
    pub pi_throttle: f64,
    /// PI integrator of the brake branch [m].
    pub pi_brake: f64,
    /// Whether the body is near the ground, so body–ground contact is evaluated this step.
    pub body_contact_active: bool,
}

/// The whole mutable state of one vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Simulated time [s].
    pub time: f64,
    /// Integrated states.
    pub x: Continuous,
    /// Between-step states.
    pub d: Discrete,
}

impl VehicleState {
    /// The vehicle at rest in its design position (static equilibrium on flat ground at height
    /// `ground`), heading `yaw` at (x, y), rolling at `speed` [m/s] with matching wheel speeds.
    pub fn at_rest(model: &VehicleModel, x: f64, y: f64, ground: f64, yaw: f64, speed: f64) -> Self {
        let p = &model.params;
        let mut c = Continuous {
            position: Vec3::new(x, y, ground + p.geometry.sprung_cg_height),
            orientation: Quat::from_euler(0.0, 0.0, yaw),
            velocity: Vec3::new(speed, 0.0, 0.0),
            ..Default::default()
        };
        for (w, load) in c.wheel_speed.iter_mut().zip(model.static_load) {
            // Effective rolling radius R₀ − d/3 at the static compression d.
            *w = speed / (p.tire.radius - load / p.tire.vertical_stiffness / 3.0);
        }
        let d = Discrete {
            gear: match &p.powertrain {
                Powertrain::Engine(e) => e.gear_for(speed / p.tire.radius),
                _ => 0,
            },
            time_in_gear: f64::INFINITY,
            ..Discrete::default()
        };
        VehicleState { time: 0.0, x: c, d }
    }
}
