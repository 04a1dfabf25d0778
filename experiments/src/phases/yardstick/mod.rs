//! A yardstick beyond the paper: every saved exploration model scored on one shared, held-out
//! set of driving, so "did exploration collect the data the task needs?" (what Q2 asks through
//! lap counts) is answered directly, per iteration, for a fraction of the simulator hours of
//! deployment trials.
//!
//! The set is the appendix's scripted driving (`ablate/dataset.csv`, built by
//! [`crate::drive::dataset`] if it does not exist yet: zig-zag at low speed, high-speed laps and
//! drifts at the sharp curves, both directions, on the appendix track, with the run's
//! observation noise). No exploration model ever trains on it.
//!
//! From every [`STRIDE`]-th step t of each episode with a full history window (observed states
//! and executed actions, as the controller sees them), a model predicts
//! - one step: x̂_{t+1} = x_t + Δt·mean_b μ_b(window_t), and
//! - [`HORIZON`] steps (the MPPI horizon T = 10): the same, fed back into the window, with the
//!   recorded actions,
//!
//! starting, as MPPI's rollouts do, from the observed state x_t; the RMSE of (v_x, v_y, r)
//! against the simulator's true states x*_{t+1} and x*_{t+10} is its score. A model trained on
//! noisy observations learns to undo part of the newest observation's noise (its targets are
//! differences of noisy states), so integrating its rates from the true state instead would
//! count that correction as an error. Each exploration cell (seed,
//! method) is a cell here: `yardstick/seed_S/<method>.json` holds one row per iteration.

pub mod figures;
use crate::config::ExperimentConfig;
use crate::drive::dataset::{DatasetEpisode, dataset};
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
use crate::store::cells::Cells;
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use mppi::strategy::Exploration;
use penn::{InferenceEngine, Penn, Uncertainty};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::PathBuf;

/// Steps of the multi-step prediction: the exploration MPPI horizon of Table I.
pub const HORIZON: usize = 10;

/// Every how many steps a prediction starts.
pub const STRIDE: usize = 5;

/// One model's score.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// The model's exploration iteration.
    pub iteration: usize,
    /// One-step RMSE of (v_x [m/s], v_y [m/s], r [rad/s]) against the true next state.
    pub one_step: [f64; 3],
    /// [`HORIZON`]-step RMSE of the same.
    pub horizon: [f64; 3],
    /// Starts scored.
    pub starts: usize,
}

/// The pooled RMSE of the three components, √(mean of the squares), as the appendix's tables.
pub fn total(r: &[f64; 3]) -> f64 {
    (r.iter().map(|v| v * v).sum::<f64>() / 3.0).sqrt()
}

/// An exploration cell's scores, one per iteration in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellScores {
    /// Hash of the configuration.
    pub config_hash: String,
    /// Seed of the exploration cell.
    pub seed: u64,
    /// Its method.
    pub method: Exploration,
    /// Scores per iteration.
    pub scores: Vec<Score>,
}

fn path(store: &Store, seed: u64, m: Exploration) -> PathBuf {
    store
        .root
        .join("yardstick")
        .join(format!("seed_{seed}"))
        .join(format!("{}.json", m.name()))
}

