//! The appendix's ablations of the learned dynamics ("Additional Details for Learned Dynamics"):
//! a driving dataset on the appendix track, then (a) a deterministic MLP against GRU and LSTM
//! first layers, and (b) the PENN with history lengths H = 1 … 10.
//!
//! **The dataset.** The paper's human drove zig-zag at low speed, high-speed laps and sliding
//! manoeuvres in both directions, 70 minutes at 10 Hz. Here the scripted driver of
//! [`crate::drive::scripted`] drives the same three styles on the appendix track (1016 m, two moderate
//! and four sharp curves), each for its share of the minutes, half the episodes clockwise, with
//! the run's observation noise. The dataset is written to `ablate/dataset.csv` (format in
//! [`write_dataset`]) and every model trains on what is read back from that file.
//!
//! **One split for all.** Every model predicts the same transitions: each episode is cut so that
//! its first target is the step after the longest history of the study (H_max − H leading steps
//! dropped for history H), so all datasets line up row for row and one seeded 7:3 random split
//! serves every model.
//!
//! **Scores.** The RMSE of the predicted next state per component in the paper's units, the
//! scaled next state x/s with s = (10 m/s, 5 m/s, 1 rad/s) ([`penn::ResidualSpace`]: the error
//! of x̃_t + Δt·ẋ̂ divided by s), at the best epoch on the test split (lowest test MSE for the
//! L2 models, lowest test NLL for the PENNs), and "Total", the RMSE over all three components
//! pooled (√ of the mean of the three squared RMSEs; the paper's Totals agree with this reading
//! to rounding, e.g. H = 3: √((0.0548² + 0.0373² + 0.0319²)/3) = 0.0425 vs 0.0423). Three
//! scores: the ensemble mean against the observed next state (the test targets) and against the
//! true one, and — as the first author's training code scores its test split
//! (`dynamics/nn_vehicle.py`, `test`) — a *sample* x̃ ~ N(μ_b, σ_b²) drawn from each member's
//! Gaussian against the observed next state, its squared error averaged over the members.
//! Physical units (m/s, rad/s) stay in the CSV as extra columns.
//!
//! Cells: one per model (MLP, GRU, LSTM) and one per history length; each writes
//! `ablate/cells/<cell>.json`, `--resume` skips written cells, `--shard` splits them.

use crate::analysis::claims::Claim;
use crate::analysis::stats::{MeanInterval, mean_interval, sign_of_mean};
use crate::config::ExperimentConfig;
use crate::config::ScriptedConfig;
use crate::drive::scripted::scripted_runs;
use crate::drive::{Run, seed_for};
use crate::phases::{Invocation, Phase, Ran, Report};
use crate::store::cells::Cells;
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use penn::{Episode, FirstLayer, Loss, Penn, PennConfig, TrainConfig, TransitionDataset, train_on_split};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A cell of the study.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cell {
    /// (a) A deterministic model (B = 1, L2) with this first layer, H = `model_history`.
    Model(FirstLayer),
    /// (b) The PENN (the run's B, Gaussian NLL) with this history length.
    History(usize),
}

impl Cell {
    /// File stem of its result.
    pub fn name(self) -> String {
        match self {
            Cell::Model(f) => format!("model_{}", f.name()),
            Cell::History(h) => format!("history_{h:02}"),
        }
    }
}

/// The cells in order: the three models, then the history lengths.
pub fn cells(cfg: &ExperimentConfig) -> Vec<Cell> {
    [FirstLayer::Dense, FirstLayer::Gru, FirstLayer::Lstm]
        .into_iter()
        .map(Cell::Model)
        .chain(cfg.ablate.history.iter().map(|&h| Cell::History(h)))
        .collect()
}

/// What a cell found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// [`Cell::name`].
    pub cell: String,
    /// MLP, GRU or LSTM.
    pub model: String,
    /// History length H.
    pub history: usize,
    /// Ensemble members B.
    pub members: usize,
    /// `L2` or `GaussianNll`.
    pub loss: String,
    /// RMSE of the ensemble mean's scaled next state (v_x/10, v_y/5, r/1) against the observed
    /// one at the best epoch (the paper's units, see the module docs).
    pub rmse: [f64; 3],
    /// The pooled RMSE of the three (see the module docs).
    pub total: f64,
    /// The same against the true next state (the simulator's, without observation noise).
    pub true_rmse: [f64; 3],
    /// Their pooled RMSE.
    pub true_total: f64,
    /// RMSE of a sample of each member's Gaussian against the observed next state (the
    /// authors' test metric; equal to `rmse` for the deterministic L2 models).
    pub sample_rmse: [f64; 3],
    /// Its pooled RMSE.
    pub sample_total: f64,
    /// `rmse` in physical units (m/s, m/s, rad/s).
    pub physical_rmse: [f64; 3],
    /// `true_rmse` in physical units.
    pub physical_true_rmse: [f64; 3],
    /// The best epoch (1-based) and the epochs run.
    pub best_epoch: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Total RMSE of every epoch (the learning curve).
    pub curve: Vec<f64>,
    /// Transitions in the training and test splits.
    pub split: [usize; 2],
    /// Mean squared error of the scaled next state against the true one, pooled over (v_x, v_y, r), in each of
    /// [`TEST_BLOCKS`] consecutive blocks of the test split (the split is the same for every
    /// cell, so blocks pair across cells: the claims' paired t intervals).
    #[serde(default)]
    pub true_block_mse: Vec<f64>,
}

