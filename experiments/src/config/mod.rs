//! The experiment configuration: presets (`paper`, `quick`), JSON overrides, validation, and
//! the hash that identifies a results folder's configuration.
//!
//! Every number an experiment uses is here, resolved and written to `config.json` before any
//! work starts.

pub mod ablate;
pub mod ranges;
pub mod safe;
pub mod scripted;
pub mod speed;
mod validate;
pub mod wheeled;
pub mod work;

pub use ablate::{AblateConfig, DrivingStyle};
use mppi::MemberChoice;
use mppi::strategy::{Exploration, TableI};
use penn::{PennConfig, TrainConfig};
pub use safe::{GateConfig, SafeConfig, SafeMethod};
pub use scripted::ScriptedConfig;
use serde::{Deserialize, Serialize};
use serde_json::Value;
pub use speed::{ModelKind, SpeedConfig};
pub(crate) use validate::{non_negative, positive};
use vehicle_sim::NoiseModel;
use vehicle_sim::world::{FieldConfig, TrackConfig};
pub use wheeled::{Domain, WheeledConfig};

/// A configuration problem, named by its field.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A value is invalid.
    #[error("invalid config value `{field}`: {problem}")]
    Invalid {
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A value lies outside its documented range ([`ranges::RANGES`]).
    #[error("invalid config value `{field}` = {value}: must be in {range} ({why})")]
    OutOfRange {
        /// The key as the user writes it.
        field: String,
        /// The value, as written.
        value: String,
        /// The range.
        range: String,
        /// Unit and why.
        why: &'static str,
    },
    /// The overrides do not fit the schema (unknown field, wrong type).
    #[error("config overrides do not fit the schema: {0}")]
    Schema(String),
    /// Unknown preset.
    #[error("unknown preset `{0}` (use `quick`, `study` or `paper`)")]
    Preset(String),
}

impl ConfigError {
    /// `Err(Invalid)` for `field`, the validators' early return.
    pub(crate) fn invalid<T>(field: &str, problem: &str) -> Result<T, ConfigError> {
        Err(ConfigError::Invalid {
            field: field.into(),
            problem: problem.into(),
        })
    }
}

/// Characters of user input an error message repeats at most.
pub const ECHO_LIMIT: usize = 120;

/// `s` as an error message repeats it: whole up to [`ECHO_LIMIT`] characters, else its first
/// [`ECHO_LIMIT`] and "… (N bytes)".
pub fn clip_echo(s: &str) -> String {
    match s.char_indices().nth(ECHO_LIMIT) {
        None => s.to_string(),
        Some((at, _)) => format!("{}… ({} bytes)", &s[..at], s.len()),
    }
}

/// A message with every backtick-quoted part (serde's and ours: the user's key or value) cut by
/// [`clip_echo`], and the whole cut to 4 × [`ECHO_LIMIT`] characters.
pub fn clip_quoted(message: &str) -> String {
    let parts: Vec<&str> = message.split('`').collect();
    let joined = parts
        .iter()
        .enumerate()
        .map(|(i, p)| if i % 2 == 1 { clip_echo(p) } else { p.to_string() })
        .collect::<Vec<_>>()
        .join("`");
    match joined.char_indices().nth(4 * ECHO_LIMIT) {
        None => joined,
        Some((at, _)) => format!("{}… ({} bytes)", &joined[..at], joined.len()),
    }
}

