//! Deployment at speed: is it the controller or the model? The deployment controller of Q2
//! (SMPPI, T = 35, Track + Speed + Stable) drives one lap of the race track with three rollout
//! models — (a) the analytic dynamic bicycle fitted to the vehicle ([`crate::drive::identify`]), (b) a
//! PENN trained on every exploration episode of the run pooled, (c) a PENN trained on scripted
//! high-speed driving on the race track ([`crate::drive::scripted`]) — and then with each suspect of
//! the controller changed one at a time ([`VARIANTS`]). If (a) cannot hold the target speed,
//! the controller or the cost is at fault; if (a) can and (b), (c) cannot, the model is.
//!
//! A second, open-loop check compares how each model's predicted speed follows a step of v_des
//! with what the simulator's PI loop does ([`lag_check`]).

pub mod report;

use crate::config::ExperimentConfig;
use crate::config::{ModelKind, ScriptedConfig};
use crate::drive::identify::{Identification, identify};
use crate::drive::scripted::scripted_runs;
use crate::drive::{Run, drive, seed_for, smooth_controller, trial_sim, vehicle};
use crate::phases::deploy::distance_along;
use crate::phases::{Invocation, Phase, Ran, Report};
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::Result;
use mppi::{DynamicBicycle, Dynamics, PennDynamics, Situated, UncertaintyKind};
use penn::{Penn, TrainConfig, TransitionDataset};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::sync::Arc;
use vehicle_sim::world::curves;
use vehicle_sim::{Action, Sim, SimConfig, World};

/// A rollout model, ready to be wrapped in the deployment controller.
pub enum Model {
    /// The fitted bicycle.
    Bicycle(DynamicBicycle),
    /// A PENN.
    Penn(Box<Penn>),
}

/// One lap attempt of the study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpeedTrial {
    /// The rollout model.
    pub model: ModelKind,
    /// The controller variant ([`VARIANTS`], [`BEFORE`]; `chosen` is the configuration as
    /// given).
    pub variant: String,
    /// Which lap of the cell (its seed).
    pub index: usize,
    /// Lap completed without leaving the track.
    pub completed: bool,
    /// Lap time [s].
    pub lap_time: Option<f64>,
    /// Fraction of the lap driven.
    pub progress: f64,
    /// Mean speed over the trial [m/s].
    pub mean_speed: f64,
    /// Lowest speed inside each sharp curve reached, in driving order [m/s].
    pub corner_min_speed: Vec<f64>,
    /// Largest |β| [rad].
    pub max_abs_sideslip: f64,
    /// Fraction of control steps with |β| > 0.3.
    pub sideslip_fraction: f64,
    /// Mean |Δδ| of the steering-wheel command per control step [rad].
    pub mean_steer_change: f64,
    /// Mean |Δv_des| per control step [m/s].
    pub mean_speed_change: f64,
    /// Mean effective sample size 1/Σw².
    pub mean_ess: f64,
    /// How it ended.
    pub ending: String,
    /// Along the lap, per control step: distance driven [m], speed [m/s], v_des [m/s],
    /// steering-wheel angle [rad], lateral offset from the centreline [m] (left positive).
    pub trace: Vec<[f32; 5]>,
}

/// One changed suspect of the controller, as overrides of the configuration.
pub struct Variant {
    /// Short name.
    pub name: &'static str,
    /// The suspect of the issue it tests.
    pub suspect: &'static str,
    /// Overrides merged into the configuration they change.
    pub patch: fn(&ExperimentConfig) -> Value,
}

/// The deployment settings before issue 10 (λ = 30, cross-term 0.01 λ, v_des rate bound
/// 5 m/s²): the model table drives every model with them too.
pub const BEFORE: Variant = Variant {
    name: "before",
    suspect: "the settings before the fix: λ = 30, cross-term 0.01, v_des rate bound 5 m/s²",
    patch: |c| {
        let r = c.controller.rate_limits;
        json!({"controller": {"smppi_temperature": 30.0, "smppi_cross_term": 0.01, "rate_limits": [r[0], 5.0]}})
    },
};