/// Blocks of the test split for the paired comparisons of cells.
pub const TEST_BLOCKS: usize = 20;

/// The folder of the study.
fn dir(store: &Store) -> PathBuf {
    store.root.join("ablate")
}

/// Where the dataset is written.
pub fn dataset_path(store: &Store) -> PathBuf {
    dir(store).join("dataset.csv")
}

fn cell_path(store: &Store, cell: Cell) -> PathBuf {
    dir(store).join("cells").join(format!("{}.json", cell.name()))
}

/// The columns of the dataset file.
pub const COLUMNS: [&str; 14] = [
    "episode", "style", "step", "t", "vx", "vy", "r", "steer", "v_des", "vx_true", "vy_true", "r_true", "x",
    "y",
];

/// One episode of the dataset as read back: its style and the model's view of it.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetEpisode {
    /// The driving style's name.
    pub style: String,
    /// Observed states and executed actions.
    pub episode: Episode,
    /// The true states, `[T][3]`.
    pub truth: Vec<f32>,
}

/// A dataset file that cannot be used, naming the file and the line.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file cannot be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The header is not the documented one.
    #[error("{path}:1: the header must be `{expected}`")]
    Header {
        /// The file.
        path: PathBuf,
        /// The documented header.
        expected: String,
    },
    /// A row has the wrong number of columns.
    #[error("{path}:{line}: {found} columns, expected {expected}")]
    Columns {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Columns found.
        found: usize,
        /// Columns expected.
        expected: usize,
    },
    /// A value does not parse or is not finite.
    #[error("{path}:{line}: column `{column}` is `{text}`, not a finite number")]
    Value {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The text found.
        text: String,
    },
    /// Steps of an episode are not 0, 1, 2, … in order.
    #[error("{path}:{line}: episode {episode} step {step} does not follow its previous row")]
    Order {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Episode id.
        episode: usize,
        /// Step found.
        step: usize,
    },
    /// No rows.
    #[error("{path}: no data rows")]
    Empty {
        /// The file.
        path: PathBuf,
    },
}

/// Writes the dataset as CSV: the header [`COLUMNS`], then one row per 10 Hz sample —
/// episode id (0, 1, … in order), style name, step within the episode (0, 1, …), time [s], the
/// observed (noisy) v_x, v_y [m/s] and r [rad/s] that the models see, the executed action
/// (steering-wheel angle [rad], desired speed [m/s]; 0, 0 in an episode's last row, which has no
/// action), the true v_x, v_y, r, and the position x, y [m]. Numbers are written in the shortest
/// form that reads back to the same f32.
///
/// # Errors
/// A failed write.
pub fn write_dataset(path: &Path, runs: &[(String, Run)]) -> Result<()> {
    let mut s = COLUMNS.join(",");
    s.push('\n');
    for (e, (style, run)) in runs.iter().enumerate() {
        let rows = run
            .samples
            .iter()
            .map(|x| (x, x.u))
            .chain([(&run.last, [0.0, 0.0])]);
        for (k, (x, u)) in rows.enumerate() {
            let _ = writeln!(
                s,
                "{e},{style},{k},{},{},{},{},{},{},{},{},{},{},{}",
                x.t, x.x[0], x.x[1], x.x[2], u[0], u[1], x.truth[0], x.truth[1], x.truth[2], x.p[0], x.p[1]
            );
        }
    }
    write_bytes(path, s.as_bytes())
}

