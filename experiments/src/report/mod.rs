//! Merging whatever cells a results folder holds into the figures, `summary.json`, the deploy
//! CSV and `REPORT.md`: our numbers beside the paper's claims, each claim marked supported or
//! not supported by this run.

pub mod diagnose;
pub mod units;

use crate::analysis::claims::{Claim, all_of, rate};
use crate::analysis::hull::convex_hull;
use crate::analysis::stats::{MeanInterval, Verdict, compare_rates, mean_interval, sign_of_mean};
use crate::config::ExperimentConfig;
use crate::drive::Run;
use crate::phases::deploy::{Trial, cells};
use crate::phases::explore::Progress;
use crate::render::figures::{self, TrialRate};
use crate::render::markdown::{columns, table};
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::{Context, Result};
use mppi::strategy::Exploration;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// One exploration cell found: its seed, method, progress and episodes (in iteration order).
pub struct Explored {
    /// The seed.
    pub seed: u64,
    /// The method.
    pub method: Exploration,
    /// Its progress.
    pub progress: Progress,
    /// Its episodes.
    pub runs: Vec<Run>,
}

/// Everything found in a results folder.
pub struct Collected {
    /// The exploration cells found, seed by seed, method by method.
    pub explored: Vec<Explored>,
    /// Deployment trials per method, every seed's, in cell order (seed, then iteration).
    pub trials: Vec<(Exploration, Vec<Trial>)>,
    /// The last Ours model's laps.
    pub showcase: Option<Run>,
    /// Cells not found (explore methods short of their iterations, deploy trials).
    pub missing: Vec<String>,
}

/// Reads every cell of `cfg` that exists in `store`.
///
/// # Errors
/// A file that exists but cannot be read or parsed.
pub fn collect(cfg: &ExperimentConfig, store: &Store) -> Result<Collected> {
    let mut c = Collected {
        explored: Vec::new(),
        trials: Vec::new(),
        showcase: None,
        missing: Vec::new(),
    };
    for (seed, m) in cfg.explore_cells() {
        match crate::phases::explore::read_progress(cfg, store, seed, m)? {
            Some(p) => {
                if p.finished < cfg.explore.iterations {
                    c.missing.push(format!(
                        "explore {} seed {seed}: {} of {} iterations",
                        m.name(),
                        p.finished,
                        cfg.explore.iterations
                    ));
                }
                let mut runs = Vec::with_capacity(p.finished);
                for i in 1..=p.finished {
                    runs.push(read_json::<Run>(&store.run(seed, m, i))?.with_context(|| {
                        format!(
                            "explore {} seed {seed} lists iteration {i} but its episode is missing",
                            m.name()
                        )
                    })?);
                }
                c.explored.push(Explored {
                    seed,
                    method: m,
                    progress: p,
                    runs,
                });
            }
            None => c
                .missing
                .push(format!("explore {} seed {seed}: not started", m.name())),
        }
    }
    for &m in &cfg.methods {
        let mut ts = Vec::new();
        for cell in cells(cfg).into_iter().filter(|cell| cell.method == m) {
            match crate::phases::deploy::read_trial(&store.trial(cell.seed, m, cell.iteration))? {
                Some(t) => ts.push(t),
                None => c.missing.push(format!(
                    "deploy {} seed {} model {}",
                    m.name(),
                    cell.seed,
                    cell.iteration
                )),
            }
        }
        if !ts.is_empty() {
            c.trials.push((m, ts));
        }
    }
    c.showcase = read_json::<Run>(&store.showcase())?;
    if c.showcase.is_none() && cfg.methods.contains(&Exploration::Ours) {
        c.missing.push("deploy showcase (last Ours model)".into());
    }
    Ok(c)
}

/// One exploration cell's numbers (Q1).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct SeedSummary {
    /// The seed.
    pub seed: u64,
    /// The method.
    pub method: String,
    /// Finished exploration iterations.
    pub iterations: usize,
    /// Transitions collected.
    pub transitions: usize,
    /// Final 5-D hull volume.
    pub hull_volume: f64,
    /// Area of the 2-D convex hull of all (β, r) collected [rad·rad/s].
    pub beta_r_area: f64,
    /// Largest |β| collected [rad].
    pub max_abs_sideslip: f64,
    /// Deployment trials of this cell's models.
    pub trials: usize,
    /// Of those, completed laps.
    pub laps: usize,
}

/// Per-method numbers behind the claims: Q1 averaged over the seeds that finished, Q2 pooled
/// over every seed's trials.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct MethodSummary {
    /// The method.
    pub method: String,
    /// Seeds whose exploration finished.
    pub seeds: usize,
    /// Finished exploration iterations (the smallest over its seeds).
    pub iterations: usize,
    /// Transitions collected (mean over seeds).
    pub transitions: f64,
    /// Final 5-D hull volume (mean over seeds).
    pub hull_volume: f64,
    /// Area of the 2-D convex hull of all (β, r) collected [rad·rad/s] (mean over seeds).
    pub beta_r_area: f64,
    /// Largest |β| collected [rad] (over every seed).
    pub max_abs_sideslip: f64,
    /// Deployment trials found.
    pub trials: usize,
    /// Completed laps.
    pub laps: usize,
    /// Wilson 95 % interval of the lap-completion rate.
    pub lap_rate_ci95: [f64; 2],
    /// Mean over trials of the mean speed cost [m²/s²].
    pub mean_speed_cost: f64,
    /// Trials that reached |β| > 0.3.
    pub sideslip_violations: usize,
    /// Wilson 95 % interval of that rate.
    pub sideslip_rate_ci95: [f64; 2],
    /// Mean lap time of completed laps [s].
    pub mean_lap_time: Option<f64>,
}

