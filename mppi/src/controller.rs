//! The MPPI loop, generic over dynamics, cost and sampler (static dispatch): sample K action
//! sequences, roll them out, weigh them by their costs, update the nominal sequence, and execute
//! its first action (eq. 10–11; Williams et al. 2017/2018).
//!
//! Weights are the softmin `w_k = exp(−(S_k − min S)/λ) / Σ_j exp(−(S_j − min S)/λ)`; subtracting
//! the minimum keeps the best sample's weight at exp(0) so nothing underflows.

use crate::noise::mix;
use crate::traits::{Cost, Dynamics, Sampler};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Settings of the MPPI loop itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MppiConfig {
    /// Number of sampled sequences K (Table I: 5000).
    pub num_samples: usize,
    /// Temperature λ (10, as in the SMPPI reference implementation's examples): lower values
    /// concentrate the update on the best samples.
    pub temperature: f32,
    /// Seed of all randomness; every control step draws from `mix(seed, step)`.
    pub seed: u64,
}

/// What one control step computed, for diagnostics.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Lowest trajectory cost.
    pub min_cost: f32,
    /// Weighted mean trajectory cost.
    pub mean_cost: f32,
    /// Effective sample size 1/Σw².
    pub effective_samples: f32,
}

/// Where the last control step's time went (wall clock; each stage's share of
/// [`Mppi::command`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimes {
    /// Sampling the K perturbed sequences and their perturbation cost (the sampler).
    pub noise: Duration,
    /// The rollouts' model steps (for a PENN, the network).
    pub dynamics: Duration,
    /// Running and terminal costs.
    pub cost: Duration,
    /// The softmin weights and the nominal sequence's update.
    pub weights: Duration,
    /// The warm start's shift of the nominal sequence ([`Mppi::advance`] after the step).
    pub shift: Duration,
}

/// Model predictive path integral control over `D`, `C`, `S`.
pub struct Mppi<D, C, S> {
    /// Settings (read-only after [`Mppi::new`]: K sizes the buffers).
    config: MppiConfig,
    /// The rollout model.
    pub dynamics: D,
    /// The trajectory cost.
    pub cost: C,
    /// The sampling distribution and nominal sequence.
    pub sampler: S,
    actions: Vec<f32>,
    step_states: Vec<f32>,
    uncertainty: Vec<f32>,
    costs: Vec<f32>,
    weights: Vec<f32>,
    /// Per step of the last rollout: states `[T][K][S]`, kept for inspection only after
    /// [`Mppi::record_trajectories`] (empty otherwise: copying them costs every control step).
    trajectories: Vec<f32>,
    times: StepTimes,
    step: u64,
}

impl<D: Dynamics, C: Cost, S: Sampler> Mppi<D, C, S> {
    /// A controller; all buffers are allocated here, none per control step.
    pub fn new(config: MppiConfig, dynamics: D, cost: C, sampler: S) -> Self {
        let (k, t, m, s) = (
            config.num_samples,
            sampler.horizon(),
            sampler.action_dim(),
            dynamics.state_dim(),
        );
        Mppi {
            actions: vec![0.0; t * k * m],
            step_states: vec![0.0; k * s],
            uncertainty: vec![0.0; k],
            costs: vec![0.0; k],
            weights: vec![0.0; k],
            trajectories: Vec::new(),
            times: StepTimes::default(),
            step: 0,
            config,
            dynamics,
            cost,
            sampler,
        }
    }

