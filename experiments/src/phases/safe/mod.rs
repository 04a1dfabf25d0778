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

use crate::analysis::claims::Claim;
use crate::analysis::stats::{MeanInterval, Verdict, sign_of_mean, welch_difference};
use crate::config::{ExperimentConfig, SafeMethod};
use crate::drive::{
    DeployTask, Ending, Run, drive_watched, seed_for, smooth_controller_for, trial_sim, vehicle,
};
use crate::phases::{Invocation, Phase, Ran, Report};
use crate::render::figures;
use crate::store::cells::Cells;
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::{Context, Result, bail};
use indicatif::ProgressBar;
use mppi::strategy::{Deployment, Exploration};
use mppi::{PatchSource, PennDynamics, Situated, TaskCostConfig, UncertaintyKind, UncertaintyTerm};
use penn::{
    Episode, InferenceEngine, MapEncoderConfig, Penn, PennConfig, TrainConfig, TransitionDataset, Uncertainty,
};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vehicle_sim::terrain::Bump;
use vehicle_sim::world::ElevationMap;
use vehicle_sim::{SimConfig, World};

/// One trial's recorded path, at the control rate.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PathPoint {
    /// Time [s].
    pub t: f64,
    /// Position [m].
    pub x: f32,
    /// Position [m].
    pub y: f32,
    /// True speed [m/s].
    pub speed: f32,
    /// Largest p² + q² over the control period [rad²/s²].
    pub impact: f32,
    /// 𝔘 of the executed action at the vehicle's real patch (uncertainty sampling).
    pub uncertainty: f32,
}

/// Mean of |·| and max of |·| of one motion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Σ|v| over the samples.
    pub sum: f64,
    /// max |v|.
    pub max: f64,
    /// Samples.
    pub count: u64,
}

impl Motion {
    fn add(&mut self, v: f64) {
        self.sum += v.abs();
        self.max = self.max.max(v.abs());
        self.count += 1;
    }

    /// Mean |v| (0 without samples).
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }

    fn merge(&mut self, o: &Motion) {
        self.sum += o.sum;
        self.max = self.max.max(o.max);
        self.count += o.count;
    }
}

/// Names of the six motions of Table safe, in its order.
pub const MOTIONS: [&str; 6] = [
    "vertical velocity [m/s]",
    "vertical acceleration [m/s²]",
    "roll rate [rad/s]",
    "pitch rate [rad/s]",
    "roll acceleration [rad/s²]",
    "pitch acceleration [rad/s²]",
];

/// The paper's Table safe: (mean, max) of the six motions for UN, NP, Hybrid, Conservative.
pub const PAPER_TABLE: [(&str, [(f64, f64); 6]); 4] = [
    (
        "UN",
        [
            (2.07, 28.23),
            (0.13, 1.09),
            (0.28, 2.46),
            (0.43, 1.10),
            (2.22, 30.67),
            (1.64, 12.78),
        ],
    ),
    (
        "NP",
        [
            (1.97, 23.30),
            (0.05, 0.38),
            (0.33, 2.06),
            (0.44, 2.22),
            (2.73, 33.97),
            (1.80, 8.02),
        ],
    ),
    (
        "Hybrid",
        [
            (1.42, 9.37),
            (0.04, 0.20),
            (0.21, 1.56),
            (0.39, 1.15),
            (1.85, 18.37),
            (1.28, 5.91),
        ],
    ),
    (
        "Conservative",
        [
            (1.40, 10.60),
            (0.04, 0.22),
            (0.14, 1.60),
            (0.42, 1.11),
            (1.16, 22.23),
            (1.46, 6.93),
        ],
    ),
];

/// One trial of one method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafeTrial {
    /// The method.
    pub method: Deployment,
    /// Trial index (0-based).
    pub trial: usize,
    /// The goal line was reached.
    pub completed: bool,
    /// How it ended.
    pub ending: Ending,
    /// Duration [s].
    pub time: f64,
    /// Mean true speed [m/s].
    pub mean_speed: f64,
    /// Distance driven [m].
    pub distance: f64,
    /// Progress along the course (x of the end over x of the goal line), in [0, 1].
    pub progress: f64,
    /// The six motions of Table safe, in [`MOTIONS`] order.
    pub motions: [Motion; 6],
    /// Indices into the course's bumps whose upper half (within half its radius of the top)
    /// the centre of gravity crossed.
    pub bumps_crossed: Vec<usize>,
    /// The path at 10 Hz.
    pub path: Vec<PathPoint>,
}

impl SafeTrial {
    /// Rolled over.
    pub fn rollover(&self) -> bool {
        matches!(&self.ending, Ending::Event(e) if e.starts_with("Rollover"))
    }

    /// Hit an obstacle.
    pub fn collision(&self) -> bool {
        matches!(&self.ending, Ending::Event(e) if e.starts_with("Collision"))
    }

    fn problem(&self) -> Option<&'static str> {
        let fine = |x: f64| x.is_finite() && x >= 0.0;
        if !(0.0..=1.0).contains(&self.progress) {
            return Some("progress must lie in [0, 1]");
        }
        if !(fine(self.time) && fine(self.mean_speed) && fine(self.distance)) {
            return Some("time, speed and distance must be finite and ≥ 0");
        }
        if self.motions.iter().any(|m| !(fine(m.sum) && fine(m.max))) {
            return Some("motion statistics must be finite and ≥ 0");
        }
        if self.completed != (self.ending == Ending::Goal) {
            return Some("a trial is completed exactly when it ended at the goal");
        }
        None
    }
}