fn seed_summaries(c: &Collected) -> Vec<SeedSummary> {
    c.explored
        .iter()
        .map(|e| {
            let br: Vec<f64> = e
                .runs
                .iter()
                .flat_map(|r| r.samples.iter())
                .flat_map(|x| [x.sideslip(), x.truth[2] as f64])
                .collect();
            let last = e.progress.rows.last();
            let mine: Vec<&Trial> = c
                .trials
                .iter()
                .filter(|(m, _)| *m == e.method)
                .flat_map(|(_, ts)| ts.iter().filter(|t| t.seed == e.seed))
                .collect();
            SeedSummary {
                trials: mine.len(),
                laps: mine.iter().filter(|t| t.completed).count(),
                seed: e.seed,
                method: e.method.name().into(),
                iterations: e.progress.finished,
                transitions: last.map_or(0, |r| r.transitions),
                hull_volume: last.map_or(0.0, |r| r.hull_volume),
                beta_r_area: convex_hull(&br, 2).volume,
                max_abs_sideslip: br.chunks_exact(2).map(|p| p[0].abs()).fold(0.0, f64::max),
            }
        })
        .collect()
}

fn summaries(cfg: &ExperimentConfig, c: &Collected, per_seed: &[SeedSummary]) -> Vec<MethodSummary> {
    let mut out = Vec::new();
    for &m in &cfg.methods {
        let mine: Vec<&SeedSummary> = per_seed.iter().filter(|x| x.method == m.name()).collect();
        let done: Vec<&&SeedSummary> = mine
            .iter()
            .filter(|x| x.iterations == cfg.explore.iterations)
            .collect();
        let ts: &[Trial] = c
            .trials
            .iter()
            .find(|(tm, _)| *tm == m)
            .map_or(&[], |(_, ts)| ts.as_slice());
        if mine.is_empty() && ts.is_empty() {
            continue;
        }
        let mean = |f: &dyn Fn(&SeedSummary) -> f64| {
            if done.is_empty() {
                0.0
            } else {
                done.iter().map(|x| f(x)).sum::<f64>() / done.len() as f64
            }
        };
        let laps = ts.iter().filter(|t| t.completed).count();
        let violations = ts.iter().filter(|t| t.sideslip_violation).count();
        let (a, b) = crate::analysis::stats::wilson(laps, ts.len());
        let (va, vb) = crate::analysis::stats::wilson(violations, ts.len());
        let times: Vec<f64> = ts.iter().filter_map(|t| t.lap_time).collect();
        out.push(MethodSummary {
            method: m.name().into(),
            seeds: done.len(),
            iterations: mine.iter().map(|x| x.iterations).min().unwrap_or(0),
            transitions: mean(&|x| x.transitions as f64),
            hull_volume: mean(&|x| x.hull_volume),
            beta_r_area: mean(&|x| x.beta_r_area),
            max_abs_sideslip: mine.iter().map(|x| x.max_abs_sideslip).fold(0.0, f64::max),
            trials: ts.len(),
            laps,
            lap_rate_ci95: [a, b],
            mean_speed_cost: if ts.is_empty() {
                0.0
            } else {
                ts.iter().map(|t| t.speed_cost).sum::<f64>() / ts.len() as f64
            },
            sideslip_violations: violations,
            sideslip_rate_ci95: [va, vb],
            mean_lap_time: (!times.is_empty()).then(|| times.iter().sum::<f64>() / times.len() as f64),
        });
    }
    out
}

/// The per-seed ratios a/b of a Q1 quantity, for the seeds where both methods finished, and
/// the t interval of their mean logarithm.
fn seed_ratios(
    cfg: &ExperimentConfig,
    per_seed: &[SeedSummary],
    a: Exploration,
    b: Exploration,
    f: fn(&SeedSummary) -> f64,
) -> (Vec<f64>, MeanInterval) {
    let done = |m: Exploration, seed: u64| {
        per_seed
            .iter()
            .find(|x| x.seed == seed && x.method == m.name() && x.iterations == cfg.explore.iterations)
    };
    let ratios: Vec<f64> = cfg
        .seeds
        .iter()
        .filter_map(|&s| Some(f(done(a, s)?) / f(done(b, s)?).max(f64::MIN_POSITIVE)))
        .collect();
    let logs: Vec<f64> = ratios.iter().map(|r| r.max(f64::MIN_POSITIVE).ln()).collect();
    (ratios, mean_interval(&logs))
}

