//! Q1, active exploration (Experiments A): per method, iterations of a 30 s episode on the
//! field followed by retraining the PENN on all data so far; the hull volume of all (x, u) and
//! the episode's statistics per iteration; every iteration's model saved. Each (seed, method)
//! is a cell; an interrupted cell resumes after its last finished iteration, with identical
//! results (every random stream is seeded per seed, method and iteration, and the model
//! resumes from its file).

pub mod figures;
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
pub mod report;

use crate::analysis::hull::convex_hull;
use crate::config::ExperimentConfig;
use crate::drive::{Run, drive, exploration_controller, seed_for, trial_sim};
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use mppi::strategy::Exploration;
use penn::{Penn, PennError, TrainConfig, TransitionDataset};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::SimConfig;

/// One iteration's numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRow {
    /// 1-based iteration.
    pub iteration: usize,
    /// Transitions collected so far.
    pub transitions: usize,
    /// Control steps of this episode.
    pub steps: usize,
    /// How the episode ended.
    pub ending: String,
    /// Mean true speed of the episode [m/s].
    pub mean_speed: f64,
    /// Largest |β| of the episode's true states [rad].
    pub max_abs_sideslip: f64,
    /// Largest |r| of the episode's true states [rad/s].
    pub max_abs_yaw_rate: f64,
    /// 5-D convex-hull volume of all (v_x, v_y, r, δ, v_des) so far, physical units, over the
    /// true states visited (observation noise would inflate the hull by its tails).
    pub hull_volume: f64,
    /// Mean training loss of the kept epoch; None if the model was not trained (fewer
    /// transitions than a train/test split needs) — written as `null`, read back as None.
    pub train_loss: Option<f64>,
    /// Test NLL of the kept epoch (None: not trained).
    pub test_nll: Option<f64>,
    /// Test RMSE of ẋ (v̇_x, v̇_y, ṙ) of the kept epoch (None: not trained).
    pub test_rmse: Option<[f64; 3]>,
    /// Median over the episode's executed steps of the JRD (eq. 8–9) of the model that drove
    /// it (None: no full window) — Ours' information gain, whatever the method.
    #[serde(default)]
    pub jrd_median: Option<f64>,
    /// The same for uncertainty sampling 𝔘 (eq. 5, in the paper's space Δx̃ = ẋ·Δt/s) — US's.
    #[serde(default)]
    pub sampling_median: Option<f64>,
}

/// The medians of the JRD and of 𝔘 that `model` assigns to the executed steps of `run` (each
/// step's window of the last H observed pairs, its own action newest): the magnitudes behind the
/// paper's "the quantified information gain in both methods is of similar magnitude" (w_D = 100
/// for both). 𝔘's draws come from `seed`.
///
/// # Errors
/// The episode's arrays do not fit the model.
pub fn bonus_medians(model: &Penn, run: &Run, seed: u64) -> Result<(Option<f64>, Option<f64>)> {
    let mut data = TransitionDataset::new(model.config());
    data.push_episode(model.config(), &run.episode())?;
    if data.is_empty() {
        return Ok((None, None));
    }
    let engine = penn::InferenceEngine::new(model);
    let mut ws = engine.workspace(data.len());
    let mut measure = |mode| -> Option<f64> {
        let p = engine.predict(data.inputs(), None, mode, &mut ws);
        let u: Vec<f64> = p.uncertainty.iter().map(|&v| v as f64).collect();
        crate::analysis::stats::median(&u)
    };
    Ok((
        measure(penn::Uncertainty::Jrd),
        measure(penn::Uncertainty::Sampling { seed }),
    ))
}

/// A method's progress: the commit point of every iteration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Hash of the configuration that produced it.
    pub config_hash: String,
    /// Last finished iteration (0: none).
    pub finished: usize,
    /// Vertices of the hull so far (physical units), to grow it incrementally.
    pub hull_points: Vec<[f64; 5]>,
    /// Rows of the finished iterations.
    pub rows: Vec<IterationRow>,
}