/// The heading-aligned patches of a world's elevation map: the rollouts' patch source, the
/// same function as the simulator's elevation sensor ([`Sim::elevation_patch`]).
pub struct ElevationPatches {
    world: Arc<World>,
    cells: usize,
    spacing: f32,
}

impl ElevationPatches {
    /// Patches of `encoder`'s size from `world`'s elevation map.
    ///
    /// # Errors
    /// The world has no elevation map.
    pub fn new(world: Arc<World>, encoder: &MapEncoderConfig) -> Result<Self> {
        anyhow::ensure!(
            world.elevation.is_some(),
            "world `{}` has no elevation map: the terrain-aware PENN needs one",
            world.name
        );
        Ok(ElevationPatches {
            world,
            cells: encoder.patch_cells,
            spacing: encoder.cell_size as f32,
        })
    }

    fn map(&self) -> &ElevationMap {
        self.world.elevation.as_ref().expect("checked in new")
    }
}

impl PatchSource for ElevationPatches {
    fn fill(&self, x: f32, y: f32, yaw: f32, out: &mut [f32]) {
        self.map().patch(x, y, yaw, self.cells, self.spacing, out);
    }
}

/// The terrain-aware PENN's configuration: the run's PENN with the map encoder.
pub fn terrain_config(cfg: &ExperimentConfig) -> PennConfig {
    PennConfig {
        map_encoder: Some(cfg.safe.encoder.clone()),
        ..cfg.penn.clone()
    }
}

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

/// Ours' exploration episodes from `source` (a results folder; its own `config.json` says how
/// many iterations it ran), as training episodes of the terrain-aware model: the field is flat,
/// so each step's patch is zeros (training replaces it by noise anyway).
///
/// # Errors
/// No configuration or no Ours data in `source`, or a PENN layout other than this run's.
pub fn source_episodes(cfg: &ExperimentConfig, source: &Path) -> Result<Vec<Episode>> {
    let src = Store::new(source);
    let src_cfg: ExperimentConfig = read_json(&src.config())?
        .with_context(|| format!("{} has no config.json: not a results folder", source.display()))?;
    if (
        src_cfg.penn.history,
        src_cfg.penn.dt,
        src_cfg.penn.state_dim,
        src_cfg.penn.action_dim,
    ) != (
        cfg.penn.history,
        cfg.penn.dt,
        cfg.penn.state_dim,
        cfg.penn.action_dim,
    ) {
        bail!(
            "{} was explored with another history window or control period (H = {}, Δt = {} vs H = {}, Δt = {})",
            source.display(),
            src_cfg.penn.history,
            src_cfg.penn.dt,
            cfg.penn.history,
            cfg.penn.dt
        );
    }
    let progress = crate::phases::explore::read_progress(&src_cfg, &src, src_cfg.seed(), Exploration::Ours)?
        .filter(|p| p.finished > 0)
        .with_context(|| {
            format!(
                "{} holds no exploration data of Ours (run `explore --methods Ours` there, or pass --from with a folder that has it)",
                source.display()
            )
        })?;
    let patch = cfg.safe.encoder.patch_len();
    let mut episodes = Vec::with_capacity(progress.finished);
    for i in 1..=progress.finished {
        let run: Run = read_json(&src.run(src_cfg.seed(), Exploration::Ours, i))?.with_context(|| {
            format!(
                "{}: Ours iteration {i} is listed but its episode is missing",
                source.display()
            )
        })?;
        let mut e = run.episode();
        let steps = e.len(cfg.penn.state_dim);
        e.maps = Some(vec![0.0; steps * patch]);
        episodes.push(e);
    }
    Ok(episodes)
}

