//! The two samplers: MPPI's Gaussian perturbations of the actions, and Smooth MPPI's
//! perturbations of the action *derivatives*, integrated over MPC iterations.

use crate::noise::gaussian;
use crate::traits::Sampler;
use serde::{Deserialize, Serialize};

/// Box bounds on each action (or action-derivative) component.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Lower bound per component.
    pub lower: Vec<f32>,
    /// Upper bound per component.
    pub upper: Vec<f32>,
}

impl Bounds {
    #[inline]
    fn clamp(&self, d: usize, v: f32) -> f32 {
        v.clamp(self.lower[d], self.upper[d])
    }
}

/// MPPI's sampling distribution and control cost (Williams et al. 2018, information-theoretic
/// form): v = clamp(u + ε), ε ~ N(0, Σ) with Σ diagonal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaussianConfig {
    /// Horizon T.
    pub horizon: usize,
    /// Sampling standard deviations √diag(Σ) (Table I: Σ = diag(4.0, 3.0) for exploration).
    pub std: Vec<f32>,
    /// Action bounds; perturbations are clamped, then the effective noise recomputed.
    pub bounds: Bounds,
    /// Explicit quadratic control cost ½ vᵀ R v on the sampled actions, R diagonal (the paper's
    /// eq. 11 R). Default 0: the SMPPI reference leaves it unused.
    pub control_weight: Vec<f32>,
    /// Weight of the information-theoretic noise cross-term γ uᵀΣ⁻¹ε as a fraction of λ,
    /// γ = λ(1 − α) in Williams et al. (2018). In expectation the term acts like a quadratic cost
    /// ½γ uᵀΣ⁻¹u pulling the actions toward 0; with Table I's Σ and λ = 10 the full term
    /// (fraction 1) would hold v_des near λu/σ² balance, ≈ 3.5 m/s instead of the 13.9 m/s
    /// target, so the exploration presets use a small fraction (see `strategy`).
    pub control_cost_fraction: f32,
    /// Initial nominal action (the first sequence).
    pub initial: Vec<f32>,
}

/// Panics naming `config` unless every length is `m`, the number of action components.
#[track_caller]
fn one_per_component(config: &str, std: &[f32], vectors: &[&[f32]]) {
    let m = std.len();
    assert!(
        vectors.iter().all(|v| v.len() == m),
        "{config}: every vector needs one entry per action component ({m})"
    );
}

/// Σ⁻¹'s diagonal from the standard deviations, 1/σ².
fn inverse_variances(std: &[f32]) -> Vec<f32> {
    std.iter().map(|s| 1.0 / (s * s)).collect()
}

/// `initial` at every one of `horizon` steps, `[T][m]`.
fn repeated(initial: &[f32], horizon: usize) -> Vec<f32> {
    initial
        .iter()
        .copied()
        .cycle()
        .take(horizon * initial.len())
        .collect()
}

/// MPPI's sampler.
pub struct GaussianSampler {
    config: GaussianConfig,
    /// Σ⁻¹'s diagonal, 1/σ² per component.
    inv_var: Vec<f32>,
    nominal: Vec<f32>,
    /// Effective perturbations `[T][K][m]`.
    noise: Vec<f32>,
    samples: usize,
}

impl GaussianSampler {
    /// A sampler whose nominal sequence starts at `config.initial` everywhere.
    ///
    /// # Panics
    /// If the dimensions of the config disagree.
    pub fn new(config: GaussianConfig) -> Self {
        let (b, c) = (&config.bounds, &config);
        one_per_component(
            "GaussianConfig",
            &c.std,
            &[&b.lower, &b.upper, &c.initial, &c.control_weight],
        );
        GaussianSampler {
            inv_var: inverse_variances(&config.std),
            nominal: repeated(&config.initial, config.horizon),
            noise: Vec::new(),
            samples: 0,
            config,
        }
    }
}

impl Sampler for GaussianSampler {
    fn horizon(&self) -> usize {
        self.config.horizon
    }

    fn action_dim(&self) -> usize {
        self.config.std.len()
    }

    fn sample(&mut self, samples: usize, seed: u64, actions: &mut [f32]) {
        let (t_len, m) = (self.config.horizon, self.action_dim());
        self.samples = samples;
        self.noise.resize(t_len * samples * m, 0.0);
        gaussian(&mut self.noise, &self.config.std, seed);
        for t in 0..t_len {
            let u = &self.nominal[t * m..][..m];
            let block = t * samples * m;
            for k in 0..samples {
                for d in 0..m {
                    let i = block + k * m + d;
                    let v = self.config.bounds.clamp(d, u[d] + self.noise[i]);
                    actions[i] = v;
                    self.noise[i] = v - u[d];
                }
            }
        }
    }

