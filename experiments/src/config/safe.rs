//! Q3's section (`safe`): the off-road course, the terrain-aware PENN's data, the methods and
//! their thresholds.

use mppi::strategy::Deployment;
use mppi::{UncertaintyKind, UncertaintyTerm};
use penn::MapEncoderConfig;
use serde::{Deserialize, Serialize};
use vehicle_sim::world::OffroadConfig;

/// One method of Q3: its name and its uncertainty term (the numbers of eq. 14–15).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafeMethod {
    /// UN, NP, Hybrid or Conservative.
    pub method: Deployment,
    /// The cost's uncertainty term.
    pub term: UncertaintyTerm,
}

/// Settings of Q3.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafeConfig {
    /// The off-road course.
    pub course: OffroadConfig,
    /// v_target [m/s]. Paper: 30 km/h.
    pub target_speed: f32,
    /// Sampled sequences K. Paper: 5000.
    pub samples: usize,
    /// Trials per method (each with its own seeds).
    pub trials: usize,
    /// The map encoder of the terrain-aware PENN.
    pub encoder: MapEncoderConfig,
    /// σ [m] of the N(0, σ²) noise that replaces every patch in training (see the module docs).
    pub map_noise_std: f32,
    /// Training epochs of the terrain-aware PENN (the best test-NLL epoch is kept).
    pub train_epochs: usize,
    /// A trial ends after this multiple of course length / target speed.
    pub time_limit_factor: f64,
    /// The goal line lies this far before the course's end [m, full scale]: reaching it
    /// completes the trial.
    pub goal_margin: f64,
    /// Penalty while heading backwards along the course (see `TaskCostConfig`).
    pub wrong_way_penalty: f32,
    /// The methods and their terms.
    pub methods: Vec<SafeMethod>,
    /// Bumps at least this high [m, full scale] are "large" in the claims.
    pub large_bump: f64,
    /// What 𝔘 is in the rollouts of the methods with an uncertainty term: `Sampling` (the
    /// paper's eq. 5), or `Jrd` / `MixtureVariance` to try other measures.
    pub uncertainty: UncertaintyKind,
}

impl SafeConfig {
    /// The paper's numbers: 30 km/h, K = 5000, 10 trials per method, the four methods of eq.
    /// (14)–(15) with the paper's weights.
    pub fn paper() -> Self {
        SafeConfig {
            course: OffroadConfig::default(),
            target_speed: 30.0 / 3.6,
            samples: 5000,
            trials: 10,
            encoder: MapEncoderConfig::default(),
            map_noise_std: 0.2,
            train_epochs: 50,
            time_limit_factor: 2.5,
            goal_margin: 10.0,
            wrong_way_penalty: 10_000.0,
            methods: Deployment::ALL
                .iter()
                .map(|&method| SafeMethod {
                    method,
                    term: method.preset().0,
                })
                .collect(),
            large_bump: 0.6,
            uncertainty: UncertaintyKind::Sampling,
        }
    }

    /// Checks every value, naming the first bad one.
    ///
    /// # Errors
    /// The field and what is wrong.
    pub fn validate(&self) -> std::result::Result<(), (String, String)> {
        let bad = |f: &str, p: &str| Err((format!("safe.{f}"), p.to_string()));
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if self.samples == 0 || self.trials == 0 || self.train_epochs == 0 {
            return bad("samples", "samples, trials and train_epochs must be positive");
        }
        if !pos(self.target_speed as f64) {
            return bad("target_speed", "must be positive");
        }
        if !(pos(self.map_noise_std as f64)) {
            return bad("map_noise_std", "must be positive");
        }
        if !(self.time_limit_factor.is_finite() && self.time_limit_factor >= 1.0) {
            return bad("time_limit_factor", "must be at least 1");
        }
        if !(self.goal_margin.is_finite()
            && self.goal_margin >= 0.0
            && self.goal_margin < 0.8 * self.course.length)
        {
            return bad("goal_margin", "must be ≥ 0 and well inside the course");
        }
        if !(self.wrong_way_penalty.is_finite() && self.wrong_way_penalty >= 0.0) {
            return bad("wrong_way_penalty", "must be ≥ 0");
        }
        if self.methods.is_empty() {
            return bad("methods", "needs at least one method");
        }
        for (i, m) in self.methods.iter().enumerate() {
            if self.methods[..i].iter().any(|o| o.method == m.method) {
                return bad("methods", &format!("{} is listed twice", m.method.name()));
            }
            let ok = match m.term {
                UncertaintyTerm::None => true,
                UncertaintyTerm::Naive { weight } => weight.is_finite() && weight >= 0.0,
                UncertaintyTerm::Hybrid {
                    weight,
                    hard_weight,
                    threshold,
                } => [weight, hard_weight, threshold]
                    .iter()
                    .all(|v| v.is_finite() && *v >= 0.0),
                UncertaintyTerm::InfoGain { .. } => false,
            };
            if !ok {
                return bad(
                    "methods",
                    &format!(
                        "{}: the term must be None, Naive or Hybrid with finite weights ≥ 0",
                        m.method.name()
                    ),
                );
            }
        }
        let c = &self.course;
        let sizes = [c.length, c.width, c.grid_cell, c.scale, c.map_cell, c.mu];
        let margins = [c.margin, c.obstacle_margin];
        if !sizes.iter().all(|&v| pos(v)) || !margins.iter().all(|m| m.is_finite() && *m >= 0.0) {
            return bad(
                "course",
                "lengths, cells, scale and friction must be positive, margin ≥ 0",
            );
        }
        if c.length < 20.0 || c.width < 4.0 * c.margin + 2.0 {
            return bad(
                "course",
                "needs a length of at least 20 m and room inside the margins",
            );
        }
        if !(pos(self.large_bump)) {
            return bad("large_bump", "must be positive");
        }
        Ok(())
    }
}