/// The terrain-aware PENN, trained on Ours' episodes of `source` with noise patches (cached in
/// `safe/model.json`; a cached model must carry this run's encoder). `Ok(Err(why))` when the
/// data cannot train a model (too few transitions for the split).
///
/// # Errors
/// As [`source_episodes`]; a cached model without the encoder or of another patch size;
/// diverged training.
pub fn terrain_model(cfg: &ExperimentConfig, store: &Store, source: &Path) -> Result<Result<Penn, String>> {
    let path = dir(store).join("model.json");
    let want = terrain_config(cfg);
    if path.exists() {
        let model = Penn::load(&path)?;
        match &model.config().map_encoder {
            None => bail!(
                "{} has no map encoder: Q3 needs the terrain-aware PENN (delete the file to retrain)",
                path.display()
            ),
            Some(e) if *e != cfg.safe.encoder => bail!(
                "{}: its encoder reads {}² patches of {} m, the configuration {}² of {} m (delete the file to retrain)",
                path.display(),
                e.patch_cells,
                e.cell_size,
                cfg.safe.encoder.patch_cells,
                cfg.safe.encoder.cell_size
            ),
            Some(_) if *model.config() != want => bail!(
                "{} was trained with another PENN configuration (delete the file to retrain)",
                path.display()
            ),
            Some(_) => return Ok(Ok(model)),
        }
    }
    let episodes = source_episodes(cfg, source)?;
    let data = TransitionDataset::from_episodes(&want, &episodes)?;
    let seed = seed_for(cfg.seed(), "safe-model", 0, 0);
    let mut model = Penn::new(want, seed)?;
    let train = TrainConfig {
        epochs: cfg.safe.train_epochs,
        map_noise_std: Some(cfg.safe.map_noise_std),
        seed,
        ..cfg.train.clone()
    };
    match penn::train(&mut model, &data, &train, |_| {}) {
        Ok(_) => {}
        Err(e @ penn::PennError::NotEnoughData(_)) => {
            return Ok(Err(format!(
                "the terrain-aware PENN cannot be trained on {} transitions: {e}",
                data.len()
            )));
        }
        Err(e) => {
            return Err(anyhow::Error::from(e))
                .with_context(|| format!("training the terrain-aware PENN on {} transitions", data.len()));
        }
    }
    write_bytes(&path, &model.to_json())?;
    Ok(Ok(model))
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

/// The rollout dynamics of a method: the terrain-aware PENN over the course's patches,
/// computing uncertainty sampling when the method's term reads it.
///
/// # Errors
/// The model has no encoder, or the world no elevation map.
pub fn dynamics(
    cfg: &ExperimentConfig,
    model: &Penn,
    world: Arc<World>,
    m: &SafeMethod,
) -> Result<PennDynamics> {
    let kind = match m.term {
        UncertaintyTerm::None => UncertaintyKind::None,
        _ => cfg.safe.uncertainty,
    };
    let patches = Arc::new(ElevationPatches::new(world, &cfg.safe.encoder)?);
    Ok(PennDynamics::with_patches(
        model,
        cfg.safe.samples,
        kind,
        cfg.controller.smppi_members,
        patches,
    )?)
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

/// 𝔘 and its parts over one class of terrain, in the paper's space Δx̃ = ẋ·Δt/s
/// ([`penn::ResidualSpace`]), the space of the thresholds ξ.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TerrainUncertainty {
    /// `flat`, `noise` (a patch of the training noise), `moderate bumps`, `large bumps`.
    pub terrain: String,
    /// Patches measured.
    pub patches: usize,
    /// Mean 𝔘 over the patches (each the mean of [`MECHANISM_DRAWS`] uncertainty-sampling draws).
    pub u: f64,
    /// Largest per-patch 𝔘.
    pub u_max: f64,
    /// Aleatoric part: the members' mean predicted variance, summed over components.
    pub aleatoric: f64,
    /// Epistemic part: the unbiased variance of the members' means, summed over components.
    /// The expectation of 𝔘 is aleatoric + epistemic.
    pub epistemic: f64,
}

/// Uncertainty-sampling draws averaged per patch in [`mechanism`].
pub const MECHANISM_DRAWS: u64 = 64;

/// The mechanism of Q3, measured on the trained model: 𝔘 and its aleatoric and epistemic parts
/// for a vehicle driving straight at the target speed over flat ground, over a patch of training
/// noise, and over the course's moderate and large bumps (at the top and half a radius before
/// it, heading +x).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mechanism {
    /// The speed of the history window [m/s].
    pub speed: f64,
    /// One row per terrain class, in the order of [`TerrainUncertainty::terrain`]'s list;
    /// a bump class the course lacks is left out.
    pub terrain: Vec<TerrainUncertainty>,
}

impl Mechanism {
    /// The row of a terrain class.
    pub fn class(&self, terrain: &str) -> Option<&TerrainUncertainty> {
        self.terrain.iter().find(|t| t.terrain == terrain)
    }

    /// Mean 𝔘 over every bump patch, and the largest (None without bumps).
    pub fn bumps(&self) -> Option<(f64, f64)> {
        let rows: Vec<&TerrainUncertainty> = self
            .terrain
            .iter()
            .filter(|t| t.terrain.ends_with("bumps"))
            .collect();
        let n: usize = rows.iter().map(|t| t.patches).sum();
        (n > 0).then(|| {
            (
                rows.iter().map(|t| t.u * t.patches as f64).sum::<f64>() / n as f64,
                rows.iter().map(|t| t.u_max).fold(0.0, f64::max),
            )
        })
    }
}