/// "ratios 1.02, 0.87; geometric mean 0.94 (95 % CI 0.40–2.2)".
fn ratio_text(ratios: &[f64], m: &MeanInterval) -> String {
    let list = ratios
        .iter()
        .map(|r| format!("{r:.2}"))
        .collect::<Vec<_>>()
        .join(", ");
    if ratios.len() < 2 {
        return format!("ratio {list} (one seed: no interval)");
    }
    format!(
        "per seed {list}; geometric mean {:.2} (95 % CI {:.2}–{:.2})",
        m.mean.exp(),
        m.lo.exp(),
        m.hi.exp()
    )
}

/// The statistic of a seed-ratio claim.
fn seeds_statistic(m: &MeanInterval) -> String {
    format!("t interval of the mean log ratio over {} seed(s)", m.n)
}

fn claims(
    cfg: &ExperimentConfig,
    c: &Collected,
    per_seed: &[SeedSummary],
    s: &[MethodSummary],
) -> Vec<Claim> {
    use Exploration::*;
    let get = |m: Exploration| s.iter().find(|x| x.method == m.name());
    let explored = |m: Exploration| get(m).filter(|x| x.seeds > 0);
    let deployed = |m: Exploration| get(m).filter(|x| x.trials > 0);
    let mut out = Vec::new();
    let mut push = |exp: &str, claim: &str, ours: String, statistics: String, verdict: Verdict| {
        out.push(Claim {
            experiment: exp.into(),
            claim: claim.into(),
            ours,
            statistics,
            verdict,
        });
    };
    let na = "not evaluated: cells missing";
    let vol = |x: &SeedSummary| x.hull_volume;
    let area = |x: &SeedSummary| x.beta_r_area;
    // Q1, from the per-seed ratios.
    let claim = "Hull volume: Ours ≈ RN (within a factor 2)";
    if explored(Ours).is_some() && explored(Rn).is_some() {
        let (r, m) = seed_ratios(cfg, per_seed, Ours, Rn, vol);
        let l2 = 2f64.ln();
        let v = if m.lo >= -l2 && m.hi <= l2 {
            Verdict::Supported
        } else if m.lo > l2 || m.hi < -l2 {
            Verdict::Contradicted
        } else {
            Verdict::Inconclusive
        };
        push(
            "Q1",
            claim,
            format!("Ours/RN {}", ratio_text(&r, &m)),
            format!("{}: supported if it lies within ½–2", seeds_statistic(&m)),
            v,
        );
    } else {
        push("Q1", claim, na.into(), "–".into(), Verdict::NotEvaluated);
    }
    let claim = "Hull volume: Ours and RN > US";
    if explored(Ours).is_some() && explored(Rn).is_some() && explored(Us).is_some() {
        let (r1, m1) = seed_ratios(cfg, per_seed, Ours, Us, vol);
        let (r2, m2) = seed_ratios(cfg, per_seed, Rn, Us, vol);
        push(
            "Q1",
            claim,
            format!("Ours/US {}; RN/US {}", ratio_text(&r1, &m1), ratio_text(&r2, &m2)),
            format!("{}: supported if both lie above 1", seeds_statistic(&m1)),
            all_of(&[sign_of_mean(&m1), sign_of_mean(&m2)]),
        );
    } else {
        push("Q1", claim, na.into(), "–".into(), Verdict::NotEvaluated);
    }
    let claim = "Hull volume: US > JDRX";
    if explored(Us).is_some() && explored(Jdrx).is_some() {
        let (r, m) = seed_ratios(cfg, per_seed, Us, Jdrx, vol);
        push(
            "Q1",
            claim,
            format!("US/JDRX {}", ratio_text(&r, &m)),
            format!("{}: supported if it lies above 1", seeds_statistic(&m)),
            sign_of_mean(&m),
        );
    } else {
        push("Q1", claim, na.into(), "–".into(), Verdict::NotEvaluated);
    }
    let claim = "Ours covers the widest β–r region (area of the 2-D hull of (β, r))";
    let others: Vec<Exploration> = cfg.methods.iter().copied().filter(|&m| m != Ours).collect();
    if explored(Ours).is_some() && !others.is_empty() && others.iter().all(|&m| explored(m).is_some()) {
        let mut texts = Vec::new();
        let mut vs = Vec::new();
        let mut n = 0;
        for &m in &others {
            let (r, mi) = seed_ratios(cfg, per_seed, Ours, m, area);
            texts.push(format!("Ours/{} {}", m.name(), ratio_text(&r, &mi)));
            vs.push(sign_of_mean(&mi));
            n = mi.n;
        }
        push(
            "Q1",
            claim,
            texts.join("; "),
            format!(
                "t interval of the mean log area ratio over {n} seed(s): supported if every one lies above 1"
            ),
            all_of(&vs),
        );
    } else {
        push("Q1", claim, na.into(), "–".into(), Verdict::NotEvaluated);
    }
    // Q2, from the trials of every seed pooled.
    let claim = "Ours completes the most laps";
    let all_deployed = cfg.methods.iter().all(|&m| deployed(m).is_some());
    match deployed(Ours) {
        Some(o) if all_deployed && cfg.methods.len() > 1 => {
            let mut vs = Vec::new();
            let mut ps = Vec::new();
            for x in s.iter().filter(|x| x.method != "Ours" && x.trials > 0) {
                let (v, p, _) = compare_rates(o.laps, o.trials, x.laps, x.trials);
                vs.push(v);
                ps.push(format!("Ours > {} p = {p:.3}", x.method));
            }
            push(
                "Q2",
                claim,
                s.iter()
                    .filter(|x| x.trials > 0)
                    .map(|x| format!("{} {}", x.method, rate(x.laps, x.trials)))
                    .collect::<Vec<_>>()
                    .join(", "),
                format!("one-sided Fisher exact: {}", ps.join(", ")),
                all_of(&vs),
            );
        }
        _ => push("Q2", claim, na.into(), "–".into(), Verdict::NotEvaluated),
    }
    let claim = "JDRX completes no lap";
    match deployed(Jdrx) {
        Some(j) => {
            let (_, hi) = crate::analysis::stats::wilson(j.laps, j.trials);
            let v = if j.laps > 0 {
                Verdict::Contradicted
            } else if hi < 0.2 {
                Verdict::Supported
            } else {
                Verdict::Inconclusive
            };
            push(
                "Q2",
                claim,
                format!("JDRX {}", rate(j.laps, j.trials)),
                "a completed lap contradicts it; no lap supports it once the Wilson upper bound is below 0.2"
                    .into(),
                v,
            );
        }
        None => push("Q2", claim, na.into(), "–".into(), Verdict::NotEvaluated),
    }
    // US degrades after ~100 of 300 iterations: its lap rate over the models of the first third
    // against the rate of the last two thirds, every seed pooled.
    let claim = "US degrades after ~1/3 of the iterations (paper: ~100 of 300)";
    let third = cfg.explore.iterations as f64 / 3.0;
    match c.trials.iter().find(|(m, _)| *m == Us) {
        Some((_, ts)) => {
            let count = |early: bool| {
                let sel: Vec<&Trial> = ts
                    .iter()
                    .filter(|t| ((t.iteration as f64) <= third) == early)
                    .collect();
                (sel.iter().filter(|t| t.completed).count(), sel.len())
            };
            let ((a, na_), (b, nb)) = (count(true), count(false));
            let (v, p, q) = compare_rates(a, na_, b, nb);
            push(
                "Q2",
                claim,
                format!(
                    "US laps {} for models ≤ {third:.0}, {} after",
                    rate(a, na_),
                    rate(b, nb)
                ),
                format!("one-sided Fisher exact: early > late p = {p:.3} (late > early p = {q:.3})"),
                v,
            );
        }
        None => push("Q2", claim, na.into(), "–".into(), Verdict::NotEvaluated),
    }
    let claim = "RN exceeds |β| > 0.3 more often than Ours";
    match (deployed(Rn), deployed(Ours)) {
        (Some(r), Some(o)) => {
            let (v, p, q) = compare_rates(r.sideslip_violations, r.trials, o.sideslip_violations, o.trials);
            push(
                "Q2",
                claim,
                format!(
                    "RN {}, Ours {} trials",
                    rate(r.sideslip_violations, r.trials),
                    rate(o.sideslip_violations, o.trials)
                ),
                format!("one-sided Fisher exact: RN > Ours p = {p:.3} (Ours > RN p = {q:.3})"),
                v,
            );
        }
        _ => push("Q2", claim, na.into(), "–".into(), Verdict::NotEvaluated),
    }
    out
}