/// The ablation: each suspect changed alone, from the configuration as given.
pub const VARIANTS: &[Variant] = &[
    Variant {
        name: "lambda_10",
        suspect: "temperature λ = 10 (the reference's)",
        patch: |_| json!({"controller": {"smppi_temperature": 10.0}}),
    },
    Variant {
        name: "lambda_30",
        suspect: "temperature λ = 30 (before)",
        patch: |_| json!({"controller": {"smppi_temperature": 30.0}}),
    },
    Variant {
        name: "lambda_100",
        suspect: "temperature λ = 100",
        patch: |_| json!({"controller": {"smppi_temperature": 100.0}}),
    },
    Variant {
        name: "cross_0.01",
        suspect: "noise cross-term weight 0.01 λ (before)",
        patch: |_| json!({"controller": {"smppi_cross_term": 0.01}}),
    },
    Variant {
        name: "cross_1",
        suspect: "noise cross-term weight λ (the information-theoretic value)",
        patch: |_| json!({"controller": {"smppi_cross_term": 1.0}}),
    },
    Variant {
        name: "di_0.1",
        suspect: "SMPPI integration step Δi = 0.1 s (the paper's text)",
        patch: |_| json!({"controller": {"smppi_integration_step": 0.1}}),
    },
    Variant {
        name: "speed_rate_5",
        suspect: "v_des rate bound 5 m/s² (before)",
        patch: |c| {
            let r = c.controller.rate_limits;
            json!({"controller": {"rate_limits": [r[0], 5.0]}})
        },
    },
    Variant {
        name: "steer_rate_x4",
        suspect: "steering rate bound ×4",
        patch: |c| {
            let r = c.controller.rate_limits;
            json!({"controller": {"rate_limits": [4.0 * r[0], r[1]]}})
        },
    },
    Variant {
        name: "per_rollout",
        suspect: "one member per rollout (TS∞) instead of a fresh one per step (eq. 4)",
        patch: |_| json!({"controller": {"smppi_members": "PerRollout"}}),
    },
    Variant {
        name: "variance_x4",
        suspect: "sampling variance of U̇ ×4",
        patch: |c| {
            let v = c.controller.table.smppi_variance;
            json!({"controller": {"table": {"smppi_variance": [4.0 * v[0], 4.0 * v[1]]}}})
        },
    },
    Variant {
        name: "variance_div4",
        suspect: "sampling variance of U̇ ÷4",
        patch: |c| {
            let v = c.controller.table.smppi_variance;
            json!({"controller": {"table": {"smppi_variance": [0.25 * v[0], 0.25 * v[1]]}}})
        },
    },
    Variant {
        name: "k_x4",
        suspect: "K ×4",
        patch: |c| json!({"deploy": {"samples": 4 * c.deploy.samples}}),
    },
    Variant {
        name: "v_des_max_15",
        suspect: "v_des bound 15 m/s instead of 25",
        patch: |c| json!({"controller": {"speed_range": [c.controller.speed_range[0], 15.0]}}),
    },
    Variant {
        name: "speed_x3",
        suspect: "speed term α₂ ×3 against the track penalty 10000·0.9ᵗ·M",
        patch: |c| json!({"deploy": {"speed_weight": 3.0 * c.deploy.speed_weight}}),
    },
    Variant {
        name: "track_ramp",
        suspect: "M rises over a 1.5 m ramp inside the margin (not binary)",
        patch: |_| json!({"deploy": {"track": {"ramp": 1.5}}}),
    },
];

/// Where the study's files go.
fn path(store: &Store, name: &str) -> std::path::PathBuf {
    store.root.join("speed").join(name)
}

/// The identification of (a) (cached in `speed/bicycle.json`).
pub fn bicycle_model(cfg: &ExperimentConfig, store: &Store) -> Result<Identification> {
    let p = path(store, "bicycle.json");
    if let Some(id) = read_json(&p)? {
        return Ok(id);
    }
    let id = identify(&cfg.vehicle, cfg.deploy.track.mu, cfg.controller.table.dt as f64)?;
    write_json(&p, &id)?;
    Ok(id)
}

/// Trains a PENN on `data` for the study's epochs (seeded from the config).
fn train_model(cfg: &ExperimentConfig, data: &TransitionDataset, seed: u64) -> Result<Penn> {
    let mut model = Penn::new(cfg.penn.clone(), seed)?;
    let train = TrainConfig {
        epochs: cfg.speed.train_epochs,
        seed,
        ..cfg.train.clone()
    };
    penn::train(&mut model, data, &train, |_| {})?;
    Ok(model)
}

