//! Q3, uncertainty-aware deployment off-road (Experiments C, eq. 14–16, Fig. safe, Table safe).
//!
//! **The course** ([`vehicle_sim::world::OffroadConfig`]) is a route — the paper's "track"
//! off-road, an open centreline with its edges in M, a 6 m trail that opens to 16 m at each
//! scenario so every method meets it on its centreline — through five scenarios after the
//! paper's Fig. safe: a large bump with room beside it, a ridge across the whole width, the
//! largest bump among moderate ones, a rough patch with a smooth way round, and a bump beside
//! trees and pillars. Every method drives SMPPI (T = 35, the deployment controller of Q2 built
//! by [`smooth_controller_for`]) along it at 30 km/h with Track + Speed + Stable and its
//! uncertainty term: UN none, NP w₁·𝔘 (eq. 14), Hybrid and Conservative w₁·𝔘 + w₂·I(𝔘 > ξ)
//! (eq. 15). Nothing in the cost marks a bump: M holds only the route's edges and the obstacles.
//! A trial ends at the goal, 6 m past the last scenario (the route runs on beyond the
//! controller's horizon).
//!
//! **The model.** The exploration data were collected on a flat field, so a terrain-aware PENN
//! trained on them has never seen a bump. It is the paper's MLP with the elevation-patch encoder
//! (conv 1→8, 8→4, kernel 3, stride 2, ReLU) concatenated to the history features, trained on
//! the transitions Ours collected with every patch replaced by N(0, σ²) noise. The paper writes
//! N(0, 0.2); in the usual N(μ, σ²) notation that is a variance, σ = 0.447 m, which the presets
//! follow. Measured before choosing (the `quick` data, 20 epochs, the old 100 m course, 𝔘 of 64
//! draws driving straight at 30 km/h): the members' disagreement on the large bumps was 0.0006
//! with σ = 0.447 m, 0.0010 with σ = 0.2 m and 0.0019 with σ = 0.05 m, against 0.0004–0.0007 on
//! flat ground and an aleatoric part of 0.017 everywhere — no σ made the bumps stand out, so
//! nothing argues against the notation. A second model trained with σ = 0.2 m
//! (`map_noise_alternative`) is measured beside it in the 𝔘-per-terrain table.
//!
//! **𝔘** is uncertainty sampling, eq. (5): per sample and rollout step, one draw
//! x̃_b ~ N(μ_b, σ_b²) from each of the B members' Gaussians, the unbiased variance of the B
//! draws per component, summed over (v_x, v_y, r) —
//! [`penn::uncertainty::uncertainty_sampling`] — in the paper's space of the scaled next-state
//! residual Δx̃ = ẋ·Δt/s, s = (10 m/s, 5 m/s, 1 rad/s) ([`penn::ResidualSpace`]), where the
//! paper's thresholds ξ = 0.02 and 0.15 live. [`mechanism`] measures it per terrain class along
//! the route, and what its draw-to-draw noise does to the controller's weights.
//!
//! **Before the trials**, the gate runs of [`gates`] check that the set-up can show the effects:
//! a failed gate marks the claims "not testable".
//!
//! Every trial records, at the simulator's 100 Hz, the true vertical velocity (world frame) and
//! acceleration, roll and pitch rates (body frame) and their accelerations (finite differences
//! over 10 ms), at 10 Hz the path, the speed, the rotational impact p² + q² (the maximum over the
//! control period) and 𝔘 of the executed action at the vehicle's real patch, and every bump,
//! ridge and rough patch it drove onto with the speed there.

pub mod figures;
pub mod gates;
mod trial;
pub use trial::{Crossing, MOTIONS, Motion, PAPER_TABLE, PathPoint, SafeTrial, read_trial};
mod model;
pub use model::{ElevationPatches, dynamics, source_episodes, terrain_config, terrain_model};
mod mechanism;
pub use mechanism::{
    DrawNoise, MECHANISM_DRAWS, Mechanism, TerrainUncertainty, mechanism, mechanism_table, thresholds,
};
mod report;
pub use report::{
    MethodTrials, SafeFound, SafeSummary, claims, collect, markdown, report, summarize, table_csv,
    write_outputs,
};