/// Scores `model` on the episodes.
pub fn score(model: &Penn, episodes: &[DatasetEpisode], iteration: usize) -> Score {
    let c = model.config();
    let layout = c.layout();
    let (n, m, h, dt) = (c.state_dim, c.action_dim, c.history, c.dt);
    let engine = InferenceEngine::new(model);
    let b = engine.members();
    // Starts: (episode, t) with a full window behind t and HORIZON recorded steps ahead.
    let starts: Vec<(usize, usize)> = episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| {
            let steps = ep.episode.states.len() / n;
            (h.saturating_sub(1)..steps.saturating_sub(HORIZON))
                .step_by(STRIDE)
                .map(move |t| (e, t))
        })
        .collect();
    let k = starts.len();
    let mut ws = engine.workspace(k.max(1));
    // The windows of every start at t: observed pairs t − H + 1 … t.
    let mut windows = vec![0.0f32; k * layout.window()];
    let mut states = vec![0.0f32; k * n];
    for (s, &(e, t)) in starts.iter().enumerate() {
        let ep = &episodes[e].episode;
        let w = &mut windows[s * layout.window()..][..layout.window()];
        layout.window_at(w, &ep.states, &ep.actions, t);
        states[s * n..][..n].copy_from_slice(&ep.states[t * n..][..n]);
    }
    let mut one = [0.0f64; 3];
    let mut far = [0.0f64; 3];
    for step in 1..=HORIZON {
        let p = engine.predict(&windows, None, Uncertainty::None, &mut ws);
        for s in 0..k {
            for d in 0..n {
                let rate = (0..b).map(|j| p.member_mean(s, j)[d] as f64).sum::<f64>() / b as f64;
                states[s * n + d] = (states[s * n + d] as f64 + dt * rate) as f32;
            }
        }
        if step == 1 || step == HORIZON {
            let acc = if step == 1 { &mut one } else { &mut far };
            for (s, &(e, t)) in starts.iter().enumerate() {
                let truth = &episodes[e].truth[(t + step) * n..][..n];
                for d in 0..n.min(3) {
                    acc[d] += (states[s * n + d] as f64 - truth[d] as f64).powi(2);
                }
            }
        }
        // Next window: shift, the predicted state with the recorded action of t + step.
        for (s, &(e, t)) in starts.iter().enumerate() {
            let w = &mut windows[s * layout.window()..][..layout.window()];
            layout.shift(w);
            w[layout.newest_state()].copy_from_slice(&states[s * n..][..n]);
            w[layout.newest_action()].copy_from_slice(&episodes[e].episode.actions[(t + step) * m..][..m]);
        }
    }
    let kk = k.max(1) as f64;
    Score {
        iteration,
        one_step: one.map(|v| (v / kk).sqrt()),
        horizon: far.map(|v| (v / kk).sqrt()),
        starts: k,
    }
}

/// Scores every saved model of `cells`' shard of the exploration cells (skipping finished
/// cells under `resume`; a cell's file is rewritten once all its models are scored); returns
/// how many cells the shard holds.
///
/// # Errors
/// The dataset, an unreadable model, or a failed write.
pub fn run_cells(cfg: &ExperimentConfig, store: &Store, cells: Cells, bar: &ProgressBar) -> Result<usize> {
    cells.run(
        &cfg.explore_cells(),
        bar,
        |&(s, m)| Ok(read(cfg, store, s, m).ok().flatten().is_some()),
        |bar| {
            bar.set_message("the held-out driving set");
            dataset(cfg, store).map(Some)
        },
        |(seed, m)| format!("scoring {} seed {seed}", m.name()),
        |episodes, &(seed, m)| {
            let mut scores = Vec::with_capacity(cfg.explore.iterations);
            for i in 1..=cfg.explore.iterations {
                let p = store.model(seed, m, i);
                let model = Penn::load(&p).with_context(|| {
                    format!(
                        "the model of {} seed {seed} iteration {i} (run explore first)",
                        m.name()
                    )
                })?;
                scores.push(score(&model, episodes, i));
            }
            write_json(
                &path(store, seed, m),
                &CellScores {
                    config_hash: cfg.hash(),
                    seed,
                    method: m,
                    scores,
                },
            )
        },
    )
}

/// A cell's scores if written for this configuration and complete.
///
/// # Errors
/// An unreadable file, or one of another configuration.
pub fn read(cfg: &ExperimentConfig, store: &Store, seed: u64, m: Exploration) -> Result<Option<CellScores>> {
    let p = path(store, seed, m);
    let Some(c) = read_json::<CellScores>(&p)? else {
        return Ok(None);
    };
    anyhow::ensure!(
        c.config_hash == cfg.hash(),
        "{} was written by another configuration",
        p.display()
    );
    Ok((c.scores.len() == cfg.explore.iterations).then_some(c))
}