/// Model (b): every exploration episode of the run's methods (first seed) pooled (cached in
/// `speed/pooled.json`).
pub fn pooled_model(cfg: &ExperimentConfig, store: &Store) -> Result<Penn> {
    let p = path(store, "pooled.json");
    if p.exists() {
        return Ok(Penn::load(&p)?);
    }
    let mut data = TransitionDataset::new(&cfg.penn);
    for &m in &cfg.methods {
        for i in 1..=cfg.explore.iterations {
            if let Some(run) = read_json::<Run>(&store.run(cfg.seed(), m, i))? {
                data.push_episode(&cfg.penn, &run.episode())?;
            }
        }
    }
    anyhow::ensure!(
        !data.is_empty(),
        "no exploration episodes in {} (run explore first)",
        store.root.display()
    );
    let model = train_model(cfg, &data, seed_for(cfg.seed(), "pooled", 0, 0))?;
    write_bytes(&p, &model.to_json())?;
    Ok(model)
}

/// Model (c): scripted high-speed driving on the race track (cached in `speed/scripted.json`).
pub fn scripted_model(cfg: &ExperimentConfig, store: &Store, world: Arc<World>) -> Result<Penn> {
    let p = path(store, "scripted.json");
    if p.exists() {
        return Ok(Penn::load(&p)?);
    }
    let runs = scripted_runs(
        cfg,
        &cfg.speed.scripted,
        world,
        seed_for(cfg.seed(), "scripted", 0, 0),
    )?;
    let mut data = TransitionDataset::new(&cfg.penn);
    for run in &runs {
        data.push_episode(&cfg.penn, &run.episode())?;
    }
    let model = train_model(cfg, &data, seed_for(cfg.seed(), "scripted-train", 0, 0))?;
    write_bytes(&p, &model.to_json())?;
    Ok(model)
}

/// Drives the deployment controller over `dynamics` from the track's start for up to
/// `seconds` or `laps` laps.
///
/// # Errors
/// An invalid vehicle preset.
pub fn drive_track<D: Situated>(
    cfg: &ExperimentConfig,
    dynamics: D,
    world: Arc<World>,
    seed: u64,
    seconds: f64,
    laps: Option<usize>,
) -> Result<Run> {
    let mut controller = smooth_controller(cfg, dynamics, world.clone(), seed_for(seed, "mppi", 0, 0));
    let sim_seed = seed_for(seed, "sim", 0, 0);
    let mut sim = trial_sim(cfg, &vehicle(cfg)?, world, SimConfig::default(), sim_seed);
    Ok(drive(cfg, &mut sim, &mut controller, seconds, laps, None, 0))
}

/// Drives one lap (within the deployment's time limit) and returns it with the distance driven
/// at every step.
///
/// # Errors
/// An invalid vehicle preset.
pub fn lap<D: Situated>(
    cfg: &ExperimentConfig,
    dynamics: D,
    world: Arc<World>,
    seed: u64,
) -> Result<(Run, Vec<f64>)> {
    let line = world.centreline.as_ref().expect("a track");
    let seconds = cfg.deploy.time_limit_factor * line.length / cfg.deploy.target_speed as f64;
    let run = drive_track(cfg, dynamics, world.clone(), seed, seconds, Some(1))?;
    let along = distance_along(&world, &run.samples);
    Ok((run, along))
}