use crate::config::{ExperimentConfig, SafeMethod};
use crate::drive::identify::{bicycle, fitted};
use crate::drive::{
    Controller, DeployTask, Ending, drive_watched, seed_for, smooth_controller_for, trial_sim, vehicle,
};
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
use crate::store::cells::Cells;
use crate::store::{Store, read_json, write_json};
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use mppi::strategy::Deployment;
use mppi::{DynamicBicycle, PatchSource, Situated, TaskCostConfig, UncertaintyTerm};
use penn::{InferenceEngine, Penn, Uncertainty};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vehicle_sim::world::{OffroadConfig, PlacedRelief};
use vehicle_sim::{SimConfig, World};

fn dir(store: &Store) -> PathBuf {
    store.root.join("safe")
}

/// The trial file of (method, trial).
pub fn trial_path(store: &Store, m: Deployment, trial: usize) -> PathBuf {
    dir(store).join(m.name()).join(format!("trial_{trial:02}.json"))
}

/// The rollout model of a flat-course gate run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateModel {
    /// (b): the trial's terrain-aware PENN.
    Penn,
    /// (c): the dynamic bicycle fitted to the vehicle.
    Bicycle,
}

impl GateModel {
    /// Name in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            GateModel::Penn => "PENN",
            GateModel::Bicycle => "bicycle",
        }
    }
}

/// The file of gate (a).
pub fn scripted_gate_path(store: &Store) -> PathBuf {
    dir(store).join("gates").join("scripted.json")
}

/// The file of a flat-course gate trial.
pub fn gate_trial_path(store: &Store, model: GateModel, trial: usize) -> PathBuf {
    dir(store)
        .join("gates")
        .join(model.name())
        .join(format!("trial_{trial:02}.json"))
}

/// One unit of Q3's work.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafeCell {
    /// Gate (a).
    Scripted,
    /// Gate (b) or (c): a UN trial on the flattened course.
    Flat(GateModel, usize),
    /// A trial of method index `.0`.
    Trial(usize, usize),
}

/// The cells of Q3 in order: the gates, then (method index, trial).
pub fn cells(cfg: &ExperimentConfig) -> Vec<SafeCell> {
    let gates = cfg.safe.gates.trials;
    std::iter::once(SafeCell::Scripted)
        .chain((0..gates).map(|t| SafeCell::Flat(GateModel::Penn, t)))
        .chain((0..gates).map(|t| SafeCell::Flat(GateModel::Bicycle, t)))
        .chain(
            (0..cfg.safe.methods.len())
                .flat_map(|m| (0..cfg.safe.trials).map(move |t| SafeCell::Trial(m, t))),
        )
        .collect()
}

/// The world of `course`, checked: the start must be free (M = 0, no obstacle within the
/// vehicle's reach).
///
/// # Errors
/// The start lies in M or inside an obstacle.
pub fn build_course(course: &OffroadConfig) -> Result<Arc<World>> {
    let world = course.build();
    let (sx, sy) = (world.spawn.x, world.spawn.y);
    if world.map.value(sx, sy) != 0.0 {
        bail!(
            "safe.course: the start ({sx:.1}, {sy:.1}) lies where M forbids driving (an obstacle or the margin); change the course's lead_in, margin or obstacles"
        );
    }
    let reach = 2.5 * course.scale;
    if let Some(c) = world
        .obstacles
        .cylinders
        .iter()
        .find(|c| (c.x - sx).hypot(c.y - sy) < c.radius + reach)
    {
        bail!(
            "safe.course: a {:?} at ({:.1}, {:.1}) stands on the start ({sx:.1}, {sy:.1}); change the course's seed or obstacles",
            c.kind,
            c.x,
            c.y
        );
    }
    Ok(Arc::new(world))
}

/// The course of `cfg` ([`build_course`]).
///
/// # Errors
/// As [`build_course`].
pub fn course(cfg: &ExperimentConfig) -> Result<Arc<World>> {
    build_course(&cfg.safe.course)
}

/// Arc length of the goal along the route [m].
fn goal_s(cfg: &ExperimentConfig, world: &World) -> f64 {
    let route = world.centreline.as_ref().expect("the course has a route");
    route.length - cfg.safe.goal_margin * cfg.safe.course.scale
}

/// The deployment task of a method: Track + Speed + Stable at 30 km/h and its term.
pub fn task(cfg: &ExperimentConfig, m: &SafeMethod) -> DeployTask {
    DeployTask {
        samples: cfg.safe.samples,
        cost: TaskCostConfig {
            speed_weight: cfg.deploy.speed_weight,
            wrong_way_penalty: cfg.safe.wrong_way_penalty,
            ..TaskCostConfig::deployment(cfg.safe.target_speed, m.term)
        },
    }
}

