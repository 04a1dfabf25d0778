//! Q2, direct deployment (Experiments B): every saved exploration model (or every N-th) drives
//! the race track counter-clockwise with SMPPI, T = 35, 45 km/h, Track + Speed + Stable and no
//! information gain. A trial is one lap attempt; each (seed, method, iteration) is a cell.

pub mod corners;
pub mod figures;
pub mod report;

use crate::config::ExperimentConfig;
use crate::drive::{Ending, Run, Sample, deployment_controller, drive, seed_for, trial_sim, vehicle};
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
use crate::store::cells::Cells;
use crate::store::{Store, read_json, write_json};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use mppi::strategy::Exploration;
use penn::Penn;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::{SimConfig, World};

/// One deployment trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Seed of the exploration cell whose model drives (and of the trial's own streams).
    pub seed: u64,
    /// Exploration method of the model.
    pub method: Exploration,
    /// Exploration iteration of the model.
    pub iteration: usize,
    /// Whether a full lap was completed without leaving the track.
    pub completed: bool,
    /// Lap time [s] if completed.
    pub lap_time: Option<f64>,
    /// Fraction of the lap driven before the end.
    pub progress: f64,
    /// Mean speed cost (|v| − v_target)² over the trial [m²/s²].
    pub speed_cost: f64,
    /// 95 % confidence half-width of that mean (1.96·s/√n over the control steps).
    pub speed_cost_ci95: f64,
    /// Whether |β| > 0.3 rad was reached (true state).
    pub sideslip_violation: bool,
    /// Largest |β| [rad].
    pub max_abs_sideslip: f64,
    /// How it ended.
    pub ending: Ending,
    /// How it took each corner it reached ([`corners::passes`]).
    #[serde(default)]
    pub corners: Vec<corners::CornerPass>,
}

impl Trial {
    /// Whether the numbers are possible: progress in [0, 1] (1 when completed), a lap time
    /// exactly when completed and then positive, costs and sideslip finite and ≥ 0.
    fn problem(&self) -> Option<&'static str> {
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !(0.0..=1.0).contains(&self.progress) {
            return Some("progress must lie in [0, 1]");
        }
        if self.completed != self.lap_time.is_some() {
            return Some("a lap time is recorded exactly when the lap is completed");
        }
        if self.lap_time.is_some_and(|t| !(t.is_finite() && t > 0.0)) {
            return Some("the lap time must be positive");
        }
        if self.completed && self.progress != 1.0 {
            return Some("a completed lap has progress 1");
        }
        if !(nonneg(self.speed_cost) && nonneg(self.speed_cost_ci95) && nonneg(self.max_abs_sideslip)) {
            return Some("speed cost, its interval and |β| must be finite and ≥ 0");
        }
        if self.sideslip_violation != (self.max_abs_sideslip > 0.3) {
            return Some("the |β| > 0.3 flag disagrees with the largest |β|");
        }
        None
    }
}

/// Reads a trial file, checked ([`Trial`]'s numbers must be possible); `None` if absent.
///
/// # Errors
/// An unreadable file or impossible values, naming the file.
pub fn read_trial(path: &std::path::Path) -> Result<Option<Trial>> {
    let Some(t) = read_json::<Trial>(path)? else {
        return Ok(None);
    };
    if let Some(problem) = t.problem() {
        anyhow::bail!("{} holds an impossible trial: {problem}", path.display());
    }
    Ok(Some(t))
}

/// One deployment cell: the model of `iteration` of the exploration cell (`seed`, `method`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cell {
    /// Seed of the exploration cell.
    pub seed: u64,
    /// Its method.
    pub method: Exploration,
    /// The model's iteration.
    pub iteration: usize,
}

/// The deploy cells in order: every deployed iteration of every exploration cell (seed by
/// seed, method by method).
pub fn cells(cfg: &ExperimentConfig) -> Vec<Cell> {
    let iters: Vec<usize> = (1..=cfg.explore.iterations)
        .filter(|i| i % cfg.deploy.every == 0 || *i == cfg.explore.iterations)
        .collect();
    cfg.explore_cells()
        .into_iter()
        .flat_map(|(seed, method)| {
            iters.iter().map(move |&iteration| Cell {
                seed,
                method,
                iteration,
            })
        })
        .collect()
}

/// Lap length of the track.
fn lap_length(world: &World) -> f64 {
    world.centreline.as_ref().expect("a track").length
}

/// Distance driven along the centreline at every sample [m]: the projections unwrapped across
/// the start line, counting back-and-forth.
pub fn distance_along<'a>(world: &World, samples: impl IntoIterator<Item = &'a Sample>) -> Vec<f64> {
    let line = world.centreline.as_ref().expect("a track");
    let mut total = 0.0;
    let mut prev: Option<f64> = None;
    samples
        .into_iter()
        .map(|s| {
            let (a, _) = line.project(s.p[0] as f64, s.p[1] as f64);
            if let Some(p) = prev {
                let mut ds = a - p;
                if ds > 0.5 * line.length {
                    ds -= line.length;
                } else if ds < -0.5 * line.length {
                    ds += line.length;
                }
                total += ds;
            }
            prev = Some(a);
            total
        })
        .collect()
}

/// Unwrapped progress along the centreline over the run, as a fraction of a lap.
fn lap_progress(world: &World, run: &Run) -> f64 {
    let along = distance_along(world, run.samples.iter().chain(std::iter::once(&run.last)));
    (along.last().copied().unwrap_or(0.0) / lap_length(world)).max(0.0)
}