/// Controller settings beyond Table I.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Table I (λ = 10 of the SMPPI reference is the MPPI exploration temperature).
    pub table: TableI,
    /// Desired-speed bounds [m/s].
    pub speed_range: [f32; 2],
    /// SMPPI's bound on the v_des rate [m/s²], converted to its integration step; it bounds
    /// the sampled rates as well as the nominal's. 20 m/s², 3.2 σ of the sampled v_des rate
    /// (σ = √0.4 per iteration): a bound below σ (5 m/s² = 0.8 σ) clips most samples on one
    /// side whenever the nominal rate is not 0, and the clipped samples pull every update back
    /// toward a zero rate — the deployment could not accelerate (see ARCHITECTURE.md, "Smooth
    /// MPPI at speed"). The steering bounds are the vehicle's own ([`ActionLimits`]).
    pub speed_rate_limit: f32,
    /// SMPPI's own bound on the steering rate [rad/s of steering wheel]: 20 rad/s, the first
    /// author's deployment node's 2.0 rad per 0.1 s (`d_steer_max` in `mppi_deploy.py` of
    /// tkkim-robot/safe_control). The bound used is the smaller of this and the vehicle's
    /// actuator rate ([`ActionLimits`]): the Defender's actuator (10.2 rad/s) is the slower,
    /// the robot's servo (194 rad/s) the faster.
    pub steer_rate_limit: f32,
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

/// The controllers' action space for one vehicle: the action is (δ, v_des), δ the angle of the
/// vehicle's steering wheel, which its actuator receives as δ / ratio at the road wheels
/// (`vehicle_sim::Steering`). The steering bounds come from the actuator, in those units: lock
/// `max_angle · ratio`; rate `max_rate · ratio`, capped by SMPPI's own bound
/// `controller.steer_rate_limit` (20 rad/s). For the Defender 0.52 rad × 17 = 8.84 rad and
/// min(0.6 rad/s × 17, 20) = 10.2 rad/s; for the 1:5 robot, whose virtual steering wheel has the
/// Defender's range (ratio 24.1), 0.3665 rad × 24.1 = 8.84 rad and min(its servo's 8.055 rad/s
/// × 24.1 = 194 rad/s, 20) = 20 rad/s. Measured on the scaled track over the fitted bicycle
/// (3 laps per domain): with the Defender's 10.2 rad/s the robot left the track in the first
/// sharp curve in both domains; with the servo's 194 rad/s the nominal steering swung from lock to
/// lock within a few iterations and it left after 2 and 1 laps; with 19–49 rad/s it drove 3 of 3
/// in both. The ratio is the one mapping between the two vehicles: Table I's sampling variances,
/// given in the Defender's steering-wheel radians, mean the same share of lock on both, and the
/// same code builds both vehicles' controllers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionLimits {
    /// Steering-wheel angle bound [rad].
    pub steer: f32,
    /// Steering-wheel rate bound of SMPPI [rad/s].
    pub steer_rate: f32,
    /// Desired-speed bounds [m/s].
    pub speed: [f32; 2],
    /// v_des rate bound of SMPPI [m/s²].
    pub speed_rate: f32,
}

impl ActionLimits {
    /// The limits of `vehicle` under the controller settings `c`.
    pub fn new(vehicle: &vehicle_sim::VehicleParams, c: &ControllerConfig) -> Self {
        let s = &vehicle.steering;
        ActionLimits {
            steer: (s.max_angle * s.ratio) as f32,
            steer_rate: ((s.max_rate * s.ratio) as f32).min(c.steer_rate_limit),
            speed: c.speed_range,
            speed_rate: c.speed_rate_limit,
        }
    }

    /// SMPPI's bounds on U̇ in its own integration step (`table.dt / smppi_integration_step` of
    /// the per-second bounds): the nominal actions change by at most the per-second bound · Δt
    /// per control period.
    pub fn smppi_rate_bounds(&self, c: &ControllerConfig) -> [f32; 2] {
        let k = c.table.dt / c.smppi_integration_step;
        [self.steer_rate * k, self.speed_rate * k]
    }
}