/// UN: the method the gate runs drive.
fn uncertainty_neutral() -> SafeMethod {
    SafeMethod {
        method: Deployment::Un,
        term: UncertaintyTerm::None,
    }
}

/// Drives one trial of `m` from the route's start to its goal (`cell` seeds it).
///
/// # Errors
/// An invalid vehicle preset, a model without an encoder.
pub fn run_trial(
    cfg: &ExperimentConfig,
    model: &Penn,
    world: Arc<World>,
    m: &SafeMethod,
    trial: usize,
) -> Result<SafeTrial> {
    let mi = cfg.safe.methods.iter().position(|x| x == m).unwrap_or(0) as u64;
    let seed = seed_for(cfg.seed(), "safe", mi, trial as u64);
    let dyn_ = dynamics(cfg, model, world.clone(), m)?;
    let controller = smooth_controller_for(
        cfg,
        &task(cfg, m),
        dyn_,
        world.clone(),
        seed_for(seed, "mppi", 0, 0),
    );
    let id = TrialId {
        method: m.method,
        trial,
        seed,
    };
    drive_course(cfg, controller, Some(model), world, id, &cfg.safe.course.relief())
}

/// Drives gate trial `trial` of `which` on the flattened course.
///
/// # Errors
/// As [`run_trial`].
pub fn run_gate_trial(
    cfg: &ExperimentConfig,
    model: &Penn,
    bicycle: &DynamicBicycle,
    flat: Arc<World>,
    which: GateModel,
    trial: usize,
) -> Result<SafeTrial> {
    let un = uncertainty_neutral();
    let seed = seed_for(cfg.seed(), "safe-gate", which as u64, trial as u64);
    let mppi_seed = seed_for(seed, "mppi", 0, 0);
    let id = TrialId {
        method: un.method,
        trial,
        seed,
    };
    match which {
        GateModel::Penn => {
            let d = dynamics(cfg, model, flat.clone(), &un)?;
            let c = smooth_controller_for(cfg, &task(cfg, &un), d, flat.clone(), mppi_seed);
            drive_course(cfg, c, Some(model), flat, id, &[])
        }
        GateModel::Bicycle => {
            let c = smooth_controller_for(cfg, &task(cfg, &un), bicycle.clone(), flat.clone(), mppi_seed);
            drive_course(cfg, c, None, flat, id, &[])
        }
    }
}

/// Which trial a run is: its method (UN for the gates), index and seed.
#[derive(Clone, Copy)]
struct TrialId {
    method: Deployment,
    trial: usize,
    seed: u64,
}