/// Measures [`Mechanism`] for `model` on `world` (the course).
///
/// # Errors
/// The model has no encoder or the world no elevation map.
pub fn mechanism(cfg: &ExperimentConfig, model: &Penn, world: Arc<World>) -> Result<Mechanism> {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let engine = InferenceEngine::new(model);
    anyhow::ensure!(engine.patch_len() > 0, "the model has no map encoder");
    let patches = ElevationPatches::new(world, &cfg.safe.encoder)?;
    let mut ws = engine.workspace(1);
    let (f, n, b) = (engine.input_dim(), engine.state_dim(), engine.members());
    let v = cfg.safe.target_speed;
    let mut window = vec![0.0f32; f];
    for pair in window.chunks_exact_mut(cfg.penn.pair_dim()) {
        pair.copy_from_slice(&[v, 0.0, 0.0, 0.0, v]);
    }
    let space = penn::ResidualSpace::of(model.config());
    // (𝔘, aleatoric, epistemic) of one patch.
    let mut eval = |patch: &[f32]| -> [f64; 3] {
        let mut u = 0.0;
        for seed in 0..MECHANISM_DRAWS {
            u += engine
                .predict(&window, Some(patch), Uncertainty::Sampling { seed }, &mut ws)
                .uncertainty[0] as f64;
        }
        let p = engine.predict(&window, Some(patch), Uncertainty::None, &mut ws);
        let (mut alea, mut epi) = (0.0, 0.0);
        for d in 0..n {
            let x: Vec<f64> = (0..b)
                .map(|m| space.residual(d, p.member_mean(0, m)[d] as f64))
                .collect();
            let mean = x.iter().sum::<f64>() / b as f64;
            epi += x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (b as f64 - 1.0).max(1.0);
            alea += (0..b)
                .map(|m| space.variance(d, p.member_variance(0, m)[d] as f64))
                .sum::<f64>()
                / b as f64;
        }
        [u / MECHANISM_DRAWS as f64, alea, epi]
    };
    let row = |terrain: &str, values: &[[f64; 3]]| -> TerrainUncertainty {
        let k = values.len().max(1) as f64;
        let mean = |i: usize| values.iter().map(|v| v[i]).sum::<f64>() / k;
        TerrainUncertainty {
            terrain: terrain.into(),
            patches: values.len(),
            u: mean(0),
            u_max: values.iter().map(|v| v[0]).fold(0.0, f64::max),
            aleatoric: mean(1),
            epistemic: mean(2),
        }
    };
    let flat = vec![0.0f32; engine.patch_len()];
    let mut rows = vec![row("flat", &[eval(&flat)])];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed_for(cfg.seed(), "safe-noise", 0, 0));
    let normal = rand_distr::Normal::new(0.0f32, cfg.safe.map_noise_std).expect("validated");
    let noise: Vec<f32> = (0..engine.patch_len()).map(|_| normal.sample(&mut rng)).collect();
    rows.push(row("noise", &[eval(&noise)]));
    let large = cfg.safe.large_bump * cfg.safe.course.scale;
    let mut patch = vec![0.0f32; engine.patch_len()];
    let (mut moderate, mut big) = (Vec::new(), Vec::new());
    for bump in cfg.safe.course.bumps() {
        for offset in [-0.5, 0.0] {
            let x = bump.x + offset * bump.radius * bump.stretch;
            patches.fill(x as f32, bump.y as f32, 0.0, &mut patch);
            let e = eval(&patch);
            if bump.height >= large {
                big.push(e)
            } else {
                moderate.push(e)
            }
        }
    }
    for (terrain, values) in [("moderate bumps", &moderate), ("large bumps", &big)] {
        if !values.is_empty() {
            rows.push(row(terrain, values));
        }
    }
    Ok(Mechanism {
        speed: v as f64,
        terrain: rows,
    })
}

/// The mechanism as a markdown table, each class's 𝔘 against the thresholds `xis`.
pub fn mechanism_table(k: &Mechanism, xis: &[f64]) -> String {
    let mut head = vec![
        "terrain".to_string(),
        "patches".into(),
        "𝔘".into(),
        "max 𝔘".into(),
    ];
    head.extend(["aleatoric".into(), "epistemic".into()]);
    // The thresholds are f32 in the config: shown as written there.
    head.extend(xis.iter().map(|&x| format!("𝔘 vs ξ = {}", x as f32)));
    let rows: Vec<Vec<String>> = k
        .terrain
        .iter()
        .map(|t| {
            let mut r = vec![
                t.terrain.clone(),
                t.patches.to_string(),
                format!("{:.4}", t.u),
                format!("{:.4}", t.u_max),
                format!("{:.4}", t.aleatoric),
                format!("{:.4}", t.epistemic),
            ];
            r.extend(xis.iter().map(|&x| {
                if t.u > x {
                    "above".into()
                } else {
                    "below".to_string()
                }
            }));
            r
        })
        .collect();
    let mut m = String::new();
    crate::render::markdown::table(&mut m, &head, rows);
    m
}

/// Reads a trial file, checked; `None` if absent.
///
/// # Errors
/// An unreadable file or impossible values, naming the file.
pub fn read_trial(path: &Path) -> Result<Option<SafeTrial>> {
    let Some(t) = read_json::<SafeTrial>(path)? else {
        return Ok(None);
    };
    if let Some(p) = t.problem() {
        bail!("{} holds an impossible trial: {p}", path.display());
    }
    Ok(Some(t))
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

/// Per-method numbers of Q3.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SafeSummary {
    /// Method name.
    pub method: String,
    /// Trials found.
    pub trials: usize,
    /// Trials that reached the goal.
    pub completed: usize,
    /// Rollovers.
    pub rollovers: usize,
    /// Collisions.
    pub collisions: usize,
    /// Other terminal events (stuck, out of bounds).
    pub other_events: usize,
    /// Mean speed over all trials [m/s].
    pub mean_speed: f64,
    /// (mean, max) of the six motions over every 100 Hz sample of every trial.
    pub motions: [(f64, f64); 6],
    /// Mean of p² + q² over every control step of every trial [rad²/s²].
    pub mean_impact: f64,
    /// Large bumps crossed per trial.
    pub large_bumps_per_trial: f64,
    /// Moderate (not large) bumps crossed per trial.
    pub moderate_bumps_per_trial: f64,
    /// Path length over course progress (1: straight down the course).
    pub detour: f64,
    /// Mean 𝔘 along the path.
    pub mean_uncertainty: f64,
    /// Share of the path's steps whose 𝔘 exceeds each threshold ξ of the configuration's
    /// methods: (ξ, share).
    pub share_above: Vec<(f32, f64)>,
}

/// The trials of each method, in the configuration's order of methods.
pub type MethodTrials = Vec<(Deployment, Vec<SafeTrial>)>;