/// The metrics of a lap.
pub fn measure(world: &World, model: ModelKind, variant: &str, run: &Run, along: &[f64]) -> SpeedTrial {
    let line = world.centreline.as_ref().expect("a track");
    let n = run.samples.len().max(1) as f64;
    let speed = |s: &crate::drive::Sample| s.speed();
    let betas: Vec<f64> = run.samples.iter().map(|s| s.sideslip().abs()).collect();
    let corner_min_speed = curves(line, 1.0)
        .iter()
        .filter(|c| c.sharp)
        .filter_map(|c| {
            run.samples
                .iter()
                .zip(along)
                .filter(|(_, d)| **d >= c.start && **d <= c.end)
                .map(|(s, _)| speed(s))
                .reduce(f64::min)
        })
        .collect();
    let completed = !run.laps.is_empty();
    SpeedTrial {
        model,
        variant: variant.into(),
        index: 0,
        completed,
        lap_time: run.laps.first().copied(),
        progress: if completed {
            1.0
        } else {
            (along.last().copied().unwrap_or(0.0) / line.length).clamp(0.0, 1.0)
        },
        mean_speed: run.samples.iter().map(speed).sum::<f64>() / n,
        corner_min_speed,
        max_abs_sideslip: betas.iter().copied().fold(0.0, f64::max),
        sideslip_fraction: betas.iter().filter(|b| **b > 0.3).count() as f64 / n,
        mean_steer_change: run
            .samples
            .windows(2)
            .map(|w| (w[1].u[0] - w[0].u[0]).abs() as f64)
            .sum::<f64>()
            / (n - 1.0).max(1.0),
        mean_speed_change: run
            .samples
            .windows(2)
            .map(|w| (w[1].u[1] - w[0].u[1]).abs() as f64)
            .sum::<f64>()
            / (n - 1.0).max(1.0),
        mean_ess: run.samples.iter().map(|s| s.ess as f64).sum::<f64>() / n,
        ending: format!("{:?}", run.ending),
        trace: run
            .samples
            .iter()
            .zip(along)
            .map(|(s, d)| {
                let (_, off) = line.project(s.p[0] as f64, s.p[1] as f64);
                [*d as f32, speed(s) as f32, s.u[1], s.u[0], off as f32]
            })
            .collect(),
    }
}

/// Lap `index` of `model` under `cfg`, measured. Its seed depends on the model and the index,
/// not on the variant, so variants are compared on the same noise.
pub fn trial(
    cfg: &ExperimentConfig,
    kind: ModelKind,
    model: &Model,
    variant: &str,
    index: usize,
    world: Arc<World>,
) -> Result<SpeedTrial> {
    let seed = seed_for(cfg.seed(), "speed", kind as u64, index as u64);
    let (run, along) = match model {
        Model::Bicycle(b) => lap(cfg, b.clone(), world.clone(), seed)?,
        Model::Penn(p) => lap(
            cfg,
            PennDynamics::new(
                p,
                cfg.deploy.samples,
                UncertaintyKind::None,
                cfg.controller.smppi_members,
            )?,
            world.clone(),
            seed,
        )?,
    };
    let mut t = measure(&world, kind, variant, &run, &along);
    t.index = index;
    Ok(t)
}

/// The open-loop speed response of the simulator and of a model to a step of v_des.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LagCheck {
    /// Who: `simulator` or a model's label.
    pub who: String,
    /// Speed [m/s] every 0.1 s after the step, from the steady start speed.
    pub speed: Vec<f64>,
}

/// The step of [`lag_check`]: steady at 6 m/s, then v_des = 11 m/s for 3 s, straight ahead.
pub const LAG_STEP: (f32, f32, usize) = (6.0, 11.0, 30);

