//! Q2, direct deployment (Experiments B): every saved exploration model (or every N-th) drives
//! the race track counter-clockwise with SMPPI, T = 35, 45 km/h, Track + Speed + Stable and no
//! information gain. A trial is one lap attempt; each (seed, method, iteration) is a cell. The
//! last model of every exploration cell drives `last_model_laps` consecutive laps (the paper's
//! Fig. direct_inference (a): 10 laps at 300 iterations), its trial being the first of them.

pub mod corners;
pub mod figures;
pub mod laps;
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

/// The trial of `cell` from the drive `run` of its model ([`Run::first_lap`] of a longer
/// drive gives the same trial as a one-lap drive).
fn trial_of(cfg: &ExperimentConfig, world: &World, cell: Cell, run: &Run) -> Trial {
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
    let passes = corners::passes(world, &corners::corners(world, scale), scale, run);
    Trial {
        seed: cell.seed,
        method: cell.method,
        iteration: cell.iteration,
        completed,
        lap_time: run.laps.first().copied(),
        progress: if completed {
            1.0
        } else {
            lap_progress(world, run).min(1.0)
        },
        speed_cost: mean,
        speed_cost_ci95: 1.96 * sd / n.sqrt(),
        sideslip_violation: max_beta > 0.3,
        max_abs_sideslip: max_beta,
        ending: run.ending.clone(),
        corners: passes,
    }
}

/// Control steps of a one-lap trial: `time_limit_factor` × lap length / target speed.
fn trial_steps(cfg: &ExperimentConfig, world: &World) -> usize {
    let seconds = cfg.deploy.time_limit_factor * lap_length(world) / cfg.deploy.target_speed as f64;
    (seconds / cfg.controller.table.dt as f64).round() as usize
}

/// Loads the model of `cell`.
fn load_model(store: &Store, cell: Cell) -> Result<Penn> {
    Penn::load(&store.model(cell.seed, cell.method, cell.iteration)).with_context(|| {
        format!(
            "the model of {} seed {} iteration {} (run explore first)",
            cell.method.name(),
            cell.seed,
            cell.iteration
        )
    })
}

/// The seed of `cell`'s drive (its trial, and for the last model its laps).
fn drive_seed(cell: Cell) -> u64 {
    seed_for(cell.seed, "deploy", cell.method as u64, cell.iteration as u64)
}

/// The seed of the drive of the last model of (`seed`, `method`): its laps (and trial).
pub fn last_model_seed(cfg: &ExperimentConfig, seed: u64, method: Exploration) -> u64 {
    drive_seed(Cell {
        seed,
        method,
        iteration: cfg.explore.iterations,
    })
}

/// Runs the trial of one cell: one lap attempt.
///
/// # Errors
/// An unreadable model or an unbuildable vehicle.
pub fn run_trial(cfg: &ExperimentConfig, store: &Store, world: Arc<World>, cell: Cell) -> Result<Trial> {
    let model = load_model(store, cell)?;
    let run = drive_track(cfg, &model, world.clone(), 1, drive_seed(cell))?;
    Ok(trial_of(cfg, &world, cell, &run))
}

/// Runs the last model of an exploration cell: `last_model_laps` consecutive laps from the
/// seed of its trial, and the trial as their first lap.
///
/// # Errors
/// An unreadable model or an unbuildable vehicle.
pub fn run_laps(
    cfg: &ExperimentConfig,
    store: &Store,
    world: Arc<World>,
    cell: Cell,
) -> Result<(Run, Trial)> {
    let model = load_model(store, cell)?;
    let run = drive_track(
        cfg,
        &model,
        world.clone(),
        cfg.deploy.last_model_laps,
        drive_seed(cell),
    )?;
    let trial = trial_of(cfg, &world, cell, &run.first_lap(trial_steps(cfg, &world)));
    Ok((run, trial))
}

/// Whether `cell` holds its exploration cell's last model (which drives the laps).
fn is_last(cfg: &ExperimentConfig, cell: Cell) -> bool {
    cell.iteration == cfg.explore.iterations
}

