//! Observations: the paper's noisy (vx, vy, r), the true state, an IMU, and the motion
//! quantities the Q3 table reports. Noise is applied to the observation only, never fed back.
//!
//! **Noise form** ("10 % i.i.d. Gaussian on each observed state"): ỹ = y + ε with
//! ε ~ N(0, σ²), σ = fraction·|y| + floor, per component, independently each period. The floor
//! (default 0.01 in the component's units: m/s for vx, vy, rad/s for r) keeps a zero reading
//! noisy too, as a real sensor's is.

use crate::dynamics::Diagnostics;
use crate::math::Vec3;
use crate::model::{VehicleModel, WHEELS};
use crate::state::VehicleState;
use crate::world::World;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Observation noise on (vx, vy, r).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseModel {
    /// Multiplicative standard deviation (paper: 0.10).
    pub fraction: f64,
    /// Additive floor of the standard deviation [units of each component].
    pub floor: f64,
}

impl NoiseModel {
    /// The paper's 10 % noise with a 0.01 floor.
    pub fn paper() -> Self {
        NoiseModel {
            fraction: 0.1,
            floor: 0.01,
        }
    }

    /// No noise.
    pub fn none() -> Self {
        NoiseModel {
            fraction: 0.0,
            floor: 0.0,
        }
    }
}

/// Everything the vehicle reports in one control period.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Time [s].
    pub time: f64,
    /// Noisy (vx, vy, r), the PENN's state x.
    pub noisy: [f64; 3],
    /// True (vx, vy, r).
    pub true_state: [f64; 3],
    /// Position of the sprung CG (x, y, z) [m].
    pub position: [f64; 3],
    /// Roll, pitch, yaw [rad].
    pub euler: [f64; 3],
    /// Body velocity (vx, vy, vz) [m/s].
    pub velocity: [f64; 3],
    /// Body angular velocity (p, q, r) [rad/s].
    pub angular_velocity: [f64; 3],
    /// Body angular acceleration [rad/s²].
    pub angular_acceleration: [f64; 3],
    /// Kinematic acceleration a_b = v̇_b + ω × v_b, body frame [m/s²].
    pub acceleration: [f64; 3],
    /// IMU specific force f = a_b − Rᵀ g, body frame [m/s²].
    pub specific_force: [f64; 3],
    /// World vertical velocity of the CG [m/s].
    pub vertical_velocity: f64,
    /// World vertical acceleration of the CG [m/s²] (over the last period).
    pub vertical_acceleration: f64,
    /// Sideslip β = −atan(vy/|vx|) [rad] (the paper's sign convention).
    pub sideslip: f64,
    /// Wheel spin rates [rad/s].
    pub wheel_speed: [f64; WHEELS],
    /// Tyre normal loads [N].
    pub wheel_load: [f64; WHEELS],
    /// Engaged gear (1-based; 0 for a motor).
    pub gear: usize,
    /// Throttle and brake commands.
    pub pedals: [f64; 2],
    /// Terrain height under the CG [m].
    pub ground_height: f64,
}

/// Stateful sensor processing (differences over the period for the vertical acceleration).
pub struct Sensors {
    noise: NoiseModel,
    last_vertical_velocity: Option<f64>,
}

impl Sensors {
    /// Sensors with the given noise.
    pub fn new(noise: NoiseModel) -> Self {
        Sensors {
            noise,
            last_vertical_velocity: None,
        }
    }

    /// The observation after a control period; `before` is the body velocity at its start.
    // The period's state, world, diagnostics and noise stream are read together once per period.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn observe<R: Rng>(
        &mut self,
        model: &VehicleModel,
        world: &World,
        s: &VehicleState,
        diag: &Diagnostics,
        _before: Vec3,
        period: f64,
        rng: &mut R,
    ) -> Observation {
        let x = &s.x;
        let (v, w) = (x.velocity, x.angular_velocity);
        let rot = x.orientation.to_matrix();
        let truth = [v.x, v.y, w.z];
        let mut noisy = truth;
        for y in &mut noisy {
            let sigma = self.noise.fraction * y.abs() + self.noise.floor;
            let e: f64 = StandardNormal.sample(rng);
            *y += sigma * e;
        }
        let accel = diag.velocity_rate + w.cross(v);
        let g = rot.tmul_vec(Vec3::new(0.0, 0.0, -crate::model::GRAVITY));
        let f = accel - g;
        let vz = rot.mul_vec(v).z;
        let az = match self.last_vertical_velocity {
            Some(prev) => (vz - prev) / period,
            None => rot.mul_vec(accel).z,
        };
        self.last_vertical_velocity = Some(vz);
        let (roll, pitch, yaw) = x.orientation.to_euler();
        let gear = match &model.params.powertrain {
            crate::params::Powertrain::Engine(_) => s.d.gear + 1,
            _ => 0,
        };
        Observation {
            time: s.time,
            noisy,
            true_state: truth,
            position: [x.position.x, x.position.y, x.position.z],
            euler: [roll, pitch, yaw],
            velocity: [v.x, v.y, v.z],
            angular_velocity: [w.x, w.y, w.z],
            angular_acceleration: [
                diag.angular_acceleration.x,
                diag.angular_acceleration.y,
                diag.angular_acceleration.z,
            ],
            acceleration: [accel.x, accel.y, accel.z],
            specific_force: [f.x, f.y, f.z],
            vertical_velocity: vz,
            vertical_acceleration: az,
            sideslip: -(v.y / v.x.abs().max(1e-3)).atan(),
            wheel_speed: x.wheel_speed,
            wheel_load: diag.wheel_load,
            gear,
            pedals: [s.d.throttle, s.d.brake_pedal],
            ground_height: world.terrain.height(x.position.x, x.position.y),
        }
    }
}