/// Drives `model` around the track for up to `laps` laps.
pub fn drive_track(
    cfg: &ExperimentConfig,
    model: &Penn,
    world: Arc<World>,
    laps: usize,
    seed: u64,
) -> Result<Run> {
    let mut controller = deployment_controller(cfg, model, world.clone(), seed_for(seed, "mppi", 0, 0));
    let sim_seed = seed_for(seed, "sim", 0, 0);
    let mut sim = trial_sim(cfg, &vehicle(cfg)?, world.clone(), SimConfig::default(), sim_seed);
    let seconds =
        cfg.deploy.time_limit_factor * laps as f64 * lap_length(&world) / cfg.deploy.target_speed as f64;
    Ok(drive(
        cfg,
        &mut sim,
        &mut controller,
        seconds,
        Some(laps),
        None,
        0,
    ))
}

/// Runs the trial of one cell.
pub fn run_trial(cfg: &ExperimentConfig, store: &Store, world: Arc<World>, cell: Cell) -> Result<Trial> {
    let Cell {
        seed,
        method,
        iteration,
    } = cell;
    let model = Penn::load(&store.model(seed, method, iteration)).with_context(|| {
        format!(
            "the model of {} seed {seed} iteration {iteration} (run explore first)",
            method.name()
        )
    })?;
    let run = drive_track(
        cfg,
        &model,
        world.clone(),
        1,
        seed_for(seed, "deploy", method as u64, iteration as u64),
    )?;
    let v_target = cfg.deploy.target_speed as f64;
    let costs: Vec<f64> = run
        .samples
        .iter()
        .map(|s| (s.speed() - v_target).powi(2))
        .collect();
    let n = costs.len().max(1) as f64;
    let mean = costs.iter().sum::<f64>() / n;
    let sd = (costs.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let max_beta = run.samples.iter().map(|s| s.sideslip().abs()).fold(0.0, f64::max);
    let completed = !run.laps.is_empty();
    let scale = cfg.deploy.track.scale;
    let passes = corners::passes(&world, &corners::corners(&world, scale), scale, &run);
    Ok(Trial {
        seed,
        method,
        iteration,
        completed,
        lap_time: run.laps.first().copied(),
        progress: if completed {
            1.0
        } else {
            lap_progress(&world, &run).min(1.0)
        },
        speed_cost: mean,
        speed_cost_ci95: 1.96 * sd / n.sqrt(),
        sideslip_violation: max_beta > 0.3,
        max_abs_sideslip: max_beta,
        ending: run.ending,
        corners: passes,
    })
}

/// Runs the deploy cells of `cells`' shard (skipping finished ones when resuming); returns
/// how many the shard holds.
///
/// # Errors
/// An unbuildable track, unreadable models, failed writes.
pub fn run_cells(cfg: &ExperimentConfig, store: &Store, cells: Cells, bar: &ProgressBar) -> Result<usize> {
    cells.run(
        &self::cells(cfg),
        bar,
        |c| Ok(read_trial(&store.trial(c.seed, c.method, c.iteration))?.is_some()),
        |_| Ok(Some(Arc::new(cfg.deploy.track.build()?))),
        |c| format!("{} seed {} model {}", c.method.name(), c.seed, c.iteration),
        |world, &cell| {
            let trial = run_trial(cfg, store, world.clone(), cell)?;
            write_json(&store.trial(cell.seed, cell.method, cell.iteration), &trial)
        },
    )
}

/// The showcase: the first seed's last Ours model driving `showcase_laps` laps; None without
/// Ours.
pub fn run_showcase(cfg: &ExperimentConfig, store: &Store, resume: bool) -> Result<Option<Run>> {
    if !cfg.methods.contains(&Exploration::Ours) {
        return Ok(None);
    }
    if resume && let Some(run) = read_json::<Run>(&store.showcase())? {
        return Ok(Some(run));
    }
    let model = Penn::load(&store.model(cfg.seed(), Exploration::Ours, cfg.explore.iterations))?;
    let world = Arc::new(cfg.deploy.track.build()?);
    let run = drive_track(
        cfg,
        &model,
        world,
        cfg.deploy.showcase_laps,
        seed_for(cfg.seed(), "showcase", 0, 0),
    )?;
    write_json(&store.showcase(), &run)?;
    Ok(Some(run))
}

/// Q2 as a phase: one cell per (seed, method, deployed model), plus the showcase laps.
pub struct Deploy;

impl Phase for Deploy {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "deploy",
            help: "Q2: every saved exploration model drives the race track with SMPPI.",
            config_section: "deploy",
            counts: "trial(s)",
        }
    }
    fn check_inputs(&self, inv: &Invocation) -> Result<()> {
        let missing: Vec<String> = inv
            .cells
            .mine(&cells(inv.cfg))
            .into_iter()
            .filter(|c| !inv.store.model(c.seed, c.method, c.iteration).exists())
            .map(|c| format!("{} seed {} iteration {}", c.method.name(), c.seed, c.iteration))
            .collect();
        crate::phases::phase::require_explored(
            "deploy needs the exploration models first; missing",
            inv,
            &missing,
        )
    }
    fn steps(&self, inv: &Invocation) -> usize {
        let all = cells(inv.cfg);
        inv.cells.mine(&all).len() + inv.cells.shard.has(all.len()) as usize
    }
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran> {
        let (cfg, store) = (inv.cfg, inv.store);
        let n = run_cells(cfg, store, inv.cells, bar)?;
        // The showcase is the cell after the last trial.
        if inv.cells.shard.has(cells(cfg).len()) {
            bar.set_message("showcase laps of the last Ours model");
            run_showcase(cfg, store, inv.cells.resume)?;
            bar.inc(1);
        }
        Ok(Ran::done(n))
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report::report(r)
    }
}