/// Reads a dataset written by [`write_dataset`] (or by hand in its format).
///
/// # Errors
/// [`DatasetError`] naming the file and line of the first problem.
pub fn read_dataset(path: &Path) -> Result<Vec<DatasetEpisode>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines();
    let expected = COLUMNS.join(",");
    if lines.next().map(str::trim) != Some(expected.as_str()) {
        return Err(DatasetError::Header {
            path: path.to_path_buf(),
            expected,
        });
    }
    let mut out: Vec<DatasetEpisode> = Vec::new();
    let mut current: Option<usize> = None;
    let mut next_step = 0;
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != COLUMNS.len() {
            return Err(DatasetError::Columns {
                path: path.to_path_buf(),
                line: line_no,
                found: f.len(),
                expected: COLUMNS.len(),
            });
        }
        let value_error = |c: usize| DatasetError::Value {
            path: path.to_path_buf(),
            line: line_no,
            column: COLUMNS[c],
            text: f[c].to_string(),
        };
        let int = |c: usize| f[c].trim().parse::<usize>().map_err(|_| value_error(c));
        let num = |c: usize| {
            f[c].trim()
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| value_error(c))
        };
        let (episode, step) = (int(0)?, int(2)?);
        let values: Vec<f32> = (3..COLUMNS.len()).map(num).collect::<Result<_, _>>()?;
        let new_episode = current != Some(episode);
        let in_order = if new_episode {
            step == 0 && current.is_none_or(|c| episode == c + 1) && (current.is_some() || episode == 0)
        } else {
            step == next_step
        };
        if !in_order {
            return Err(DatasetError::Order {
                path: path.to_path_buf(),
                line: line_no,
                episode,
                step,
            });
        }
        if new_episode {
            out.push(DatasetEpisode {
                style: f[1].trim().to_string(),
                episode: Episode::default(),
                truth: Vec::new(),
            });
            current = Some(episode);
        }
        next_step = step + 1;
        let e = out.last_mut().expect("pushed above");
        e.episode.states.extend_from_slice(&values[1..4]);
        e.episode.actions.extend_from_slice(&values[4..6]);
        e.truth.extend_from_slice(&values[6..9]);
    }
    if out.is_empty() {
        return Err(DatasetError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(out)
}

/// Drives the dataset (every style on the appendix track), seeded from the run's seed.
///
/// # Errors
/// An invalid track or vehicle.
pub fn drive_dataset(cfg: &ExperimentConfig) -> Result<Vec<(String, Run)>> {
    let world = Arc::new(cfg.ablate.track.build()?);
    let mut out = Vec::new();
    for (i, style) in cfg.ablate.styles.iter().enumerate() {
        let seed = seed_for(cfg.seed(), "ablate-dataset", i as u64, 0);
        let driving = ScriptedConfig {
            minutes: cfg.ablate.minutes / cfg.ablate.styles.len() as f64,
            ..style.driving.clone()
        };
        for run in scripted_runs(cfg, &driving, world.clone(), seed)? {
            out.push((style.name.clone(), run));
        }
    }
    Ok(out)
}

/// The dataset of the run: read from `ablate/dataset.csv`, driven and written first if absent.
///
/// # Errors
/// A failed drive or write, or a dataset file that cannot be used.
pub fn dataset(cfg: &ExperimentConfig, store: &Store) -> Result<Vec<DatasetEpisode>> {
    let path = dataset_path(store);
    if !path.exists() {
        write_dataset(&path, &drive_dataset(cfg)?)?;
    }
    Ok(read_dataset(&path)?)
}

/// The transitions of history `h` whose targets line up with every other history's: each
/// episode without its first `h_max − h` steps. With each row: the true next state, `[N][3]`.
///
/// # Errors
/// Inconsistent episode arrays.
fn aligned(
    config: &PennConfig,
    episodes: &[DatasetEpisode],
    h_max: usize,
) -> Result<(TransitionDataset, Vec<f32>)> {
    let (n, m) = (config.state_dim, config.action_dim);
    let cut = h_max - config.history;
    let mut d = TransitionDataset::new(config);
    let mut truth_next = Vec::new();
    for e in episodes {
        let steps = e.episode.states.len() / n;
        if steps <= cut {
            continue;
        }
        // Rows t = h_max − 1 … T − 2 of the episode (original indexing), target step t + 1.
        for t in h_max.saturating_sub(1)..steps.saturating_sub(1) {
            truth_next.extend_from_slice(&e.truth[(t + 1) * n..][..n]);
        }
        d.push_episode(
            config,
            &Episode {
                states: e.episode.states[cut * n..].to_vec(),
                actions: e.episode.actions[cut * m..].to_vec(),
                maps: None,
            },
        )?;
    }
    anyhow::ensure!(
        truth_next.len() == d.len() * n,
        "true states do not line up with the transitions"
    );
    Ok((d, truth_next))
}

/// The scores of a model on the test rows, per component, in the paper's scaled units.
struct Scores {
    /// Ensemble mean vs the observed next state.
    observed: [f64; 3],
    /// Ensemble mean vs the true next state.
    truth: [f64; 3],
    /// One sample per member vs the observed next state, averaged over members.
    sample: [f64; 3],
    /// MSE vs the true next state pooled over components, per test block.
    block_mse: Vec<f64>,
}

/// Next-state RMSE per component of the model's prediction x̃_t + Δt·ẋ on the rows `idx`,
/// scaled by s ([`penn::ResidualSpace`]): the ensemble mean against the observed next state (the
/// test targets, which carry the target's own observation noise) and against the true one, and
/// (with `stochastic`) one draw of each member's Gaussian, from `seed`, against the observed one.
fn next_state_scores(
    model: &Penn,
    data: &TransitionDataset,
    truth_next: &[f32],
    idx: &[usize],
    stochastic: bool,
    seed: u64,
) -> Scores {
    use autodiff::{Graph, Tensor};
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let c = model.config();
    let (hist, n, b) = (c.history_dim(), c.state_dim, c.members);
    let space = penn::ResidualSpace::of(c);
    let newest = c.layout().newest_state();
    let norm = model.normalizer();
    let (hi, lo) = model.logvar_bounds();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut obs, mut tru, mut smp) = ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3]);
    let mut blocks = vec![(0.0f64, 0usize); TEST_BLOCKS];
    for (c_index, chunk) in idx.chunks(4096).enumerate() {
        let mut x = Vec::with_capacity(chunk.len() * hist);
        for &i in chunk {
            let start = x.len();
            x.extend_from_slice(data.input(i));
            norm.standardize_input(&mut x[start..], hist);
        }
        let mut g = Graph::<f32>::untracked();
        let pv = model.param_vars(&mut g, false);
        let inputs = g.constant(Tensor::from_vec(&[chunk.len(), hist], x));
        let (mean, raw) = model.forward(&mut g, &pv, &penn::ForwardInput::Shared { inputs, maps: None });
        let (mean, raw) = (g.value(mean).data(), g.value(raw).data());
        for (r, &i) in chunk.iter().enumerate() {
            let current = &data.input(i)[newest.clone()];
            for d in 0..n {
                let (sd, m0) = (norm.target_std[d], norm.target_mean[d]);
                let at = |m: usize| (m * chunk.len() + r) * n + d;
                let z: f64 = (0..b).map(|m| mean[at(m)] as f64).sum::<f64>() / b as f64;
                // Errors of the next state are Δt times errors of ẋ: scaled, Δt/s times them.
                let observed_rate = data.target(i)[d] as f64;
                let true_rate = (truth_next[i * n + d] as f64 - current[d] as f64) / c.dt;
                let rate = z * sd + m0;
                obs[d] += space.residual(d, rate - observed_rate).powi(2);
                let e = space.residual(d, rate - true_rate).powi(2);
                tru[d] += e;
                let blk = &mut blocks[(c_index * 4096 + r) * TEST_BLOCKS / idx.len()];
                blk.0 += e;
                blk.1 += 1;
                smp[d] += if stochastic {
                    (0..b)
                        .map(|m| {
                            let lv =
                                autodiff::bounded_log_variance(raw[at(m)], hi.data()[d], lo.data()[d]) as f64;
                            let eps: f64 = rand_distr::StandardNormal.sample(&mut rng);
                            let draw = (mean[at(m)] as f64 + (0.5 * lv).exp() * eps) * sd + m0;
                            space.residual(d, draw - observed_rate).powi(2)
                        })
                        .sum::<f64>()
                        / b as f64
                } else {
                    space.residual(d, rate - observed_rate).powi(2)
                };
            }
        }
    }
    let k = idx.len().max(1) as f64;
    let rms = |v: [f64; 3]| v.map(|v| (v / k).sqrt());
    Scores {
        observed: rms(obs),
        truth: rms(tru),
        sample: rms(smp),
        block_mse: blocks.iter().map(|&(e, c)| e / c.max(1) as f64).collect(),
    }
}

