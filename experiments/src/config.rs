//! The experiment configuration: presets (`paper`, `quick`), JSON overrides, validation, and
//! the hash that identifies a results folder's configuration.
//!
//! Every number an experiment uses is here, resolved and written to `config.json` before any
//! work starts.

use crate::speed::{ModelKind, SpeedConfig};
use mppi::MemberChoice;
use mppi::strategy::{Exploration, TableI};
use penn::{PennConfig, TrainConfig};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use vehicle_sim::NoiseModel;
use vehicle_sim::world::{FieldConfig, TrackConfig};

/// A configuration problem, named by its field.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A value is out of range.
    #[error("invalid config value `{field}`: {problem}")]
    Invalid {
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// The overrides do not fit the schema (unknown field, wrong type).
    #[error("config overrides do not fit the schema: {0}")]
    Schema(String),
    /// Unknown preset.
    #[error("unknown preset `{0}` (use `quick` or `paper`)")]
    Preset(String),
}

/// Controller settings beyond Table I.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Table I (λ = 10 of the SMPPI reference is the MPPI exploration temperature).
    pub table: TableI,
    /// Steering-wheel angle bound [rad] (Defender: 0.52 rad road-wheel × ratio 17).
    pub steer_limit: f32,
    /// Desired-speed bounds [m/s].
    pub speed_range: [f32; 2],
    /// SMPPI's bounds on U̇ per second (steering wheel [rad/s], v_des [m/s²]), converted to its
    /// integration step; they bound the sampled rates as well as the nominal's. Steering: the
    /// actuator's 0.6 rad/s at the road wheels × ratio 17. v_des: 20 m/s², 3.2 σ of the
    /// sampled v_des rate (σ = √0.4 per iteration): a bound below σ (5 m/s² = 0.8 σ) clips
    /// most samples on one side whenever the nominal rate is not 0, and the clipped samples
    /// pull every update back toward a zero rate — the deployment could not accelerate (see
    /// ARCHITECTURE.md, "Smooth MPPI at speed").
    pub rate_limits: [f32; 2],
    /// Fraction of λ weighting MPPI's noise cross-term (see `mppi::GaussianConfig`).
    pub mppi_cross_term: f32,
    /// Fraction of λ weighting SMPPI's noise cross-term on the derivatives. It damps the
    /// nominal rates, which otherwise carry over from one iteration to the next: with 0.01 the
    /// v_des command swings and the vehicle leaves the track; with 1 (the information-theoretic
    /// value) the rates are damped so hard that it is slow again. 0.2 (measured,
    /// ARCHITECTURE.md).
    pub smppi_cross_term: f32,
    /// SMPPI's Δi in U = U_prev + U̇·Δi [s]. The paper writes Δi = Δt = 0.1 s; its SMPPI
    /// reference code integrates without it (1), which is what lets the paper's derivative
    /// variance move the samples: with 0.1 the controller cannot accelerate (see
    /// `mppi::SmoothConfig`).
    pub smppi_integration_step: f32,
    /// SMPPI temperature λ for deployment. λ = 10 collapses the weights under the per-step
    /// member sampling of eq. (4) with the pooled PENN (ESS 9 of 600, the steering chatters off
    /// the track); λ = 30 let it enter a sharp curve too fast; higher λ averages the speed
    /// term's signal away (λ = 100: 7.5–9.2 m/s mean). 45 (measured, ARCHITECTURE.md).
    pub smppi_temperature: f32,
    /// Which member propagates an SMPPI rollout sample: a fresh draw per step (the paper's
    /// eq. 4) or one per rollout.
    pub smppi_members: MemberChoice,
}

impl ControllerConfig {
    /// SMPPI's bounds on U̇ in its own integration step: the nominal actions change by at most
    /// `rate_limits · Δt` per control period.
    pub fn smppi_rate_bounds(&self) -> [f32; 2] {
        let k = self.table.dt / self.smppi_integration_step;
        [self.rate_limits[0] * k, self.rate_limits[1] * k]
    }
}

/// Q1: active exploration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExploreConfig {
    /// Iterations (episode + retraining). Paper: 300.
    pub iterations: usize,
    /// Episode length [s]. Paper: 30.
    pub episode_seconds: f64,
    /// Sampled sequences K.
    pub samples: usize,
    /// Target speed [m/s]. Paper: 50 km/h.
    pub target_speed: f32,
    /// The field.
    pub field: FieldConfig,
    /// Observation noise. Paper: 10 %.
    pub noise: NoiseModel,
    /// Iterations shown in the β–r coverage figure. Paper: 10, 30, 100, 300.
    pub coverage_iterations: Vec<usize>,
}

