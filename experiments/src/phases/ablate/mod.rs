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

pub use crate::drive::dataset::{
    COLUMNS, DatasetEpisode, DatasetError, dataset, dataset_path, drive_dataset, read_dataset, write_dataset,
};
pub mod figures;
mod report;
pub use report::{PAPER_HISTORY, PAPER_MODEL, claims, markdown, report, write_outputs};

use crate::config::ExperimentConfig;
use crate::drive::seed_for;
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
use crate::store::cells::Cells;
use crate::store::{Store, read_json, write_json};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use penn::{Episode, FirstLayer, Loss, Penn, PennConfig, TrainConfig, TransitionDataset, train_on_split};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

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

fn cell_path(store: &Store, cell: Cell) -> PathBuf {
    dir(store).join("cells").join(format!("{}.json", cell.name()))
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

/// The appendix's ablations as a phase: one cell per model and per history length.
pub struct Ablate;

impl Phase for Ablate {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "ablate",
            help: "Appendix: a scripted driving dataset on the appendix track, then MLP vs GRU vs LSTM (deterministic, L2) and the PENN with history lengths H = 1 … 10.",
            config_section: "ablate",
            counts: "model(s)",
        }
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