/// Every cell's scores found, and `yardstick/scores.csv` written from them.
///
/// # Errors
/// Unreadable files or a failed write.
pub fn collect(cfg: &ExperimentConfig, store: &Store) -> Result<Vec<CellScores>> {
    let mut out = Vec::new();
    for (seed, m) in cfg.explore_cells() {
        if let Some(c) = read(cfg, store, seed, m)? {
            out.push(c);
        }
    }
    if !out.is_empty() {
        let mut csv = String::from(
            "seed,method,iteration,one_step_vx,one_step_vy,one_step_r,one_step_total,horizon_vx,horizon_vy,horizon_r,horizon_total,starts\n",
        );
        for c in &out {
            for s in &c.scores {
                let _ = writeln!(
                    csv,
                    "{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
                    c.seed,
                    c.method.name(),
                    s.iteration,
                    s.one_step[0],
                    s.one_step[1],
                    s.one_step[2],
                    total(&s.one_step),
                    s.horizon[0],
                    s.horizon[1],
                    s.horizon[2],
                    total(&s.horizon),
                    s.starts
                );
            }
        }
        write_bytes(&store.root.join("yardstick").join("scores.csv"), csv.as_bytes())?;
    }
    Ok(out)
}

/// The REPORT.md section: per method, the first and last iteration's totals (mean over seeds,
/// with the range over seeds).
pub fn markdown(cfg: &ExperimentConfig, scores: &[CellScores]) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "\n## Yardstick: prediction error on held-out driving\n\n\
         Every saved exploration model predicts the appendix's scripted driving set (`ablate/dataset.csv`; no \
         exploration model trains on it) from every {STRIDE}th step: one step and {HORIZON} steps (the MPPI horizon) \
         ahead with the recorded actions, scored by the RMSE of (v_x, v_y, r) against the true states, pooled as \
         √(mean of squares). Per iteration: `yardstick/scores.csv`, `figures/yardstick.svg`. Mean over seeds \
         (min–max over seeds):\n\n\
         | Method | Seeds | 1-step, iteration 1 | 1-step, iteration {n} | {HORIZON}-step, iteration 1 | {HORIZON}-step, iteration {n} | Best {HORIZON}-step (iteration) |\n|---|---|---|---|---|---|---|",
        n = cfg.explore.iterations
    );
    for &method in &cfg.methods {
        let mine: Vec<&CellScores> = scores.iter().filter(|c| c.method == method).collect();
        if mine.is_empty() {
            continue;
        }
        let at = |i: usize, f: fn(&Score) -> f64| {
            let v: Vec<f64> = mine.iter().filter_map(|c| c.scores.get(i)).map(f).collect();
            let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
            let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
            if v.len() > 1 {
                format!("{mean:.3} ({lo:.3}–{hi:.3})")
            } else {
                format!("{mean:.3}")
            }
        };
        let last = cfg.explore.iterations - 1;
        let one = |s: &Score| total(&s.one_step);
        let far = |s: &Score| total(&s.horizon);
        // The iteration whose seed-mean 10-step error is lowest.
        let (best_i, best) = (0..cfg.explore.iterations)
            .map(|i| {
                let v: Vec<f64> = mine.iter().filter_map(|c| c.scores.get(i)).map(far).collect();
                (i + 1, v.iter().sum::<f64>() / v.len().max(1) as f64)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, f64::NAN));
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} | {} | {best:.3} ({best_i}) |",
            method.name(),
            mine.len(),
            at(0, one),
            at(last, one),
            at(0, far),
            at(last, far)
        );
    }
    m
}

/// The yardstick as a phase: one cell per exploration cell.
pub struct Yardstick;

