//! A dynamic bicycle with saturating tyres, as analytic rollout dynamics: the reference model
//! that separates controller and cost problems from learned-model problems (a PENN that is
//! perfect within its data could do no better than the physics it learned).
//!
//! State (v_x, v_y, r) in the body frame, pose integrated as for the PENN. With the paper's
//! action u = (steering-wheel angle, desired speed), δ = steering-wheel angle / ratio and
//!
//! * slip angles α_f = δ − atan((v_y + a r)/v_x), α_r = −atan((v_y − b r)/v_x);
//! * lateral tyre forces F_i = D_i tanh(C_i α_i / D_i) per axle (cornering stiffness C_i
//!   [N/rad], peak force D_i [N]): linear for small slip, saturating at the axle's grip;
//! * v̇_x = clamp((v_des − v_x)/τ, −a_brake, a_drive) + v_y r − F_f sin δ / m — the PI speed
//!   loop as a first-order lag with the powertrain's and brakes' limits;
//! * v̇_y = (F_f cos δ + F_r)/m − v_x r, ṙ = (a F_f cos δ − b F_r)/I_z;
//!
//! integrated with `substeps` explicit Euler steps per Δt (the lateral mode is stiff at low
//! speed), with |v_x| floored at `min_speed` inside the slip angles.

use crate::costs::state;
use crate::traits::{Dynamics, Situated};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Samples per parallel task.
const CHUNK: usize = 256;

/// The parameters of the dynamic bicycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DynamicBicycleParams {
    /// Mass m [kg].
    pub mass: f32,
    /// Yaw inertia I_z of the whole vehicle [kg m²].
    pub yaw_inertia: f32,
    /// CG to front axle a [m].
    pub cg_to_front: f32,
    /// CG to rear axle b [m].
    pub cg_to_rear: f32,
    /// Steering ratio (steering-wheel / road-wheel angle).
    pub steering_ratio: f32,
    /// Front axle cornering stiffness C_f [N/rad].
    pub front_stiffness: f32,
    /// Front axle peak lateral force D_f [N].
    pub front_peak: f32,
    /// Rear axle cornering stiffness C_r [N/rad].
    pub rear_stiffness: f32,
    /// Rear axle peak lateral force D_r [N].
    pub rear_peak: f32,
    /// Time constant τ of the speed loop [s].
    pub speed_lag: f32,
    /// Largest drive acceleration [m/s²].
    pub max_accel: f32,
    /// Largest braking deceleration [m/s²].
    pub max_decel: f32,
    /// Speed floor inside the slip angles [m/s].
    pub min_speed: f32,
    /// Euler substeps per Δt.
    pub substeps: usize,
    /// Δt [s].
    pub dt: f32,
}

/// The dynamic bicycle as batched rollout dynamics.
#[derive(Clone, Debug)]
pub struct DynamicBicycle {
    /// Parameters.
    pub params: DynamicBicycleParams,
    /// Where every rollout starts: (x, y, ψ, v_x, v_y, r).
    pub initial: [f32; 6],
    x: Vec<[f32; 6]>,
}

impl DynamicBicycle {
    /// A bicycle with the given parameters, starting at rest at the origin.
    pub fn new(params: DynamicBicycleParams) -> Self {
        DynamicBicycle {
            params,
            initial: [0.0; 6],
            x: Vec::new(),
        }
    }

    /// The lateral forces (F_f, F_r) of both axles at body velocities (v_x, v_y, r) and
    /// road-wheel angle δ.
    #[inline]
    pub fn axle_forces(&self, vx: f32, vy: f32, r: f32, delta: f32) -> (f32, f32) {
        let p = &self.params;
        let u = vx.abs().max(p.min_speed);
        let alpha_f = delta - ((vy + p.cg_to_front * r) / u).atan();
        let alpha_r = -((vy - p.cg_to_rear * r) / u).atan();
        (
            p.front_peak * (p.front_stiffness * alpha_f / p.front_peak).tanh(),
            p.rear_peak * (p.rear_stiffness * alpha_r / p.rear_peak).tanh(),
        )
    }

    /// One Δt of a single state (x, y, ψ, v_x, v_y, r) under (steering-wheel angle, v_des).
    pub fn advance(&self, s: [f32; 6], steer: f32, speed: f32) -> [f32; 6] {
        let p = &self.params;
        let [mut x, mut y, mut psi, mut vx, mut vy, mut r] = s;
        let delta = steer / p.steering_ratio;
        let (sd, cd) = delta.sin_cos();
        let h = p.dt / p.substeps as f32;
        for _ in 0..p.substeps {
            let (ff, fr) = self.axle_forces(vx, vy, r, delta);
            let drive = ((speed - vx) / p.speed_lag).clamp(-p.max_decel, p.max_accel);
            let ax = drive + vy * r - ff * sd / p.mass;
            let ay = (ff * cd + fr) / p.mass - vx * r;
            let yaw_acc = (p.cg_to_front * ff * cd - p.cg_to_rear * fr) / p.yaw_inertia;
            vx += ax * h;
            vy += ay * h;
            r += yaw_acc * h;
            // A vehicle held by its brakes does not roll backwards.
            if vx < 0.0 && speed >= 0.0 {
                vx = 0.0;
            }
            psi += r * h;
            let (s, c) = psi.sin_cos();
            x += (c * vx - s * vy) * h;
            y += (s * vx + c * vy) * h;
        }
        [x, y, psi, vx, vy, r]
    }
}