/// The model and training of a cell.
pub fn cell_setup(cfg: &ExperimentConfig, cell: Cell) -> (PennConfig, TrainConfig) {
    let train = TrainConfig {
        epochs: cfg.ablate.epochs,
        seed: seed_for(cfg.seed(), "ablate-train", 0, 0),
        ..cfg.train.clone()
    };
    match cell {
        Cell::Model(first_layer) => (
            PennConfig {
                members: 1,
                history: cfg.ablate.model_history,
                first_layer,
                ..cfg.penn.clone()
            },
            TrainConfig {
                loss: Loss::L2,
                ..train
            },
        ),
        Cell::History(history) => (
            PennConfig {
                history,
                ..cfg.penn.clone()
            },
            train,
        ),
    }
}

/// Trains and scores one cell.
///
/// # Errors
/// Too little data for a split, or diverged training.
pub fn run_cell(cfg: &ExperimentConfig, episodes: &[DatasetEpisode], cell: Cell) -> Result<CellResult> {
    let (pc, tc) = cell_setup(cfg, cell);
    let (data, truth_next) = aligned(&pc, episodes, cfg.ablate.max_history())?;
    let (train_idx, test_idx) = data
        .split(
            cfg.ablate.train_fraction,
            seed_for(cfg.seed(), "ablate-split", 0, 0),
        )
        .with_context(|| format!("ablate: splitting the {} transitions of the dataset", data.len()))?;
    let mut model = Penn::new(pc.clone(), seed_for(cfg.seed(), "ablate-init", 0, 0))?;
    let report = train_on_split(&mut model, &data, &train_idx, &test_idx, &tc, |_| {})
        .with_context(|| format!("ablate: training {}", cell.name()))?;
    let space = penn::ResidualSpace::of(&pc);
    let scaled = |r: &[f64]| -> [f64; 3] { std::array::from_fn(|d| space.residual(d, r[d])) };
    let physical = |r: &[f64; 3]| -> [f64; 3] { std::array::from_fn(|d| r[d] * pc.state_scale[d]) };
    let total = |r: &[f64; 3]| (r.iter().map(|v| v * v).sum::<f64>() / 3.0).sqrt();
    let stochastic = tc.loss == Loss::GaussianNll;
    let scores = next_state_scores(
        &model,
        &data,
        &truth_next,
        &test_idx,
        stochastic,
        seed_for(cfg.seed(), "ablate-sample", 0, 0),
    );
    Ok(CellResult {
        cell: cell.name(),
        model: pc.first_layer.name().into(),
        history: pc.history,
        members: pc.members,
        loss: format!("{:?}", tc.loss),
        total: total(&scores.observed),
        rmse: scores.observed,
        true_total: total(&scores.truth),
        true_rmse: scores.truth,
        sample_total: total(&scores.sample),
        sample_rmse: scores.sample,
        physical_rmse: physical(&scores.observed),
        physical_true_rmse: physical(&scores.truth),
        best_epoch: report.best_epoch,
        epochs: report.epochs.len(),
        curve: report
            .epochs
            .iter()
            .map(|e| total(&scaled(&e.test_rmse)))
            .collect(),
        split: [train_idx.len(), test_idx.len()],
        true_block_mse: scores.block_mse,
    })
}

/// Runs `cells`' shard of [`cells`], skipping written ones under `resume`; returns how many the
/// shard holds.
///
/// # Errors
/// As [`dataset`] and [`run_cell`], or a failed write.
pub fn run_cells(cfg: &ExperimentConfig, store: &Store, cells: Cells, bar: &ProgressBar) -> Result<usize> {
    cells.run(
        &self::cells(cfg),
        bar,
        |&c| Ok(cell_path(store, c).exists()),
        |bar| {
            bar.set_message("driving the dataset");
            dataset(cfg, store).map(Some)
        },
        |c| c.name(),
        |episodes, &cell| {
            let result = run_cell(cfg, episodes, cell)?;
            write_json(&cell_path(store, cell), &result)
        },
    )
}