impl Phase for Yardstick {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "yardstick",
            help: "A yardstick beyond the paper: every saved exploration model's one-step and 10-step prediction error on a held-out driving set (the appendix's scripted driving; needs `explore` first).",
            config_section: "ablate",
            counts: "cell(s)",
        }
    }
    fn check_inputs(&self, inv: &Invocation) -> Result<()> {
        let cfg = inv.cfg;
        let missing: Vec<String> = inv
            .cells
            .mine(&cfg.explore_cells())
            .into_iter()
            .filter(|&(s, m)| !inv.store.model(s, m, cfg.explore.iterations).exists())
            .map(|(s, m)| format!("{} seed {s}", m.name()))
            .collect();
        crate::phases::phase::require_explored(
            "the yardstick needs every exploration model first; unfinished",
            inv,
            &missing,
        )
    }
    fn steps(&self, inv: &Invocation) -> usize {
        inv.cells.mine(&inv.cfg.explore_cells()).len()
    }
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran> {
        run_cells(inv.cfg, inv.store, inv.cells, bar).map(Ran::done)
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report(r)
    }
}

/// Draws every model's scores, adds the yardstick's section and `summary.json`'s `yardstick`;
/// shares the [`CellScores`].
///
/// # Errors
/// Unreadable cells or an unwritable figure.
pub fn report(r: &mut Report) -> Result<()> {
    let (cfg, store) = (r.cfg, r.store);
    let yard = collect(cfg, store)?;
    if !yard.is_empty() {
        figures::yardstick(&store.figure("yardstick.svg"), &yard, &cfg.methods)?;
        r.figure(
            "yardstick.svg",
            "Yardstick: one-step and 10-step prediction RMSE of every saved model on held-out driving",
        );
        r.sections.push(markdown(cfg, &yard));
    }
    for (seed, m) in cfg.explore_cells() {
        if !yard.iter().any(|c| c.seed == seed && c.method == m) {
            r.missing.push(format!("yardstick {} seed {seed}", m.name()));
        }
    }
    r.summarize("yardstick", &yard)?;
    r.put(yard);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use penn::{Episode, PennConfig};

    /// An episode whose true states rise by 0.1 per step (observed without noise): a model
    /// predicting ẋ = 0 misses by 0.1 per step of horizon.
    #[test]
    fn a_model_that_predicts_zero_rates_scores_the_drift_of_the_truth() {
        let mut cfg = PennConfig::paper();
        cfg.members = 2;
        let mut model = Penn::new(cfg.clone(), 1).unwrap();
        // Zero every weight: the network outputs its bias (0), and the normalizer's target
        // mean becomes the predicted rate.
        for t in model.parameters_mut() {
            t.data_mut().iter_mut().for_each(|x| *x = 0.0);
        }
        let mut norm = model.normalizer().clone();
        norm.target_mean = vec![0.0; 3];
        norm.target_std = vec![1.0; 3];
        model.set_normalizer(norm);
        let steps = 40;
        let truth: Vec<f32> = (0..steps)
            .flat_map(|t| [5.0 + 0.1 * t as f32, 0.0, 0.0])
            .collect();
        let ep = DatasetEpisode {
            style: "test".into(),
            episode: Episode {
                states: truth.clone(),
                actions: vec![0.0; steps * 2],
                maps: None,
            },
            truth,
        };
        let s = score(&model, &[ep], 1);
        // The truth rises by 0.1 per step; predicting no change misses it by 0.1·steps.
        assert!((s.one_step[0] - 0.1).abs() < 1e-5, "{s:?}");
        assert!((s.horizon[0] - 0.1 * HORIZON as f64).abs() < 1e-4, "{s:?}");
        assert_eq!((s.one_step[1], s.horizon[2]), (0.0, 0.0));
        // Starts: t = H − 1 = 3, 8, … while t + HORIZON < 40.
        assert_eq!(s.starts, (3..30).step_by(STRIDE).count());
    }
}