/// Q2: direct deployment on the race track.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeployConfig {
    /// Deploy every N-th saved model (1 = all).
    pub every: usize,
    /// Sampled sequences K.
    pub samples: usize,
    /// Target speed [m/s]. Paper: 45 km/h.
    pub target_speed: f32,
    /// The race track.
    pub track: TrackConfig,
    /// A trial fails if no lap is done within this multiple of lap length / target speed.
    pub time_limit_factor: f64,
    /// Iterations per bin of the per-bin figures. Paper: 50.
    pub bin_iterations: usize,
    /// Laps of the last Ours model's trajectory figure. Paper: 10.
    pub showcase_laps: usize,
    /// α₂, the weight of the Speed term against Track's 10000·0.9ᵗ·M. Paper: 1.
    pub speed_weight: f32,
}

/// Everything an `experiments` run uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Preset the values started from.
    pub preset: String,
    /// Seed of every random stream.
    pub seed: u64,
    /// Exploration methods to run (Ours, US, JDRX, RN).
    pub methods: Vec<Exploration>,
    /// Vehicle preset of `vehicle_sim`.
    pub vehicle: String,
    /// The PENN.
    pub penn: PennConfig,
    /// Training after every exploration episode.
    pub train: TrainConfig,
    /// The controllers.
    pub controller: ControllerConfig,
    /// Q1.
    pub explore: ExploreConfig,
    /// Q2.
    pub deploy: DeployConfig,
    /// The deployment-at-speed study (controller or model?).
    pub speed: SpeedConfig,
}

impl ExperimentConfig {
    /// The paper's numbers.
    pub fn paper() -> Self {
        ExperimentConfig {
            preset: "paper".into(),
            seed: 0,
            methods: Exploration::ALL.to_vec(),
            vehicle: "defender110".into(),
            penn: PennConfig::paper(),
            train: TrainConfig::default(),
            controller: ControllerConfig {
                table: TableI::default(),
                steer_limit: 0.52 * 17.0,
                speed_range: [0.0, 25.0],
                rate_limits: [10.2, 20.0],
                mppi_cross_term: 0.01,
                smppi_cross_term: 0.2,
                smppi_integration_step: 1.0,
                smppi_temperature: 45.0,
                smppi_members: MemberChoice::PerStep,
            },
            explore: ExploreConfig {
                iterations: 300,
                episode_seconds: 30.0,
                samples: 5000,
                target_speed: 50.0 / 3.6,
                // The paper does not give the field's size. A 1-s horizon sees 14 m ahead at
                // 50 km/h, but turning away from a wall takes R = v²/(μg) ≈ 28 m: M rising from
                // 0 to 1 over a 30 m band inside the boundary lets the vehicle turn back before
                // the episode ends at the boundary itself, leaving a 185 m square free.
                field: FieldConfig {
                    size: 250.0,
                    ramp: 30.0,
                    ..FieldConfig::default()
                },
                noise: NoiseModel::paper(),
                coverage_iterations: vec![10, 30, 100, 300],
            },
            deploy: DeployConfig {
                every: 1,
                samples: 5000,
                target_speed: 45.0 / 3.6,
                track: TrackConfig::race(0),
                time_limit_factor: 2.5,
                bin_iterations: 50,
                showcase_laps: 10,
                speed_weight: 1.0,
            },
            speed: SpeedConfig::paper(),
        }
    }

    /// Every code path at a reduced scale: 30 iterations, K = 800 (explore) / 600 (deploy),
    /// every 5th model deployed on the full track, 2 showcase laps (about 10 minutes on 2
    /// cores).
    pub fn quick() -> Self {
        let mut c = Self::paper();
        c.preset = "quick".into();
        c.explore.iterations = 30;
        c.explore.samples = 800;
        c.explore.coverage_iterations = vec![3, 10, 20, 30];
        c.deploy.samples = 600;
        c.deploy.every = 5;
        c.deploy.time_limit_factor = 2.0;
        c.deploy.bin_iterations = 10;
        c.deploy.showcase_laps = 2;
        c.speed.scripted.minutes = 15.0;
        c.speed.train_epochs = 50;
        c.speed.trials = 2;
        c.speed.ablation_trials = 1;
        c.speed.ablation_models = vec![ModelKind::Pooled];
        c
    }