    fn perturbation_cost(&self, temperature: f32, actions: &[f32], cost: &mut [f32]) {
        let (t_len, m, k_len) = (self.config.horizon, self.action_dim(), self.samples);
        let gamma = temperature * self.config.control_cost_fraction;
        let inv_var = &self.inv_var;
        for t in 0..t_len {
            let u = &self.nominal[t * m..][..m];
            for k in 0..k_len {
                let i = (t * k_len + k) * m;
                let mut c = 0.0;
                for d in 0..m {
                    // γ uᵀ Σ⁻¹ ε (the information-theoretic cross-term) + ½ vᵀ R v.
                    c += gamma * u[d] * inv_var[d] * self.noise[i + d]
                        + 0.5 * self.config.control_weight[d] * actions[i + d] * actions[i + d];
                }
                cost[k] += c;
            }
        }
    }

    fn update(&mut self, weights: &[f32]) {
        let (t_len, m, k_len) = (self.config.horizon, self.action_dim(), self.samples);
        for t in 0..t_len {
            for d in 0..m {
                let mut du = 0.0f64;
                for k in 0..k_len {
                    du += weights[k] as f64 * self.noise[(t * k_len + k) * m + d] as f64;
                }
                let u = &mut self.nominal[t * m + d];
                *u = self.config.bounds.clamp(d, *u + du as f32);
            }
        }
    }

    fn current(&self) -> &[f32] {
        &self.nominal[..self.action_dim()]
    }

    fn nominal(&self) -> &[f32] {
        &self.nominal
    }

    fn shift(&mut self) {
        let m = self.action_dim();
        self.nominal.copy_within(m.., 0);
        // The last step repeats its predecessor (the best guess for a slowly varying command).
        let n = self.nominal.len();
        if n >= 2 * m {
            self.nominal.copy_within(n - 2 * m..n - m, n - m);
        }
    }
}

/// Smooth MPPI (Kim et al. 2022): noise is sampled on the action *derivatives* U̇, the sampled
/// actions are `U + U̇·Δi`, and the optimal derivatives update the action trajectory by
/// `U*_{i+1} = U*_i + U̇*_{i+1}·Δi` across MPC iterations, as the paper writes it.
///
/// **Convention.** The SMPPI reference implementation (smooth-mppi-pytorch, built on
/// pytorch_mppi) adds the derivative sequence to the action sequence *without* Δi; our
/// `integration_step` is Δi (0.1 s in Table I), and setting it to 1 reproduces the reference.
/// With Δi = 0.1 s the paper's derivative variance diag(1.6, 0.4) moves the actions by
/// √1.6·0.1 ≈ 0.13 rad of steering-wheel angle per iteration; the reference convention moves
/// them ten times as far. The sampled actions are *not* integrated along the horizon (neither
/// here nor in the reference): a derivative perturbation shifts one step's action by U̇·Δi, so
/// with Δi = 0.1 s and the paper's Σ the K samples barely differ, and with the full noise
/// cross-term the controller cannot even accelerate (measured on the race track: v_des stays
/// below 2 m/s for 80 s with an analytic bicycle as the model). The `experiments` deployment
/// therefore uses the reference convention (`integration_step` = 1); its temperature,
/// cross-term and rate bounds are measured choices documented there.
///
/// **Rate bounds bound the samples.** As in the reference, each sampled rate U̇ + ε is clamped to
/// `rate_bounds` before it moves the action, and the update uses the clamped perturbation. A
/// bound below the noise's σ clips most samples on one side whenever the nominal rate is not 0,
/// and the clipped noise pulls the update back toward a zero rate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SmoothConfig {
    /// Horizon T.
    pub horizon: usize,
    /// Standard deviations of the derivative noise (Table I: Σ = diag(1.6, 0.4) for
    /// deployment).
    pub std: Vec<f32>,
    /// Bounds on the actions U.
    pub bounds: Bounds,
    /// Bounds on the derivatives U̇ [units/s].
    pub rate_bounds: Bounds,
    /// Δi [s], the MPC update period (0.1 s). 1.0 gives the reference code's convention.
    pub integration_step: f32,
    /// ω of the smoothing cost Ω (eq. 13), diagonal (Table I: diag(0.4, 0.1)).
    pub smoothing: Vec<f32>,
    /// Quadratic cost ½ u̇ᵀ R u̇ on the sampled derivatives (eq. 14–15), diagonal. Default 0.
    pub control_weight: Vec<f32>,
    /// Weight of the noise cross-term γ U̇ᵀΣ⁻¹ε as a fraction of λ. It tilts the weights toward
    /// samples whose perturbation opposes the nominal rate, so it damps the rates, which
    /// otherwise carry over from one MPC iteration to the next (1: the information-theoretic
    /// value).
    pub control_cost_fraction: f32,
    /// Initial action.
    pub initial: Vec<f32>,
}