impl Dynamics for DynamicBicycle {
    fn state_dim(&self) -> usize {
        state::DIM
    }

    fn begin(&mut self, samples: usize, _seed: u64) {
        self.x.clear();
        self.x.resize(samples, self.initial);
    }

    fn step(&mut self, _t: usize, actions: &[f32], states: &mut [f32], uncertainty: &mut [f32]) {
        // Samples are independent: fixed chunks in parallel give the same result on any number
        // of threads. The rollout states leave `self` for the loop, so `advance` can borrow it.
        let mut rollouts = std::mem::take(&mut self.x);
        let model = &*self;
        rollouts
            .par_chunks_mut(CHUNK)
            .zip(actions.par_chunks(2 * CHUNK))
            .zip(states.par_chunks_mut(state::DIM * CHUNK))
            .for_each(|((xs, acts), sts)| {
                for ((x, a), s) in xs
                    .iter_mut()
                    .zip(acts.chunks_exact(2))
                    .zip(sts.chunks_exact_mut(state::DIM))
                {
                    *x = model.advance(*x, a[0], a[1]);
                    s.copy_from_slice(x);
                }
            });
        self.x = rollouts;
        uncertainty.fill(0.0);
    }
}

impl Situated for DynamicBicycle {
    fn set_context(&mut self, _past: &[f32], current: [f32; 3], pose: [f32; 3]) {
        self.initial = [pose[0], pose[1], pose[2], current[0], current[1], current[2]];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defender_like() -> DynamicBicycleParams {
        DynamicBicycleParams {
            mass: 2300.0,
            yaw_inertia: 4800.0,
            cg_to_front: 1.35,
            cg_to_rear: 1.444,
            steering_ratio: 17.0,
            front_stiffness: 90_000.0,
            front_peak: 8_000.0,
            rear_stiffness: 110_000.0,
            rear_peak: 7_800.0,
            speed_lag: 1.0,
            max_accel: 3.0,
            max_decel: 7.0,
            min_speed: 1.0,
            substeps: 10,
            dt: 0.1,
        }
    }

    /// Holds (steer, speed) until the state settles.
    fn settle(bike: &DynamicBicycle, steer: f32, speed: f32) -> [f32; 6] {
        let mut s = [0.0, 0.0, 0.0, speed, 0.0, 0.0];
        for _ in 0..300 {
            s = bike.advance(s, steer, speed);
        }
        s
    }

    #[test]
    fn small_steer_matches_the_linear_bicycle_in_closed_form() {
        // Linear steady state: r = v δ / (L + K v²), K = m (b C_r − a C_f) / (L C_f C_r).
        let p = defender_like();
        let bike = DynamicBicycle::new(p.clone());
        let l = p.cg_to_front + p.cg_to_rear;
        let k = p.mass * (p.cg_to_rear * p.rear_stiffness - p.cg_to_front * p.front_stiffness)
            / (l * p.front_stiffness * p.rear_stiffness);
        for v in [5.0f32, 10.0, 15.0] {
            let steer = 0.2;
            let s = settle(&bike, steer, v);
            let delta = steer / p.steering_ratio;
            // The speed loop holds v_x at v; the tiny F_f sin δ drag is balanced by the lag.
            let want = s[3] * delta / (l + k * s[3] * s[3]);
            assert!(
                (s[5] - want).abs() < 0.01 * want.abs(),
                "v {v}: r {} vs {want}",
                s[5]
            );
        }
    }

    #[test]
    fn lateral_acceleration_saturates_at_the_axles_grip() {
        let p = defender_like();
        let bike = DynamicBicycle::new(p.clone());
        let grip = (p.front_peak + p.rear_peak) / p.mass;
        let mut prev = 0.0;
        for steer in [1.0f32, 2.0, 4.0, 8.0] {
            let s = settle(&bike, steer, 12.0);
            let ay = (s[3] * s[5]).abs();
            assert!(ay <= grip * 1.001, "a_y {ay} above the grip {grip}");
            assert!(ay + 1e-3 >= prev * 0.9, "a_y fell from {prev} to {ay}");
            prev = ay;
        }
        // Full lock at speed is limited by the front axle's grip: in steady state
        // F_f cos δ = m b a_y / L with F_f → D_f.
        let l = p.cg_to_front + p.cg_to_rear;
        let delta = 8.0 / p.steering_ratio;
        let front_limit = p.front_peak * delta.cos() * l / (p.mass * p.cg_to_rear);
        assert!(
            (prev - front_limit).abs() < 0.02 * front_limit,
            "a_y {prev} vs the front limit {front_limit}"
        );
    }

    #[test]
    fn speed_follows_v_des_with_the_lag_and_the_limits() {
        let mut p = defender_like();
        p.max_accel = 100.0;
        let bike = DynamicBicycle::new(p.clone());
        // Unsaturated: v(t) = v_des (1 − exp(−t/τ)), within the Euler error of 10 substeps.
        let mut s = [0.0; 6];
        for _ in 0..10 {
            s = bike.advance(s, 0.0, 5.0);
        }
        let want = 5.0 * (1.0 - (-1.0f32).exp());
        assert!((s[3] - want).abs() < 0.02, "{} vs {want}", s[3]);
        // Saturated: 3 m/s² for 1 s.
        let bike = DynamicBicycle::new(defender_like());
        let mut s = [0.0; 6];
        for _ in 0..10 {
            s = bike.advance(s, 0.0, 20.0);
        }
        assert!((s[3] - 3.0).abs() < 1e-3, "{}", s[3]);
    }
}