/// Wall times of the invocations that wrote `timing*.json`.
/// "2nd", "3rd", "11th", "21st": the English ordinal of `k`.
pub fn ordinal(k: usize) -> String {
    let suffix = match (k % 10, k % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{k}{suffix}")
}

fn timings(store: &Store) -> Vec<(String, serde_json::Value)> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(&store.root) {
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("timing") && n.ends_with(".json"))
            .collect();
        names.sort();
        for n in names {
            if let Ok(Some(v)) = read_json::<serde_json::Value>(&store.root.join(&n)) {
                out.push((n, v));
            }
        }
    }
    out
}

/// The deploy trials as CSV.
pub fn trials_csv(c: &Collected) -> String {
    let mut s = String::from(
        "seed,method,iteration,completed,lap_time,progress,speed_cost,speed_cost_ci95,sideslip_violation,max_abs_sideslip,ending\n",
    );
    for (m, ts) in &c.trials {
        for t in ts {
            let ending = match &t.ending {
                crate::drive::Ending::Event(e) => {
                    e.split(['{', ' ', '(']).next().unwrap_or("Event").to_string()
                }
                other => format!("{other:?}"),
            };
            let _ = writeln!(
                s,
                "{},{},{},{},{},{:.4},{:.6},{:.6},{},{:.6},{}",
                t.seed,
                m.name(),
                t.iteration,
                t.completed,
                t.lap_time.map_or(String::new(), |x| format!("{x:.2}")),
                t.progress,
                t.speed_cost,
                t.speed_cost_ci95,
                t.sideslip_violation,
                t.max_abs_sideslip,
                ending
            );
        }
    }
    s
}