/// Smooth MPPI's sampler.
pub struct SmoothSampler {
    config: SmoothConfig,
    /// Σ⁻¹'s diagonal of the derivative noise, 1/σ² per component.
    inv_var: Vec<f32>,
    /// U `[T][m]`.
    actions: Vec<f32>,
    /// U̇ `[T][m]`.
    rates: Vec<f32>,
    /// Effective derivative perturbations `[T][K][m]`.
    noise: Vec<f32>,
    samples: usize,
}

impl SmoothSampler {
    /// A sampler with U at `config.initial` and U̇ = 0.
    ///
    /// # Panics
    /// If the dimensions of the config disagree.
    pub fn new(config: SmoothConfig) -> Self {
        let m = config.std.len();
        let vectors: [&[f32]; 7] = [
            &config.bounds.lower,
            &config.bounds.upper,
            &config.rate_bounds.lower,
            &config.rate_bounds.upper,
            &config.smoothing,
            &config.control_weight,
            &config.initial,
        ];
        one_per_component("SmoothConfig", &config.std, &vectors);
        assert!(
            config.integration_step > 0.0,
            "SmoothConfig: integration_step must be positive"
        );
        SmoothSampler {
            inv_var: inverse_variances(&config.std),
            rates: vec![0.0; config.horizon * m],
            actions: repeated(&config.initial, config.horizon),
            noise: Vec::new(),
            samples: 0,
            config,
        }
    }

    /// The nominal derivative sequence U̇ `[T][m]`.
    pub fn rates(&self) -> &[f32] {
        &self.rates
    }
}

impl Sampler for SmoothSampler {
    fn horizon(&self) -> usize {
        self.config.horizon
    }

    fn action_dim(&self) -> usize {
        self.config.std.len()
    }

    fn sample(&mut self, samples: usize, seed: u64, out: &mut [f32]) {
        let (t_len, m) = (self.config.horizon, self.action_dim());
        let di = self.config.integration_step;
        self.samples = samples;
        self.noise.resize(t_len * samples * m, 0.0);
        gaussian(&mut self.noise, &self.config.std, seed);
        for t in 0..t_len {
            let (u, r) = (&self.actions[t * m..][..m], &self.rates[t * m..][..m]);
            let block = t * samples * m;
            for k in 0..samples {
                for d in 0..m {
                    let i = block + k * m + d;
                    let rate = self.config.rate_bounds.clamp(d, r[d] + self.noise[i]);
                    let v = self.config.bounds.clamp(d, u[d] + rate * di);
                    out[i] = v;
                    // The derivative perturbation that produced v after both clamps.
                    self.noise[i] = (v - u[d]) / di - r[d];
                }
            }
        }
    }

    fn perturbation_cost(&self, temperature: f32, actions: &[f32], cost: &mut [f32]) {
        let (t_len, m, k_len) = (self.config.horizon, self.action_dim(), self.samples);
        let gamma = temperature * self.config.control_cost_fraction;
        let inv_var = &self.inv_var;
        for t in 0..t_len {
            let r = &self.rates[t * m..][..m];
            for k in 0..k_len {
                let i = (t * k_len + k) * m;
                let mut c = 0.0;
                for d in 0..m {
                    let rate = r[d] + self.noise[i + d];
                    c += gamma * r[d] * inv_var[d] * self.noise[i + d]
                        + 0.5 * self.config.control_weight[d] * rate * rate;
                    // Ω, eq. (13): Σ_{t≥1} (v_t − v_{t−1})ᵀ ω (v_t − v_{t−1}).
                    if t >= 1 {
                        let dv = actions[i + d] - actions[((t - 1) * k_len + k) * m + d];
                        c += self.config.smoothing[d] * dv * dv;
                    }
                }
                cost[k] += c;
            }
        }
    }

    fn update(&mut self, weights: &[f32]) {
        let (t_len, m, k_len) = (self.config.horizon, self.action_dim(), self.samples);
        let di = self.config.integration_step;
        for t in 0..t_len {
            for d in 0..m {
                let mut dr = 0.0f64;
                for k in 0..k_len {
                    dr += weights[k] as f64 * self.noise[(t * k_len + k) * m + d] as f64;
                }
                let i = t * m + d;
                self.rates[i] = self.config.rate_bounds.clamp(d, self.rates[i] + dr as f32);
                self.actions[i] = self.config.bounds.clamp(d, self.actions[i] + self.rates[i] * di);
            }
        }
    }

