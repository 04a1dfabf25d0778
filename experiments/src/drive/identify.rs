//! Fitting the analytic [`DynamicBicycle`] to a `vehicle_sim` preset by driving the simulator:
//! the reference model of the deployment-at-speed study (the deployment-at-speed study).
//!
//! * **Geometry and inertia** from the preset: total mass, CG position, steering ratio, and the
//!   yaw inertia of the whole vehicle (the sprung body's I_zz, its offset from the total CG, and
//!   the axles as point masses at the wheel centres).
//! * **Every speed scales with the speed the model is fitted around**: the constants below are
//!   the Defender's at the race track's 45 km/h ([`LAUNCH_SPEED`]); a fit around v uses them ×
//!   v / [`LAUNCH_SPEED`] (the 1:5 robot's 15 km/h: cornering at 2, 3 and 4 m/s).
//! * **Steady-state cornering.** At each speed of [`CORNERING_SPEEDS`] and steering-wheel angle
//!   of [`CORNERING_STEERS`] the simulator holds the action for [`SETTLE_SECONDS`] and the
//!   last second is averaged. Steady state gives both axle forces from the lateral acceleration
//!   a_y = v_x r (F_f + F_r = m a_y, a F_f = b F_r) and both slip angles from (v_x, v_y, r) and
//!   δ. Per axle, the cornering stiffness C is the least-squares slope through the origin of
//!   the points below 40 % of the largest force, and the peak D of D tanh(Cα/D) is the value of
//!   a grid search that fits all points best (at least the largest force seen).
//! * **Speed loop.** From rest with v_des = v: the drive limit a (50–100 % of the
//!   largest acceleration over any 0.5 s window) and the lag τ are the grid pair whose
//!   first-order, rate-limited response matches the recorded speed best. From v
//!   with v_des = 0: the largest deceleration over a 0.5 s window is the braking limit.

use anyhow::Result;
use mppi::{DynamicBicycle, DynamicBicycleParams};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::world::FieldConfig;
use vehicle_sim::{Action, NoiseModel, Sim, SimConfig, VehicleModel, VehicleParams, World};

/// Speeds of the cornering points at [`LAUNCH_SPEED`] [m/s].
pub const CORNERING_SPEEDS: [f64; 3] = [6.0, 9.0, 12.0];
/// Steering-wheel angles of the cornering points [rad].
pub const CORNERING_STEERS: [f64; 9] = [0.3, 0.6, 1.0, 1.5, 2.2, 3.0, 4.0, 5.5, 7.5];
/// How long each cornering point is held [s] (the last second is averaged).
pub const SETTLE_SECONDS: f64 = 6.0;
/// The launch's desired speed and the braking run's start of a fit around the race track's
/// 45 km/h [m/s]; the speed every other constant here is given at.
pub const LAUNCH_SPEED: f64 = 12.5;

/// One steady-state cornering point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CorneringPoint {
    /// Speed held [m/s].
    pub speed: f64,
    /// Steering-wheel angle held [rad].
    pub steer: f64,
    /// Mean (v_x, v_y, r) of the last second.
    pub state: [f64; 3],
    /// Lateral acceleration v_x r [m/s²].
    pub lateral_accel: f64,
    /// Slip angles (front, rear) [rad].
    pub slip: [f64; 2],
    /// Axle forces (front, rear) [N].
    pub force: [f64; 2],
}

/// The fitted model and the measurements it came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Identification {
    /// The fitted parameters.
    pub params: DynamicBicycleParams,
    /// The cornering points that settled (a point that spun is left out).
    pub cornering: Vec<CorneringPoint>,
    /// The launch: (t, v_x) every 0.1 s.
    pub launch: Vec<[f64; 2]>,
    /// The braking run: (t, v_x) every 0.1 s.
    pub braking: Vec<[f64; 2]>,
    /// The speed the fit is around: the launch's v_des and the braking run's start [m/s].
    pub launch_speed: f64,
}

/// A large flat field with the track's friction for the identification runs.
fn open_field(mu: f64) -> Arc<World> {
    Arc::new(FieldConfig::open_ground(mu).build())
}