/// Summaries of the trials per method, in the configuration's order.
pub fn summarize(cfg: &ExperimentConfig, trials: &[(Deployment, Vec<SafeTrial>)]) -> Vec<SafeSummary> {
    let bumps = cfg.safe.course.bumps();
    let mut thresholds: Vec<f32> = cfg
        .safe
        .methods
        .iter()
        .filter_map(|m| match m.term {
            UncertaintyTerm::Hybrid { threshold, .. } => Some(threshold),
            _ => None,
        })
        .collect();
    thresholds.sort_by(f32::total_cmp);
    thresholds.dedup();
    let large = cfg.safe.large_bump * cfg.safe.course.scale;
    trials
        .iter()
        .map(|(m, ts)| {
            let n = ts.len().max(1) as f64;
            let mut motions = [Motion::default(); 6];
            for t in ts {
                for (a, b) in motions.iter_mut().zip(&t.motions) {
                    a.merge(b);
                }
            }
            let points: Vec<&PathPoint> = ts.iter().flat_map(|t| &t.path).collect();
            let np = points.len().max(1) as f64;
            let (mut large_n, mut moderate_n) = (0usize, 0usize);
            for t in ts {
                for &b in &t.bumps_crossed {
                    if bumps.get(b).is_some_and(|b| b.height >= large) {
                        large_n += 1;
                    } else {
                        moderate_n += 1;
                    }
                }
            }
            let progress_m: f64 = ts
                .iter()
                .map(|t| {
                    t.path.last().map_or(0.0, |p| p.x as f64) - t.path.first().map_or(0.0, |p| p.x as f64)
                })
                .sum();
            SafeSummary {
                method: m.name().to_string(),
                trials: ts.len(),
                completed: ts.iter().filter(|t| t.completed).count(),
                rollovers: ts.iter().filter(|t| t.rollover()).count(),
                collisions: ts.iter().filter(|t| t.collision()).count(),
                other_events: ts
                    .iter()
                    .filter(|t| matches!(t.ending, Ending::Event(_)) && !t.rollover() && !t.collision())
                    .count(),
                mean_speed: points.iter().map(|p| p.speed as f64).sum::<f64>() / np,
                motions: motions.map(|m| (m.mean(), m.max)),
                mean_impact: points.iter().map(|p| p.impact as f64).sum::<f64>() / np,
                large_bumps_per_trial: large_n as f64 / n,
                moderate_bumps_per_trial: moderate_n as f64 / n,
                detour: ts.iter().map(|t| t.distance).sum::<f64>() / progress_m.max(1e-9),
                mean_uncertainty: points.iter().map(|p| p.uncertainty as f64).sum::<f64>() / np,
                share_above: thresholds
                    .iter()
                    .map(|&xi| {
                        (
                            xi,
                            points.iter().filter(|p| p.uncertainty > xi).count() as f64 / np,
                        )
                    })
                    .collect(),
            }
        })
        .collect()
}

/// Every trial file of `cfg` found in `store`, per method, and the cells missing.
///
/// # Errors
/// A trial file that cannot be read or holds impossible values.
pub fn collect(cfg: &ExperimentConfig, store: &Store) -> Result<(MethodTrials, Vec<String>)> {
    let mut out = Vec::new();
    let mut missing = Vec::new();
    for m in &cfg.safe.methods {
        let mut ts = Vec::new();
        for t in 0..cfg.safe.trials {
            match read_trial(&trial_path(store, m.method, t))? {
                Some(x) => ts.push(x),
                None => missing.push(format!("safe {} trial {}", m.method.name(), t + 1)),
            }
        }
        if !ts.is_empty() {
            out.push((m.method, ts));
        }
    }
    Ok((out, missing))
}

/// Table safe as CSV: per method the mean and max of each motion, events, speed, ours and the
/// paper's.
pub fn table_csv(s: &[SafeSummary]) -> String {
    let mut c = String::from("source,method,trials,completed,rollovers,collisions,other_events,mean_speed");
    for name in ["vz", "az", "roll_rate", "pitch_rate", "roll_acc", "pitch_acc"] {
        let _ = write!(c, ",{name}_mean,{name}_max");
    }
    c.push('\n');
    for x in s {
        let _ = write!(
            c,
            "ours,{},{},{},{},{},{},{:.4}",
            x.method, x.trials, x.completed, x.rollovers, x.collisions, x.other_events, x.mean_speed
        );
        for (mean, max) in x.motions {
            let _ = write!(c, ",{mean:.5},{max:.5}");
        }
        c.push('\n');
    }
    for (name, row) in PAPER_TABLE {
        let _ = write!(c, "paper,{name},,,,,,");
        for (mean, max) in row {
            let _ = write!(c, ",{mean},{max}");
        }
        c.push('\n');
    }
    c
}

/// Per-trial values of one method: the twelve motion statistics (mean and max of each of the
/// six motions), large and moderate bumps crossed, mean speed, path per metre of course, mean
/// roll² + pitch² rate.
struct PerTrial {
    motions: Vec<[f64; 12]>,
    large: Vec<f64>,
    moderate: Vec<f64>,
    speed: Vec<f64>,
    detour: Vec<f64>,
    impact: Vec<f64>,
}

fn per_trial(cfg: &ExperimentConfig, ts: &[SafeTrial]) -> PerTrial {
    let bumps = cfg.safe.course.bumps();
    let large = cfg.safe.large_bump * cfg.safe.course.scale;
    let is_large = |b: &usize| bumps.get(*b).is_some_and(|b| b.height >= large);
    PerTrial {
        motions: ts
            .iter()
            .map(|t| {
                let mut s = [0.0; 12];
                for (k, m) in t.motions.iter().enumerate() {
                    (s[2 * k], s[2 * k + 1]) = (m.mean(), m.max);
                }
                s
            })
            .collect(),
        large: ts
            .iter()
            .map(|t| t.bumps_crossed.iter().filter(|b| is_large(b)).count() as f64)
            .collect(),
        moderate: ts
            .iter()
            .map(|t| t.bumps_crossed.iter().filter(|b| !is_large(b)).count() as f64)
            .collect(),
        speed: ts.iter().map(|t| t.mean_speed).collect(),
        detour: ts
            .iter()
            .map(|t| {
                let along =
                    t.path.last().map_or(0.0, |p| p.x as f64) - t.path.first().map_or(0.0, |p| p.x as f64);
                t.distance / along.max(1e-9)
            })
            .collect(),
        impact: ts
            .iter()
            .map(|t| t.path.iter().map(|p| p.impact as f64).sum::<f64>() / t.path.len().max(1) as f64)
            .collect(),
    }
}