/// Reads the `progress.json` of the cell (`seed`, `method`), checked: it belongs to `cfg` (its configuration hash),
/// and its rows are exactly iterations 1 … `finished`, no more than `cfg` runs. `None` if the
/// method has not started.
///
/// # Errors
/// An unreadable file, another configuration's progress, or rows that disagree with
/// `finished` (each naming the file).
pub fn read_progress(
    cfg: &ExperimentConfig,
    store: &Store,
    seed: u64,
    method: Exploration,
) -> Result<Option<Progress>> {
    let path = store.progress(seed, method);
    let Some(p) = read_json::<Progress>(&path)? else {
        return Ok(None);
    };
    if p.config_hash != cfg.hash() {
        anyhow::bail!(
            "{} was produced by another configuration (hash {} vs {}): its models do not belong to this run; use the run's own config.json or another --out",
            path.display(),
            p.config_hash,
            cfg.hash()
        );
    }
    let numbered = p.rows.iter().enumerate().all(|(k, r)| r.iteration == k + 1);
    if p.rows.len() != p.finished || !numbered || p.finished > cfg.explore.iterations {
        anyhow::bail!(
            "{} is inconsistent: `finished` is {} but it holds {} rows{} (the configuration runs {} iterations)",
            path.display(),
            p.finished,
            p.rows.len(),
            if numbered { "" } else { " not numbered 1, 2, …" },
            cfg.explore.iterations
        );
    }
    Ok(Some(p))
}

/// Rewrites `iterations.csv` from the progress rows unless it already holds them (a damaged
/// or deleted CSV is rebuilt by `report` and `--resume`). With `newer_ok` (a reader such as
/// `report`, beside a writer that may have committed more iterations since) a CSV that holds
/// these rows followed by more is left alone.
///
/// # Errors
/// The write.
pub fn write_iterations_csv(
    store: &Store,
    seed: u64,
    method: Exploration,
    progress: &Progress,
    newer_ok: bool,
) -> Result<()> {
    let path = store.explore_dir(seed, method).join("iterations.csv");
    let text = csv(&progress.rows);
    let old = std::fs::read(&path).unwrap_or_default();
    let fine = old == text.as_bytes() || (newer_ok && old.starts_with(text.as_bytes()));
    if !fine {
        write_bytes(&path, text.as_bytes())?;
    }
    Ok(())
}