/// The trial loop: `controller` drives the vehicle along `world`'s route until the goal, an
/// event or the time limit; `model` (when given) measures 𝔘 of the executed action at the
/// vehicle's real patch; `relief` (the world's) lists what it drove onto.
fn drive_course<D: Situated>(
    cfg: &ExperimentConfig,
    mut controller: Controller<D>,
    model: Option<&Penn>,
    world: Arc<World>,
    id: TrialId,
    relief: &[PlacedRelief],
) -> Result<SafeTrial> {
    let TrialId { method, trial, seed } = id;
    let sim_seed = seed_for(seed, "sim", 0, 0);
    let mut sim = trial_sim(cfg, &vehicle(cfg)?, world.clone(), SimConfig::offroad(), sim_seed);
    let route = world.centreline.clone().expect("the course has a route");
    let engine = model.map(InferenceEngine::new);
    let mut ws = engine.as_ref().map(|e| e.workspace(1));
    let patches = ElevationPatches::new(world.clone(), &cfg.safe.encoder)?;
    let mut patch = vec![0.0f32; engine.as_ref().map_or(0, |e| e.patch_len())];
    let layout = cfg.penn.layout();
    let mut window = vec![0.0f32; layout.window()];
    let mut on_path: Vec<f32> = Vec::new();
    // The 100 Hz motions and the per-period impact.
    let mut motions = [Motion::default(); 6];
    let mut previous: Option<(f64, f64, f64)> = None;
    let mut impact = 0.0f32;
    let mut impacts: Vec<f32> = Vec::new();
    let goal = goal_s(cfg, &world);
    let seconds = cfg.safe.time_limit_factor * goal / cfg.safe.target_speed as f64;
    let period_steps = (cfg.controller.table.dt as f64 / 0.01).round() as usize;
    let mut sub = 0usize;
    let run = drive_watched(
        cfg,
        &mut sim,
        seconds,
        None,
        |past, current, yaw| {
            controller
                .dynamics()
                .set_context(past, current.x, [current.p[0], current.p[1], yaw]);
            let (u, info) = controller.command();
            if let (Some(engine), Some(ws)) = (&engine, ws.as_mut()) {
                layout.fill(&mut window, past, &current.x, &u);
                patches.fill(current.p[0], current.p[1], yaw, &mut patch);
                let mode = Uncertainty::Sampling {
                    seed: seed_for(seed, "path-u", on_path.len() as u64, 0),
                };
                on_path.push(engine.predict(&window, Some(&patch), mode, ws).uncertainty[0]);
            }
            (u, info)
        },
        |sim| {
            let s = &sim.state().x;
            let vz = s.orientation.to_matrix().mul_vec(s.velocity).z;
            let (p, q) = (s.angular_velocity.x, s.angular_velocity.y);
            motions[0].add(vz);
            motions[2].add(p);
            motions[3].add(q);
            if let Some((vz0, p0, q0)) = previous {
                motions[1].add((vz - vz0) / 0.01);
                motions[4].add((p - p0) / 0.01);
                motions[5].add((q - q0) / 0.01);
            }
            previous = Some((vz, p, q));
            impact = impact.max((p * p + q * q) as f32);
            sub += 1;
            if sub.is_multiple_of(period_steps) {
                impacts.push(impact);
                impact = 0.0;
                return route.project(s.position.x, s.position.y).0 >= goal;
            }
            false
        },
    );
    if !sub.is_multiple_of(period_steps) {
        impacts.push(impact);
    }
    let path: Vec<PathPoint> = run
        .samples
        .iter()
        .enumerate()
        .map(|(k, s)| PathPoint {
            t: s.t,
            s: route.project(s.p[0] as f64, s.p[1] as f64).0 as f32,
            x: s.p[0],
            y: s.p[1],
            speed: (s.truth[0]).hypot(s.truth[1]),
            impact: impacts.get(k).copied().unwrap_or(0.0),
            uncertainty: on_path.get(k).copied().unwrap_or(0.0),
        })
        .collect();
    let distance: f64 = path
        .windows(2)
        .map(|w| ((w[1].x - w[0].x) as f64).hypot((w[1].y - w[0].y) as f64))
        .sum();
    let end_s = route.project(run.last.p[0] as f64, run.last.p[1] as f64).0;
    let n = path.len().max(1) as f64;
    Ok(SafeTrial {
        method,
        trial,
        completed: run.ending == Ending::Goal,
        ending: run.ending.clone(),
        time: run.last.t,
        mean_speed: path.iter().map(|p| p.speed as f64).sum::<f64>() / n,
        distance,
        progress: (end_s / goal).clamp(0.0, 1.0),
        motions,
        crossings: crossings(relief, &path),
        path,
    })
}

/// The relief the path drove onto, in the order met, with the speed where it first did.
fn crossings(relief: &[PlacedRelief], path: &[PathPoint]) -> Vec<Crossing> {
    let mut met: Vec<(usize, Crossing)> = relief
        .iter()
        .filter_map(|r| {
            path.iter()
                .position(|p| r.covers(p.x as f64, p.y as f64))
                .map(|k| {
                    (
                        k,
                        Crossing {
                            scenario: r.scenario,
                            class: r.class,
                            height: r.height,
                            speed: path[k].speed,
                        },
                    )
                })
        })
        .collect();
    met.sort_by_key(|(k, _)| *k);
    met.into_iter().map(|(_, c)| c).collect()
}

/// What the cells share once set up: the trained model, the fitted bicycle, both courses.
struct Setup {
    model: Penn,
    bicycle: DynamicBicycle,
    world: Arc<World>,
    flat: Arc<World>,
}

/// Whether a cell's file exists (and reads back).
fn finished(store: &Store, cfg: &ExperimentConfig, cell: &SafeCell) -> Result<bool> {
    Ok(match *cell {
        SafeCell::Scripted => read_json::<gates::ScriptedGate>(&scripted_gate_path(store))?.is_some(),
        SafeCell::Flat(g, t) => read_trial(&gate_trial_path(store, g, t))?.is_some(),
        SafeCell::Trial(m, t) => read_trial(&trial_path(store, cfg.safe.methods[m].method, t))?.is_some(),
    })
}