/// "a is larger than b" from per-trial values: Welch's 95 % interval of the difference.
fn larger(a: &[f64], b: &[f64]) -> (Verdict, MeanInterval) {
    let d = welch_difference(a, b);
    (sign_of_mean(&d), d)
}

/// The claims of Q3 with our numbers, decided by Welch 95 % intervals over the trials.
pub fn claims(
    cfg: &ExperimentConfig,
    s: &[SafeSummary],
    trials: &[(Deployment, Vec<SafeTrial>)],
) -> Vec<Claim> {
    let get = |n: &str| s.iter().find(|x| x.method == n && x.trials > 0);
    let pt = |n: &str| {
        trials
            .iter()
            .find(|(m, ts)| m.name() == n && !ts.is_empty())
            .map(|(_, ts)| per_trial(cfg, ts))
    };
    let claim = |claim: &str, ours: String, statistics: String, verdict: Verdict| Claim {
        experiment: "Q3".into(),
        claim: claim.into(),
        ours,
        statistics,
        verdict,
    };
    let show = |d: &MeanInterval| format!("{:+.3} ({:+.3} to {:+.3})", d.mean, d.lo, d.hi);
    let mut out = Vec::new();
    let (un, np, hy, co) = (get("UN"), get("NP"), get("Hybrid"), get("Conservative"));
    let (tun, tnp, thy, tco) = (pt("UN"), pt("NP"), pt("Hybrid"), pt("Conservative"));
    // 1. Hybrid and Conservative below UN and NP: each of the 12 statistics (mean and max of
    //    six motions) per pair, by Welch intervals over the trials; a pair holds if at least
    //    10 of 12 are significantly lower, fails if more than 2 are significantly higher.
    let c1 = "Hybrid and Conservative have lower vertical and angular motion than UN and NP (mean and max; ≥ 10 of 12 statistics per pair)";
    out.push(match (&tun, &tnp, &thy, &tco) {
        (Some(un), Some(np), Some(hy), Some(co)) => {
            let pair = |a: &PerTrial, b: &PerTrial| {
                let (mut lower, mut higher) = (0, 0);
                for k in 0..12 {
                    let xa: Vec<f64> = a.motions.iter().map(|m| m[k]).collect();
                    let xb: Vec<f64> = b.motions.iter().map(|m| m[k]).collect();
                    match larger(&xb, &xa).0 {
                        Verdict::Supported => lower += 1,
                        Verdict::Contradicted => higher += 1,
                        _ => {}
                    }
                }
                let v = if lower >= 10 {
                    Verdict::Supported
                } else if higher > 2 {
                    Verdict::Contradicted
                } else {
                    Verdict::Inconclusive
                };
                (lower, higher, v)
            };
            let pairs = [
                ("Hybrid<UN", pair(hy, un)),
                ("Hybrid<NP", pair(hy, np)),
                ("Cons.<UN", pair(co, un)),
                ("Cons.<NP", pair(co, np)),
            ];
            claim(
                c1,
                pairs
                    .iter()
                    .map(|(n, (l, h, _))| format!("{n}: {l}/12 significantly lower, {h} higher"))
                    .collect::<Vec<_>>()
                    .join("; "),
                format!(
                    "Welch 95 % interval per statistic over {} trial(s) per method; a pair holds with ≥ 10 lower, fails with > 2 higher",
                    un.speed.len()
                ),
                crate::analysis::claims::all_of(&pairs.map(|p| p.1.2)),
            )
        }
        _ => Claim::missing("Q3", c1, "needs all four methods"),
    });
    // 2. UN drives over the large bumps (the paper: and overturns).
    let c2 = "UN drives over the large bumps (more large bumps crossed per trial than Hybrid)";
    out.push(match (un, hy, &tun, &thy) {
        (Some(un), Some(hy), Some(tun), Some(thy)) => {
            let (v, d) = larger(&tun.large, &thy.large);
            let ours = format!(
                "UN {:.2} vs Hybrid {:.2} large bumps per trial; UN rollovers {}/{}",
                un.large_bumps_per_trial, hy.large_bumps_per_trial, un.rollovers, un.trials
            );
            claim(c2, ours, format!("UN − Hybrid {}: Welch 95 %", show(&d)), v)
        }
        _ => Claim::missing("Q3", c2, "needs UN and Hybrid"),
    });
    // 3. NP avoids moderate bumps but not the largest.
    let c3 = "NP avoids moderate bumps (fewer than UN) but not the largest (crosses some)";
    out.push(match (un, np, &tun, &tnp) {
        (Some(un), Some(np), Some(tun), Some(tnp)) => {
            let (v, d) = larger(&tun.moderate, &tnp.moderate);
            let crosses = if tnp.large.iter().any(|&x| x > 0.0) {
                Verdict::Supported
            } else {
                Verdict::Inconclusive
            };
            claim(
                c3,
                format!(
                    "moderate per trial NP {:.2} vs UN {:.2}; large per trial NP {:.2}",
                    np.moderate_bumps_per_trial, un.moderate_bumps_per_trial, np.large_bumps_per_trial
                ),
                format!(
                    "UN − NP moderate {}: Welch 95 %; \"crosses some\" holds once an NP trial crosses a large bump",
                    show(&d)
                ),
                crate::analysis::claims::all_of(&[v, crosses]),
            )
        }
        _ => Claim::missing("Q3", c3, "needs UN and NP"),
    });
    // 4. Hybrid slows before bumps and detours.
    let c4 = "Hybrid slows down and detours (lower mean speed and a longer path per metre of course than UN)";
    out.push(match (un, hy, &tun, &thy) {
        (Some(un), Some(hy), Some(tun), Some(thy)) => {
            let (v1, d1) = larger(&tun.speed, &thy.speed);
            let (v2, d2) = larger(&thy.detour, &tun.detour);
            let ours = format!(
                "mean speed Hybrid {:.2} vs UN {:.2} m/s; path per metre {:.3} vs {:.3}",
                hy.mean_speed, un.mean_speed, hy.detour, un.detour
            );
            let (speed, path) = (show(&d1), show(&d2));
            let stats = format!("speed UN − Hybrid {speed}, path per metre Hybrid − UN {path}: Welch 95 %");
            claim(c4, ours, stats, crate::analysis::claims::all_of(&[v1, v2]))
        }
        _ => Claim::missing("Q3", c4, "needs UN and Hybrid"),
    });
    // 5. Conservative is the smoothest.
    let c5 = "Conservative is the smoothest (lowest mean roll² + pitch² rate)";
    let all: Vec<&SafeSummary> = [un, np, hy, co].into_iter().flatten().collect();
    out.push(match (&tco, all.len()) {
        (Some(tco), 4) => {
            let mut vs = Vec::new();
            let mut stats = Vec::new();
            for (n, t) in [("UN", &tun), ("NP", &tnp), ("Hybrid", &thy)] {
                if let Some(t) = t {
                    let (v, d) = larger(&t.impact, &tco.impact);
                    vs.push(v);
                    stats.push(format!("{n} − Cons. {}", show(&d)));
                }
            }
            claim(
                c5,
                all.iter()
                    .map(|x| format!("{} {:.4}", x.method, x.mean_impact))
                    .collect::<Vec<_>>()
                    .join(", "),
                format!("per-trial means, Welch 95 %: {}", stats.join(", ")),
                crate::analysis::claims::all_of(&vs),
            )
        }
        _ => Claim::missing("Q3", c5, "needs all four methods"),
    });
    out
}

