//! The ablation's part of the report: Table model and Table history beside the paper's, the
//! claims, `ablate/models.csv`, `ablate/history.csv` and Fig. history.

use super::{CellResult, TEST_BLOCKS, collect, dataset_path, dir, read_dataset};
use crate::analysis::claims::Claim;
use crate::analysis::stats::{MeanInterval, mean_interval, sign_of_mean};
use crate::config::ExperimentConfig;
use crate::phases::phase::Report;
use crate::store::{Store, write_bytes};
use anyhow::Result;
use std::fmt::Write as _;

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

pub(crate) fn models(results: &[CellResult]) -> Vec<&CellResult> {
    results.iter().filter(|r| r.cell.starts_with("model_")).collect()
}

pub(crate) fn histories(results: &[CellResult]) -> Vec<&CellResult> {
    results
        .iter()
        .filter(|r| r.cell.starts_with("history_"))
        .collect()
}

/// Paired t interval of mean(a) − mean(b) over the test blocks (empty intervals for cells
/// written before blocks were recorded).
pub(crate) fn paired(a: &CellResult, b: &CellResult) -> MeanInterval {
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
        super::figures::history(
            &store.figure("history.svg"),
            &observed,
            &truth,
            &PAPER_HISTORY.map(|p| p[0]),
        )?;
    }
    Ok(())
}

/// A score of a cell in the REPORT: its name and its Total.
pub(crate) type Score = (&'static str, fn(&CellResult) -> f64);

/// The three scores compared with the paper's Totals.
pub(crate) const SCORES: [Score; 3] = [
    ("ensemble mean vs observed", |r| r.total),
    ("ensemble mean vs true", |r| r.true_total),
    ("sample vs observed", |r| r.sample_total),
];

/// Which of `scores` is closest to the paper's Totals over `cells`, by the mean |ln(ours /
/// paper)| over the cells with a paper value; None without any.
pub(crate) fn closest_score(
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
// Long because it writes the ablation's section in reading order: the dataset, Table model,
// Table history, the closest-score sentence, each beside the paper's numbers.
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