/// The written cells of this configuration, in [`cells`] order, and the missing ones.
///
/// # Errors
/// An unreadable cell file.
pub fn collect(cfg: &ExperimentConfig, store: &Store) -> Result<(Vec<CellResult>, Vec<String>)> {
    let mut found = Vec::new();
    let mut missing = Vec::new();
    for cell in cells(cfg) {
        match read_json::<CellResult>(&cell_path(store, cell))? {
            Some(r) => found.push(r),
            None => missing.push(format!("ablate {}: not run", cell.name())),
        }
    }
    Ok((found, missing))
}

/// The paper's Table model: (name, total, v_x, v_y, r).
pub const PAPER_MODEL: [(&str, [f64; 4]); 3] = [
    ("MLP", [0.0802, 0.0990, 0.0651, 0.0707]),
    ("GRU", [0.0721, 0.0861, 0.0587, 0.0660]),
    ("LSTM", [0.0701, 0.0843, 0.0576, 0.0647]),
];

/// The paper's Table history, H = 1 … 10: (total, v_x, v_y, r).
pub const PAPER_HISTORY: [[f64; 4]; 10] = [
    [0.0623, 0.0779, 0.0637, 0.0389],
    [0.0589, 0.0662, 0.0691, 0.0357],
    [0.0423, 0.0548, 0.0373, 0.0319],
    [0.0453, 0.0610, 0.0389, 0.0305],
    [0.0437, 0.0593, 0.0373, 0.0284],
    [0.0667, 0.0826, 0.0701, 0.0399],
    [0.0852, 0.0982, 0.1024, 0.0404],
    [0.0528, 0.0734, 0.0429, 0.0336],
    [0.0523, 0.0742, 0.0408, 0.0321],
    [0.0511, 0.0709, 0.0419, 0.0327],
];

fn models(results: &[CellResult]) -> Vec<&CellResult> {
    results.iter().filter(|r| r.cell.starts_with("model_")).collect()
}

fn histories(results: &[CellResult]) -> Vec<&CellResult> {
    results
        .iter()
        .filter(|r| r.cell.starts_with("history_"))
        .collect()
}

/// Paired t interval of mean(a) − mean(b) over the test blocks (empty intervals for cells
/// written before blocks were recorded).
fn paired(a: &CellResult, b: &CellResult) -> MeanInterval {
    let d: Vec<f64> = a
        .true_block_mse
        .iter()
        .zip(&b.true_block_mse)
        .map(|(x, y)| x - y)
        .collect();
    mean_interval(&d)
}

/// The paper's claims of the appendix, judged on the cells written: differences of the MSE
/// against the true next state, paired over [`TEST_BLOCKS`] blocks of the shared test split,
/// with Student-t 95 % intervals.
pub fn claims(results: &[CellResult]) -> Vec<Claim> {
    let mut out = Vec::new();
    let ms = models(results);
    let get = |name: &str| ms.iter().find(|r| r.model == name).copied();
    let show = |m: &MeanInterval| format!("{:+.2e} ({:+.2e} to {:+.2e})", m.mean, m.lo, m.hi);
    if let (Some(mlp), Some(gru), Some(lstm)) = (get("MLP"), get("GRU"), get("LSTM")) {
        let (g, l) = (paired(mlp, gru), paired(mlp, lstm));
        out.push(Claim {
            experiment: "Appendix".into(),
            claim: "GRU and LSTM first layers predict slightly better than the MLP (Table model)".into(),
            ours: format!(
                "total RMSE vs the true next state MLP {:.4}, GRU {:.4}, LSTM {:.4}; vs the observed one {:.4}, {:.4}, {:.4} (paper 0.0802, 0.0721, 0.0701)",
                mlp.true_total, gru.true_total, lstm.true_total, mlp.total, gru.total, lstm.total
            ),
            statistics: format!(
                "MSE(MLP) − MSE(GRU) {}, − MSE(LSTM) {}: paired t over {} test blocks; supported if both lie above 0",
                show(&g),
                show(&l),
                g.n
            ),
            verdict: crate::analysis::claims::all_of(&[sign_of_mean(&g), sign_of_mean(&l)]),
        });
    }
    let hs = histories(results);
    if hs.len() >= 2 {
        let best_of = |range: std::ops::RangeInclusive<usize>| {
            hs.iter()
                .filter(|r| range.contains(&r.history))
                .min_by(|a, b| a.true_total.total_cmp(&b.true_total))
                .copied()
        };
        let best = best_of(1..=usize::MAX).expect("non-empty");
        let (short, mid, long) = (best_of(1..=2), best_of(3..=5), best_of(6..=usize::MAX));
        let claim = "H = 3–5 give the best predictions; longer histories are worse (Table history)";
        let Some(mid) = mid else {
            out.push(Claim::missing("Appendix", claim, "no history of 3–5 was run"));
            return out;
        };
        let mut vs = Vec::new();
        let mut stats = Vec::new();
        for (name, other) in [("H ≤ 2", short), ("H ≥ 6", long)] {
            if let Some(o) = other {
                let m = paired(o, mid);
                vs.push(sign_of_mean(&m));
                stats.push(format!(
                    "MSE(best {name}, H = {}) − MSE(best H 3–5, H = {}) {}",
                    o.history,
                    mid.history,
                    show(&m)
                ));
            }
        }
        out.push(Claim {
            experiment: "Appendix".into(),
            claim: claim.into(),
            ours: format!(
                "vs the true next state: best H = {} (total {:.4}); best of H 3–5 {:.4}, best of H ≥ 6 {} (paper: H = 3, 0.0423; H ≥ 6 best 0.0511)",
                best.history,
                best.true_total,
                mid.true_total,
                long.map_or("–".into(), |l| format!("{:.4}", l.true_total))
            ),
            statistics: format!(
                "{}: paired t over {} test blocks; supported if each lies above 0",
                stats.join("; "),
                TEST_BLOCKS
            ),
            verdict: crate::analysis::claims::all_of(&vs),
        });
    }
    out
}