impl ExperimentConfig {
    /// The action limits of the configuration's vehicle.
    ///
    /// # Panics
    /// On an unknown vehicle preset, which [`ExperimentConfig::validate`] refuses.
    pub fn action_limits(&self) -> ActionLimits {
        let v = vehicle_sim::VehicleParams::preset(&self.vehicle).expect("validated vehicle preset");
        ActionLimits::new(&v, &self.controller)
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
    /// Observation noise on (v_x, v_y, r) of every experiment. Paper: 10 %, read as the first
    /// author's code does: additive σ = (0.6 m/s, 0.3 m/s, 0.06 rad/s) ([`NoiseModel::paper`];
    /// `{"kind": "proportional", "fraction": 0.1, "floor": 0.01}` is 10 % of each value).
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
    /// Consecutive laps the last model of every method and seed drives (its one-lap trial is
    /// the first of them); Fig. direct_inference (a) draws the first seed's Ours laps. Paper: 10
    /// ("our method at 300 iterations for driving 10 laps").
    pub last_model_laps: usize,
    /// α₂, the weight of the Speed term against Track's 10000·0.9ᵗ·M. Paper: 1.
    pub speed_weight: f32,
}

/// Everything an `experiments` run uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Preset the values started from.
    pub preset: String,
    /// Seeds of the exploration and deployment cells (Q1, Q2): each seed explores with every
    /// method and deploys its models. The first seed is also every single-run phase's (the
    /// speed study, Q3, Q4, the appendix). A config file's `"seed": S` means `[S]`.
    #[serde(alias = "seed", deserialize_with = "one_or_many")]
    pub seeds: Vec<u64>,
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
    /// Q3, uncertainty-aware deployment off-road.
    pub safe: SafeConfig,
    /// Q4, the 1:5 wheeled robot.
    pub wheeled: WheeledConfig,
    /// The appendix's ablations of the learned dynamics.
    pub ablate: AblateConfig,
}

/// A seed list, or one seed (`"seed": 3` of older config files).
fn one_or_many<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<u64>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Seeds {
        One(u64),
        Many(Vec<u64>),
    }
    Ok(match Seeds::deserialize(d)? {
        Seeds::One(s) => vec![s],
        Seeds::Many(v) => v,
    })
}

impl ExperimentConfig {
    /// The first seed: the seed of every single-run phase.
    pub fn seed(&self) -> u64 {
        self.seeds[0]
    }

    /// The exploration cells, in order: every method for the first seed, then for the next.
    pub fn explore_cells(&self) -> Vec<(u64, Exploration)> {
        self.seeds
            .iter()
            .flat_map(|&s| self.methods.iter().map(move |&m| (s, m)))
            .collect()
    }

    /// The paper's numbers.
    pub fn paper() -> Self {
        ExperimentConfig {
            preset: "paper".into(),
            seeds: vec![0],
            methods: Exploration::ALL.to_vec(),
            vehicle: "defender110".into(),
            penn: PennConfig::paper(),
            train: TrainConfig::default(),
            controller: ControllerConfig {
                table: TableI::default(),
                speed_range: [0.0, 25.0],
                speed_rate_limit: 20.0,
                steer_rate_limit: 20.0,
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
                last_model_laps: 10,
                speed_weight: 1.0,
            },
            speed: SpeedConfig::paper(),
            safe: SafeConfig::paper(),
            wheeled: WheeledConfig::paper(),
            ablate: AblateConfig::paper(),
        }
    }