/// Fits the dynamic bicycle to the preset `vehicle` on flat ground of friction `mu`, for the
/// control period `dt`, around the speed `speed` (the deployment's target).
///
/// # Errors
/// An unknown or invalid preset.
// Long because the identification is one experiment in the simulator: cornering sweeps, the
// launch, and the fits of each, sharing one world and vehicle.
pub fn identify(vehicle: &str, mu: f64, dt: f64, speed: f64) -> Result<Identification> {
    anyhow::ensure!(
        speed.is_finite() && speed > 0.0,
        "identification speed {speed} m/s: must be positive"
    );
    let params = VehicleParams::preset(vehicle)?;
    let model = Arc::new(VehicleModel::new(params.clone())?);
    let world = open_field(mu);
    let m = params.total_mass();
    let (x_cg, _) = params.total_cg();
    let l = params.geometry.wheelbase;
    let (a, b) = (x_cg, l - x_cg);
    let ms = &params.mass;
    let yaw_inertia = ms.sprung_inertia[2]
        + ms.sprung * (params.geometry.sprung_cg_to_front - x_cg).powi(2)
        + ms.unsprung_front * a * a
        + ms.unsprung_rear * b * b;
    let ratio = params.steering.ratio;

    let scale = speed / LAUNCH_SPEED;
    let grid: Vec<(f64, f64)> = CORNERING_SPEEDS
        .iter()
        .flat_map(|&v| CORNERING_STEERS.iter().map(move |&s| (v * scale, s)))
        .collect();
    let cornering: Vec<CorneringPoint> = grid
        .par_iter()
        .filter_map(|&(speed, steer)| {
            let mut sim = Sim::new(
                model.clone(),
                world.clone(),
                SimConfig::default(),
                NoiseModel::none(),
                0,
                speed,
            );
            let periods = (SETTLE_SECONDS / 0.01).round() as usize;
            let mut sum = [0.0; 3];
            let mut n = 0.0;
            for i in 0..periods {
                let r = sim.step(Action::SteerSpeed { steer, speed });
                let s = r.observation.true_state;
                if (s[1] / s[0].abs().max(0.1)).abs() > 0.5 || r.events.iter().any(|e| e.is_terminal()) {
                    return None;
                }
                if i + 100 >= periods {
                    (0..3).for_each(|d| sum[d] += s[d]);
                    n += 1.0;
                }
            }
            let [vx, vy, r] = sum.map(|v| v / n);
            let ay = vx * r;
            let delta = steer / ratio;
            Some(CorneringPoint {
                speed,
                steer,
                state: [vx, vy, r],
                lateral_accel: ay,
                slip: [delta - ((vy + a * r) / vx).atan(), -((vy - b * r) / vx).atan()],
                force: [m * ay * b / l / delta.cos(), m * ay * a / l],
            })
        })
        .collect();
    let axle = |i: usize| -> (f64, f64) {
        let pts: Vec<(f64, f64)> = cornering.iter().map(|p| (p.slip[i], p.force[i])).collect();
        fit_tanh_axle(&pts)
    };
    let (front_stiffness, front_peak) = axle(0);
    let (rear_stiffness, rear_peak) = axle(1);

    // Speed loop: launch and braking.
    let trace = |start: f64, target: f64, seconds: f64| -> Vec<[f64; 2]> {
        let mut sim = Sim::new(
            model.clone(),
            world.clone(),
            SimConfig::default(),
            NoiseModel::none(),
            0,
            start,
        );
        let mut out = vec![[0.0, start]];
        for k in 1..=(seconds / 0.1).round() as usize {
            let r = sim.run(
                Action::SteerSpeed {
                    steer: 0.0,
                    speed: target,
                },
                0.1,
            );
            out.push([k as f64 * 0.1, r.observation.true_state[0]]);
        }
        out
    };
    let launch = trace(0.0, speed, 12.0);
    let braking = trace(speed, 0.0, 5.0);
    let window_rate = |t: &[[f64; 2]]| -> f64 {
        t.windows(6)
            .map(|w| (w[5][1] - w[0][1]) / (w[5][0] - w[0][0]))
            .fold(0.0f64, |m, r| m.max(r.abs()))
    };
    let max_decel = window_rate(&braking);
    // Drive limit and lag together: the grid pair whose response matches the launch best.
    let peak = window_rate(&launch);
    let (mut max_accel, mut speed_lag, mut best) = (peak, 1.0, f64::INFINITY);
    for i in 0..=50 {
        let a = peak * (0.5 + 0.01 * i as f64);
        for j in 1..=60 {
            let tau = j as f64 * 0.05;
            let e = launch_error(&launch, speed, tau, a);
            if e < best {
                (max_accel, speed_lag, best) = (a, tau, e);
            }
        }
    }
    Ok(Identification {
        params: DynamicBicycleParams {
            mass: m as f32,
            yaw_inertia: yaw_inertia as f32,
            cg_to_front: a as f32,
            cg_to_rear: b as f32,
            steering_ratio: ratio as f32,
            front_stiffness: front_stiffness as f32,
            front_peak: front_peak as f32,
            rear_stiffness: rear_stiffness as f32,
            rear_peak: rear_peak as f32,
            speed_lag: speed_lag as f32,
            max_accel: max_accel as f32,
            max_decel: max_decel as f32,
            min_speed: 1.0,
            substeps: 10,
            dt: dt as f32,
        },
        cornering,
        launch,
        braking,
        launch_speed: speed,
    })
}