/// Open-loop: the simulator and each model follow the same v_des step from the same steady
/// history (models: the mean over 64 rollouts, members drawn as in deployment).
pub fn lag_check(cfg: &ExperimentConfig, models: &[(ModelKind, &Model)]) -> Result<Vec<LagCheck>> {
    let (v0, v1, steps) = LAG_STEP;
    let vehicle = crate::drive::vehicle(cfg)?;
    let world = Arc::new(cfg.deploy.track.build()?);
    let mut sim = Sim::new(
        vehicle,
        world,
        SimConfig::default(),
        vehicle_sim::NoiseModel::none(),
        0,
        v0 as f64,
    );
    let hold = |sim: &mut Sim, v: f32| {
        sim.run(
            Action::SteerSpeed {
                steer: 0.0,
                speed: v as f64,
            },
            cfg.controller.table.dt as f64,
        )
        .observation
        .true_state
    };
    for _ in 0..30 {
        hold(&mut sim, v0);
    }
    let x0 = sim.state().x.velocity.x as f32;
    let mut out = vec![LagCheck {
        who: "simulator".into(),
        speed: std::iter::once(x0 as f64)
            .chain((0..steps).map(|_| hold(&mut sim, v1)[0]))
            .collect(),
    }];
    let k = 64;
    let past: Vec<f32> = (0..cfg.penn.history - 1)
        .flat_map(|_| [x0, 0.0, 0.0, 0.0, v0])
        .collect();
    for (kind, model) in models {
        let actions: Vec<f32> = (0..k).flat_map(|_| [0.0, v1]).collect();
        let mut states = vec![0.0; k * mppi::costs::state::DIM];
        let mut unc = vec![0.0; k];
        let mut speed = vec![x0 as f64];
        let mut roll = |d: &mut dyn Dynamics| {
            d.begin(k, 1);
            for t in 0..steps {
                d.step(t, &actions, &mut states, &mut unc);
                let mean = states
                    .chunks_exact(mppi::costs::state::DIM)
                    .map(|s| s[mppi::costs::state::VX] as f64)
                    .sum::<f64>()
                    / k as f64;
                speed.push(mean);
            }
        };
        match model {
            Model::Bicycle(b) => {
                let mut b = b.clone();
                b.set_context(&past, [x0, 0.0, 0.0], [0.0; 3]);
                roll(&mut b);
            }
            Model::Penn(p) => {
                let mut d = PennDynamics::new(p, k, UncertaintyKind::None, cfg.controller.smppi_members)?;
                d.set_context(&past, [x0, 0.0, 0.0], [0.0; 3]);
                roll(&mut d);
            }
        }
        out.push(LagCheck {
            who: kind.label().into(),
            speed,
        });
    }
    Ok(out)
}

/// How far each model's open-loop prediction lands from where the vehicle went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HorizonCheck {
    /// The model's label.
    pub who: String,
    /// Mean position error after [`HORIZON_STEPS`] steps over the start points [m].
    pub position_error: f64,
    /// Mean speed error (predicted − true) at the end [m/s].
    pub speed_bias: f64,
    /// Start points used.
    pub starts: usize,
}

/// Steps of the open-loop check: the deployment horizon T = 35 (3.5 s).
pub const HORIZON_STEPS: usize = 35;

/// Open-loop: from every 25th step of held-out scripted driving (up to 2 minutes, not in
/// model c's data),
/// each model rolls the executed actions forward [`HORIZON_STEPS`] steps from the observed
/// history (64 rollouts, members drawn as in deployment; their mean is the prediction).
pub fn horizon_check(
    cfg: &ExperimentConfig,
    world: Arc<World>,
    models: &[(ModelKind, &Model)],
) -> Result<Vec<HorizonCheck>> {
    let sc = ScriptedConfig {
        minutes: cfg.speed.scripted.minutes.min(2.0),
        ..cfg.speed.scripted.clone()
    };
    let runs = scripted_runs(cfg, &sc, world, seed_for(cfg.seed(), "held-out", 0, 0))?;
    let h = cfg.penn.history;
    let k = 64;
    let dim = mppi::costs::state::DIM;
    let mut out = Vec::new();
    for (kind, model) in models {
        let (mut pos, mut bias, mut n) = (0.0, 0.0, 0usize);
        for run in &runs {
            let s = &run.samples;
            let mut start = h;
            while start + HORIZON_STEPS < s.len() {
                let past: Vec<f32> = (start + 1 - h..start)
                    .flat_map(|i| [s[i].x[0], s[i].x[1], s[i].x[2], s[i].u[0], s[i].u[1]])
                    .collect();
                let (a, b) = (&s[start], &s[start + 1]);
                // Heading from the motion over the first step (the run records no yaw).
                let yaw = (b.p[1] - a.p[1]).atan2(b.p[0] - a.p[0]) - (a.x[1]).atan2(a.x[0].max(0.1));
                let mut states = vec![0.0; k * dim];
                let mut unc = vec![0.0; k];
                let mut roll = |d: &mut dyn Situated| {
                    d.set_context(&past, a.x, [a.p[0], a.p[1], yaw]);
                    d.begin(k, start as u64);
                    for t in 0..HORIZON_STEPS {
                        let acts: Vec<f32> = (0..k).flat_map(|_| s[start + t].u).collect();
                        d.step(t, &acts, &mut states, &mut unc);
                    }
                };
                match model {
                    Model::Bicycle(bk) => roll(&mut bk.clone()),
                    Model::Penn(p) => roll(&mut PennDynamics::new(
                        p,
                        k,
                        UncertaintyKind::None,
                        cfg.controller.smppi_members,
                    )?),
                }
                let mean = |i: usize| states.chunks_exact(dim).map(|x| x[i] as f64).sum::<f64>() / k as f64;
                let truth = &s[start + HORIZON_STEPS];
                pos += (mean(0) - truth.p[0] as f64).hypot(mean(1) - truth.p[1] as f64);
                let v_pred = states
                    .chunks_exact(dim)
                    .map(|x| (x[3] as f64).hypot(x[4] as f64))
                    .sum::<f64>()
                    / k as f64;
                bias += v_pred - truth.speed();
                n += 1;
                start += 25;
            }
        }
        out.push(HorizonCheck {
            who: kind.label().into(),
            position_error: pos / n.max(1) as f64,
            speed_bias: bias / n.max(1) as f64,
            starts: n,
        });
    }
    Ok(out)
}