    /// Every code path at a reduced scale: 20 iterations, K = 800 (explore) / 600 (deploy),
    /// every 4th model deployed on the full track, the last models driving 2 laps, the speed study on 15
    /// minutes of scripted driving with one lap per setting, Q3 with K = 300 and 3 trials per
    /// method along the five-scenario route after 2 trials per gate, Q4 with 10 iterations per
    /// domain and 3 laps of its oracle and last model.
    ///
    /// Sized to stay within 30 minutes of `all` on 2 cores: on a 2-core Zen 3 (AVX2), alone on
    /// the machine, it took 15 min 27 s (`docs/reference-run/quick/`), Q3 225 s of it (its
    /// gates and the route's five scenarios), deploy 130 s (the last models' 2 laps add one lap
    /// each: their trial is the first lap) and Q4 151 s; earlier builds took 16 min 12 s and
    /// 25 min 41 s, and 29 min 01 s beside a compiler. Q3's K is 300 so
    /// that the route fits: a trial with an uncertainty term costs ≈ 45 s at K = 300, ≈ 55 s at
    /// K = 400.
    ///
    /// The previous sizes (30 iterations, every 5th model, 2 laps per speed setting, 15 Q4
    /// iterations) took 71 min there before the AVX2 kernels and the one-member deployment
    /// rollouts, and an estimated 27–28 min after them (scaled from this run's phases): too close
    /// to the limit.
    pub fn quick() -> Self {
        let mut c = Self::paper();
        c.preset = "quick".into();
        c.explore.iterations = 20;
        c.explore.samples = 800;
        c.explore.coverage_iterations = vec![3, 10, 15, 20];
        c.deploy.samples = 600;
        c.deploy.every = 4;
        c.deploy.time_limit_factor = 2.0;
        c.deploy.bin_iterations = 10;
        c.deploy.last_model_laps = 2;
        c.speed.scripted.minutes = 15.0;
        c.speed.train_epochs = 50;
        c.speed.trials = 1;
        c.speed.ablation_trials = 1;
        c.speed.ablation_models = vec![ModelKind::Pooled];
        // Q3 on the full route, K = 300, 3 trials per method, 2 per gate.
        c.safe.samples = 300;
        c.safe.trials = 3;
        c.safe.gates.trials = 2;
        c.safe.train_epochs = 20;
        // Q4: 10 iterations per domain, three laps of the last model and of the oracle.
        c.wheeled.iterations = 10;
        c.wheeled.showcase_laps = 3;
        c.ablate = AblateConfig::quick();
        c
    }