    /// One optimization: returns the action to execute now. Call [`Mppi::advance`] after
    /// executing it.
    pub fn command(&mut self) -> (&[f32], StepInfo) {
        let (k, t_len, m, s) = (
            self.config.num_samples,
            self.sampler.horizon(),
            self.sampler.action_dim(),
            self.dynamics.state_dim(),
        );
        let seed = mix(self.config.seed, self.step);
        let start = Instant::now();
        self.sampler.sample(k, mix(seed, 1), &mut self.actions);
        self.costs.iter_mut().for_each(|c| *c = 0.0);
        self.sampler
            .perturbation_cost(self.config.temperature, &self.actions, &mut self.costs);
        let sampled = Instant::now();
        let (mut dynamics, mut cost) = (Duration::ZERO, Duration::ZERO);
        self.dynamics.begin(k, mix(seed, 2));
        let mut t0 = Instant::now();
        dynamics += t0 - sampled;
        for t in 0..t_len {
            let a = &self.actions[t * k * m..][..k * m];
            self.dynamics
                .step(t, a, &mut self.step_states, &mut self.uncertainty);
            let t1 = Instant::now();
            self.cost
                .running(t, &self.step_states, a, &self.uncertainty, &mut self.costs);
            if !self.trajectories.is_empty() {
                self.trajectories[t * k * s..][..k * s].copy_from_slice(&self.step_states);
            }
            let t2 = Instant::now();
            (dynamics, cost) = (dynamics + (t1 - t0), cost + (t2 - t1));
            t0 = t2;
        }
        self.cost.terminal(&self.step_states, &mut self.costs);
        let costed = Instant::now();
        let info = softmin_weights(&self.costs, self.config.temperature, &mut self.weights);
        self.sampler.update(&self.weights);
        self.times = StepTimes {
            noise: sampled - start,
            dynamics,
            cost: cost + (costed - t0),
            weights: costed.elapsed(),
            shift: Duration::ZERO,
        };
        (self.sampler.current(), info)
    }

    /// Where the last [`Mppi::command`]'s (and [`Mppi::advance`]'s) time went.
    pub fn times(&self) -> StepTimes {
        self.times
    }

    /// The settings.
    pub fn config(&self) -> &MppiConfig {
        &self.config
    }

    /// Keeps every rollout's states of each optimization for [`Mppi::trajectories`] from now on
    /// (allocates the `[T][K][S]` buffer once).
    pub fn record_trajectories(&mut self) {
        let n = self.sampler.horizon() * self.config.num_samples * self.dynamics.state_dim();
        self.trajectories = vec![0.0; n];
    }

    /// Warm start for the next control step (shift the nominal sequence).
    pub fn advance(&mut self) {
        let start = Instant::now();
        self.sampler.shift();
        self.times.shift = start.elapsed();
        self.step += 1;
    }

    /// The normalized weights of the last optimization `[K]`.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// The trajectory costs of the last optimization `[K]`.
    pub fn costs(&self) -> &[f32] {
        &self.costs
    }

    /// The sampled actions of the last optimization `[T][K][m]`.
    pub fn sampled_actions(&self) -> &[f32] {
        &self.actions
    }

    /// The rollout states of the last optimization `[T][K][S]` (empty unless
    /// [`Mppi::record_trajectories`] was called).
    pub fn trajectories(&self) -> &[f32] {
        &self.trajectories
    }
}

