//! Q2's part of the report: every deployment trial read back, the per-method and per-seed
//! tables beside Q1's numbers, the lap-completion and sideslip claims, Fig. direct_inference
//! and `deploy/trials.csv`.

use super::figures::{self, TrialRate};
use crate::analysis::claims::{Claim, all_of, rate};
use crate::analysis::stats::{Verdict, compare_rates, sign_of_mean, welch_difference, wilson};
use crate::config::ExperimentConfig;
use crate::drive::Run;
use crate::phases::deploy::Trial;
use crate::phases::deploy::corners::{Corner, CornerPass, DRIFT_SIDESLIP, EXIT_LENGTH, corners};
use crate::phases::deploy::laps::LastLaps;
use crate::phases::explore::report::{Explorations, Explored, SeedSummary};
use crate::phases::phase::Report;
use crate::render::markdown::{columns, table};
use crate::store::{Store, read_json, write_bytes};
use anyhow::Result;
use mppi::strategy::Exploration;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Deployment trials per method, every seed's, in cell order (seed, then iteration).
pub type MethodTrials = Vec<(Exploration, Vec<Trial>)>;

/// What deploy's report read: the trials, the last models' laps, and the Q1/Q2 numbers.
pub struct Deployments {
    /// Trials per method.
    pub trials: MethodTrials,
    /// Every last model's laps.
    pub laps: Vec<LastLaps>,
    /// Every exploration cell's numbers with its deployments counted.
    pub per_seed: Vec<SeedSummary>,
    /// Per-method numbers.
    pub methods: Vec<MethodSummary>,
}

/// The exploration cells and the deployment trials together, as the report's analyses read
/// them.
pub struct Collected<'a> {
    /// Every exploration cell found.
    pub explored: &'a [Explored],
    /// Trials per method.
    pub trials: &'a [(Exploration, Vec<Trial>)],
}

/// Every exploration cell's last-model laps found: (seed, method, laps).
pub type CellLaps = Vec<(u64, Exploration, Run)>;