    /// The scale at which each claim can be decided: `quick`'s per-cell sizes (K = 800 / 600,
    /// 30 s episodes, the full race track) with the paper's shape of Q1/Q2 at a third of its
    /// length — three seeds of 100 exploration iterations per method (the paper's US "after 100
    /// iterations" and its 10/30/100 coverage panels), every 5th model deployed (20 per cell,
    /// 60 trials per method; bins of 20 iterations, the paper's 50 of 300) and every last
    /// model's 10 laps (Fig. direct_inference (a)); Q3 with 10 trials per method after 5 per
    /// gate; Q4 with 21 iterations per domain and 10 laps of the last model and the oracle; the
    /// appendix at `quick`'s scale.
    ///
    /// Sizing, from the phases of a `quick` run on a 2-core Zen 3 (AVX2; 29 min 01 s, this
    /// session's run of the same code): an exploration iteration at K = 800 costs 3.7 s of
    /// rollouts (295 s for 4 methods × 20 iterations; training is ≈ 8 % there) plus its training,
    /// which grows with the data (10 epochs over ≈ 300 transitions per iteration so far, 10 µs
    /// per sample-epoch): 12 cells × 100 iterations ≈ 74 min of rollouts + 30 min of training
    /// ≈ 1 h 45 min. A deployment lap costs ≈ 10 s (247 s for 20 trials and 4 extra laps):
    /// 240 trials + 12 × 9 further laps ≈ 58 min. Q3 ≈ 30 min (a trial with an uncertainty term
    /// ≈ 45 s at K = 300), Q4 ≈ 23 min (`docs/reference-run/q4-study/`), the speed study, the
    /// yardstick (1200 models) and the appendix ≈ 10 min. In all ≈ 3 h 45 min on 2 cores.
    /// Measured (`docs/reference-run/study/`, a build after the speed work of the same machine
    /// kind): 1 h 51 min — explore 57 min, deploy 32 min, Q3 11 min, Q4 6 min, the speed study
    /// 4.5 min, the rest under a minute.
    ///
    /// The power this buys (REPORT "Power of the rate claims", `analysis::stats::
    /// detectable_difference`): 60 trials per method detect a lap-rate difference of +0.24 over
    /// a rate of 0.3 (+0.19 over 0.1, +0.11 over none) with the one-sided Fisher test at p < 0.05
    /// and 80 % power, where the earlier 45 needed +0.28; US's early models (≤ 33: 6 per seed,
    /// 18 trials) against its late ones (42) need +0.38 over 0.3.
    pub fn study() -> Self {
        let mut c = Self::quick();
        c.preset = "study".into();
        c.seeds = vec![0, 1, 2];
        c.explore.iterations = 100;
        c.explore.coverage_iterations = vec![10, 30, 60, 100];
        c.deploy.every = 5;
        c.deploy.bin_iterations = 20;
        c.deploy.last_model_laps = 10;
        c.safe.trials = 10;
        c.safe.gates.trials = 5;
        c.wheeled.iterations = 21;
        c.wheeled.showcase_laps = 10;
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
            "study" => Ok(Self::study()),
            other => Err(ConfigError::Preset(clip_echo(other))),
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
            merge(&mut v, &seeds_key(o));
        }
        let c: ExperimentConfig =
            serde_json::from_value(v).map_err(|e| ConfigError::Schema(clip_quoted(&e.to_string())))?;
        c.validate()?;
        Ok(c)
    }

    /// This configuration with a JSON object of overrides merged in, validated.
    ///
    /// # Errors
    /// As [`ExperimentConfig::resolve`].
    pub fn with_overrides(&self, overrides: &Value) -> Result<Self, ConfigError> {
        let mut v = serde_json::to_value(self).expect("configs serialize");
        merge(&mut v, &seeds_key(overrides));
        let c: ExperimentConfig =
            serde_json::from_value(v).map_err(|e| ConfigError::Schema(clip_quoted(&e.to_string())))?;
        c.validate()?;
        Ok(c)
    }

    /// FNV-1a hash of the canonical JSON: identifies the configuration of a results folder.
    pub fn hash(&self) -> String {
        let s = serde_json::to_string(self).expect("configs serialize");
        format!("{:016x}", penn::persist::fnv1a(s.as_bytes()))
    }
}

/// Overrides with an older file's `"seed": S` renamed to the `"seeds"` it means.
fn seeds_key(overrides: &Value) -> Value {
    let mut o = overrides.clone();
    if let Some(m) = o.as_object_mut()
        && let Some(s) = m.remove("seed")
    {
        m.insert("seeds".into(), s);
    }
    o
}