/// The Q3 section of REPORT.md (with the mechanism's numbers when they were measured).
pub fn markdown(cfg: &ExperimentConfig, s: &[SafeSummary], mech: Option<&Mechanism>) -> String {
    let mut m = String::new();
    let sc = &cfg.safe;
    let _ = writeln!(
        m,
        "\n## Q3: uncertainty-aware deployment off-road\n\n\
         The terrain-aware PENN (the run's MLP with a {p}×{p} patch encoder, conv 1→{c1}→{c2}, kernel 3, stride 2) was \
         trained for {e} epochs on Ours' exploration transitions with every patch replaced by N(0, {sd}²) noise; SMPPI, \
         T = {t}, K = {k}, target {v:.1} km/h, {n} trial(s) per method on a {len:.0} m × {wid:.0} m course ({b} bumps, \
         obstacles in M). 𝔘 is uncertainty sampling (eq. 5) in the paper's space of the scaled next-state residual Δx̃ = ẋ·Δt/s (see Units).\n",
        p = sc.encoder.patch_cells,
        c1 = sc.encoder.conv1_channels,
        c2 = sc.encoder.conv2_channels,
        e = sc.train_epochs,
        sd = sc.map_noise_std,
        t = cfg.controller.table.smppi_horizon,
        k = sc.samples,
        v = sc.target_speed * 3.6,
        n = sc.trials,
        len = sc.course.length * sc.course.scale,
        wid = sc.course.width * sc.course.scale,
        b = sc.course.bumps,
    );
    let _ = writeln!(
        m,
        "Mean / max over every 10 ms sample of every trial (paper's Table safe in brackets):\n"
    );
    let _ = write!(
        m,
        "| Method | Reached the end | Rollovers | Collisions | Other events (stuck, out of bounds) | Time up | Mean speed [m/s] |"
    );
    for name in MOTIONS {
        let _ = write!(m, " {name} mean / max |");
    }
    let _ = writeln!(m, "\n|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for x in s {
        let paper = PAPER_TABLE.iter().find(|(n, _)| *n == x.method).map(|p| p.1);
        let time_up = x.trials - x.completed - x.rollovers - x.collisions - x.other_events;
        let _ = write!(
            m,
            "| {} | {}/{} | {} | {} | {} | {time_up} | {:.2} |",
            x.method, x.completed, x.trials, x.rollovers, x.collisions, x.other_events, x.mean_speed
        );
        for (i, (mean, max)) in x.motions.iter().enumerate() {
            let p = paper.map_or(String::new(), |p| format!(" ({} / {})", p[i].0, p[i].1));
            let _ = write!(m, " {mean:.3} / {max:.2}{p} |");
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(
        m,
        "\n| Method | Large bumps crossed / trial | Moderate bumps / trial | Path per metre of course | Mean roll²+pitch² rate | Mean 𝔘 on the path |\n|---|---|---|---|---|---|"
    );
    for x in s {
        let shares = x
            .share_above
            .iter()
            .map(|(xi, f)| format!("𝔘 > {xi}: {:.0} %", 100.0 * f))
            .collect::<Vec<_>>()
            .join(", ");
        let _ = writeln!(
            m,
            "| {} | {:.2} | {:.2} | {:.3} | {:.4} | {:.3} ({shares}) |",
            x.method,
            x.large_bumps_per_trial,
            x.moderate_bumps_per_trial,
            x.detour,
            x.mean_impact,
            x.mean_uncertainty
        );
    }
    let reached: usize = s.iter().map(|x| x.completed).sum();
    let trials: usize = s.iter().map(|x| x.trials).sum();
    if reached < trials {
        let _ = writeln!(
            m,
            "\n{reached} of {trials} trials reached the end of the course; the others ended as the first table says, so \
             the motion statistics and the claims compare the stretches each method drove, not the whole course."
        );
    }
    if let Some(k) = mech {
        let flat = k.class("flat").map_or(0.0, |t| t.u);
        let (bumps, bumps_max) = k.bumps().unwrap_or((0.0, 0.0));
        let _ = write!(
            m,
            "\n**The mechanism.** Driving straight at {:.1} m/s, the trained model's 𝔘 (mean of {MECHANISM_DRAWS} draws, \
             in the paper's space of the scaled next-state residual: see Units) is {flat:.4} on flat ground and {bumps:.4} \
             on the course's bumps on average (at most {bumps_max:.4}); the table per terrain class is in the Units section.",
            k.speed,
        );
        for sm in &sc.methods {
            if let UncertaintyTerm::Hybrid { threshold, .. } = sm.term {
                let xi = threshold as f64;
                let what = if xi < flat {
                    "lies below 𝔘 on flat ground: the hard term is on nearly everywhere and penalizes every sample alike"
                } else if xi < bumps {
                    "lies between flat ground and the average bump: the hard term separates them"
                } else if xi < bumps_max {
                    "is exceeded only on the roughest bump patches"
                } else {
                    "is above 𝔘 on every bump patch: the hard term never fires on the bumps"
                };
                let _ = write!(m, " {}'s ξ = {threshold} {what}.", sm.method.name());
            }
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(
        m,
        "\nA bump is crossed when the centre of gravity passes within half its radius of its top; large: at least {:.2} m \
         high. Data: `safe/table.csv`, per trial `safe/<method>/trial_NN.json`.",
        sc.large_bump * sc.course.scale
    );
    m
}

/// Writes `safe/table.csv` and `safe/summary.json` for what exists.
///
/// # Errors
/// Failed writes.
pub fn write_outputs(store: &Store, s: &[SafeSummary]) -> Result<()> {
    write_bytes(&dir(store).join("table.csv"), table_csv(s).as_bytes())?;
    write_json(&dir(store).join("summary.json"), &s)
}

/// What safe's report read: the trials and the mechanism measured on the model.
pub struct SafeFound {
    /// Trials per method.
    pub trials: MethodTrials,
    /// 𝔘 per terrain class, if the model was trained.
    pub mechanism: Option<Mechanism>,
}

/// Writes Table safe and Fig. safe, adds Q3's claims, section and `summary.json`'s `safe`;
/// shares [`SafeFound`].
///
/// # Errors
/// Unreadable cells or unwritable files.
pub fn report(r: &mut Report) -> Result<()> {
    let (cfg, store) = (r.cfg, r.store);
    let (trials, missing) = collect(cfg, store)?;
    let summary = summarize(cfg, &trials);
    let mechanism: Option<Mechanism> = read_json(&dir(store).join("mechanism.json"))?;
    if !trials.is_empty() {
        write_outputs(store, &summary)?;
        r.claims.extend(claims(cfg, &summary, &trials));
        r.sections.push(markdown(cfg, &summary, mechanism.as_ref()));
        let world = course(cfg)?;
        figures::safe_paths(&store.figure("safe.svg"), cfg, &world, &trials)?;
        r.figure(
            "safe.svg",
            "Fig. safe: each method's trials on the off-road course, coloured by roll² + pitch² rate (max over 3 s, normalized by the maximum of all trials)",
        );
        figures::safe_uncertainty(&store.figure("safe_uncertainty.svg"), &trials)?;
        r.figure(
            "safe_uncertainty.svg",
            "𝔘 of the executed action along the course, per method (mean over trials in 2 m bins)",
        );
        r.missing.extend(missing);
    } else if let Some(why) = read_json::<String>(&dir(store).join("skipped.json"))? {
        r.missing.push(format!("safe: not run — {why}"));
    } else {
        r.missing.push("safe: no trials yet".into());
    }
    r.summarize("safe", &summary)?;
    r.put(SafeFound { trials, mechanism });
    Ok(())
}

/// Q3 as a phase: one cell per (method, trial), after the terrain-aware PENN.
pub struct Safe;

impl Phase for Safe {
    fn name(&self) -> &'static str {
        "safe"
    }
    fn about(&self) -> &'static str {
        "Q3: the terrain-aware PENN (trained on Ours' exploration data with noise patches) deploys with UN, NP, Hybrid and Conservative on the off-road course (needs `explore` of Ours first, here or in `--from DIR`)."
    }
    fn config_section(&self) -> &'static str {
        "safe"
    }
    fn counts(&self) -> &'static str {
        "trial(s)"
    }
    fn check(&self, inv: &Invocation) -> Result<()> {
        if inv.explores {
            if inv.from.is_some() {
                bail!("`all` explores into --out itself: --from is for `safe` alone");
            }
            return Ok(());
        }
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