/// `ablate/model.csv` and `ablate/history.csv` (ours and the paper's values), and the history
/// figure.
///
/// # Errors
/// A failed write.
pub fn write_outputs(store: &Store, results: &[CellResult]) -> Result<()> {
    const SCORES: &str = "total,vx,vy,r,true_total,true_vx,true_vy,true_r,paper_total,paper_vx,paper_vy,paper_r,\
                          sample_total,sample_vx,sample_vy,sample_r,physical_vx,physical_vy,physical_r,\
                          physical_true_vx,physical_true_vy,physical_true_r,best_epoch,epochs";
    // The columns after the leading ones: ours in the paper's units (observed, true), the
    // paper's, the sampled score, ours in physical units (observed, true), the epochs.
    let row = |lead: String, r: &CellResult, paper: Option<&[f64; 4]>| {
        let p = paper.map_or(",,,".into(), |p| format!("{},{},{},{}", p[0], p[1], p[2], p[3]));
        let four = |t: f64, c: [f64; 3]| format!("{t},{},{},{}", c[0], c[1], c[2]);
        let three = |c: [f64; 3]| format!("{},{},{}", c[0], c[1], c[2]);
        format!(
            "{lead},{},{},{p},{},{},{},{},{}\n",
            four(r.total, r.rmse),
            four(r.true_total, r.true_rmse),
            four(r.sample_total, r.sample_rmse),
            three(r.physical_rmse),
            three(r.physical_true_rmse),
            r.best_epoch,
            r.epochs
        )
    };
    let mut m = format!("model,history,{SCORES}\n");
    for r in models(results) {
        let p = PAPER_MODEL.iter().find(|(n, _)| *n == r.model).map(|x| &x.1);
        m += &row(format!("{},{}", r.model, r.history), r, p);
    }
    write_bytes(&dir(store).join("model.csv"), m.as_bytes())?;
    let mut h = format!("history,{SCORES}\n");
    for r in histories(results) {
        h += &row(
            r.history.to_string(),
            r,
            PAPER_HISTORY.get(r.history.wrapping_sub(1)),
        );
    }
    write_bytes(&dir(store).join("history.csv"), h.as_bytes())?;
    let hs = histories(results);
    if !hs.is_empty() {
        let observed: Vec<(usize, f64)> = hs.iter().map(|r| (r.history, r.total)).collect();
        let truth: Vec<(usize, f64)> = hs.iter().map(|r| (r.history, r.true_total)).collect();
        crate::render::figures::history(
            &store.figure("history.svg"),
            &observed,
            &truth,
            &PAPER_HISTORY.map(|p| p[0]),
        )?;
    }
    Ok(())
}