/// Deep merge of `patch` into `base`.
fn merge(base: &mut Value, patch: &Value) {
    match (base, patch) {
        // A tagged choice (`"kind"`, e.g. the noise model) switched to another kind is replaced
        // whole: the old kind's fields do not belong to the new one.
        (Value::Object(b), Value::Object(p))
            if p.get("kind")
                .is_some_and(|k| b.get("kind").is_some_and(|o| o != k)) =>
        {
            *b = p.clone();
        }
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
    use super::validate::GIB;
    use super::*;

    #[test]
    fn presets_validate_and_hash_stably() {
        for p in ["quick", "study", "paper"] {
            let c = ExperimentConfig::resolve(p, None).unwrap();
            assert_eq!(c.hash(), ExperimentConfig::resolve(p, None).unwrap().hash());
        }
        assert_ne!(ExperimentConfig::quick().hash(), ExperimentConfig::paper().hash());
    }

    /// `study` derives from `quick`: retuning `quick` must not change the configuration of the
    /// committed reference run (it would no longer be what `all --preset study` produces).
    #[test]
    fn study_is_the_committed_reference_runs_configuration() {
        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../docs/reference-run/study/config.json"
        );
        let committed: Value = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
        // Through text, as the file was written (an f32 reads back as its shortest decimal).
        let text = serde_json::to_string(&ExperimentConfig::study()).unwrap();
        let study: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(study, committed);
    }

    #[test]
    fn overrides_merge_and_bad_values_are_named() {
        let o = serde_json::json!({"explore": {"iterations": 3}, "seed": 9});
        let c = ExperimentConfig::resolve("quick", Some(&o)).unwrap();
        assert_eq!(
            (c.explore.iterations, c.seeds.clone(), c.explore.samples),
            (3, vec![9], 800)
        );
        let o = serde_json::json!({"seeds": [4, 2]});
        let c = ExperimentConfig::resolve("quick", Some(&o)).unwrap();
        assert_eq!((c.seed(), c.explore_cells().len()), (4, 8));
        assert!(problem(serde_json::json!({"seeds": []})).contains("seeds"));
        assert!(problem(serde_json::json!({"seeds": [1, 1]})).contains("seeds"));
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

    fn problem(overrides: serde_json::Value) -> String {
        match ExperimentConfig::resolve("quick", Some(&overrides)) {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn control_periods_are_compared_in_whole_milliseconds() {
        for dt in [0.01, 0.1, 0.3, 0.45, 0.6] {
            let o = serde_json::json!({"controller": {"table": {"dt": dt}}, "penn": {"dt": dt}});
            assert_eq!(problem(o), "", "dt {dt}");
        }
        for dt in [1e-9, 0.015] {
            let o = serde_json::json!({"controller": {"table": {"dt": dt}}, "penn": {"dt": dt}});
            assert!(problem(o).contains("controller.table.dt"), "dt {dt}");
        }
        // The PENN's own check names its field first.
        for dt in [0.0, -0.1] {
            let o = serde_json::json!({"controller": {"table": {"dt": dt}}, "penn": {"dt": dt}});
            assert!(problem(o).contains("dt"), "dt {dt}");
        }
    }

    #[test]
    fn infinite_negative_and_zero_values_are_named() {
        // 1e39 overflows f32 to ∞ when read.
        let cases = [
            (
                serde_json::json!({"explore": {"target_speed": 1e39}}),
                "explore.target_speed",
            ),
            (
                serde_json::json!({"deploy": {"time_limit_factor": 1e308, "speed_weight": 1e39}}),
                "deploy.speed_weight",
            ),
            (
                serde_json::json!({"explore": {"noise": {"std": [0.6, -0.3, 0.06]}}}),
                "explore.noise",
            ),
            (
                serde_json::json!({"explore": {"noise": {"kind": "proportional", "fraction": 1e30, "floor": 0.0}}}),
                "explore.noise",
            ),
            (
                serde_json::json!({"explore": {"field": {"margin": -1.0}}}),
                "explore.field.margin",
            ),
            (
                serde_json::json!({"deploy": {"track": {"margin": -1.0}}}),
                "deploy.track.margin",
            ),
            (
                serde_json::json!({"controller": {"table": {"smoothing": [-0.4, 0.1]}}}),
                "controller.table.smoothing",
            ),
            (
                serde_json::json!({"explore": {"field": {"mu": 0.0}}}),
                "explore.field.mu",
            ),
            (
                serde_json::json!({"deploy": {"track": {"mu": 0.0}}}),
                "deploy.track.mu",
            ),
            (
                serde_json::json!({"deploy": {"track": {"target_length": -5.0}}}),
                "deploy.track.target_length",
            ),
            (
                serde_json::json!({"deploy": {"track": {"jitter": -5.0}}}),
                "deploy.track.jitter",
            ),
            (
                serde_json::json!({"controller": {"smppi_cross_term": -1.0}}),
                "controller.smppi_cross_term",
            ),
        ];
        for (o, field) in cases {
            let e = problem(o.clone());
            assert!(e.contains(field), "{o}: {e}");
        }
    }

    #[test]
    fn sizes_beyond_the_machine_are_refused_by_the_memory_estimate() {
        // Each value within its range, the run beyond the machine.
        let cases = [
            serde_json::json!({"explore": {"samples": 100_000}, "penn": {"members": 64, "hidden": [4096, 4096, 4096, 4096]}}),
            serde_json::json!({"explore": {"field": {"size": 10_000.0, "map_cell": 0.01}}}),
            serde_json::json!({"deploy": {"track": {"scale": 10.0, "map_cell": 0.01}}}),
        ];
        for o in cases {
            let e = problem(o.clone());
            assert!(e.contains("GiB"), "{o}: {e}");
        }
        // The refusal names a key that was written.
        let e = problem(serde_json::json!({"explore": {"field": {"size": 10_000.0, "map_cell": 0.01}}}));
        assert!(e.contains("`explore.field.map_cell`"), "{e}");
        // Beyond its range, a value is refused by its own key before any estimate.
        let e = problem(serde_json::json!({"explore": {"samples": 1_000_000_000_000u64}}));
        assert!(
            e.contains("`explore.samples` = 1e12: must be in [1, 100000]"),
            "{e}"
        );
        // The presets fit.
        let paper = ExperimentConfig::paper();
        let line = paper.deploy.track.centreline().unwrap();
        assert!(paper.memory_estimate(&line).0 < 2.0 * GIB);
    }

    #[test]
    fn long_user_input_is_echoed_cut_and_an_unknown_preset_is_refused() {
        let long = "v".repeat(10_000_000);
        for o in [
            serde_json::json!({ "vehicle": long }),
            serde_json::json!({ "explore": { long.clone(): 1 } }),
        ] {
            let e = problem(o);
            assert!(e.len() < 700, "{} bytes: {}", e.len(), &e[..200]);
            assert!(e.contains("… (10000000 bytes)"), "{e}");
        }
        let e = problem(serde_json::json!({ "preset": long }));
        assert!(
            e.contains("`preset`") && e.contains("(10000000 bytes)") && e.len() < 400,
            "{e}"
        );
        let e = ExperimentConfig::resolve(&long, None).unwrap_err().to_string();
        assert!(e.len() < 300, "{e}");
        // Short input is echoed whole.
        assert_eq!(clip_echo("Ours"), "Ours");
        let e = problem(serde_json::json!({ "preset": "fast" }));
        assert!(e.contains("`fast` is not a preset"), "{e}");
    }

    #[test]
    fn unknown_keys_of_nested_settings_are_refused() {
        for o in [
            serde_json::json!({"controller": {"table": {"num_samples": 10}}}),
            serde_json::json!({"explore": {"noise": {"fractoin": 0.1}}}),
        ] {
            let e = problem(o.clone());
            assert!(e.contains("unknown field"), "{o}: {e}");
        }
    }

    #[test]
    fn the_noise_model_switches_kind_and_keeps_the_papers_by_default() {
        let quick = ExperimentConfig::resolve("quick", None).unwrap();
        assert_eq!(quick.explore.noise, NoiseModel::paper());
        let o = serde_json::json!({"explore": {"noise": {"kind": "proportional", "fraction": 0.1, "floor": 0.01}}});
        let c = ExperimentConfig::resolve("quick", Some(&o)).unwrap();
        assert_eq!(c.explore.noise, NoiseModel::ten_percent_of_value());
        // Within a kind, a field merges into the preset's.
        let o = serde_json::json!({"explore": {"noise": {"std": [0.3, 0.15, 0.03]}}});
        let c = ExperimentConfig::resolve("quick", Some(&o)).unwrap();
        assert_eq!(
            c.explore.noise,
            NoiseModel::Additive {
                std: [0.3, 0.15, 0.03]
            }
        );
    }

    #[test]
    fn a_history_of_one_step_is_valid() {
        assert_eq!(problem(serde_json::json!({"penn": {"history": 1}})), "");
    }
}
