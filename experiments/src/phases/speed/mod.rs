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

pub mod figures;
pub mod report;

mod variants;
pub use variants::{BEFORE, VARIANTS, Variant};
mod checks;
pub use checks::{HORIZON_STEPS, HorizonCheck, LAG_STEP, LagCheck, horizon_check, lag_check};
mod summary;
pub use summary::{CellSummary, summarize, summary_table, trials_csv};

use crate::config::ExperimentConfig;
use crate::config::ModelKind;
use crate::drive::identify::{Identification, fitted};
use crate::drive::scripted::scripted_runs;
use crate::drive::{Run, drive, seed_for, smooth_controller, trial_sim, vehicle};
use crate::phases::deploy::distance_along;
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::Result;
use mppi::{DynamicBicycle, PennDynamics, Situated, UncertaintyKind};
use penn::{Penn, TrainConfig, TransitionDataset};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::world::curves;
use vehicle_sim::{SimConfig, World};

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
    /// How it took each corner it reached (`deploy::corners::passes`).
    #[serde(default)]
    pub corners: Vec<crate::phases::deploy::corners::CornerPass>,
    /// Along the lap, per control step: distance driven [m], speed [m/s], v_des [m/s],
    /// steering-wheel angle [rad], lateral offset from the centreline [m] (left positive).
    pub trace: Vec<[f32; 5]>,
}

/// Where the study's files go.
fn path(store: &Store, name: &str) -> std::path::PathBuf {
    store.root.join("speed").join(name)
}

/// The identification of (a) (cached in `speed/bicycle.json`).
pub fn bicycle_model(cfg: &ExperimentConfig, store: &Store) -> Result<Identification> {
    fitted(cfg, cfg.deploy.track.mu, &path(store, "bicycle.json"))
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

/// Mean |Δu_k| per control step of the run's actions (k = 0: steering, 1: v_des).
fn mean_abs_change(run: &Run, k: usize) -> f64 {
    let n = run.samples.len() as f64;
    run.samples
        .windows(2)
        .map(|w| (w[1].u[k] - w[0].u[k]).abs() as f64)
        .sum::<f64>()
        / (n - 1.0).max(1.0)
}

/// The metrics of a lap.
pub fn measure(
    world: &World,
    scale: f64,
    model: ModelKind,
    variant: &str,
    run: &Run,
    along: &[f64],
) -> SpeedTrial {
    use crate::phases::deploy::corners;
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
        mean_steer_change: mean_abs_change(run, 0),
        mean_speed_change: mean_abs_change(run, 1),
        mean_ess: run.samples.iter().map(|s| s.ess as f64).sum::<f64>() / n,
        ending: run.ending.label(),
        corners: corners::passes(world, &corners::corners(world, scale), scale, run),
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
    let mut t = measure(&world, cfg.deploy.track.scale, kind, variant, &run, &along);
    t.index = index;
    Ok(t)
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
    let before = BEFORE.applied(cfg)?;
    let mut cells: Vec<(usize, &str, ExperimentConfig, usize, bool)> = Vec::new();
    for (m, _) in models.iter().enumerate() {
        for i in 0..sp.trials {
            cells.push((m, CHOSEN, cfg.clone(), i, true));
            cells.push((m, BEFORE.name, before.clone(), i, true));
        }
    }
    for v in VARIANTS {
        let vcfg = v.applied(cfg)?;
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

/// The deployment-at-speed study as a phase: one process, its bar one step.
pub struct Speed;

impl Phase for Speed {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "speed",
            help: "Deployment at speed: SMPPI over (a) a dynamic bicycle fitted to the vehicle, (b) a PENN on the run's pooled exploration data, (c) a PENN on scripted high-speed driving, and the ablation of the controller's settings (needs `explore` first).",
            config_section: "speed",
            counts: "lap(s)",
        }
    }
    fn check_inputs(&self, inv: &Invocation) -> Result<()> {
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
        crate::phases::phase::require_explored(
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