/// Runs the exploration cell of `method` with `seed` (resuming from its progress if `resume`).
/// `budget` caps the iterations finished in this call (None: run to the end).
// Long because an iteration is one transaction: episode, dataset, training, hull, then the
// commit point written last; splitting it would spread the commit order over functions.
pub fn run_method(
    cfg: &ExperimentConfig,
    store: &Store,
    seed: u64,
    method: Exploration,
    resume: bool,
    budget: Option<usize>,
    bar: &ProgressBar,
) -> Result<Progress> {
    let mi = method as u64;
    let hash = cfg.hash();
    let mut progress: Progress = if resume {
        read_progress(cfg, store, seed, method)?.unwrap_or_default()
    } else {
        Progress::default()
    };
    if progress.finished > 0 {
        write_iterations_csv(store, seed, method, &progress, false)?;
    }
    progress.config_hash = hash;
    // The finished iterations' data, and their models: one that is missing or does not load is
    // rebuilt from the model before it and the data so far, as the iteration trained it (the
    // same seed, so the same bytes).
    let mut data = TransitionDataset::new(&cfg.penn);
    let mut model = Penn::new(cfg.penn.clone(), seed_for(seed, "penn", mi, 0))?;
    let mut rebuilt = Vec::new();
    for i in 1..=progress.finished {
        let run: Run = read_json(&store.run(seed, method, i))?.with_context(|| {
            format!(
                "missing episode {i} of {} seed {seed} ({}): the iterations from {i} on cannot be rebuilt; delete {} to redo the cell",
                method.name(),
                store.run(seed, method, i).display(),
                store.progress(seed, method).display()
            )
        })?;
        data.push_episode(&cfg.penn, &run.episode())?;
        match Penn::load(&store.model(seed, method, i)) {
            Ok(m) => model = m,
            Err(_) => {
                train_iteration(cfg, &mut model, &data, seed, mi, i)?;
                write_bytes(&store.model(seed, method, i), &model.to_json())?;
                rebuilt.push(i);
            }
        }
    }
    if !rebuilt.is_empty() {
        bar.println(format!(
            "{} seed {seed}: rebuilt the missing or damaged model(s) of iteration(s) {rebuilt:?} from their episodes",
            method.name()
        ));
    }
    bar.inc(progress.finished as u64);
    let world = Arc::new(cfg.explore.field.build());
    let vehicle = crate::drive::vehicle(cfg)?;
    let preset = method.preset(&cfg.controller.table);
    let last = budget.map_or(cfg.explore.iterations, |b| {
        (progress.finished + b).min(cfg.explore.iterations)
    });
    for i in progress.finished + 1..=last {
        bar.set_message(format!("{} iteration {i}", method.name()));
        let it = i as u64;
        let mut controller = exploration_controller(
            cfg,
            &model,
            world.clone(),
            preset.horizon,
            preset.term,
            preset.uncertainty,
            seed_for(seed, "mppi", mi, it),
        );
        let sim_seed = seed_for(seed, "sim", mi, it);
        let mut sim = trial_sim(cfg, &vehicle, world.clone(), SimConfig::default(), sim_seed);
        // Each episode starts at the centre with its own heading (the supervisors' reset).
        let yaw = (seed_for(seed, "spawn", mi, it) % 3600) as f64 / 3600.0 * std::f64::consts::TAU;
        sim.state_mut().x.orientation = vehicle_sim::Quat::from_euler(0.0, 0.0, yaw);
        let run = drive(
            cfg,
            &mut sim,
            &mut controller,
            cfg.explore.episode_seconds,
            None,
            preset.execution_noise,
            seed_for(seed, "rn", mi, it),
        );
        let (jrd_median, sampling_median) = bonus_medians(&model, &run, seed_for(seed, "bonus", mi, it))?;
        data.push_episode(&cfg.penn, &run.episode())?;
        // Grow the hull from its previous vertices and the new (x, u).
        let mut pts: Vec<f64> = progress
            .hull_points
            .iter()
            .flat_map(|p| p.iter().copied())
            .collect();
        for s in &run.samples {
            pts.extend([
                s.truth[0] as f64,
                s.truth[1] as f64,
                s.truth[2] as f64,
                s.u[0] as f64,
                s.u[1] as f64,
            ]);
        }
        let hull = convex_hull(&pts, 5);
        progress.hull_points = hull
            .vertices
            .iter()
            .map(|&v| {
                [
                    pts[v * 5],
                    pts[v * 5 + 1],
                    pts[v * 5 + 2],
                    pts[v * 5 + 3],
                    pts[v * 5 + 4],
                ]
            })
            .collect();
        if hull.vertices.is_empty() {
            // Too few points for a 5-D hull yet: keep them all.
            progress.hull_points = pts
                .chunks_exact(5)
                .map(|p| [p[0], p[1], p[2], p[3], p[4]])
                .collect();
        }
        let (train_loss, test_nll, test_rmse) = train_iteration(cfg, &mut model, &data, seed, mi, i)
            .with_context(|| {
                format!(
                    "training {} after iteration {i}; the model of iteration {} is kept",
                    method.name(),
                    i - 1
                )
            })?;
        let speeds: Vec<f64> = run.samples.iter().map(|s| s.speed()).collect();
        progress.rows.push(IterationRow {
            iteration: i,
            transitions: data.len(),
            steps: run.samples.len(),
            ending: run.ending.label(),
            mean_speed: speeds.iter().sum::<f64>() / speeds.len().max(1) as f64,
            max_abs_sideslip: run.samples.iter().map(|s| s.sideslip().abs()).fold(0.0, f64::max),
            max_abs_yaw_rate: run
                .samples
                .iter()
                .map(|s| s.truth[2].abs() as f64)
                .fold(0.0, f64::max),
            hull_volume: hull.volume,
            train_loss,
            test_nll,
            test_rmse,
            jrd_median,
            sampling_median,
        });
        // Commit: model and episode first, then the progress that points at them.
        write_bytes(&store.model(seed, method, i), &model.to_json())?;
        write_json(&store.run(seed, method, i), &run)?;
        progress.finished = i;
        write_json(&store.progress(seed, method), &progress)?;
        write_iterations_csv(store, seed, method, &progress, false)?;
        bar.inc(1);
    }
    Ok(progress)
}