/// Everything the study writes to `speed/study.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Study {
    /// Item 1: each model with the configuration as given (`chosen`) and with [`BEFORE`].
    pub models: Vec<SpeedTrial>,
    /// The ablation: each variant on each of the ablation models.
    pub ablation: Vec<SpeedTrial>,
    /// The open-loop speed responses.
    pub lag: Vec<LagCheck>,
    /// The open-loop horizon errors.
    pub horizon: Vec<HorizonCheck>,
    /// Lap length of the track [m].
    pub lap_length: f64,
    /// The sharp curves (start, end) along the lap [m].
    pub sharp_curves: Vec<[f64; 2]>,
    /// Models left out, and why (a PENN with too little data to train).
    #[serde(default)]
    pub skipped: Vec<(ModelKind, String)>,
}

/// Name of the configuration as given in the tables.
pub const CHOSEN: &str = "chosen";

/// Runs the whole study into `speed/`: models and trials are cached, so `resume` only drives
/// what is missing.
///
/// # Errors
/// No exploration data (model b), failed training, failed writes.
pub fn run(
    cfg: &ExperimentConfig,
    store: &Store,
    resume: bool,
    bar: &indicatif::ProgressBar,
) -> Result<Study> {
    let world = Arc::new(cfg.deploy.track.build()?);
    bar.set_message("identifying the bicycle");
    let id = bicycle_model(cfg, store)?;
    bar.set_message("training the pooled PENN");
    let pooled = pooled_model(cfg, store);
    bar.set_message("scripted driving and its PENN");
    let scripted = scripted_model(cfg, store, world.clone());
    let mut models = vec![(
        ModelKind::Bicycle,
        Model::Bicycle(DynamicBicycle::new(id.params.clone())),
    )];
    // A PENN that cannot be trained (too few transitions for a split) is left out, with why.
    let mut skipped = Vec::new();
    for (kind, model) in [(ModelKind::Pooled, pooled), (ModelKind::Scripted, scripted)] {
        match model {
            Ok(m) => models.push((kind, Model::Penn(Box::new(m)))),
            Err(e) if matches!(e.downcast_ref(), Some(penn::PennError::NotEnoughData(_))) => {
                skipped.push((kind, format!("{e:#}")));
            }
            Err(e) => return Err(e.context(kind.label())),
        }
    }
    let sp = &cfg.speed;
    // Every cell: (model, variant name, its configuration, lap index, in the model table?).
    let before = cfg.with_overrides(&(BEFORE.patch)(cfg))?;
    let mut cells: Vec<(usize, &str, ExperimentConfig, usize, bool)> = Vec::new();
    for (m, _) in models.iter().enumerate() {
        for i in 0..sp.trials {
            cells.push((m, CHOSEN, cfg.clone(), i, true));
            cells.push((m, BEFORE.name, before.clone(), i, true));
        }
    }
    for v in VARIANTS {
        let vcfg = cfg.with_overrides(&(v.patch)(cfg))?;
        for (m, (kind, _)) in models.iter().enumerate() {
            if sp.ablation_models.contains(kind) {
                for i in 0..sp.ablation_trials {
                    cells.push((m, v.name, vcfg.clone(), i, false));
                }
            }
        }
    }
    bar.set_length(cells.len() as u64);
    let (mut table, mut ablation) = (Vec::new(), Vec::new());
    for (m, name, vcfg, i, in_table) in &cells {
        let (kind, model) = &models[*m];
        let file = path(
            store,
            &format!(
                "trials/{}_{name}_{i}.json",
                serde_json::to_value(kind)?.as_str().unwrap_or("model")
            ),
        );
        bar.set_message(format!("{} {name} lap {}", kind.label(), i + 1));
        let t = match resume
            .then(|| read_json::<SpeedTrial>(&file))
            .transpose()?
            .flatten()
        {
            Some(t) => t,
            None => {
                let vworld = if vcfg.deploy.track == cfg.deploy.track {
                    world.clone()
                } else {
                    Arc::new(vcfg.deploy.track.build()?)
                };
                let t = trial(vcfg, *kind, model, name, *i, vworld)?;
                write_json(&file, &t)?;
                t
            }
        };
        if *in_table {
            table.push(t)
        } else {
            ablation.push(t)
        }
        bar.inc(1);
    }
    let refs: Vec<(ModelKind, &Model)> = models.iter().map(|(k, m)| (*k, m)).collect();
    let lag = lag_check(cfg, &refs)?;
    let horizon = horizon_check(cfg, world.clone(), &refs)?;
    let line = world.centreline.as_ref().expect("a track");
    let study = Study {
        models: table,
        ablation,
        lag,
        horizon,
        lap_length: line.length,
        sharp_curves: curves(line, 1.0)
            .iter()
            .filter(|c| c.sharp)
            .map(|c| [c.start, c.end])
            .collect(),
        skipped,
    };
    write_json(&path(store, "study.json"), &study)?;
    write_bytes(&path(store, "models.csv"), trials_csv(&study.models).as_bytes())?;
    write_bytes(
        &path(store, "ablation.csv"),
        trials_csv(&study.ablation).as_bytes(),
    )?;
    Ok(study)
}