/// Softmin weights of `costs` at temperature λ into `weights` (Σ = 1); non-finite costs get
/// weight 0 (unless all are, then uniform).
pub fn softmin_weights(costs: &[f32], temperature: f32, weights: &mut [f32]) -> StepInfo {
    let min = costs
        .iter()
        .copied()
        .filter(|c| c.is_finite())
        .fold(f32::INFINITY, f32::min);
    if !min.is_finite() {
        let w = 1.0 / costs.len() as f32;
        weights.iter_mut().for_each(|v| *v = w);
        return StepInfo {
            min_cost: min,
            mean_cost: f32::NAN,
            effective_samples: costs.len() as f32,
        };
    }
    let mut sum = 0.0f64;
    for (w, &c) in weights.iter_mut().zip(costs) {
        *w = if c.is_finite() {
            (-(c - min) / temperature).exp()
        } else {
            0.0
        };
        sum += *w as f64;
    }
    let (mut mean, mut sq) = (0.0f64, 0.0f64);
    for (w, &c) in weights.iter_mut().zip(costs) {
        *w = (*w as f64 / sum) as f32;
        if *w > 0.0 {
            mean += *w as f64 * c as f64;
        }
        sq += (*w as f64).powi(2);
    }
    StepInfo {
        min_cost: min,
        mean_cost: mean as f32,
        effective_samples: (1.0 / sq) as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_match_a_brute_force_softmin() {
        let costs = [3.0f32, 1.0, 7.5, 1.0, 40.0, 2.2];
        let lambda = 2.0;
        let mut w = [0.0f32; 6];
        softmin_weights(&costs, lambda, &mut w);
        // Brute force in f64 without the min shift.
        let e: Vec<f64> = costs
            .iter()
            .map(|&c| (-(c as f64) / lambda as f64).exp())
            .collect();
        let z: f64 = e.iter().sum();
        for (a, b) in w.iter().zip(&e) {
            assert!((*a as f64 - b / z).abs() < 1e-7);
        }
        // Huge costs do not underflow thanks to the shift.
        let big = [1e6f32, 1e6 + 1.0];
        let mut w2 = [0.0f32; 2];
        softmin_weights(&big, 1.0, &mut w2);
        assert!((w2[0] - 1.0 / (1.0 + (-1.0f32).exp())).abs() < 1e-6);
        // Non-finite costs are excluded.
        let mut w3 = [0.0f32; 3];
        softmin_weights(&[1.0, f32::NAN, f32::INFINITY], 1.0, &mut w3);
        assert_eq!(w3, [1.0, 0.0, 0.0]);
    }

    /// Random cost vectors with some non-finite entries, over several orders of magnitude.
    fn random_costs(rng: &mut rand_chacha::ChaCha8Rng) -> (Vec<f32>, f32) {
        use rand::RngExt;
        let k = rng.random_range(1..300);
        let scale = 10f32.powf(rng.random_range(-2.0..5.0));
        let costs = (0..k)
            .map(|_| match rng.random_range(0..40) {
                0 => f32::NAN,
                1 => f32::INFINITY,
                _ => rng.random_range(0.0..1.0f32) * scale,
            })
            .collect();
        (costs, 10f32.powf(rng.random_range(-1.0..3.0)))
    }

    #[test]
    fn weights_are_a_normalized_order_reversing_distribution() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for case in 0..500 {
            let (costs, lambda) = random_costs(&mut rng);
            let mut w = vec![0.0f32; costs.len()];
            let info = softmin_weights(&costs, lambda, &mut w);
            let sum: f64 = w.iter().map(|&v| v as f64).sum();
            assert!((sum - 1.0).abs() < 1e-5, "case {case}: Σw = {sum}");
            assert!(w.iter().all(|&v| (0.0..=1.0).contains(&v)), "case {case}");
            // Lower cost never gets less weight; non-finite costs get none (unless all are).
            let any_finite = costs.iter().any(|c| c.is_finite());
            for i in 0..costs.len() {
                if !costs[i].is_finite() && any_finite {
                    assert_eq!(w[i], 0.0, "case {case}");
                }
                for j in 0..costs.len() {
                    if costs[i].is_finite() && costs[j].is_finite() && costs[i] < costs[j] {
                        assert!(
                            w[i] >= w[j],
                            "case {case}: {} < {} but w {} < {}",
                            costs[i],
                            costs[j],
                            w[i],
                            w[j]
                        );
                    }
                }
            }
            let n = costs.len() as f32;
            assert!(
                info.effective_samples >= 1.0 - 1e-4 && info.effective_samples <= n * (1.0 + 1e-4),
                "case {case}"
            );
            // Shifting every cost leaves the weights unchanged.
            if any_finite {
                let shift = 1000.0 * lambda;
                let shifted: Vec<f32> = costs.iter().map(|c| c + shift).collect();
                let mut w2 = vec![0.0f32; costs.len()];
                softmin_weights(&shifted, lambda, &mut w2);
                for (a, b) in w.iter().zip(&w2) {
                    // The shift rounds the costs by up to ½ ulp of `shift`, i.e. exp(±ulp/λ).
                    let tol = 1e-5 + 2.0 * a * (shift * f32::EPSILON / lambda);
                    assert!((a - b).abs() <= tol, "case {case}: {a} vs {b}");
                }
            }
        }
    }
}