    fn current(&self) -> &[f32] {
        &self.actions[..self.action_dim()]
    }

    fn nominal(&self) -> &[f32] {
        &self.actions
    }

    fn shift(&mut self) {
        let m = self.action_dim();
        let n = self.actions.len();
        self.actions.copy_within(m.., 0);
        self.rates.copy_within(m.., 0);
        if n >= 2 * m {
            self.actions.copy_within(n - 2 * m..n - m, n - m);
        }
        for v in &mut self.rates[n - m..] {
            *v = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn smooth(horizon: usize, wide: bool) -> SmoothSampler {
        let (lo, hi) = if wide { (-1e6, 1e6) } else { (-0.5, 0.5) };
        SmoothSampler::new(SmoothConfig {
            horizon,
            std: vec![1.6, 0.4],
            bounds: Bounds {
                lower: vec![lo, 0.0],
                upper: vec![hi, 1e6],
            },
            rate_bounds: Bounds {
                lower: vec![if wide { -1e6 } else { -2.0 }; 2],
                upper: vec![if wide { 1e6 } else { 2.0 }; 2],
            },
            integration_step: 0.1,
            smoothing: vec![0.4, 0.1],
            control_weight: vec![0.0; 2],
            control_cost_fraction: 0.0,
            initial: vec![0.1, 5.0],
        })
    }

    #[test]
    fn smooth_samples_integrate_bounded_rates_and_the_update_follows_a_chosen_sample() {
        let (t_len, k_len, m) = (12, 64, 2);
        for seed in 0..20u64 {
            // Bounded: every action and every rate that produced it stay within their bounds.
            let mut sm = smooth(t_len, false);
            let mut a = vec![0.0; t_len * k_len * m];
            sm.sample(k_len, seed, &mut a);
            let u = sm.nominal().to_vec();
            for t in 0..t_len {
                for k in 0..k_len {
                    let v = &a[(t * k_len + k) * m..][..m];
                    assert!((-0.5..=0.5).contains(&v[0]) && v[1] >= 0.0, "seed {seed}");
                    let rate = (v[0] - u[t * m]) / 0.1;
                    assert!(rate.abs() <= 2.0 + 1e-3, "seed {seed}: rate {rate}");
                }
            }
            // Unbounded: all weight on sample k makes the nominal that sample's sequence, the
            // derivative perturbation integrated by Δi (eq. 13's U ← U + Δi·U̇).
            let mut sm = smooth(t_len, true);
            sm.sample(k_len, seed, &mut a);
            let k = (seed as usize * 7) % k_len;
            let mut w = vec![0.0; k_len];
            w[k] = 1.0;
            sm.update(&w);
            for t in 0..t_len {
                for d in 0..m {
                    let want = a[(t * k_len + k) * m + d];
                    let got = sm.nominal()[t * m + d];
                    assert!(
                        (got - want).abs() <= 1e-5 * want.abs().max(1.0),
                        "seed {seed} t {t}: {got} vs {want}"
                    );
                }
            }
            // The rates are what was integrated: U̇ = (U − U_before)/Δi.
            for i in 0..t_len * m {
                let want = (sm.nominal()[i] - u[i]) / 0.1;
                assert!(
                    (sm.rates()[i] - want).abs() <= 1e-3 * want.abs().max(1.0),
                    "seed {seed}"
                );
            }
        }
    }

    #[test]
    fn the_smoothing_cost_is_omega_of_the_sampled_actions() {
        let (t_len, k_len, m) = (8, 16, 2);
        let mut sm = smooth(t_len, true);
        let mut a = vec![0.0; t_len * k_len * m];
        sm.sample(k_len, 5, &mut a);
        let mut cost = vec![0.0f32; k_len];
        sm.perturbation_cost(10.0, &a, &mut cost);
        for k in 0..k_len {
            // Ω = Σ_{t≥1} Σ_d ω_d (v_t,d − v_{t−1},d)², recomputed in f64.
            let mut want = 0.0f64;
            for t in 1..t_len {
                for (d, w) in [0.4f64, 0.1].iter().enumerate() {
                    let dv = a[(t * k_len + k) * m + d] as f64 - a[((t - 1) * k_len + k) * m + d] as f64;
                    want += w * dv * dv;
                }
            }
            assert!(
                (cost[k] as f64 - want).abs() <= 1e-4 * want.max(1.0),
                "{k}: {} vs {want}",
                cost[k]
            );
        }
    }
}