    /// A preset by name.
    ///
    /// # Errors
    /// [`ConfigError::Preset`].
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        match name {
            "paper" => Ok(Self::paper()),
            "quick" => Ok(Self::quick()),
            other => Err(ConfigError::Preset(other.into())),
        }
    }

    /// The preset with a JSON object of overrides merged in (nested objects merge; other values
    /// replace), then validated.
    ///
    /// # Errors
    /// [`ConfigError::Schema`] for unknown fields or wrong types, [`ConfigError::Invalid`] for
    /// out-of-range values.
    pub fn resolve(preset: &str, overrides: Option<&Value>) -> Result<Self, ConfigError> {
        let base = Self::preset(preset)?;
        let mut v = serde_json::to_value(&base).expect("configs serialize");
        if let Some(o) = overrides {
            merge(&mut v, o);
        }
        let c: ExperimentConfig =
            serde_json::from_value(v).map_err(|e| ConfigError::Schema(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// This configuration with a JSON object of overrides merged in, validated.
    ///
    /// # Errors
    /// As [`ExperimentConfig::resolve`].
    pub fn with_overrides(&self, overrides: &Value) -> Result<Self, ConfigError> {
        let mut v = serde_json::to_value(self).expect("configs serialize");
        merge(&mut v, overrides);
        let c: ExperimentConfig =
            serde_json::from_value(v).map_err(|e| ConfigError::Schema(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every value, naming the first bad one.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`].
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &str, problem: &str| {
            Err(ConfigError::Invalid {
                field: field.into(),
                problem: problem.into(),
            })
        };
        if self.methods.is_empty() {
            return bad("methods", "needs at least one method");
        }
        self.penn.validate().map_err(|e| ConfigError::Invalid {
            field: "penn".into(),
            problem: e.to_string(),
        })?;
        self.train.validate().map_err(|e| ConfigError::Invalid {
            field: "train".into(),
            problem: e.to_string(),
        })?;
        if self.penn.state_dim != 3 || self.penn.action_dim != 2 || self.penn.map_encoder.is_some() {
            return bad(
                "penn",
                "exploration and deployment need the paper's (vx, vy, r) / (δ, v_des) model without a map encoder",
            );
        }
        if (self.penn.dt - self.controller.table.dt as f64).abs() > 1e-6 {
            return bad("penn.dt", "must equal controller.table.dt (the control period)");
        }
        vehicle_sim::VehicleParams::preset(&self.vehicle).map_err(|e| ConfigError::Invalid {
            field: "vehicle".into(),
            problem: e.to_string(),
        })?;
        let t = &self.controller.table;
        if t.num_samples == 0 || t.mppi_horizon == 0 || t.smppi_horizon == 0 {
            return bad("controller.table", "samples and horizons must be positive");
        }
        if !positive(t.temperature as f64) {
            return bad("controller.table.temperature", "must be positive");
        }
        if t.mppi_variance
            .iter()
            .chain(&t.smppi_variance)
            .any(|&v| !positive(v as f64))
        {
            return bad("controller.table", "sampling variances must be positive");
        }
        if !positive(t.dt as f64) || ((t.dt as f64 / 0.01).round() - t.dt as f64 / 0.01).abs() > 1e-6 {
            return bad(
                "controller.table.dt",
                "must be a positive multiple of the 10 ms speed-loop period",
            );
        }
        let c = &self.controller;
        if !positive(c.steer_limit as f64) {
            return bad("controller.steer_limit", "must be positive");
        }
        if !(c.speed_range[0] >= 0.0 && c.speed_range[1] > c.speed_range[0]) {
            return bad("controller.speed_range", "needs 0 ≤ min < max");
        }
        if c.rate_limits.iter().any(|&r| !positive(r as f64)) {
            return bad("controller.rate_limits", "must be positive");
        }
        if !positive(c.smppi_integration_step as f64) {
            return bad("controller.smppi_integration_step", "must be positive");
        }
        if !positive(c.smppi_temperature as f64) {
            return bad("controller.smppi_temperature", "must be positive");
        }
        if !at_least(c.mppi_cross_term as f64, 0.0) || !at_least(c.smppi_cross_term as f64, 0.0) {
            return bad("controller.mppi_cross_term", "cross-term fractions must be ≥ 0");
        }
        let e = &self.explore;
        if e.iterations == 0 {
            return bad("explore.iterations", "must be at least 1");
        }
        if !at_least(e.episode_seconds, 1.0) {
            return bad("explore.episode_seconds", "must be at least 1 s");
        }
        if e.samples == 0 {
            return bad("explore.samples", "must be at least 1");
        }
        if !positive(e.target_speed as f64) {
            return bad("explore.target_speed", "must be positive");
        }
        if !(e.field.size > 10.0
            && positive(e.field.map_cell)
            && positive(e.field.mu)
            && at_least(e.field.ramp, 0.0))
        {
            return bad(
                "explore.field",
                "needs size > 10 m, a positive map cell and friction",
            );
        }
        if e.coverage_iterations.contains(&0) {
            return bad("explore.coverage_iterations", "iterations are counted from 1");
        }
        let d = &self.deploy;
        if d.every == 0 || d.samples == 0 || d.bin_iterations == 0 {
            return bad("deploy", "every, samples and bin_iterations must be positive");
        }
        if !positive(d.target_speed as f64) {
            return bad("deploy.target_speed", "must be positive");
        }
        if !at_least(d.speed_weight as f64, 0.0) {
            return bad("deploy.speed_weight", "must be ≥ 0");
        }
        let sp = &self.speed;
        if sp.train_epochs == 0 || sp.trials == 0 {
            return bad("speed", "train_epochs and trials must be positive");
        }
        if !positive(sp.scripted.minutes) || !at_least(sp.scripted.episode_seconds, 1.0) {
            return bad(
                "speed.scripted",
                "needs positive minutes and episodes of at least 1 s",
            );
        }
        let ranges = [sp.scripted.top_speed, sp.scripted.grip_factor, sp.scripted.weave];
        if ranges.iter().any(|r| !(r[0] >= 0.0 && r[1] >= r[0]))
            || !(0.0..=1.0).contains(&sp.scripted.clockwise)
        {
            return bad(
                "speed.scripted",
                "ranges need 0 ≤ low ≤ high and clockwise a fraction in [0, 1]",
            );
        }
        if !(positive(sp.scripted.braking)
            && at_least(sp.scripted.steer_noise, 0.0)
            && at_least(sp.scripted.speed_noise, 0.0))
        {
            return bad(
                "speed.scripted",
                "needs a positive braking deceleration and noise levels ≥ 0",
            );
        }
        if !at_least(d.track.ramp, 0.0) {
            return bad("deploy.track.ramp", "must be ≥ 0");
        }
        if !at_least(d.time_limit_factor, 1.0) {
            return bad("deploy.time_limit_factor", "must be at least 1");
        }
        if !(d.track.width > 2.0 * d.track.margin && positive(d.track.scale)) {
            return bad("deploy.track", "needs width > 2·margin and a positive scale");
        }
        Ok(())
    }

    /// FNV-1a hash of the canonical JSON: identifies the configuration of a results folder.
    pub fn hash(&self) -> String {
        let s = serde_json::to_string(self).expect("configs serialize");
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in s.bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x100_0000_01b3);
        }
        format!("{h:016x}")
    }
}

/// `x > 0`, false for NaN.
fn positive(x: f64) -> bool {
    x > 0.0
}

/// `x ≥ lo`, false for NaN.
fn at_least(x: f64, lo: f64) -> bool {
    x >= lo
}

/// Deep merge of `patch` into `base`.
fn merge(base: &mut Value, patch: &Value) {
    match (base, patch) {
        (Value::Object(b), Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, p) => *b = p.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_hash_stably() {
        for p in ["quick", "paper"] {
            let c = ExperimentConfig::resolve(p, None).unwrap();
            assert_eq!(c.hash(), ExperimentConfig::resolve(p, None).unwrap().hash());
        }
        assert_ne!(ExperimentConfig::quick().hash(), ExperimentConfig::paper().hash());
    }

    #[test]
    fn overrides_merge_and_bad_values_are_named() {
        let o = serde_json::json!({"explore": {"iterations": 3}, "seed": 9});
        let c = ExperimentConfig::resolve("quick", Some(&o)).unwrap();
        assert_eq!((c.explore.iterations, c.seed, c.explore.samples), (3, 9, 800));
        let o = serde_json::json!({"explore": {"iterations": 0}});
        let e = ExperimentConfig::resolve("quick", Some(&o))
            .unwrap_err()
            .to_string();
        assert!(e.contains("explore.iterations"), "{e}");
        let o = serde_json::json!({"explore": {"iteratoins": 3}});
        let e = ExperimentConfig::resolve("quick", Some(&o))
            .unwrap_err()
            .to_string();
        assert!(e.contains("iteratoins"), "{e}");
        assert!(ExperimentConfig::resolve("fast", None).is_err());
    }
}