/// Writes the figures, `summary.json`, `deploy/trials.csv` and `REPORT.md` from what exists.
///
/// # Errors
/// Unreadable cells or unwritable files.
pub fn write(cfg: &ExperimentConfig, store: &Store) -> Result<Vec<Claim>> {
    let c = collect(cfg, store)?;
    for e in &c.explored {
        crate::phases::explore::write_iterations_csv(store, e.seed, e.method, &e.progress, true)?;
    }
    let per_seed = seed_summaries(&c);
    let s = summaries(cfg, &c, &per_seed);
    let mut claims = claims(cfg, &c, &per_seed, &s);
    let (safe_trials, safe_missing) = crate::phases::safe::collect(cfg, store)?;
    let safe_summary = crate::phases::safe::summarize(cfg, &safe_trials);
    let mut figs: Vec<(&str, &str)> = Vec::new();
    if !c.explored.is_empty() {
        let progress: Vec<(Exploration, Vec<&Progress>)> = cfg
            .methods
            .iter()
            .map(|&m| {
                let ps = c.explored.iter().filter(|e| e.method == m).map(|e| &e.progress);
                (m, ps.collect())
            })
            .filter(|(_, ps): &(Exploration, Vec<&Progress>)| !ps.is_empty())
            .collect();
        // Fig. coverage shows the first seed's data, as the paper shows one run.
        let runs: Vec<(Exploration, Vec<Run>)> = c
            .explored
            .iter()
            .filter(|e| e.seed == cfg.seed())
            .map(|e| (e.method, e.runs.clone()))
            .collect();
        figures::hull_volume(&store.figure("hull_volume.svg"), &progress)?;
        let shown: Vec<usize> = cfg
            .explore
            .coverage_iterations
            .iter()
            .copied()
            .filter(|&i| i <= cfg.explore.iterations)
            .collect();
        figures::coverage(&store.figure("coverage.svg"), &runs, &shown)?;
        figs.push((
            "hull_volume.svg",
            "Fig. volume: 5-D hull volume of the collected (x, u) per iteration",
        ));
        figs.push((
            "coverage.svg",
            "Fig. coverage: β–r of the data collected up to the shown iterations",
        ));
    }
    if !c.trials.is_empty() {
        let (bin, n) = (cfg.deploy.bin_iterations, cfg.explore.iterations);
        let rates = [
            ("lap_completions.svg", TrialRate::LapCompletion),
            ("sideslip_violations.svg", TrialRate::SideslipViolation),
        ];
        for (file, rate) in rates {
            figures::binned_rates(&store.figure(file), rate, &c.trials, bin, n)?;
        }
        figures::speed_cost(&store.figure("speed_cost.svg"), &c.trials, n)?;
        write_bytes(
            &store.root.join("deploy").join("trials.csv"),
            trials_csv(&c).as_bytes(),
        )?;
        figs.push((
            "lap_completions.svg",
            "Fig. direct_inference (b): completed laps per bin",
        ));
        figs.push((
            "speed_cost.svg",
            "Fig. direct_inference (c): speed cost per model, 95 % CI",
        ));
        figs.push((
            "sideslip_violations.svg",
            "Fig. direct_inference (d): trials with |β| > 0.3",
        ));
    }
    if let Some(run) = &c.showcase {
        let world = cfg.deploy.track.build()?;
        figures::showcase(
            &store.figure("showcase.svg"),
            &world,
            run,
            cfg.deploy.showcase_laps,
        )?;
        figs.push((
            "showcase.svg",
            "Fig. direct_inference (a): the last Ours model's laps, coloured by speed",
        ));
    }
    let study: Option<crate::phases::speed::Study> = read_json(&store.root.join("speed").join("study.json"))?;
    if let Some(st) = &study {
        figures::deploy_speed(
            &store.figure("deploy_speed.svg"),
            st,
            cfg.deploy.target_speed as f64,
        )?;
        figs.push((
            "deploy_speed.svg",
            "Deployment at speed: speed along the lap with each rollout model, chosen settings vs before",
        ));
    }
    let mut missing = c.missing.clone();
    let mech: Option<crate::phases::safe::Mechanism> =
        read_json(&store.root.join("safe").join("mechanism.json"))?;
    let units_text = crate::report::units::write(cfg, store, &c.explored, mech.as_ref())?;
    let mut safe_text = String::new();
    if !safe_trials.is_empty() {
        crate::phases::safe::write_outputs(store, &safe_summary)?;
        claims.extend(crate::phases::safe::claims(cfg, &safe_summary, &safe_trials));
        safe_text = crate::phases::safe::markdown(cfg, &safe_summary, mech.as_ref());
        let world = crate::phases::safe::course(cfg)?;
        figures::safe_paths(&store.figure("safe.svg"), cfg, &world, &safe_trials)?;
        figs.push((
            "safe.svg",
            "Fig. safe: each method's trials on the off-road course, coloured by roll² + pitch² rate (max over 3 s, normalized by the maximum of all trials)",
        ));
        figures::safe_uncertainty(&store.figure("safe_uncertainty.svg"), &safe_trials)?;
        figs.push((
            "safe_uncertainty.svg",
            "𝔘 of the executed action along the course, per method (mean over trials in 2 m bins)",
        ));
        missing.extend(safe_missing);
    } else if let Some(why) = read_json::<String>(&store.root.join("safe").join("skipped.json"))? {
        missing.push(format!("safe: not run — {why}"));
    } else {
        missing.push("safe: no trials yet".into());
    }
    let (wheeled, wheeled_missing) = crate::phases::wheeled::collect(cfg, store)?;
    let mut wheeled_text = String::new();
    if !wheeled.is_empty() {
        let sums: Vec<crate::phases::wheeled::DomainSummary> = wheeled.iter().map(|w| w.0.clone()).collect();
        claims.extend(crate::phases::wheeled::claims(&sums));
        wheeled_text = crate::phases::wheeled::markdown(cfg, &sums);
        for (sum, progress, run) in &wheeled {
            let name = sum.domain.name();
            let dc = crate::phases::wheeled::domain_config(cfg, sum.domain)?;
            figures::hull_volume(
                &store.figure(&format!("wheeled_{name}_hull.svg")),
                &[(Exploration::Ours, vec![progress])],
            )?;
            if let Some(run) = run {
                let world = dc.deploy.track.build()?;
                figures::showcase(
                    &store.figure(&format!("wheeled_{name}.svg")),
                    &world,
                    run,
                    dc.deploy.showcase_laps,
                )?;
                figs.push((
                    match sum.domain {
                        crate::config::Domain::Coulomb => "wheeled_coulomb.svg",
                        crate::config::Domain::Mf => "wheeled_mf.svg",
                    },
                    match sum.domain {
                        crate::config::Domain::Coulomb => {
                            "Fig. wheeled (c): the 1:5 robot's last model on the scaled track, Coulomb domain"
                        }
                        crate::config::Domain::Mf => {
                            "Fig. wheeled (f): the 1:5 robot's last model on the scaled track, Magic-Formula domain"
                        }
                    },
                ));
            }
        }
    }
    missing.extend(wheeled_missing);
    let yard = crate::phases::yardstick::collect(cfg, store)?;
    let mut yard_text = String::new();
    if !yard.is_empty() {
        figures::yardstick(&store.figure("yardstick.svg"), &yard, &cfg.methods)?;
        figs.push((
            "yardstick.svg",
            "Yardstick: one-step and 10-step prediction RMSE of every saved model on held-out driving",
        ));
        yard_text = crate::phases::yardstick::markdown(cfg, &yard);
    }
    for (seed, m) in cfg.explore_cells() {
        if !yard.iter().any(|c| c.seed == seed && c.method == m) {
            missing.push(format!("yardstick {} seed {seed}", m.name()));
        }
    }
    let (ablated, ablate_missing) = crate::phases::ablate::collect(cfg, store)?;
    let mut ablate_text = String::new();
    if !ablated.is_empty() {
        crate::phases::ablate::write_outputs(store, &ablated)?;
        claims.extend(crate::phases::ablate::claims(&ablated));
        ablate_text = crate::phases::ablate::markdown(cfg, store, &ablated);
    }
    missing.extend(ablate_missing);
    let speed_summary = study.as_ref().map(|st| {
        serde_json::json!({
            "models": crate::phases::speed::summarize(&st.models),
            "ablation": crate::phases::speed::summarize(&st.ablation),
        })
    });
    write_json(
        &store.root.join("summary.json"),
        &serde_json::json!({ "config_hash": cfg.hash(), "methods": s, "seeds": per_seed, "yardstick": yard, "claims": claims, "missing": missing, "speed": speed_summary, "safe": safe_summary, "ablate": ablated }),
    )?;
    let wheeled_sums: Vec<crate::phases::wheeled::DomainSummary> =
        wheeled.iter().map(|w| w.0.clone()).collect();
    let diagnosis =
        crate::report::diagnose::markdown(cfg, &c, &per_seed, &yard, &claims, &safe_trials, &wheeled_sums)?;
    let speed = units_text
        + &diagnosis
        + &yard_text
        + &study.as_ref().map_or(String::new(), |st| speed_markdown(cfg, st))
        + &safe_text
        + &wheeled_text
        + &ablate_text;
    let text = markdown(cfg, store, (&s, &per_seed), &claims, &missing, &figs, &speed);
    write_bytes(&store.root.join("REPORT.md"), text.as_bytes())?;
    Ok(claims)
}