/// Runs the deploy cells of `cells`' shard (skipping finished ones when resuming); returns
/// how many the shard holds. A last model's cell drives its laps and writes them beside its
/// trial.
///
/// # Errors
/// An unbuildable track, unreadable models, failed writes.
pub fn run_cells(cfg: &ExperimentConfig, store: &Store, cells: Cells, bar: &ProgressBar) -> Result<usize> {
    cells.run(
        &self::cells(cfg),
        bar,
        |c| {
            let trial = read_trial(&store.trial(c.seed, c.method, c.iteration))?.is_some();
            let laps = !is_last(cfg, *c) || read_json::<Run>(&store.laps(c.seed, c.method))?.is_some();
            Ok(trial && laps)
        },
        |_| Ok(Some(Arc::new(cfg.deploy.track.build()?))),
        |c| {
            let what = if is_last(cfg, *c) {
                format!("{} laps of", cfg.deploy.last_model_laps)
            } else {
                "a lap of".into()
            };
            format!("{} seed {} {what} model {}", c.method.name(), c.seed, c.iteration)
        },
        |world, &cell| {
            let trial = if is_last(cfg, cell) {
                let (run, trial) = run_laps(cfg, store, world.clone(), cell)?;
                write_json(&store.laps(cell.seed, cell.method), &run)?;
                trial
            } else {
                run_trial(cfg, store, world.clone(), cell)?
            };
            write_json(&store.trial(cell.seed, cell.method, cell.iteration), &trial)
        },
    )
}

/// Q2 as a phase: one cell per (seed, method, deployed model); the last model's cell drives
/// its laps.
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
        inv.cells.mine(&cells(inv.cfg)).len()
    }
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran> {
        Ok(Ran::done(run_cells(inv.cfg, inv.store, inv.cells, bar)?))
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report::report(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::drive_policy;
    use crate::drive::scripted::pursue;
    use vehicle_sim::{VehicleModel, VehicleParams};

    /// Pure pursuit of the centreline at 5 m/s; from step `off` on, full lock to the left.
    fn pursuit(
        cfg: &ExperimentConfig,
        world: &Arc<World>,
        off: usize,
    ) -> impl FnMut(&[f32], &Sample, f32) -> ([f32; 2], mppi::StepInfo) {
        let params = VehicleParams::preset(&cfg.vehicle).unwrap();
        let (wheelbase, ratio) = (params.geometry.wheelbase, params.steering.ratio);
        let lock = cfg.action_limits().steer as f64;
        let line = world.centreline.clone().unwrap();
        let mut step = 0;
        move |_, current, yaw| {
            let (px, py) = (current.p[0] as f64, current.p[1] as f64);
            let (s, _) = line.project(px, py);
            let (tx, ty, _) = line.pose_at((s + 4.0).rem_euclid(line.length));
            let road = pursue(wheelbase, (px, py, yaw as f64), (tx, ty), 4.0);
            let steer = if step >= off {
                lock
            } else {
                (road * ratio).clamp(-lock, lock)
            };
            step += 1;
            ([steer as f32, 5.0], mppi::StepInfo::default())
        }
    }

    /// A drive of `seconds` stopping after `laps`, from the same start and seed every time.
    fn run(cfg: &ExperimentConfig, world: &Arc<World>, seconds: f64, laps: usize, off: usize) -> Run {
        let params = VehicleParams::preset(&cfg.vehicle).unwrap();
        let vehicle = Arc::new(VehicleModel::new(params).unwrap());
        let mut sim = trial_sim(cfg, &vehicle, world.clone(), SimConfig::default(), 7);
        drive_policy(cfg, &mut sim, seconds, Some(laps), pursuit(cfg, world, off))
    }

    /// The last model's trial is the first lap of its laps: the same trial a one-lap drive
    /// gives, whether the lap is completed, the time runs out first, or the vehicle leaves.
    #[test]
    fn the_first_lap_of_a_longer_drive_is_the_one_lap_trial() {
        let mut cfg = ExperimentConfig::quick();
        cfg.deploy.track = cfg.deploy.track.scaled(0.5);
        let world = Arc::new(cfg.deploy.track.build().unwrap());
        let cell = Cell {
            seed: 0,
            method: Exploration::Ours,
            iteration: 1,
        };
        let dt = cfg.controller.table.dt as f64;
        let lap_seconds = lap_length(&world) / 5.0;
        // (time limit of the one-lap drive, step the vehicle turns off the track, ending).
        for (seconds, off, ending) in [
            (1.5 * lap_seconds, usize::MAX, "Laps"),
            (0.5 * lap_seconds, usize::MAX, "TimeUp"),
            (1.5 * lap_seconds, 60, "OutOfBounds"),
        ] {
            let one = run(&cfg, &world, seconds, 1, off);
            let long = run(&cfg, &world, 3.5 * lap_seconds, 3, off);
            let first = long.first_lap((seconds / dt).round() as usize);
            assert_eq!(one.ending.name(), ending);
            assert_eq!(
                (&first.samples, &first.laps, &first.ending),
                (&one.samples, &one.laps, &one.ending)
            );
            assert_eq!((first.last.truth, first.last.p), (one.last.truth, one.last.p));
            assert_eq!(
                trial_of(&cfg, &world, cell, &first),
                trial_of(&cfg, &world, cell, &one)
            );
            if ending == "Laps" {
                assert_eq!(long.laps.len(), 3, "the longer drive laps on");
            }
        }
    }
}