/// The dynamic bicycle of `cfg`'s vehicle fitted on flat ground of friction `mu` for its control
/// period, around its deployment's target speed: read from `path` if it is there, else
/// identified and written there (the speed study's, Q3's gate (c) and Q4's oracle).
///
/// # Errors
/// An unreadable or unwritable `path`, an invalid preset.
pub fn fitted(
    cfg: &crate::config::ExperimentConfig,
    mu: f64,
    path: &std::path::Path,
) -> Result<Identification> {
    if let Some(id) = crate::store::read_json(path)? {
        return Ok(id);
    }
    let id = identify(
        &cfg.vehicle,
        mu,
        cfg.controller.table.dt as f64,
        cfg.deploy.target_speed as f64,
    )?;
    crate::store::write_json(path, &id)?;
    Ok(id)
}

/// Squared error of the first-order, rate-limited response v̇ = clamp((v* − v)/τ, ·, a_max)
/// against a recorded launch toward v* = `target`.
fn launch_error(launch: &[[f64; 2]], target: f64, tau: f64, max_accel: f64) -> f64 {
    let mut v = launch[0][1];
    let mut err = 0.0;
    for w in launch.windows(2) {
        let h = (w[1][0] - w[0][0]) / 10.0;
        for _ in 0..10 {
            v += ((target - v) / tau).min(max_accel) * h;
        }
        err += (v - w[1][1]).powi(2);
    }
    err
}

/// Fits F = D tanh(C α / D) to (α, F) points: a first C by least squares through the origin
/// on the points below 40 % of the largest |F|, then (C, D) by grid search on all points, C
/// within −10 %…+30 % of the first guess (tanh bends below its tangent even there) and
/// D ≥ max |F|.
pub fn fit_tanh_axle(points: &[(f64, f64)]) -> (f64, f64) {
    let f_max = points.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
    let linear: Vec<&(f64, f64)> = points.iter().filter(|p| p.1.abs() <= 0.4 * f_max).collect();
    let (sxy, sxx) = linear
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.0 * p.1, b + p.0 * p.0));
    let c0 = sxy / sxx.max(1e-12);
    let sse = |c: f64, d: f64| -> f64 {
        points
            .iter()
            .map(|&(x, y)| (d * (c * x / d).tanh() - y).powi(2))
            .sum()
    };
    let mut best = (c0, f_max, f64::INFINITY);
    for i in 0..=80 {
        let c = c0 * (0.9 + i as f64 * 0.005);
        for j in 0..=100 {
            let d = f_max * (1.0 + j as f64 * 0.01);
            let e = sse(c, d);
            if e < best.2 {
                best = (c, d, e);
            }
        }
    }
    (best.0, best.1)
}