/// The fitted bicycle of gate (c) (cached in `safe/bicycle.json`).
fn fitted_bicycle(cfg: &ExperimentConfig, store: &Store) -> Result<DynamicBicycle> {
    // The Defender's bicycle of the speed study (fitted around the race track's target).
    let id = fitted(cfg, cfg.safe.course.mu, &dir(store).join("bicycle.json"))?;
    Ok(bicycle(&id))
}

/// Runs `cells`' shard of [`cells`] (skipping finished ones when resuming): trains or loads
/// the terrain-aware PENN first, from Ours' exploration data in `source`; returns how many the
/// shard holds.
///
/// # Errors
/// See [`terrain_model`], [`course`], [`run_trial`]; failed writes.
pub fn run_cells(
    cfg: &ExperimentConfig,
    store: &Store,
    source: &Path,
    cells: Cells,
    bar: &ProgressBar,
) -> Result<usize> {
    let method = |m: usize| &cfg.safe.methods[m];
    cells.run(
        &self::cells(cfg),
        bar,
        |cell| finished(store, cfg, cell),
        |bar| {
            let world = course(cfg)?;
            let flat = build_course(&cfg.safe.course.flattened())?;
            bar.set_message("training the terrain-aware PENN");
            let model = match terrain_model(cfg, store, source, cfg.safe.map_noise_std, "model.json")? {
                Ok(m) => m,
                Err(why) => {
                    write_json(&dir(store).join("skipped.json"), &why)?;
                    return Ok(None);
                }
            };
            let _ = std::fs::remove_file(dir(store).join("skipped.json"));
            let alternative = match cfg.safe.map_noise_alternative {
                Some(sd) => terrain_model(cfg, store, source, sd, "model_alternative.json")?.ok(),
                None => None,
            };
            bar.set_message("measuring 𝔘 per terrain");
            write_json(
                &dir(store).join("mechanism.json"),
                &mechanism(cfg, &model, alternative.as_ref(), world.clone())?,
            )?;
            bar.set_message("fitting the bicycle of gate (c)");
            let bicycle = fitted_bicycle(cfg, store)?;
            Ok(Some(Setup {
                model,
                bicycle,
                world,
                flat,
            }))
        },
        |cell| match *cell {
            SafeCell::Scripted => "gate (a): scripted passes".into(),
            SafeCell::Flat(g, t) => format!(
                "gate {}: {} trial {}",
                if g == GateModel::Penn { "(b)" } else { "(c)" },
                g.name(),
                t + 1
            ),
            SafeCell::Trial(m, t) => format!("{} trial {}", method(m).method.name(), t + 1),
        },
        |setup, cell| match *cell {
            SafeCell::Scripted => write_json(&scripted_gate_path(store), &gates::scripted_gate(cfg)?),
            SafeCell::Flat(g, t) => {
                let trial = run_gate_trial(cfg, &setup.model, &setup.bicycle, setup.flat.clone(), g, t)?;
                write_json(&gate_trial_path(store, g, t), &trial)
            }
            SafeCell::Trial(m, t) => {
                let trial = run_trial(cfg, &setup.model, setup.world.clone(), method(m), t)?;
                write_json(&trial_path(store, method(m).method, t), &trial)
            }
        },
    )
}

/// Q3 as a phase: one cell per (method, trial), after the terrain-aware PENN.
pub struct Safe;

impl Phase for Safe {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "safe",
            help: "Q3: the terrain-aware PENN (trained on Ours' exploration data with noise patches) deploys with UN, NP, Hybrid and Conservative along the off-road route's five scenarios, after three gate runs (needs `explore` of Ours first, here or in `--from DIR`).",
            config_section: "safe",
            counts: "gate run(s) and trial(s)",
        }
    }
    fn check(&self, inv: &Invocation) -> Result<()> {
        if inv.explores && inv.from.is_some() {
            bail!("`all` explores into --out itself: --from is for `safe` alone");
        }
        Ok(())
    }
    fn check_inputs(&self, inv: &Invocation) -> Result<()> {
        // The data source and the course, checked before anything is written (unless every
        // trial or the trained model already exists).
        if !dir(inv.store).join("model.json").exists() {
            source_episodes(inv.cfg, inv.source())?;
        }
        course(inv.cfg).map(|_| ())
    }
    fn steps(&self, inv: &Invocation) -> usize {
        inv.cells.mine(&cells(inv.cfg)).len()
    }
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran> {
        run_cells(inv.cfg, inv.store, inv.source(), inv.cells, bar).map(Ran::done)
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report(r)
    }
}