/// Trials as CSV, one row per lap (corner speeds `;`-separated).
pub fn trials_csv(trials: &[SpeedTrial]) -> String {
    let mut s = String::from(
        "model,variant,lap,completed,lap_time_s,progress,mean_speed,corner_min_speeds,max_abs_beta,beta_fraction,mean_abs_dsteer,mean_abs_dvdes,mean_ess,ending\n",
    );
    for t in trials {
        let corners: Vec<String> = t.corner_min_speed.iter().map(|v| format!("{v:.3}")).collect();
        s.push_str(&format!(
            "{:?},{},{},{},{},{:.4},{:.4},{},{:.4},{:.4},{:.4},{:.4},{:.1},{}\n",
            t.model,
            t.variant,
            t.index,
            t.completed,
            t.lap_time.map_or(String::new(), |v| format!("{v:.2}")),
            t.progress,
            t.mean_speed,
            corners.join(";"),
            t.max_abs_sideslip,
            t.sideslip_fraction,
            t.mean_steer_change,
            t.mean_speed_change,
            t.mean_ess,
            t.ending.replace(',', ";")
        ));
    }
    s
}

/// One row of a summary table: the laps of one (model, variant) cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellSummary {
    /// The model.
    pub model: ModelKind,
    /// The variant.
    pub variant: String,
    /// Laps completed.
    pub completed: usize,
    /// Laps attempted.
    pub trials: usize,
    /// Mean lap time of the completed laps [s].
    pub lap_time: Option<f64>,
    /// Mean of the trials' mean speeds [m/s].
    pub mean_speed: f64,
    /// Mean over trials of the lowest speed in each sharp curve (curves reached by every
    /// trial) [m/s].
    pub corner_min_speed: Vec<f64>,
    /// Largest |β| of any trial [rad].
    pub max_abs_sideslip: f64,
    /// Mean |Δδ| per step [rad].
    pub mean_steer_change: f64,
    /// Mean |Δv_des| per step [m/s].
    pub mean_speed_change: f64,
    /// Mean ESS.
    pub mean_ess: f64,
    /// Mean progress along the lap.
    pub progress: f64,
}