fn verdict(v: Verdict) -> String {
    match v {
        Verdict::NotEvaluated => v.label().to_string(),
        _ => format!("**{}**", v.label()),
    }
}

fn markdown(
    cfg: &ExperimentConfig,
    store: &Store,
    (s, per_seed): (&[MethodSummary], &[SeedSummary]),
    claims: &[Claim],
    missing: &[String],
    figs: &[(&str, &str)],
    speed: &str,
) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# Reproduction report\n");
    let _ = writeln!(
        m,
        "Preset `{}`, seed {}, config hash `{}` (the full configuration is in `config.json`). Vehicle `{}`; \
         {} exploration iterations of {} s, K = {} (explore) / {} (deploy); every {} model deployed.\n",
        cfg.preset,
        cfg.seed(),
        cfg.hash(),
        cfg.vehicle,
        cfg.explore.iterations,
        cfg.explore.episode_seconds,
        cfg.explore.samples,
        cfg.deploy.samples,
        match cfg.deploy.every {
            1 => "".to_string(),
            k => ordinal(k),
        }
    );
    let t = timings(store);
    if !t.is_empty() {
        let _ = writeln!(m, "Wall time of the invocations that wrote this folder:\n");
        for (name, v) in &t {
            let parts: Vec<String> = v
                .as_object()
                .map(|o| {
                    o.iter()
                        .filter_map(|(k, x)| x.as_f64().map(|f| format!("{k} {f:.0} s")))
                        .collect()
                })
                .unwrap_or_default();
            let _ = writeln!(m, "- `{name}`: {}", parts.join(", "));
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(m, "## The paper's claims\n");
    let _ = writeln!(
        m,
        "| Exp. | Paper's claim | This run | Statistics | Verdict |\n|---|---|---|---|---|"
    );
    // A `|` inside a cell (|β|) would end it: escaped.
    let cell = |t: &str| t.replace('|', "\\|");
    for c in claims {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} |",
            c.experiment,
            cell(&c.claim),
            cell(&c.ours),
            cell(&c.statistics),
            verdict(c.verdict)
        );
    }
    let count = |v: Verdict| claims.iter().filter(|c| c.verdict == v).count();
    let evaluated = claims.len() - count(Verdict::NotEvaluated);
    let _ = writeln!(
        m,
        "\nOf {evaluated} evaluated claims, {} are supported, {} contradicted and {} inconclusive (the data cannot \
         decide them at this scale). Rates carry Wilson 95 % intervals; \"A more than B\" is decided by one-sided \
         Fisher exact tests at p < 0.05 (supported if A > B is significant, contradicted if B > A is); Q1's \
         orderings by the Student-t 95 % interval of the mean log ratio over seeds (one seed gives no interval).",
        count(Verdict::Supported),
        count(Verdict::Contradicted),
        count(Verdict::Inconclusive)
    );
    if cfg.preset != "paper" {
        let _ = writeln!(
            m,
            "This is the `{}` preset: far fewer iterations and samples than the paper, so the verdicts say what this \
             small run shows, not what the paper's scale would show.",
            cfg.preset
        );
    }
    let _ = writeln!(m, "\n## Per method\n");
    let _ = writeln!(
        m,
        "Q1 columns are means over the {} seed(s) whose exploration finished; Q2 pools every seed's trials.\n\n\
         | Method | Seeds | Iterations | Transitions | Hull volume | β–r area [rad²/s] | max abs(β) [rad] | Laps / trials (Wilson 95 %) | Mean speed cost [m²/s²] | abs(β) > 0.3 trials | Mean lap time [s] |\n|---|---|---|---|---|---|---|---|---|---|---|",
        cfg.seeds.len()
    );
    for x in s {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {:.0} | {:.3e} | {:.3} | {:.3} | {} | {:.2} | {} | {} |",
            x.method,
            x.seeds,
            x.iterations,
            x.transitions,
            x.hull_volume,
            x.beta_r_area,
            x.max_abs_sideslip,
            rate(x.laps, x.trials),
            x.mean_speed_cost,
            rate(x.sideslip_violations, x.trials),
            x.mean_lap_time.map_or("–".to_string(), |t| format!("{t:.1}"))
        );
    }
    if cfg.seeds.len() > 1 {
        let _ = writeln!(m, "\nPer seed:\n");
        let head = [
            "Seed",
            "Method",
            "Iterations",
            "Hull volume",
            "β–r area [rad²/s]",
            "max abs(β) [rad]",
        ];
        let head = columns(&head, ["Laps / trials".to_string()]);
        let rows = per_seed.iter().map(|x| {
            let (volume, area) = (format!("{:.3e}", x.hull_volume), format!("{:.3}", x.beta_r_area));
            let (seed, method, iterations) =
                (x.seed.to_string(), x.method.to_string(), x.iterations.to_string());
            let laps = format!("{}/{}", x.laps, x.trials);
            vec![
                seed,
                method,
                iterations,
                volume,
                area,
                format!("{:.3}", x.max_abs_sideslip),
                laps,
            ]
        });
        table(&mut m, &head, rows);
    }
    let _ = writeln!(
        m,
        "\nHull volume is in (m/s)²·(rad/s)·rad·(m/s) (v_x, v_y, r, steering-wheel angle, v_des), over the true states the vehicle visited (the observation noise would inflate a hull by its tails); β–r likewise."
    );
    m.push_str(speed);
    if !figs.is_empty() {
        let _ = writeln!(m, "\n## Figures\n");
        for (f, caption) in figs {
            let _ = writeln!(m, "- [{caption}](figures/{f})");
        }
    }
    if !missing.is_empty() {
        let _ = writeln!(
            m,
            "\n## Missing cells\n\nThese cells were not found; claims that need them are not evaluated.\n"
        );
        for x in missing {
            let _ = writeln!(m, "- {x}");
        }
    }
    let _ = writeln!(
        m,
        "\n## Data\n\n`explore/seed_S/<method>/iterations.csv` (per iteration: transitions, episode statistics, hull volume, \
         training losses, the medians of the JRD and of 𝔘 along the episode), `explore/seed_S/<method>/models/` (every iteration's PENN), `deploy/trials.csv` (per trial: seed, lap, \
         speed cost with 95 % CI, sideslip), `speed/models.csv` and `speed/ablation.csv` (per lap of the \
         deployment-at-speed study), `summary.json` (the numbers above)."
    );
    m
}