/// A score of a cell in the REPORT: its name and its Total.
type Score = (&'static str, fn(&CellResult) -> f64);

/// The three scores compared with the paper's Totals.
const SCORES: [Score; 3] = [
    ("ensemble mean vs observed", |r| r.total),
    ("ensemble mean vs true", |r| r.true_total),
    ("sample vs observed", |r| r.sample_total),
];

/// Which of `scores` is closest to the paper's Totals over `cells`, by the mean |ln(ours /
/// paper)| over the cells with a paper value; None without any.
fn closest_score(
    table: &str,
    cells: &[&CellResult],
    scores: &[Score],
    paper: impl Fn(&CellResult) -> Option<f64>,
) -> Option<String> {
    let found: Vec<(&str, f64)> = scores
        .iter()
        .filter_map(|&(name, ours)| {
            let d: Vec<f64> = cells
                .iter()
                .filter_map(|r| paper(r).map(|p| (ours(r) / p).ln().abs()))
                .collect();
            (!d.is_empty()).then(|| (name, d.iter().sum::<f64>() / d.len() as f64))
        })
        .collect();
    let best = found.iter().min_by(|a, b| a.1.total_cmp(&b.1))?;
    let listed: Vec<String> = found.iter().map(|(n, d)| format!("{n} {d:.2}")).collect();
    Some(format!(
        "{table}: closest to the paper's Totals is the {} (mean |ln(ours/paper)|: {}; 0.69 is a factor 2).",
        best.0,
        listed.join(", ")
    ))
}

/// The REPORT.md section: both tables with the paper's values in brackets.
pub fn markdown(cfg: &ExperimentConfig, store: &Store, results: &[CellResult]) -> String {
    let a = &cfg.ablate;
    let mut s = String::new();
    let minutes = a.minutes;
    let dataset = read_dataset(&dataset_path(store)).unwrap_or_default();
    let samples: usize = dataset.iter().map(|e| e.episode.states.len() / 3).sum();
    // The observation noise itself: RMS of observed − true per component, the floor of any
    // RMSE against the observed next state.
    let mut noise = [0.0f64; 3];
    for e in &dataset {
        for (k, (o, t)) in e.episode.states.iter().zip(&e.truth).enumerate() {
            noise[k % 3] += (*o as f64 - *t as f64).powi(2);
        }
    }
    let noise = noise.map(|v| (v / samples.max(1) as f64).sqrt());
    let split = results.first().map_or([0, 0], |r| r.split);
    let _ = writeln!(
        s,
        "\n## Appendix: ablations of the learned dynamics\n\n\
         Dataset: the scripted driver on the appendix track ({} styles: {}), {minutes:.0} minutes at 10 Hz \
         ({samples} samples in `ablate/dataset.csv`), observation noise {}; every model predicts the same \
         transitions, split 7:3 at random once ({} train, {} test). RMSE of the scaled next state \
         (v_x/10, v_y/5, r/1: the paper's units) at the best test epoch of {} (paper: 1000); Total pools the three \
         components. The paper's values in brackets. The observation noise of the dataset is itself RMS {:.4}, {:.4}, \
         {:.4} in these units on (v_x, v_y, r): an RMSE against the observed next state cannot fall below it, and a \
         prediction built on the observed current state carries that noise too (√2 times it in all). Physical units: \
         `ablate/model.csv`, `ablate/history.csv`.\n",
        a.styles.len(),
        a.styles
            .iter()
            .map(|x| x.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        cfg.explore.noise,
        split[0],
        split[1],
        a.epochs,
        noise[0] / cfg.penn.state_scale[0],
        noise[1] / cfg.penn.state_scale[1],
        noise[2] / cfg.penn.state_scale[2],
    );
    let rows = ["Total", "v_x / 10", "v_y / 5", "r / 1"];
    let value = |r: &CellResult, truth: bool, row: usize| match (truth, row) {
        (false, 0) => r.total,
        (false, k) => r.rmse[k - 1],
        (true, 0) => r.true_total,
        (true, k) => r.true_rmse[k - 1],
    };
    let sampled = |r: &CellResult, row: usize| {
        if row == 0 {
            r.sample_total
        } else {
            r.sample_rmse[row - 1]
        }
    };
    let ms = models(results);
    if !ms.is_empty() {
        let _ = writeln!(
            s,
            "**Table model** — deterministic (B = 1), L2 loss, H = {}; GRU/LSTM replace the first layer by a cell of its width. \
             Against the observed next state (the test targets: what the paper's table measures, with the target's own \
             noise in it) and against the true next state.\n",
            a.model_history
        );
        let _ = writeln!(
            s,
            "| | {} | {} |",
            ms.iter()
                .map(|r| format!("{} observed", r.model))
                .collect::<Vec<_>>()
                .join(" | "),
            ms.iter()
                .map(|r| format!("{} true", r.model))
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(s, "|---|{}", "---|".repeat(2 * ms.len()));
        for (row, label) in rows.iter().enumerate() {
            let mut cells: Vec<String> = ms
                .iter()
                .map(|r| {
                    let paper = PAPER_MODEL.iter().find(|(n, _)| *n == r.model).map(|x| x.1[row]);
                    let ours = value(r, false, row);
                    paper.map_or(format!("{ours:.4}"), |p| format!("{ours:.4} ({p:.4})"))
                })
                .collect();
            cells.extend(ms.iter().map(|r| format!("{:.4}", value(r, true, row))));
            let _ = writeln!(s, "| {label} | {} |", cells.join(" | "));
        }
        let _ = writeln!(s);
    }
    let hs = histories(results);
    if !hs.is_empty() {
        let _ = writeln!(
            s,
            "**Table history** — the PENN (B = {}, Gaussian NLL): the RMSE of the ensemble mean against the observed next \
             state (paper in brackets) and against the true next state, and of a sample of each member's Gaussian against the \
             observed next state (the authors' test metric). ![history](figures/history.svg)\n",
            cfg.penn.members
        );
        let _ = writeln!(
            s,
            "| H | {} |",
            hs.iter()
                .map(|r| r.history.to_string())
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(s, "|---|{}", "---|".repeat(hs.len()));
        for which in ["observed", "true", "sampled"] {
            for (row, label) in rows.iter().enumerate() {
                let cells: Vec<String> = hs
                    .iter()
                    .map(|r| {
                        let ours = match which {
                            "sampled" => sampled(r, row),
                            w => value(r, w == "true", row),
                        };
                        match PAPER_HISTORY.get(r.history.wrapping_sub(1)) {
                            Some(p) if which != "true" => format!("{ours:.4} ({:.4})", p[row]),
                            _ => format!("{ours:.4}"),
                        }
                    })
                    .collect();
                let _ = writeln!(s, "| {label}, {which} | {} |", cells.join(" | "));
            }
        }
        let _ = writeln!(s);
    }
    // Which of our scores has the paper's magnitudes.
    let model_paper = |r: &CellResult| PAPER_MODEL.iter().find(|(n, _)| *n == r.model).map(|p| p.1[0]);
    let history_paper = |r: &CellResult| PAPER_HISTORY.get(r.history.wrapping_sub(1)).map(|p| p[0]);
    // The L2 models' sampled score is their mean's: not a score of its own.
    let sentences = [
        closest_score("Table model", &ms, &SCORES[..2], model_paper),
        closest_score("Table history", &hs, &SCORES, history_paper),
    ];
    for line in sentences.into_iter().flatten() {
        let _ = writeln!(s, "{line}\n");
    }
    s
}

/// Writes the ablation's tables and figures, adds its claims, section and `summary.json`'s
/// `ablate`.
///
/// # Errors
/// Unreadable cells or unwritable files.
pub fn report(r: &mut Report) -> Result<()> {
    let (cfg, store) = (r.cfg, r.store);
    let (ablated, missing) = collect(cfg, store)?;
    if !ablated.is_empty() {
        write_outputs(store, &ablated)?;
        r.claims.extend(claims(&ablated));
        r.sections.push(markdown(cfg, store, &ablated));
    }
    r.missing.extend(missing);
    r.summarize("ablate", &ablated)
}

/// The appendix's ablations as a phase: one cell per model and per history length.
pub struct Ablate;

impl Phase for Ablate {
    fn name(&self) -> &'static str {
        "ablate"
    }
    fn about(&self) -> &'static str {
        "Appendix: a scripted driving dataset on the appendix track, then MLP vs GRU vs LSTM (deterministic, L2) and the PENN with history lengths H = 1 … 10."
    }
    fn config_section(&self) -> &'static str {
        "ablate"
    }
    fn counts(&self) -> &'static str {
        "model(s)"
    }
    fn steps(&self, inv: &Invocation) -> usize {
        inv.cells.mine(&cells(inv.cfg)).len()
    }
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran> {
        run_cells(inv.cfg, inv.store, inv.cells, bar).map(Ran::done)
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ablate-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    const HEADER: &str = "episode,style,step,t,vx,vy,r,steer,v_des,vx_true,vy_true,r_true,x,y";

    #[test]
    fn the_dataset_file_reads_back_and_bad_rows_are_named() {
        let d = scratch("read");
        let good = format!(
            "{HEADER}\n0,zigzag,0,0,1,0.1,0.01,0.5,5,1,0,0,0,0\n0,zigzag,1,0.1,1.2,0.1,0.02,0.4,5,1,0,0,1,0\n1,sliding,0,0,3,0,0,0,9,3,0,0,5,5\n"
        );
        std::fs::write(d.join("ok.csv"), &good).unwrap();
        let eps = read_dataset(&d.join("ok.csv")).unwrap();
        assert_eq!(eps.len(), 2);
        assert_eq!(eps[0].style, "zigzag");
        assert_eq!(eps[0].episode.states, vec![1.0, 0.1, 0.01, 1.2, 0.1, 0.02]);
        assert_eq!(eps[0].episode.actions, vec![0.5, 5.0, 0.4, 5.0]);
        let cases = [
            (
                good.replace("0,zigzag,1,0.1,1.2,", "0,zigzag,1,0.1,"),
                "ok.csv:3: 13 columns",
            ),
            (
                good.replace("1.2,0.1,0.02", "NaN,0.1,0.02"),
                ":3: column `vx` is `NaN`",
            ),
            (good.replace("0,zigzag,1,", "0,zigzag,2,"), ":3: episode 0 step 2"),
            (good.replace("episode,style", "ep,style"), ":1: the header"),
            (format!("{HEADER}\n"), "no data rows"),
        ];
        for (text, want) in cases {
            std::fs::write(d.join("ok.csv"), &text).unwrap();
            let e = read_dataset(&d.join("ok.csv")).unwrap_err().to_string();
            assert!(e.contains(want), "{e} lacks {want}");
        }
    }

    #[test]
    fn aligned_datasets_predict_the_same_targets_for_every_history() {
        let cfg = ExperimentConfig::quick();
        let ep = |len: usize, off: f32| DatasetEpisode {
            style: "x".into(),
            truth: (0..len * 3).map(|i| off + 0.5 * i as f32).collect(),
            episode: Episode {
                states: (0..len * 3).map(|i| off + (i as f32).sin()).collect(),
                actions: (0..len * 2).map(|i| (i as f32).cos()).collect(),
                maps: None,
            },
        };
        let eps = vec![ep(40, 0.0), ep(8, 5.0), ep(25, 9.0)];
        let targets = |h: usize| {
            let pc = PennConfig {
                history: h,
                ..cfg.penn.clone()
            };
            let (d, truth) = aligned(&pc, &eps, 10).unwrap();
            (d.len(), d.targets().to_vec(), truth)
        };
        let (n10, t10, truth10) = targets(10);
        assert_eq!(n10, (40 - 10) + (25 - 10));
        // The first row's true next state is step 10 of the first episode.
        assert_eq!(&truth10[..3], &eps[0].truth[30..33]);
        for h in [1, 4, 7] {
            assert_eq!(targets(h), (n10, t10.clone(), truth10.clone()), "H = {h}");
        }
    }

    #[test]
    fn history_of_zero_is_rejected_by_name() {
        let mut cfg = ExperimentConfig::quick();
        cfg.ablate.history = vec![1, 0, 3];
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("ablate.history"), "{e}");
        let mut cfg = ExperimentConfig::quick();
        cfg.ablate.model_history = 0;
        assert!(
            cfg.validate()
                .unwrap_err()
                .to_string()
                .contains("ablate.model_history")
        );
    }
}