/// Summaries per (model, variant), in first-appearance order.
pub fn summarize(trials: &[SpeedTrial]) -> Vec<CellSummary> {
    let mut keys: Vec<(ModelKind, String)> = Vec::new();
    for t in trials {
        if !keys.iter().any(|(m, v)| *m == t.model && *v == t.variant) {
            keys.push((t.model, t.variant.clone()));
        }
    }
    keys.into_iter()
        .map(|(model, variant)| {
            let ts: Vec<&SpeedTrial> = trials
                .iter()
                .filter(|t| t.model == model && t.variant == variant)
                .collect();
            let n = ts.len() as f64;
            let mean = |f: &dyn Fn(&SpeedTrial) -> f64| ts.iter().map(|t| f(t)).sum::<f64>() / n;
            let laps: Vec<f64> = ts.iter().filter_map(|t| t.lap_time).collect();
            let corners = ts.iter().map(|t| t.corner_min_speed.len()).min().unwrap_or(0);
            CellSummary {
                completed: laps.len(),
                trials: ts.len(),
                lap_time: (!laps.is_empty()).then(|| laps.iter().sum::<f64>() / laps.len() as f64),
                mean_speed: mean(&|t| t.mean_speed),
                corner_min_speed: (0..corners).map(|c| mean(&|t| t.corner_min_speed[c])).collect(),
                max_abs_sideslip: ts.iter().map(|t| t.max_abs_sideslip).fold(0.0, f64::max),
                mean_steer_change: mean(&|t| t.mean_steer_change),
                mean_speed_change: mean(&|t| t.mean_speed_change),
                mean_ess: mean(&|t| t.mean_ess),
                progress: mean(&|t| t.progress),
                model,
                variant,
            }
        })
        .collect()
}

/// A markdown table of summaries.
pub fn summary_table(rows: &[CellSummary]) -> String {
    let mut s = String::from(
        "| Model | Settings | Laps | Lap time [s] | Mean speed [m/s] | Min speed per sharp curve [m/s] | max abs(β) [rad] | abs(Δδ) per step [rad] | abs(Δv_des) per step [m/s] | ESS | Progress |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let corners: Vec<String> = r.corner_min_speed.iter().map(|v| format!("{v:.1}")).collect();
        s.push_str(&format!(
            "| {} | {} | {}/{} | {} | {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.0} | {:.2} |\n",
            r.model.label(),
            r.variant,
            r.completed,
            r.trials,
            r.lap_time.map_or("–".into(), |t| format!("{t:.1}")),
            r.mean_speed,
            if corners.is_empty() {
                "–".into()
            } else {
                corners.join(", ")
            },
            r.max_abs_sideslip,
            r.mean_steer_change,
            r.mean_speed_change,
            r.mean_ess,
            r.progress
        ));
    }
    s
}

/// The deployment-at-speed study as a phase: one process, its bar one step.
pub struct Speed;

impl Phase for Speed {
    fn name(&self) -> &'static str {
        "speed"
    }
    fn about(&self) -> &'static str {
        "Deployment at speed: SMPPI over (a) a dynamic bicycle fitted to the vehicle, (b) a PENN on the run's pooled exploration data, (c) a PENN on scripted high-speed driving, and the ablation of the controller's settings (needs `explore` first)."
    }
    fn config_section(&self) -> &'static str {
        "speed"
    }
    fn counts(&self) -> &'static str {
        "lap(s)"
    }
    fn check(&self, inv: &Invocation) -> Result<()> {
        if inv.explores {
            return Ok(());
        }
        if inv.cells.shard.count > 1 {
            anyhow::bail!(
                "`speed` runs in one process: drop --shard (it needs every method's exploration episodes)"
            );
        }
        let cfg = inv.cfg;
        let missing: Vec<String> = cfg
            .methods
            .iter()
            .filter(|m| !inv.store.progress(cfg.seed(), **m).exists())
            .map(|m| m.name().to_string())
            .collect();
        super::require_explored(
            "speed needs the exploration episodes first; missing",
            inv,
            &missing,
        )
    }
    fn steps(&self, _inv: &Invocation) -> usize {
        1
    }
    fn run(&self, inv: &Invocation, bar: &indicatif::ProgressBar) -> Result<Ran> {
        let study = run(inv.cfg, inv.store, inv.cells.resume, bar)?;
        Ok(Ran::done(study.models.len() + study.ablation.len()))
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report::report(r)
    }
}
