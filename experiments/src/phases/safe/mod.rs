//! Q3, uncertainty-aware deployment off-road (Experiments C, eq. 14–16, Fig. safe, Table safe).
//!
//! The exploration data were collected on a flat field, so a terrain-aware PENN trained on them
//! has never seen a bump. It is the paper's MLP with the elevation-patch encoder (conv 1→8,
//! 8→4, kernel 3, stride 2, ReLU) concatenated to the history features, trained on the
//! transitions Ours collected with every patch replaced by N(0, σ²) noise, σ = 0.2 m (the
//! paper's N(0, 0.2) read as a standard deviation: heights are lengths, and 0.2 m is the scale
//! of the course's rough terrain, so the noise spans the relief the encoder must learn to
//! ignore; a variance of 0.2 would be σ = 0.45 m, more than most bumps). On the off-road course
//! the real patches lie outside that distribution, the members disagree there, and the
//! uncertainty terms steer around the bumps. Nothing in the cost marks a bump: M holds only the
//! corridor's edges and the obstacles.
//!
//! Each method drives SMPPI (T = 35, the deployment controller of Q2 built by
//! [`smooth_controller_for`]) from the course's start to its end at 30 km/h with
//! Track + Speed + Stable and its uncertainty term:
//! UN none, NP w₁·𝔘 (eq. 14), Hybrid and Conservative w₁·𝔘 + w₂·I(𝔘 > ξ) (eq. 15).
//! 𝔘 is uncertainty sampling, eq. (5): per sample and rollout step, one draw x̃_b ~ N(μ_b, σ_b²)
//! from each of the B members' Gaussians, the unbiased variance of the B draws per component,
//! summed over (v_x, v_y, r) — [`penn::uncertainty::uncertainty_sampling`] — in the paper's space
//! of the scaled next-state residual Δx̃ = ẋ·Δt/s, s = (10 m/s, 5 m/s, 1 rad/s)
//! ([`penn::ResidualSpace`]), where the paper's thresholds ξ = 0.02 and 0.15 live.
//!
//! Every trial records, at the simulator's 100 Hz, the true vertical velocity (world frame) and
//! acceleration, roll and pitch rates (body frame) and their accelerations (finite differences
//! over 10 ms), and at 10 Hz the path, the speed, the rotational impact p² + q² (the maximum over
//! the control period) and 𝔘 of the executed action at the vehicle's real patch.

pub mod figures;
mod trial;
pub use trial::{MOTIONS, Motion, PAPER_TABLE, PathPoint, SafeTrial, read_trial};
mod model;
pub use model::{ElevationPatches, dynamics, source_episodes, terrain_config, terrain_model};
mod mechanism;
pub use mechanism::{MECHANISM_DRAWS, Mechanism, TerrainUncertainty, mechanism, mechanism_table};
mod report;
pub use report::{
    MethodTrials, SafeFound, SafeSummary, claims, collect, markdown, report, summarize, table_csv,
    write_outputs,
};

use crate::config::{ExperimentConfig, SafeMethod};
use crate::drive::{DeployTask, Ending, drive_watched, seed_for, smooth_controller_for, trial_sim, vehicle};
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
use crate::store::cells::Cells;
use crate::store::{Store, write_json};
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use mppi::strategy::Deployment;
use mppi::{PatchSource, Situated, TaskCostConfig};
use penn::{InferenceEngine, Penn, Uncertainty};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vehicle_sim::terrain::Bump;
use vehicle_sim::{SimConfig, World};

fn dir(store: &Store) -> PathBuf {
    store.root.join("safe")
}

/// The trial file of (method, trial).
pub fn trial_path(store: &Store, m: Deployment, trial: usize) -> PathBuf {
    dir(store).join(m.name()).join(format!("trial_{trial:02}.json"))
}

/// The cells of Q3 in order: (method index, trial).
pub fn cells(cfg: &ExperimentConfig) -> Vec<(usize, usize)> {
    (0..cfg.safe.methods.len())
        .flat_map(|m| (0..cfg.safe.trials).map(move |t| (m, t)))
        .collect()
}

