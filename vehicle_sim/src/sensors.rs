//! Observations: the paper's noisy (vx, vy, r), the true state, an IMU, and the motion
//! quantities the Q3 table reports. Noise is applied to the observation only, never fed back.
//!
//! **Noise forms** ([`NoiseModel`]), each drawn independently per component and control period:
//!
//! * [`NoiseModel::Additive`] (the paper's, [`NoiseModel::paper`]): ỹ = y + ε, ε ~ N(0, σ²) with
//!   a fixed σ per component. The paper says "10 % i.i.d. Gaussian noise"; the first author's
//!   PENN package (GitHub `tkkim-robot/safe_control`, `position_control/probabilistic_ensemble_nn/
//!   module/module.py`, `inject_sensor_noise`) reads it as 10 % of each component's *range*
//!   (0–10 m/s for v_x: 3σ = 1 m/s), doubled: σ = (0.6 m/s, 0.3 m/s, 0.06 rad/s) on (v_x, v_y, r).
//! * [`NoiseModel::Proportional`]: σ = fraction·|y| + floor per component — "10 % of each value"
//!   with a floor that keeps a zero reading noisy. Kept as a choice; it was this crate's reading
//!   of the paper before the authors' code pinned the additive one down.

use crate::dynamics::Diagnostics;
use crate::math::Vec3;
use crate::model::{VehicleModel, WHEELS};
use crate::state::VehicleState;
use crate::world::World;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Observation noise on (vx, vy, r), tagged by `kind` in files (`"additive"`, `"proportional"`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum NoiseModel {
    /// ε ~ N(0, std²) per component, independent of the value.
    Additive {
        /// Standard deviation of (v_x [m/s], v_y [m/s], r [rad/s]).
        std: [f64; 3],
    },
    /// ε ~ N(0, (fraction·|y| + floor)²) per component.
    Proportional {
        /// Multiplicative standard deviation (e.g. 0.10).
        fraction: f64,
        /// Additive floor of the standard deviation [units of each component].
        floor: f64,
    },
}

impl NoiseModel {
    /// The paper's noise: additive, σ = (0.6 m/s, 0.3 m/s, 0.06 rad/s) (see the module docs).
    pub fn paper() -> Self {
        NoiseModel::Additive {
            std: [0.6, 0.3, 0.06],
        }
    }

    /// 10 % of each value with a 0.01 floor.
    pub fn ten_percent_of_value() -> Self {
        NoiseModel::Proportional {
            fraction: 0.1,
            floor: 0.01,
        }
    }

    /// No noise.
    pub fn none() -> Self {
        NoiseModel::Additive { std: [0.0; 3] }
    }

    /// The same noise for a vehicle whose velocities are `speed` × and yaw rates `rate` × these
    /// (a world scaled by L at speeds scaled by V: `speed` V, `rate` V / L): an additive σ is a
    /// share of each component's range, so it scales with the range; a proportional one is
    /// already relative and stays (its floor scales with the velocities).
    pub fn scaled(&self, speed: f64, rate: f64) -> Self {
        match *self {
            NoiseModel::Additive { std } => NoiseModel::Additive {
                std: [std[0] * speed, std[1] * speed, std[2] * rate],
            },
            NoiseModel::Proportional { fraction, floor } => NoiseModel::Proportional {
                fraction,
                floor: floor * speed,
            },
        }
    }

    /// The standard deviation of component `d` (0 v_x, 1 v_y, 2 r) at the true value `y`.
    #[inline]
    pub fn std(&self, d: usize, y: f64) -> f64 {
        match *self {
            NoiseModel::Additive { std } => std[d],
            NoiseModel::Proportional { fraction, floor } => fraction * y.abs() + floor,
        }
    }

    /// Why the numbers cannot be used (each standard deviation must be finite, ≥ 0 and at most
    /// `limit` in its component's units, a fraction at most 10), or `None`.
    pub fn problem(&self, limit: f64) -> Option<String> {
        let fine = |v: f64, max: f64| v.is_finite() && (0.0..=max).contains(&v);
        match *self {
            NoiseModel::Additive { std } => (!std.iter().all(|&v| fine(v, limit)))
                .then(|| format!("std must be three values in [0, {limit}], got {std:?}")),
            NoiseModel::Proportional { fraction, floor } => (!(fine(fraction, 10.0) && fine(floor, limit)))
                .then(|| {
                    format!(
                        "fraction must be in [0, 10] and floor in [0, {limit}], got {fraction} and {floor}"
                    )
                }),
        }
    }
}

/// How a report reads the model: "additive, σ = (0.6 m/s, 0.3 m/s, 0.06 rad/s) on (v_x, v_y, r)"
/// or "10 % of each value with a 0.01 floor".
impl std::fmt::Display for NoiseModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            NoiseModel::Additive { std } => write!(
                f,
                "additive, σ = ({} m/s, {} m/s, {} rad/s) on (v_x, v_y, r)",
                std[0], std[1], std[2]
            ),
            NoiseModel::Proportional { fraction, floor } => {
                write!(f, "{:.0} % of each value with a {floor} floor", 100.0 * fraction)
            }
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
        for (d, y) in noisy.iter_mut().enumerate() {
            let sigma = self.noise.std(d, *y);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_noise_scales_velocities_and_rates_apart() {
        let n = NoiseModel::paper().scaled(1.0 / 3.0, 5.0 / 3.0);
        let NoiseModel::Additive { std } = n else {
            panic!("additive stays additive")
        };
        for (got, want) in std.iter().zip([0.2, 0.1, 0.1]) {
            assert!((got - want).abs() < 1e-12, "{std:?}");
        }
        assert_eq!(NoiseModel::paper().scaled(1.0, 1.0), NoiseModel::paper());
        let p = NoiseModel::ten_percent_of_value().scaled(0.5, 2.0);
        assert_eq!(
            p,
            NoiseModel::Proportional {
                fraction: 0.1,
                floor: 0.005
            }
        );
    }
}