/// The fitted model as rollout dynamics.
pub fn bicycle(id: &Identification) -> DynamicBicycle {
    DynamicBicycle::new(id.params.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fit of `vehicle` around `speed` reproduces the simulator: peak lateral acceleration
    /// within `grip` g, the yaw rate of every cornering point in the linear range within 10 %,
    /// the launch within 4.8 % of `speed` RMS (0.6 m/s for the Defender) with 90 % of it reached
    /// within 0.5 s of the simulator, and the braking limit between 0.4 `speed` per second (5 m/s²
    /// for the Defender) and 0.8 g.
    fn check_fit(vehicle: &str, speed: f64, grip: (f64, f64)) {
        let id = identify(vehicle, 0.7, 0.1, speed).unwrap();
        let bike = bicycle(&id);
        let peak = id
            .cornering
            .iter()
            .map(|p| p.lateral_accel.abs())
            .fold(0.0, f64::max);
        assert!(
            peak > grip.0 * 9.81 && peak < grip.1 * 9.81,
            "{vehicle}: peak a_y {peak}"
        );
        let mut checked = 0;
        for p in id.cornering.iter().filter(|p| p.lateral_accel.abs() < 0.7 * peak) {
            let mut s = [0.0, 0.0, 0.0, p.speed as f32, 0.0, 0.0];
            for _ in 0..60 {
                s = bike.advance(s, p.steer as f32, p.speed as f32);
            }
            let r = p.state[2] as f32;
            assert!(
                (s[5] - r).abs() < 0.1 * r.abs() + 0.01,
                "{vehicle}, {} m/s, steer {}: r {} vs simulator {r}",
                p.speed,
                p.steer,
                s[5]
            );
            checked += 1;
        }
        assert!(checked >= 12, "{vehicle}: {checked} points in the linear range");
        let mut s = [0.0f32; 6];
        let (mut sq, mut t_model, mut t_sim) = (0.0, None, None);
        for w in id.launch.windows(2) {
            s = bike.advance(s, 0.0, speed as f32);
            sq += (s[3] as f64 - w[1][1]).powi(2);
            if s[3] as f64 > 0.9 * speed && t_model.is_none() {
                t_model = Some(w[1][0]);
            }
            if w[1][1] > 0.9 * speed && t_sim.is_none() {
                t_sim = Some(w[1][0]);
            }
        }
        let rms = (sq / (id.launch.len() - 1) as f64).sqrt();
        assert!(rms < 0.048 * speed, "{vehicle}: launch RMS error {rms} m/s");
        let (tm, ts) = (t_model.unwrap(), t_sim.unwrap());
        assert!(
            (tm - ts).abs() <= 0.5,
            "{vehicle}: 90 % of the target at {tm} s vs {ts} s"
        );
        assert!(
            id.params.max_decel as f64 > 0.4 * speed && id.params.max_decel < 0.8 * 9.81,
            "{vehicle}: braking {}",
            id.params.max_decel
        );
    }

    #[test]
    fn the_fitted_bicycle_reproduces_the_simulators_steady_cornering_and_launch() {
        // The Defender on μ = 0.7 around 45 km/h: grip-limited near 0.7 g, gear shifts and all.
        check_fit("defender110", LAUNCH_SPEED, (0.6, 0.75));
    }

    #[test]
    fn the_robots_fit_at_its_own_speeds_reproduces_both_domains() {
        // The 1:5 robot around 15 km/h: cornering at 2, 3 and 4 m/s.
        for vehicle in ["autorally", "autorally-coulomb"] {
            check_fit(vehicle, 15.0 / 3.6, (0.55, 0.8));
        }
    }

    #[test]
    fn the_axle_fit_recovers_a_known_tanh_curve() {
        let (c, d) = (85_000.0, 7_500.0);
        let pts: Vec<(f64, f64)> = (1..40)
            .map(|i| {
                let a = i as f64 * 0.004;
                (a, d * (c * a / d).tanh())
            })
            .collect();
        let (fc, fd) = fit_tanh_axle(&pts);
        assert!((fc - c).abs() < 0.01 * c, "C {fc}");
        assert!((fd - d).abs() < 0.01 * d, "D {fd}");
    }
}