/// Reads every deployment trial of `cfg` in `store` and the last models' laps, and names the
/// missing ones.
///
/// # Errors
/// A file that exists but cannot be read or parsed.
pub fn collect(cfg: &ExperimentConfig, store: &Store) -> Result<(MethodTrials, CellLaps, Vec<String>)> {
    let mut trials = Vec::new();
    let mut missing = Vec::new();
    for &m in &cfg.methods {
        let mut ts = Vec::new();
        for cell in super::cells(cfg).into_iter().filter(|cell| cell.method == m) {
            match super::read_trial(&store.trial(cell.seed, m, cell.iteration))? {
                Some(t) => ts.push(t),
                None => missing.push(format!(
                    "deploy {} seed {} model {}",
                    m.name(),
                    cell.seed,
                    cell.iteration
                )),
            }
        }
        if !ts.is_empty() {
            trials.push((m, ts));
        }
    }
    let mut laps = Vec::new();
    for (seed, m) in cfg.explore_cells() {
        match read_json::<Run>(&store.laps(seed, m))? {
            Some(run) => laps.push((seed, m, run)),
            None => missing.push(format!("deploy {} seed {seed} last model's laps", m.name())),
        }
    }
    Ok((trials, laps, missing))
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
    /// The same over the samples at speed (mean over seeds).
    pub beta_r_area_at_speed: f64,
    /// Samples at speed, and their shares with |β| in [0.1, 0.2) and [0.2, 0.3] rad (means
    /// over seeds).
    pub at_speed: (f64, f64, f64),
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

/// Per-method numbers: Q1 averaged over the seeds that finished, Q2 pooled over every seed.
pub fn summaries(
    cfg: &ExperimentConfig,
    trials: &[(Exploration, Vec<Trial>)],
    per_seed: &[SeedSummary],
) -> Vec<MethodSummary> {
    let mut out = Vec::new();
    for &m in &cfg.methods {
        let mine: Vec<&SeedSummary> = per_seed.iter().filter(|x| x.method == m.name()).collect();
        let done: Vec<&&SeedSummary> = mine
            .iter()
            .filter(|x| x.iterations == cfg.explore.iterations)
            .collect();
        let ts: &[Trial] = trials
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
        let (a, b) = wilson(laps, ts.len());
        let (va, vb) = wilson(violations, ts.len());
        let times: Vec<f64> = ts.iter().filter_map(|t| t.lap_time).collect();
        out.push(MethodSummary {
            method: m.name().into(),
            seeds: done.len(),
            iterations: mine.iter().map(|x| x.iterations).min().unwrap_or(0),
            transitions: mean(&|x| x.transitions as f64),
            hull_volume: mean(&|x| x.hull_volume),
            beta_r_area: mean(&|x| x.beta_r_area),
            beta_r_area_at_speed: mean(&|x| x.beta_r_area_at_speed),
            at_speed: (
                mean(&|x| x.at_speed.0 as f64),
                mean(&|x| x.at_speed.1),
                mean(&|x| x.at_speed.2),
            ),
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

/// Q2's claims, from the trials of every seed pooled.
/// The sideslip claim of Q2.
pub const SIDESLIP_CLAIM: &str = "RN exceeds |β| > 0.3 more often than Ours";

pub fn claims(
    cfg: &ExperimentConfig,
    trials: &[(Exploration, Vec<Trial>)],
    s: &[MethodSummary],
) -> Vec<Claim> {
    use Exploration::*;
    let get = |m: Exploration| s.iter().find(|x| x.method == m.name());
    let deployed = |m: Exploration| get(m).filter(|x| x.trials > 0);
    let mut out = Vec::new();
    let mut push = |exp: &str, claim: &str, ours: String, stats: String, v: Verdict| {
        out.push(Claim::new(exp, claim, ours, stats, v));
    };
    let na = "not evaluated: cells missing";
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
    // The paper's Fig. speed: "Our method has effectively regulated the speed cost compared to
    // the other methods". Welch on the per-trial means: the claim is about the mean the figure
    // plots, and with ≥ 20 trials per method its interval is close to normal despite the skew
    // the failed trials (ended slow) give the costs.
    let claim = "Ours has the lowest speed cost (per-trial mean, completed and failed trials)";
    let costs = |m: Exploration| -> Vec<f64> {
        trials
            .iter()
            .find(|(x, _)| *x == m)
            .map_or(Vec::new(), |(_, ts)| ts.iter().map(|t| t.speed_cost).collect())
    };
    match deployed(Ours) {
        Some(_) if all_deployed && cfg.methods.len() > 1 => {
            let ours = costs(Ours);
            let mut vs = Vec::new();
            let mut ds = Vec::new();
            for &m in cfg.methods.iter().filter(|&&m| m != Ours) {
                let d = welch_difference(&costs(m), &ours);
                vs.push(sign_of_mean(&d));
                ds.push(format!(
                    "{} − Ours {:+.2} ({:+.2} to {:+.2})",
                    m.name(),
                    d.mean,
                    d.lo,
                    d.hi
                ));
            }
            push(
                "Q2",
                claim,
                s.iter()
                    .filter(|x| x.trials > 0)
                    .map(|x| format!("{} {:.2}", x.method, x.mean_speed_cost))
                    .collect::<Vec<_>>()
                    .join(", ")
                    + " m²/s²",
                format!(
                    "Welch 95 % interval of the difference of per-trial means, each method against Ours: {}",
                    ds.join(", ")
                ),
                all_of(&vs),
            );
        }
        _ => push("Q2", claim, na.into(), "–".into(), Verdict::NotEvaluated),
    }
    let claim = "JDRX completes no lap";
    match deployed(Jdrx) {
        Some(j) => {
            let (_, hi) = wilson(j.laps, j.trials);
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
    match trials.iter().find(|(m, _)| *m == Us) {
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
    let claim = SIDESLIP_CLAIM;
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

/// The fitted bicycle's lap of the speed study with the chosen settings (`speed/study.json`),
/// if the study ran: the controller's own line through the corners over a good model.
///
/// # Errors
/// An unreadable `speed/study.json`.
pub fn bicycle_lap(store: &Store) -> Result<Option<crate::phases::speed::SpeedTrial>> {
    use crate::config::ModelKind;
    use crate::phases::speed::{CHOSEN, Study};
    let study: Option<Study> = read_json(&store.root.join("speed").join("study.json"))?;
    Ok(study.and_then(|st| {
        st.models
            .into_iter()
            .find(|t| t.model == ModelKind::Bicycle && t.variant == CHOSEN)
    }))
}

/// The largest |β| of a lap over the three sharpest corners, if it reached any.
pub fn sharpest_sideslip(corners: &[Corner], passes: &[CornerPass]) -> Option<f64> {
    passes
        .iter()
        .filter(|p| corners.iter().any(|c| c.number == p.corner && c.sharpest))
        .map(|p| p.max_abs_sideslip)
        .reduce(f64::max)
}

/// The |β| claim under its gate: the fitted bicycle's fastest line through the three sharpest
/// corners must drift (|β| ≥ [`DRIFT_SIDESLIP`]) for a claim about drifting to be testable on
/// this track.
fn drift_gate(claims: &mut [Claim], corners: &[Corner], bicycle: Option<&crate::phases::speed::SpeedTrial>) {
    let Some(b) = bicycle else { return };
    let Some(beta) = sharpest_sideslip(corners, &b.corners) else {
        return;
    };
    if beta >= DRIFT_SIDESLIP {
        return;
    }
    for c in claims.iter_mut().filter(|c| c.claim == SIDESLIP_CLAIM) {
        c.verdict = Verdict::NotTestable;
        c.statistics = format!(
            "{} — not testable: the fitted bicycle's lap takes the three sharpest corners ({}) at abs(β) ≤ {beta:.3} rad < {DRIFT_SIDESLIP}: our track does not ask for the drifting the paper's does (see Corners)",
            c.statistics,
            sharpest_names(corners)
        );
    }
}

/// "#5, #8, #2" of the three sharpest corners.
fn sharpest_names(corners: &[Corner]) -> String {
    corners
        .iter()
        .filter(|c| c.sharpest)
        .map(|c| format!("#{}", c.number))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `deploy/corners.csv`: one row per trial and corner reached (the fitted bicycle's lap as
/// method `bicycle`, seed and iteration 0).
pub fn corners_csv(
    corners: &[Corner],
    trials: &[(Exploration, Vec<Trial>)],
    bicycle: Option<&crate::phases::speed::SpeedTrial>,
) -> String {
    let mut s = String::from(
        "seed,method,iteration,corner,radius,sharp,sharpest,entry_speed,min_speed,max_abs_sideslip,left_track\n",
    );
    let rows = trials
        .iter()
        .flat_map(|(m, ts)| {
            ts.iter()
                .map(move |t| (t.seed, m.name(), t.iteration, &t.corners))
        })
        .chain(bicycle.map(|b| (0, "bicycle", 0, &b.corners)));
    for (seed, method, iteration, passes) in rows {
        for p in passes {
            let Some(c) = corners.iter().find(|c| c.number == p.corner) else {
                continue;
            };
            let _ = writeln!(
                s,
                "{seed},{method},{iteration},{},{:.3},{},{},{},{},{},{}",
                c.number,
                c.radius,
                c.sharp,
                c.sharpest,
                p.entry_speed,
                p.min_speed,
                p.max_abs_sideslip,
                p.left_track
            );
        }
    }
    s
}

/// The Corners section: per sharp corner and method, what the trials did there, and the fitted
/// bicycle's lap beside them.
pub fn corners_markdown(
    corners: &[Corner],
    trials: &[(Exploration, Vec<Trial>)],
    bicycle: Option<&crate::phases::speed::SpeedTrial>,
) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "\n### Corners\n\nThe paper: \"at the sharpest corners #3, #7 and #8 … the vehicle should gently slow down before entering the corners and drift continuously\". \
         Our track's curves, numbered #1–#{} in driving order from the start line (our layout is our own: its three sharpest are {}). \
         Per sharp corner and method, over the trials that reached it: mean entry and minimum speed, the largest abs(β), and how many left the track there (in it or within {:.0} m after); \
         `deploy/corners.csv` has every trial and corner.\n\n\
         | Corner | Radius [m] | Method | Reached | Entry speed [m/s] | Min speed [m/s] | max abs(β) [rad] | Left the track there |\n|---|---|---|---|---|---|---|---|",
        corners.len(),
        sharpest_names(corners),
        EXIT_LENGTH
    );
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len().max(1) as f64;
    for c in corners.iter().filter(|c| c.sharp) {
        let label = format!("#{}{}", c.number, if c.sharpest { " (sharpest)" } else { "" });
        let mut rows: Vec<(String, Vec<&CornerPass>)> = trials
            .iter()
            .map(|(meth, ts)| {
                let ps = ts
                    .iter()
                    .flat_map(|t| t.corners.iter().filter(|p| p.corner == c.number))
                    .collect();
                (meth.name().to_string(), ps)
            })
            .collect();
        if let Some(b) = bicycle {
            rows.push((
                "fitted bicycle (speed study)".into(),
                b.corners.iter().filter(|p| p.corner == c.number).collect(),
            ));
        }
        for (name, ps) in rows {
            if ps.is_empty() {
                let _ = writeln!(m, "| {label} | {:.1} | {name} | 0 | – | – | – | – |", c.radius);
                continue;
            }
            let entry: Vec<f64> = ps.iter().map(|p| p.entry_speed).collect();
            let low: Vec<f64> = ps.iter().map(|p| p.min_speed).collect();
            let _ = writeln!(
                m,
                "| {label} | {:.1} | {name} | {} | {:.2} | {:.2} | {:.3} | {} |",
                c.radius,
                ps.len(),
                mean(&entry),
                mean(&low),
                ps.iter().map(|p| p.max_abs_sideslip).fold(0.0, f64::max),
                ps.iter().filter(|p| p.left_track).count()
            );
        }
    }
    match bicycle.and_then(|b| sharpest_sideslip(corners, &b.corners)) {
        Some(beta) if beta < DRIFT_SIDESLIP => {
            let _ = writeln!(
                m,
                "\nThe fitted bicycle's lap — the deployment controller's fastest line over a good model of the vehicle — takes the three sharpest corners \
                 at abs(β) ≤ {beta:.3} rad, below the {DRIFT_SIDESLIP} rad of drifting: **our track does not ask for the drifting the paper's does**, so the \
                 claim about sideslip violations (\"{SIDESLIP_CLAIM}\") cannot be tested here."
            );
        }
        Some(beta) => {
            let _ = writeln!(
                m,
                "\nThe fitted bicycle's lap takes the three sharpest corners at up to abs(β) = {beta:.3} rad (≥ {DRIFT_SIDESLIP}): the track asks for drifting."
            );
        }
        None => {
            let _ = writeln!(
                m,
                "\nThe speed study's bicycle lap is not in this folder (run `speed`): no line to compare with."
            );
        }
    }
    m
}

/// The REPORT's power check of the Q2 rate claims, from the trial counts the configuration
/// plans (every seed's deployed models per method): the smallest difference of rates each
/// comparison detects with the one-sided Fisher exact test at p < 0.05 with 80 % power, at the
/// rate this run measured for the method compared against and at fixed rates.
pub fn power_markdown(cfg: &ExperimentConfig, s: &[MethodSummary]) -> String {
    let planned = super::cells(cfg);
    let per_method = planned.len() / cfg.methods.len().max(1);
    let third = cfg.explore.iterations as f64 / 3.0;
    let early = planned
        .iter()
        .filter(|c| c.method == cfg.methods[0] && c.iteration as f64 <= third)
        .count();
    let late = per_method - early;
    let measured = |m: &str, f: &dyn Fn(&MethodSummary) -> usize| {
        s.iter()
            .find(|x| x.method == m && x.trials > 0)
            .map(|x| f(x) as f64 / x.trials as f64)
    };
    let laps = |x: &MethodSummary| x.laps;
    let slips = |x: &MethodSummary| x.sideslip_violations;
    let rows: Vec<(String, usize, usize, Option<f64>)> = vec![
        (
            "Ours completes more laps than RN".into(),
            per_method,
            per_method,
            measured("RN", &laps),
        ),
        (
            "Ours completes more laps than US".into(),
            per_method,
            per_method,
            measured("US", &laps),
        ),
        (
            "RN exceeds abs(β) > 0.3 more often than Ours".into(),
            per_method,
            per_method,
            measured("Ours", &slips),
        ),
        (
            format!("US: early models (≤ {third:.0}) lap more than late ones"),
            early,
            late,
            // The late models' rate is the claim's own row above.
            None,
        ),
    ];
    let show = |d: Option<f64>| d.map_or("undetectable (even A at 1)".to_string(), |d| format!("+{d:.2}"));
    let mut m = String::new();
    let _ = writeln!(
        m,
        "\n### Power of the rate claims\n\n\
         Planned by this configuration: {per_method} deployment trials per method ({} seed(s) × {} deployed models). \
         For each rate comparison, the smallest difference of rates (A − B) that the one-sided Fisher exact test at p < 0.05 \
         detects with 80 % power (exact, over every pair of counts), when B's rate is the one this run measured and when it is \
         0.1, 0.3 or 0.5. The paper shows these rates as bar charts (Fig. complete, Fig. instability) without numbers; its text: \
         JDRX completes no lap, Ours the most and steadily more, RN violates the stabilizing constraint \"far more frequently\". \
         A claim left inconclusive with an observed difference below its detectable one needs more trials, not a different method.\n",
        cfg.seeds.len(),
        per_method / cfg.seeds.len().max(1)
    );
    let body = rows.into_iter().map(|(claim, na, nb, pb)| {
        let at = |pb: f64| show(crate::analysis::stats::detectable_difference(pb, na, nb, 0.8));
        vec![
            claim,
            format!("{na} vs {nb}"),
            pb.map_or("–".into(), |pb| {
                if pb >= 1.0 {
                    format!("{pb:.2}: none possible")
                } else {
                    format!("{pb:.2}: {}", at(pb))
                }
            }),
            at(0.1),
            at(0.3),
            at(0.5),
        ]
    });
    table(
        &mut m,
        &[
            "Claim (A > B)",
            "Trials A vs B",
            "B's rate here: detectable A − B",
            "B at 0.1",
            "B at 0.3",
            "B at 0.5",
        ]
        .map(String::from),
        body,
    );
    m
}

/// The deploy trials as CSV.
pub fn trials_csv(trials: &[(Exploration, Vec<Trial>)]) -> String {
    let mut s = String::from(
        "seed,method,iteration,completed,lap_time,progress,speed_cost,speed_cost_ci95,sideslip_violation,max_abs_sideslip,ending\n",
    );
    for (m, ts) in trials {
        for t in ts {
            let ending = t.ending.name();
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

/// The REPORT's per-method section (Q1 and Q2 side by side, and per seed).
pub fn markdown(cfg: &ExperimentConfig, s: &[MethodSummary], per_seed: &[SeedSummary]) -> String {
    let mut m = String::new();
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
    let _ = writeln!(
        m,
        "\nAt speed (|v| ≥ {} m/s, the β–r claim's samples; means over the seeds): the drifting data the paper's Q1 is about, \
         \"β around 0.2 rad, and even around 0.3 rad\".\n\n\
         | Method | Samples at speed | β–r area at speed [rad²/s] | abs(β) 0.1–0.2 rad | abs(β) 0.2–0.3 rad |\n|---|---|---|---|---|",
        crate::phases::explore::report::AT_SPEED
    );
    for x in s {
        let _ = writeln!(
            m,
            "| {} | {:.0} | {:.3} | {:.1} % | {:.1} % |",
            x.method,
            x.at_speed.0,
            x.beta_r_area_at_speed,
            100.0 * x.at_speed.1,
            100.0 * x.at_speed.2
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
    m
}

/// Writes `deploy/trials.csv` and Fig. direct_inference, adds Q2's claims, the per-method
/// section and `summary.json`'s `methods` and `seeds`; shares [`Deployments`].
///
/// # Errors
/// Unreadable cells or unwritable files.
pub fn report(r: &mut Report) -> Result<()> {
    let (cfg, store) = (r.cfg, r.store);
    let (trials, runs, missing) = collect(cfg, store)?;
    r.missing.extend(missing);
    let mut per_seed = r
        .get::<Explorations>()
        .map_or_else(Vec::new, |e| e.per_seed.clone());
    for x in &mut per_seed {
        let mine: Vec<&Trial> = trials
            .iter()
            .filter(|(m, _)| m.name() == x.method)
            .flat_map(|(_, ts)| ts.iter().filter(|t| t.seed == x.seed))
            .collect();
        x.trials = mine.len();
        x.laps = mine.iter().filter(|t| t.completed).count();
    }
    let s = summaries(cfg, &trials, &per_seed);
    let mut cs = claims(cfg, &trials, &s);
    let world = cfg.deploy.track.build()?;
    let track_corners = corners(&world, cfg.deploy.track.scale);
    let bicycle = bicycle_lap(store)?;
    drift_gate(&mut cs, &track_corners, bicycle.as_ref());
    r.claims.extend(cs);
    if !trials.is_empty() {
        write_bytes(
            &store.root.join("deploy").join("corners.csv"),
            corners_csv(&track_corners, &trials, bicycle.as_ref()).as_bytes(),
        )?;
        let (bin, n) = (cfg.deploy.bin_iterations, cfg.explore.iterations);
        figures::binned_rates(
            &store.figure("lap_completions.svg"),
            TrialRate::LapCompletion,
            &trials,
            bin,
            n,
        )?;
        figures::max_sideslip(&store.figure("sideslip_violations.svg"), &trials, n)?;
        figures::speed_cost(&store.figure("speed_cost.svg"), &trials, n)?;
        write_bytes(
            &store.root.join("deploy").join("trials.csv"),
            trials_csv(&trials).as_bytes(),
        )?;
        r.figure(
            "lap_completions.svg",
            "Fig. direct_inference (b): completed laps per bin",
        );
        r.figure(
            "speed_cost.svg",
            "Fig. direct_inference (c): speed cost per model, 95 % CI",
        );
        r.figure(
            "sideslip_violations.svg",
            "Fig. direct_inference (d): the largest |β| of each trial against the 0.3 rad limit (the rates are in the claim table)",
        );
    }
    let requested = cfg.deploy.last_model_laps;
    let laps: Vec<LastLaps> = runs
        .iter()
        .map(|(seed, m, run)| LastLaps::of(&world, *seed, *m, requested, run))
        .collect();
    if !laps.is_empty() {
        write_bytes(
            &store.root.join("deploy").join("laps.csv"),
            super::laps::csv(&laps).as_bytes(),
        )?;
    }
    let showcase = runs
        .iter()
        .find(|(seed, m, _)| *seed == cfg.seed() && *m == Exploration::Ours);
    if let Some((_, _, run)) = showcase {
        figures::showcase(&store.figure("showcase.svg"), &world, run, requested, None)?;
        r.figure(
            "showcase.svg",
            "Fig. direct_inference (a): the first seed's last Ours model driving its laps, coloured by speed",
        );
    }
    let mut section = markdown(cfg, &s, &per_seed);
    section.push_str(&power_markdown(cfg, &s));
    section.push_str(&super::laps::markdown(
        &laps,
        &cfg.methods,
        cfg.deploy.target_speed as f64,
    ));
    if !trials.is_empty() {
        section.push_str(&corners_markdown(&track_corners, &trials, bicycle.as_ref()));
    }
    r.sections.push(section);
    r.summarize("methods", &s)?;
    r.summarize("seeds", &per_seed)?;
    r.put(Deployments {
        trials,
        laps,
        per_seed,
        methods: s,
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corner(number: usize, sharpest: bool) -> Corner {
        Corner {
            number,
            span: [10.0 * number as f64, 10.0 * number as f64 + 5.0],
            radius: 12.0,
            sharp: true,
            sharpest,
        }
    }

    fn pass(corner: usize, beta: f64) -> CornerPass {
        CornerPass {
            corner,
            entry_speed: 11.0,
            min_speed: 9.0,
            max_abs_sideslip: beta,
            left_track: false,
        }
    }

    fn bicycle(passes: Vec<CornerPass>) -> crate::phases::speed::SpeedTrial {
        crate::phases::speed::SpeedTrial {
            model: crate::config::ModelKind::Bicycle,
            variant: "chosen".into(),
            index: 0,
            completed: true,
            lap_time: Some(70.0),
            progress: 1.0,
            mean_speed: 11.0,
            corner_min_speed: vec![],
            max_abs_sideslip: 0.3,
            sideslip_fraction: 0.0,
            mean_steer_change: 0.0,
            mean_speed_change: 0.0,
            mean_ess: 100.0,
            ending: "Laps".into(),
            corners: passes,
            trace: vec![],
        }
    }

    #[test]
    fn the_sideslip_claim_is_not_testable_when_the_bicycle_takes_the_sharpest_corners_without_drift() {
        let cs = [
            corner(1, false),
            corner(2, true),
            corner(3, true),
            corner(4, true),
        ];
        let claim = || {
            Claim::new(
                "Q2",
                SIDESLIP_CLAIM,
                "o".into(),
                "s".into(),
                Verdict::Inconclusive,
            )
        };
        // |β| 0.25 at a corner that is not among the sharpest does not count.
        let b = bicycle(vec![pass(1, 0.25), pass(2, 0.05), pass(3, 0.08), pass(4, 0.02)]);
        assert_eq!(sharpest_sideslip(&cs, &b.corners), Some(0.08));
        let mut claims = vec![
            claim(),
            Claim::new("Q2", "other", "o".into(), "s".into(), Verdict::Supported),
        ];
        drift_gate(&mut claims, &cs, Some(&b));
        assert_eq!(claims[0].verdict, Verdict::NotTestable);
        assert!(
            claims[0].statistics.contains("#2, #3, #4"),
            "{}",
            claims[0].statistics
        );
        assert_eq!(claims[1].verdict, Verdict::Supported);
        // A drifting line, or no bicycle lap: the claim stands.
        let mut claims = vec![claim()];
        drift_gate(&mut claims, &cs, Some(&bicycle(vec![pass(3, 0.12)])));
        assert_eq!(claims[0].verdict, Verdict::Inconclusive);
        drift_gate(&mut claims, &cs, None);
        assert_eq!(claims[0].verdict, Verdict::Inconclusive);
        let md = corners_markdown(&cs, &[], Some(&b));
        assert!(md.contains("does not ask for the drifting"), "{md}");
    }
}
