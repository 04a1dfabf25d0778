//! A kinematic bicycle as analytic dynamics, for testing controllers and as a reference model:
//! `ẋ = v cos ψ`, `ẏ = v sin ψ`, `ψ̇ = v tan(δ)/L`, `v̇ = (v_des − v)/τ`, with the paper's action
//! u = (steering-wheel angle, desired speed) and δ = steering-wheel angle / ratio.

use crate::costs::state;
use crate::traits::Dynamics;

/// The kinematic bicycle.
#[derive(Clone, Debug)]
pub struct KinematicBicycle {
    /// Wheelbase L [m].
    pub wheelbase: f32,
    /// Steering ratio (steering-wheel / road-wheel angle).
    pub steering_ratio: f32,
    /// Speed lag τ [s].
    pub speed_lag: f32,
    /// Time step Δt [s].
    pub dt: f32,
    /// Initial state (x, y, ψ, v) of every rollout.
    pub initial: [f32; 4],
    x: Vec<[f32; 4]>,
}

impl KinematicBicycle {
    /// A bicycle starting at `initial` = (x, y, ψ, v).
    pub fn new(wheelbase: f32, steering_ratio: f32, speed_lag: f32, dt: f32, initial: [f32; 4]) -> Self {
        KinematicBicycle {
            wheelbase,
            steering_ratio,
            speed_lag,
            dt,
            initial,
            x: Vec::new(),
        }
    }

    /// One step of a single state, for simulating the "real" system in tests.
    pub fn advance(&self, s: [f32; 4], steer: f32, speed: f32) -> [f32; 4] {
        let [x, y, psi, v] = s;
        let delta = steer / self.steering_ratio;
        let v1 = v + (speed - v) / self.speed_lag * self.dt;
        let r = v1 * delta.tan() / self.wheelbase;
        let psi1 = psi + r * self.dt;
        [
            x + v1 * psi1.cos() * self.dt,
            y + v1 * psi1.sin() * self.dt,
            psi1,
            v1,
        ]
    }
}

impl Dynamics for KinematicBicycle {
    fn state_dim(&self) -> usize {
        state::DIM
    }

    fn begin(&mut self, samples: usize, _seed: u64) {
        self.x.clear();
        self.x.resize(samples, self.initial);
    }

    fn step(&mut self, _t: usize, actions: &[f32], states: &mut [f32], uncertainty: &mut [f32]) {
        // The rollout states leave `self` for the loop, so `advance` can borrow it.
        let mut rollouts = std::mem::take(&mut self.x);
        for ((x, a), s) in rollouts
            .iter_mut()
            .zip(actions.chunks_exact(2))
            .zip(states.chunks_exact_mut(state::DIM))
        {
            let prev = *x;
            *x = self.advance(prev, a[0], a[1]);
            let r = (x[2] - prev[2]) / self.dt;
            s.copy_from_slice(&[x[0], x[1], x[2], x[3], 0.0, r]);
        }
        self.x = rollouts;
        uncertainty.fill(0.0);
    }
}

impl crate::traits::Situated for KinematicBicycle {
    fn set_context(&mut self, _past: &[f32], current: [f32; 3], pose: [f32; 3]) {
        self.initial = [pose[0], pose[1], pose[2], current[0].hypot(current[1])];
    }
}