/// The deployment-at-speed section of REPORT.md.
fn speed_markdown(cfg: &ExperimentConfig, st: &crate::phases::speed::Study) -> String {
    use crate::phases::speed::{LAG_STEP, summarize, summary_table};
    let mut m = String::new();
    let c = &cfg.controller;
    let _ = writeln!(
        m,
        "\n## Deployment at speed: controller or model?\n\n\
         The deployment controller (SMPPI, T = {}, K = {}, target {:.1} m/s) drives the race track ({:.0} m, {} sharp \
         curves) with three rollout models: (a) a dynamic bicycle fitted to the vehicle in the simulator \
         (`speed/bicycle.json`), (b) a PENN trained on every exploration episode of this run pooled, (c) a PENN trained \
         on {:.0} minutes of scripted high-speed driving on the track. `chosen` is this run's configuration \
         (λ = {}, cross-term {} λ, rate bounds {} rad/s and {} m/s²); `before` the settings before the fix \
         (λ = 30, cross-term 0.01 λ, v_des rate bound 5 m/s²). Every lap has its own seed, shared across settings.\n",
        c.table.smppi_horizon,
        cfg.deploy.samples,
        cfg.deploy.target_speed,
        st.lap_length,
        st.sharp_curves.len(),
        cfg.speed.scripted.minutes,
        c.smppi_temperature,
        c.smppi_cross_term,
        c.rate_limits[0],
        c.rate_limits[1],
    );
    m.push_str(&summary_table(&summarize(&st.models)));
    for (kind, why) in &st.skipped {
        let _ = writeln!(m, "\n{} was left out: {why}.", kind.label());
    }
    let (v0, v1, steps) = LAG_STEP;
    let _ = writeln!(
        m,
        "\nOpen-loop speed response to a v_des step from {v0} to {v1} m/s (straight ahead; models: the mean of 64 rollouts):\n\n\
         | | after 0.5 s | 1 s | 2 s | {:.0} s |\n|---|---|---|---|---|",
        steps as f64 * cfg.controller.table.dt as f64
    );
    for l in &st.lag {
        let at = |k: usize| l.speed.get(k).map_or("–".to_string(), |v| format!("{v:.2}"));
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} |",
            l.who,
            at(5),
            at(10),
            at(20),
            at(steps)
        );
    }
    let _ = writeln!(
        m,
        "\nOpen-loop prediction of a held-out scripted drive over the deployment horizon ({} steps, 3.5 s), from every 25th step:\n\n\
         | Model | Position error [m] | Speed bias [m/s] | Starts |\n|---|---|---|---|",
        crate::phases::speed::HORIZON_STEPS
    );
    for h in &st.horizon {
        let _ = writeln!(
            m,
            "| {} | {:.2} | {:+.2} | {} |",
            h.who, h.position_error, h.speed_bias, h.starts
        );
    }
    if !st.ablation.is_empty() {
        let _ = writeln!(m, "\n### Ablation: each suspect changed alone from `chosen`\n");
        let _ = writeln!(m, "| Variant | What changes |\n|---|---|");
        for v in crate::phases::speed::VARIANTS {
            let _ = writeln!(m, "| {} | {} |", v.name, v.suspect);
        }
        let _ = writeln!(m);
        let mut rows = summarize(&st.models);
        rows.retain(|r| {
            r.variant == crate::phases::speed::CHOSEN && cfg.speed.ablation_models.contains(&r.model)
        });
        rows.extend(summarize(&st.ablation));
        m.push_str(&summary_table(&rows));
    }
    let _ = writeln!(
        m,
        "\nPer lap: `speed/models.csv`, `speed/ablation.csv`; traces in `speed/study.json`."
    );
    m
}

#[cfg(test)]
mod tests {
    use super::ordinal;

    #[test]
    fn ordinals_read_as_english() {
        let got: Vec<String> = [1, 2, 3, 4, 5, 11, 12, 13, 21, 22, 23, 101, 111]
            .map(ordinal)
            .to_vec();
        assert_eq!(
            got,
            [
                "1st", "2nd", "3rd", "4th", "5th", "11th", "12th", "13th", "21st", "22nd", "23rd", "101st",
                "111th"
            ]
        );
    }
}
