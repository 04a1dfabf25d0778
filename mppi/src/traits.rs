//! The three concepts a sampling-based MPC is generic over: what the system does
//! ([`Dynamics`]), what a trajectory costs ([`Cost`]), and how candidate action sequences are
//! drawn and the nominal one updated ([`Sampler`]).
//!
//! Batches are laid out time-major: the actions of step t for all K samples are contiguous,
//! `[T][K][m]`, so each step hands the dynamics one contiguous `[K][m]` block.

/// A batch of K rollouts advanced together, one step at a time.
pub trait Dynamics {
    /// Values per sample in the state buffer handed to the cost (e.g. x, y, ψ, vx, vy, r).
    fn state_dim(&self) -> usize;

    /// Prepares K rollouts from the current situation; `seed` fixes any randomness (ensemble
    /// member choice, uncertainty sampling) of this batch.
    fn begin(&mut self, samples: usize, seed: u64);

    /// Advances all K samples by one step under `actions` `[K][m]`, writing the state after the
    /// step to `states` `[K][state_dim]` and the uncertainty of this step's prediction to
    /// `uncertainty` `[K]` (zeros when the dynamics has none).
    fn step(&mut self, t: usize, actions: &[f32], states: &mut [f32], uncertainty: &mut [f32]);
}

/// Costs of a batch of trajectories, accumulated step by step.
pub trait Cost {
    /// Adds the running cost of step t to `cost` `[K]` for states `[K][S]` (after the step),
    /// actions `[K][m]` and uncertainty `[K]`.
    fn running(&self, t: usize, states: &[f32], actions: &[f32], uncertainty: &[f32], cost: &mut [f32]);

    /// Adds the terminal cost φ(x_T) to `cost` `[K]`. Default: none.
    fn terminal(&self, _states: &[f32], _cost: &mut [f32]) {}
}

/// How action sequences are sampled around a nominal one and how the nominal is updated.
pub trait Sampler {
    /// Horizon T.
    fn horizon(&self) -> usize;

    /// Action dimension m.
    fn action_dim(&self) -> usize;

    /// Draws K perturbed action sequences into `actions` `[T][K][m]` (within the bounds) and
    /// remembers the effective perturbations for the update.
    fn sample(&mut self, samples: usize, seed: u64, actions: &mut [f32]);

    /// Adds each sample's perturbation cost (control cost with the information-theoretic noise
    /// cross-term, and for Smooth MPPI the action-smoothness cost Ω) to `cost` `[K]`.
    fn perturbation_cost(&self, temperature: f32, actions: &[f32], cost: &mut [f32]);

    /// Updates the nominal sequence with normalized weights `[K]` (Σ w = 1).
    fn update(&mut self, weights: &[f32]);

    /// The action to execute now, `[m]`.
    fn current(&self) -> &[f32];

    /// The nominal action sequence `[T][m]`.
    fn nominal(&self) -> &[f32];

    /// Warm start for the next control step: shift the nominal by one step.
    fn shift(&mut self);
}

/// Dynamics whose rollouts start from the observed situation of the real system.
pub trait Situated: Dynamics {
    /// The situation the next rollouts start from: the past H − 1 (x, u) pairs, oldest first
    /// (`penn::InputLayout::past` values; models without history ignore them), the current observed state
    /// x₀ = (v_x, v_y, r), and the pose (x, y, ψ).
    fn set_context(&mut self, past: &[f32], current: [f32; 3], pose: [f32; 3]);
}