/// The best epoch's train loss, test NLL and test RMSE of an iteration's training.
type TrainScores = (Option<f64>, Option<f64>, Option<[f64; 3]>);

/// The training of iteration `i` (its seed) on the data so far: the best epoch's train loss,
/// test NLL and test RMSE, or none when there are fewer transitions than a split needs (the
/// first episodes may end at once; the model is then unchanged).
fn train_iteration(
    cfg: &ExperimentConfig,
    model: &mut Penn,
    data: &TransitionDataset,
    seed: u64,
    mi: u64,
    i: usize,
) -> Result<TrainScores, PennError> {
    let train = TrainConfig {
        seed: seed_for(seed, "train", mi, i as u64),
        ..cfg.train.clone()
    };
    match penn::train(model, data, &train, |_| {}) {
        Ok(report) => {
            let b = report.best();
            Ok((
                Some(b.train_loss),
                Some(b.test_nll),
                Some([b.test_rmse[0], b.test_rmse[1], b.test_rmse[2]]),
            ))
        }
        Err(PennError::NotEnoughData(_)) => Ok((None, None, None)),
        Err(e) => Err(e),
    }
}

/// A CSV cell of a value spanning decades (the bonuses), six significant digits; empty for
/// a value that does not exist or is not finite.
pub(crate) fn sci_cell(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map_or(String::new(), |x| format!("{x:.6e}"))
}

/// The rows as CSV.
pub fn csv(rows: &[IterationRow]) -> String {
    let mut s = String::from(
        "iteration,transitions,steps,ending,mean_speed,max_abs_sideslip,max_abs_yaw_rate,hull_volume,train_loss,test_nll,test_rmse_vx,test_rmse_vy,test_rmse_r,jrd_median,sampling_median\n",
    );
    // An empty cell for a value that does not exist (not trained) or is not finite.
    let cell = |v: Option<f64>| {
        v.filter(|x| x.is_finite())
            .map_or(String::new(), |x| format!("{x:.6}"))
    };
    for r in rows {
        let rmse = |d: usize| cell(r.test_rmse.map(|e| e[d]));
        s.push_str(&format!(
            "{},{},{},{},{:.6},{:.6},{:.6},{:.6e},{},{},{},{},{},{},{}\n",
            r.iteration,
            r.transitions,
            r.steps,
            r.ending,
            r.mean_speed,
            r.max_abs_sideslip,
            r.max_abs_yaw_rate,
            r.hull_volume,
            cell(r.train_loss),
            cell(r.test_nll),
            rmse(0),
            rmse(1),
            rmse(2),
            sci_cell(r.jrd_median),
            sci_cell(r.sampling_median)
        ));
    }
    s
}

/// Q1 as a phase: one cell per (seed, method), its progress bar counting iterations.
pub struct Explore;

impl Phase for Explore {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "explore",
            help: "Q1: active exploration on the field (Ours, US, JDRX, RN), retraining after every episode.",
            config_section: "explore",
            counts: "cell(s) (seed × method)",
        }
    }
    fn needs_exploration(&self) -> bool {
        false
    }
    fn check_results(&self, inv: &Invocation) -> Result<()> {
        for (seed, m) in inv.cfg.explore_cells() {
            read_progress(inv.cfg, inv.store, seed, m)?;
        }
        Ok(())
    }
    fn steps(&self, inv: &Invocation) -> usize {
        inv.cells.mine(&inv.cfg.explore_cells()).len() * inv.cfg.explore.iterations
    }
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran> {
        let cfg = inv.cfg;
        let mine = inv.cells.mine(&cfg.explore_cells());
        let mut finished = true;
        for &(seed, m) in &mine {
            let p = run_method(cfg, inv.store, seed, m, inv.cells.resume, inv.budget, bar)?;
            finished &= p.finished == cfg.explore.iterations;
        }
        Ok(Ran {
            count: mine.len(),
            finished,
        })
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report::report(r)
    }
}