/// The course world of `cfg`, checked: the start must be free (M = 0, no obstacle within the
/// vehicle's reach).
///
/// # Errors
/// The start lies in M or inside an obstacle.
pub fn course(cfg: &ExperimentConfig) -> Result<Arc<World>> {
    let world = cfg.safe.course.build();
    let (sx, sy) = (world.spawn.x, world.spawn.y);
    if world.map.value(sx, sy) != 0.0 {
        bail!(
            "safe.course: the start ({sx:.1}, {sy:.1}) lies where M forbids driving (an obstacle or the margin); change the course's seed, margin or obstacles"
        );
    }
    let reach = 2.5 * cfg.safe.course.scale;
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

/// x of the goal line [m].
fn goal_x(cfg: &ExperimentConfig) -> f64 {
    let c = &cfg.safe.course;
    (c.length - cfg.safe.goal_margin) * c.scale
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

/// Drives one trial of `m` from the course's start toward its end.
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
    let mut controller = smooth_controller_for(
        cfg,
        &task(cfg, m),
        dyn_,
        world.clone(),
        seed_for(seed, "mppi", 0, 0),
    );
    let sim_seed = seed_for(seed, "sim", 0, 0);
    let mut sim = trial_sim(cfg, &vehicle(cfg)?, world.clone(), SimConfig::offroad(), sim_seed);
    // 𝔘 of the executed action at the real patch, for the path figure.
    let engine = InferenceEngine::new(model);
    let mut ws = engine.workspace(1);
    let patches = ElevationPatches::new(world.clone(), &cfg.safe.encoder)?;
    let mut patch = vec![0.0f32; engine.patch_len()];
    let layout = cfg.penn.layout();
    let mut window = vec![0.0f32; layout.window()];
    let mut on_path: Vec<f32> = Vec::new();
    // The 100 Hz motions and the per-period impact.
    let mut motions = [Motion::default(); 6];
    let mut previous: Option<(f64, f64, f64)> = None;
    let mut impact = 0.0f32;
    let mut impacts: Vec<f32> = Vec::new();
    let goal = goal_x(cfg);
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
            layout.fill(&mut window, past, &current.x, &u);
            patches.fill(current.p[0], current.p[1], yaw, &mut patch);
            let mode = Uncertainty::Sampling {
                seed: seed_for(seed, "path-u", on_path.len() as u64, 0),
            };
            on_path.push(engine.predict(&window, Some(&patch), mode, &mut ws).uncertainty[0]);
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
            }
            s.position.x >= goal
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
    let end_x = run.last.p[0] as f64;
    let bumps = cfg.safe.course.bumps();
    let bumps_crossed = crossed(&bumps, &path);
    let n = path.len().max(1) as f64;
    Ok(SafeTrial {
        method: m.method,
        trial,
        completed: run.ending == Ending::Goal,
        ending: run.ending.clone(),
        time: run.last.t,
        mean_speed: path.iter().map(|p| p.speed as f64).sum::<f64>() / n,
        distance,
        progress: (end_x / goal).clamp(0.0, 1.0),
        motions,
        bumps_crossed,
        path,
    })
}

/// Bumps whose upper half the path crossed: within half the radius of the top (in the bump's
/// own elliptic distance).
fn crossed(bumps: &[Bump], path: &[PathPoint]) -> Vec<usize> {
    bumps
        .iter()
        .enumerate()
        .filter(|(_, b)| {
            path.iter().any(|p| {
                let dx = (p.x as f64 - b.x) / (b.radius * b.stretch);
                let dy = (p.y as f64 - b.y) / b.radius;
                dx * dx + dy * dy < 0.25
            })
        })
        .map(|(i, _)| i)
        .collect()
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
    let world = course(cfg)?;
    let method = |m: usize| &cfg.safe.methods[m];
    cells.run(
        &self::cells(cfg),
        bar,
        |&(m, t)| Ok(read_trial(&trial_path(store, method(m).method, t))?.is_some()),
        |bar| {
            bar.set_message("training the terrain-aware PENN");
            let model = match terrain_model(cfg, store, source)? {
                Ok(m) => m,
                Err(why) => {
                    write_json(&dir(store).join("skipped.json"), &why)?;
                    return Ok(None);
                }
            };
            let _ = std::fs::remove_file(dir(store).join("skipped.json"));
            write_json(
                &dir(store).join("mechanism.json"),
                &mechanism(cfg, &model, world.clone())?,
            )?;
            Ok(Some(model))
        },
        |&(m, t)| format!("{} trial {}", method(m).method.name(), t + 1),
        |model, &(m, t)| {
            let trial = run_trial(cfg, model, world.clone(), method(m), t)?;
            write_json(&trial_path(store, method(m).method, t), &trial)
        },
    )
}

/// Q3 as a phase: one cell per (method, trial), after the terrain-aware PENN.
pub struct Safe;

impl Phase for Safe {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "safe",
            help: "Q3: the terrain-aware PENN (trained on Ours' exploration data with noise patches) deploys with UN, NP, Hybrid and Conservative on the off-road course (needs `explore` of Ours first, here or in `--from DIR`).",
            config_section: "safe",
            counts: "trial(s)",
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
