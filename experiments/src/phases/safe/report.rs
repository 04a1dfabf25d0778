//! Q3's part of the report: Table safe, the five claims, the section and `safe/table.csv`.

use super::figures;
use super::gates::{FlatRuns, Gates, ScriptedGate};
use super::{
    GateModel, MOTIONS, Mechanism, Motion, PAPER_TABLE, PathPoint, SafeTrial, course, dir, gate_trial_path,
    read_trial, scripted_gate_path, thresholds, trial_path,
};
use crate::analysis::claims::Claim;
use crate::analysis::stats::{
    MeanInterval, Verdict, effect_of_size, mean_interval, sign_of_mean, welch_difference, wilson,
};
use crate::config::ExperimentConfig;
use crate::drive::Ending;
use crate::phases::phase::Report;
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::Result;
use mppi::UncertaintyTerm;
use mppi::strategy::Deployment;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use vehicle_sim::world::TerrainClass;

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
    /// Path length over progress along the route (1: along the centreline).
    pub detour: f64,
    /// Per scenario: the share of trials that drove onto its large bump, onto its moderate bumps
    /// or ridge, onto its rough patch, and the mean speed where they met its relief [m/s]
    /// (None: never met).
    pub scenarios: Vec<ScenarioRates>,
    /// Mean 𝔘 along the path.
    pub mean_uncertainty: f64,
    /// Share of the path's steps whose 𝔘 exceeds each threshold ξ of the configuration's
    /// methods: (ξ, share).
    pub share_above: Vec<(f32, f64)>,
}

/// How a method's trials met one scenario.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScenarioRates {
    /// Share of trials onto its large bump.
    pub large: f64,
    /// Share onto its moderate bumps or ridge.
    pub moderate: f64,
    /// Share onto its rough patch.
    pub rough: f64,
    /// Share that reached the end of its stretch.
    pub reached: f64,
    /// Mean true speed where the trials met its relief (None: never met) [m/s].
    pub speed_at_relief: Option<f64>,
}

impl ScenarioRates {
    fn of(i: usize, end_s: f64, ts: &[SafeTrial]) -> ScenarioRates {
        let n = ts.len().max(1) as f64;
        let share = |c: TerrainClass| ts.iter().filter(|t| t.crossed(i, c)).count() as f64 / n;
        let speeds: Vec<f64> = ts
            .iter()
            .flat_map(|t| {
                t.crossings
                    .iter()
                    .filter(|c| c.scenario == i)
                    .map(|c| c.speed as f64)
            })
            .collect();
        ScenarioRates {
            large: share(TerrainClass::LargeBump),
            moderate: share(TerrainClass::ModerateBump),
            rough: share(TerrainClass::Rough),
            reached: ts
                .iter()
                .filter(|t| t.path.iter().any(|p| p.s as f64 >= end_s))
                .count() as f64
                / n,
            speed_at_relief: (!speeds.is_empty()).then(|| speeds.iter().sum::<f64>() / speeds.len() as f64),
        }
    }
}

/// Metres of route a trial covered (arc length from its first to its last point).
fn along(t: &SafeTrial) -> f64 {
    t.path.last().map_or(0.0, |p| p.s as f64) - t.path.first().map_or(0.0, |p| p.s as f64)
}

/// The trials of each method, in the configuration's order of methods.
pub type MethodTrials = Vec<(Deployment, Vec<SafeTrial>)>;

/// Summaries of the trials per method, in the configuration's order.
pub fn summarize(cfg: &ExperimentConfig, trials: &[(Deployment, Vec<SafeTrial>)]) -> Vec<SafeSummary> {
    let thresholds = thresholds(cfg);
    let arcs = cfg.safe.course.stretch_arcs();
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
            let large_n: usize = ts.iter().map(|t| t.large_bumps()).sum();
            let moderate_n: usize = ts.iter().map(|t| t.moderate_bumps()).sum();
            let progress_m: f64 = ts.iter().map(along).sum();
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
                scenarios: arcs
                    .iter()
                    .enumerate()
                    .map(|(i, &(_, end))| ScenarioRates::of(i, end, ts))
                    .collect(),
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
/// six motions), large bumps crossed (all, those of #1 and #5, #3's), mean speed, path per metre
/// of route, mean roll² + pitch² rate.
pub(crate) struct PerTrial {
    motions: Vec<[f64; 12]>,
    named_large: Vec<f64>,
    largest: Vec<f64>,
    speed: Vec<f64>,
    detour: Vec<f64>,
    impact: Vec<f64>,
}

pub(crate) fn per_trial(ts: &[SafeTrial]) -> PerTrial {
    // Large bumps of #1 and #5 (the paper's claims about UN and NP name them).
    let named = |t: &SafeTrial| {
        [0usize, 4]
            .iter()
            .filter(|&&i| t.crossed(i, TerrainClass::LargeBump))
            .count() as f64
    };
    PerTrial {
        named_large: ts.iter().map(named).collect(),
        largest: ts
            .iter()
            .map(|t| f64::from(u8::from(t.crossed(2, TerrainClass::LargeBump))))
            .collect(),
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
        speed: ts.iter().map(|t| t.mean_speed).collect(),
        detour: ts.iter().map(|t| t.distance / along(t).max(1e-9)).collect(),
        impact: ts
            .iter()
            .map(|t| t.path.iter().map(|p| p.impact as f64).sum::<f64>() / t.path.len().max(1) as f64)
            .collect(),
    }
}

/// The smallest effects of interest of Q3's trial claims: a claim is contradicted when the
/// 95 % interval of its effect lies below this size (the data rule out an effect that large),
/// supported when it lies above 0.
pub mod effect_sizes {
    /// Large bumps of #1 and #5 crossed per trial: half the paper's difference (UN drives onto
    /// both, NP and Hybrid onto neither: 2 per trial).
    pub const NAMED_BUMPS: f64 = 1.0;
    /// The share of the larger method's value a motion statistic must fall by (the paper's
    /// Table safe: Hybrid and Conservative below UN and NP "by a large margin", 10 of its 12
    /// statistics by 15–80 %).
    pub const MOTION: f64 = 0.1;
    /// Slower by this share of the target speed (5 %: a slowdown before three bumps of a 25-s
    /// route; the paper gives no speeds).
    pub const SLOWER: f64 = 0.05;
    /// Path per metre of route longer by this: half of three detours of 3.5 m aside over 20 m
    /// (1.2 m each) on a 180-m route.
    pub const DETOUR: f64 = 0.01;
    /// NP drives onto #3's largest bump in at least this share of its trials, or the claim that
    /// it "fails to circumvent" it is contradicted (when the Wilson interval lies below).
    pub const MOSTLY: f64 = 0.5;
}

/// "a is larger than b, by at least `size`" from per-trial values: Welch's 95 % interval of
/// the difference, read by [`effect_of_size`].
pub(crate) fn larger(a: &[f64], b: &[f64], size: f64) -> (Verdict, MeanInterval) {
    let d = welch_difference(a, b);
    (effect_of_size(&d, size), d)
}

/// The claims of Q3 with our numbers, decided by Welch 95 % intervals over the trials.
// Long because it holds Q3's five claims in the paper's order, each a short block over the
// shared per-trial numbers computed at its top.
pub fn claims(
    s: &[SafeSummary],
    trials: &[(Deployment, Vec<SafeTrial>)],
    gates: &Gates,
    mech: Option<&Mechanism>,
    target_speed: f64,
) -> Vec<Claim> {
    let get = |n: &str| s.iter().find(|x| x.method == n && x.trials > 0);
    let pt = |n: &str| {
        trials
            .iter()
            .find(|(m, ts)| m.name() == n && !ts.is_empty())
            .map(|(_, ts)| per_trial(ts))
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
    //    10 of 12 are significantly lower, fails if more than 2 rule out a fall of 10 %.
    let c1 = "Hybrid and Conservative have lower vertical and angular motion than UN and NP (mean and max; ≥ 10 of 12 statistics per pair)";
    out.push(match (&tun, &tnp, &thy, &tco) {
        (Some(un), Some(np), Some(hy), Some(co)) => {
            let pair = |a: &PerTrial, b: &PerTrial| {
                let (mut lower, mut higher) = (0, 0);
                for k in 0..12 {
                    let xa: Vec<f64> = a.motions.iter().map(|m| m[k]).collect();
                    let xb: Vec<f64> = b.motions.iter().map(|m| m[k]).collect();
                    let size = effect_sizes::MOTION * mean_interval(&xb).mean.abs();
                    match larger(&xb, &xa, size).0 {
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
                    .map(|(n, (l, h, _))| format!("{n}: {l}/12 significantly lower, {h} not 10 % lower"))
                    .collect::<Vec<_>>()
                    .join("; "),
                format!(
                    "Welch 95 % interval per statistic over {} trial(s) per method; a pair holds with ≥ 10 lower, fails with > 2 whose interval rules out a fall of {:.0} %",
                    un.speed.len(),
                    100.0 * effect_sizes::MOTION
                ),
                crate::analysis::claims::all_of(&pairs.map(|p| p.1.2)),
            )
        }
        _ => Claim::missing("Q3", c1, "needs all four methods"),
    });
    // 2. UN drives over the large bumps at #1 and #5 (the paper: and overturns).
    let c2 = "UN drives over the large bumps at #1 and #5 (more of them crossed per trial than Hybrid)";
    out.push(match (un, hy, &tun, &thy) {
        (Some(un), Some(hy), Some(tun), Some(thy)) => {
            let (v, d) = larger(&tun.named_large, &thy.named_large, effect_sizes::NAMED_BUMPS);
            let rate = |x: &SafeSummary, i: usize| x.scenarios.get(i).map_or(0.0, |r| r.large);
            let ours = format!(
                "onto the large bump at #1 / #5: UN {:.0} % / {:.0} %, Hybrid {:.0} % / {:.0} % of trials; UN rollovers {}/{}",
                100.0 * rate(un, 0),
                100.0 * rate(un, 4),
                100.0 * rate(hy, 0),
                100.0 * rate(hy, 4),
                un.rollovers,
                un.trials
            );
            let stats = format!(
                "UN − Hybrid (bumps of #1 and #5 per trial) {}: Welch 95 %, against 0 and the effect size {:.1}",
                show(&d),
                effect_sizes::NAMED_BUMPS
            );
            claim(c2, ours, stats, v)
        }
        _ => Claim::missing("Q3", c2, "needs UN and Hybrid"),
    });
    // 3. NP avoids the high bumps of #1 and #5 but not the largest at #3.
    let c3 = "NP avoids the high bumps at #1 and #5 (fewer crossed than UN) but not the largest at #3 (crosses it)";
    out.push(match (un, np, &tun, &tnp) {
        (Some(un), Some(np), Some(tun), Some(tnp)) => {
            let (v, d) = larger(&tun.named_large, &tnp.named_large, effect_sizes::NAMED_BUMPS);
            let crosses = tnp.largest.iter().sum::<f64>() as usize;
            let (lo, hi) = wilson(crosses, tnp.largest.len());
            let crosses_v = if crosses > 0 {
                Verdict::Supported
            } else if hi < effect_sizes::MOSTLY {
                Verdict::Contradicted
            } else {
                Verdict::Inconclusive
            };
            let rate = |x: &SafeSummary, i: usize| x.scenarios.get(i).map_or(0.0, |r| r.large);
            claim(
                c3,
                format!(
                    "#1 / #5 large bump: NP {:.0} % / {:.0} %, UN {:.0} % / {:.0} % of trials; #3's largest bump: NP {:.0} %",
                    100.0 * rate(np, 0),
                    100.0 * rate(np, 4),
                    100.0 * rate(un, 0),
                    100.0 * rate(un, 4),
                    100.0 * rate(np, 2)
                ),
                format!(
                    "UN − NP (bumps of #1 and #5 per trial) {}: Welch 95 %, against 0 and the effect size {:.1}; \"crosses it\" holds once an NP trial drives onto #3's largest bump, fails when the share's Wilson 95 % interval ({:.2} to {:.2}) lies below {:.1}",
                    show(&d),
                    effect_sizes::NAMED_BUMPS,
                    lo,
                    hi,
                    effect_sizes::MOSTLY
                ),
                crate::analysis::claims::all_of(&[v, crosses_v]),
            )
        }
        _ => Claim::missing("Q3", c3, "needs UN and NP"),
    });
    // 4. Hybrid slows before bumps and detours.
    let c4 = "Hybrid slows down and detours (lower mean speed and a longer path per metre of course than UN)";
    out.push(match (un, hy, &tun, &thy) {
        (Some(un), Some(hy), Some(tun), Some(thy)) => {
            let slower = effect_sizes::SLOWER * target_speed;
            let (v1, d1) = larger(&tun.speed, &thy.speed, slower);
            let (v2, d2) = larger(&thy.detour, &tun.detour, effect_sizes::DETOUR);
            let ours = format!(
                "mean speed Hybrid {:.2} vs UN {:.2} m/s; path per metre {:.3} vs {:.3}",
                hy.mean_speed, un.mean_speed, hy.detour, un.detour
            );
            let (speed, path) = (show(&d1), show(&d2));
            let stats = format!(
                "speed UN − Hybrid {speed}, path per metre Hybrid − UN {path}: Welch 95 %, against 0 and the effect sizes {slower:.2} m/s and {:.3}",
                effect_sizes::DETOUR
            );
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
                    let size = effect_sizes::MOTION * mean_interval(&t.impact).mean.abs();
                    let (v, d) = larger(&t.impact, &tco.impact, size);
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
                format!(
                    "per-trial means, Welch 95 %, against 0 and a fall of {:.0} %: {}",
                    100.0 * effect_sizes::MOTION,
                    stats.join(", ")
                ),
                crate::analysis::claims::all_of(&vs),
            )
        }
        _ => Claim::missing("Q3", c5, "needs all four methods"),
    });
    gated(&mut out, gates);
    out.extend(uncertainty_claims(mech));
    out
}

/// The trials' claims under the gates: with a failed gate "not testable" (the gate's numbers
/// in the statistics), with a gate not yet run "not evaluated".
fn gated(claims: &mut [Claim], gates: &Gates) {
    let unrun = gates.checks.iter().find(|c| c.passed.is_none());
    for c in claims.iter_mut() {
        if let Some(g) = gates.failed() {
            c.verdict = Verdict::NotTestable;
            c.statistics = format!(
                "{} — not testable: gate ({}) failed ({}; see Q3 set-up checks)",
                c.statistics, g.gate, g.what
            );
        } else if let Some(g) = unrun {
            c.verdict = Verdict::NotEvaluated;
            c.statistics = format!("gate ({}) has not run: {}", g.gate, c.statistics);
        }
    }
}

/// The claims about 𝔘 itself, from the mechanism's per-patch expectations along the route.
fn uncertainty_claims(mech: Option<&Mechanism>) -> Vec<Claim> {
    let c6 = "The terrain-aware model is more uncertain over large bumps than on flat ground, and flat ground is below Hybrid's threshold ξ = 0.15";
    let c7 =
        "Over the large bumps 𝔘 exceeds Hybrid's threshold ξ = 0.15 (the paper's Hybrid detours round them)";
    let Some(k) = mech else {
        return vec![
            Claim::missing("Q3", c6, "the model has not been measured"),
            Claim::missing("Q3", c7, "the model has not been measured"),
        ];
    };
    let (Some(flat), Some(large)) = (k.class("flat"), k.class("large bump")) else {
        return vec![
            Claim::missing("Q3", c6, "the course has no flat or no large-bump patches"),
            Claim::missing("Q3", c7, "the course has no flat or no large-bump patches"),
        ];
    };
    let d = welch_difference(&large.per_patch, &flat.per_patch);
    let flat_below = if flat.u_p90 < 0.15 {
        Verdict::Supported
    } else {
        Verdict::Contradicted
    };
    let xi_share = |t: &super::TerrainUncertainty| {
        t.above
            .iter()
            .find(|(x, _)| (*x - 0.15).abs() < 1e-6)
            .map_or(f64::NAN, |a| a.1)
    };
    let above = mean_interval(&large.per_patch);
    let exceeds = if above.lo > 0.15 {
        Verdict::Supported
    } else if above.hi < 0.15 {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    };
    vec![
        Claim::new(
            "Q3",
            c6,
            format!(
                "𝔘 large bumps {:.4} (epistemic {:.5}) vs flat {:.4} (epistemic {:.5}); flat's 90th percentile of single draws {:.4}",
                large.u, large.epistemic, flat.u, flat.epistemic, flat.u_p90
            ),
            format!(
                "large − flat {:+.5} ({:+.5} to {:+.5}): Welch 95 % over {} and {} patches; flat's 90th percentile against 0.15",
                d.mean, d.lo, d.hi, large.patches, flat.patches
            ),
            crate::analysis::claims::all_of(&[sign_of_mean(&d), flat_below]),
        ),
        Claim::new(
            "Q3",
            c7,
            format!(
                "𝔘 over the large bumps {:.4}; {:.0} % of single draws above 0.15",
                large.u,
                100.0 * xi_share(large)
            ),
            format!(
                "mean over {} patches {:.4} ({:.4} to {:.4}): 95 % interval against 0.15",
                above.n, above.mean, above.lo, above.hi
            ),
            exceeds,
        ),
    ]
}

/// The paper's Table safe column shown beside each of ours, matched by units: the paper's
/// "vertical velocity" (2.07 / 28.23) and "vertical acceleration" (0.13 / 1.09 m/s²) columns
/// have each other's magnitudes (a 1.09 m/s peak vertical velocity goes with a 28 m/s² peak
/// acceleration, not the reverse), so ours are laid beside the swapped pair.
const PAPER_COLUMN_FOR: [usize; 6] = [1, 0, 2, 3, 4, 5];

/// The "Q3 set-up checks" part of the section: the three gates.
fn gates_markdown(m: &mut String, g: &Gates) {
    let _ = writeln!(
        m,
        "### Q3 set-up checks\n\nBefore any claim is read, three gate runs check that the set-up can show the effects \
         (`safe/gates.json`); a failed gate marks the trials' claims \"not testable\".\n\n| Gate | Checks | Measured | Needs | Result |\n|---|---|---|---|---|"
    );
    for c in &g.checks {
        let result = match c.passed {
            Some(true) => "passed",
            Some(false) => "**failed**",
            None => "not run",
        };
        let _ = writeln!(
            m,
            "| ({}) | {} | {} | {} | {result} |",
            c.gate, c.what, c.measured, c.bound
        );
    }
    if let Some(a) = &g.scripted {
        let _ = writeln!(
            m,
            "\nGate (a)'s bounds: half the smallest peak of the paper's Table safe for the methods that hit the bumps \
             (UN, NP: 1.1–2.5 rad/s), and twice the peak of the same pass with the relief removed (the undulation alone), \
             so a bump at least doubles what the ground around it does."
        );
        let _ = writeln!(
            m,
            "\nGate (a) per scenario (each alone, the others' relief removed, from 15 m before its stretch at {:.1} km/h):\n\n\
             | Scenario | Peak roll rate [rad/s] | Peak pitch rate [rad/s] | Peak vertical acc. [m/s²] | Mean speed [m/s] | Ended | Peak rate without the relief [rad/s] |\n|---|---|---|---|---|---|---|",
            a.speed * 3.6
        );
        for p in &a.scenarios {
            let _ = writeln!(
                m,
                "| {} | {:.2} | {:.2} | {:.1} | {:.2} | {}{} | {:.2} |",
                p.name,
                p.peak_roll_rate,
                p.peak_pitch_rate,
                p.peak_vertical_acceleration,
                p.mean_speed,
                p.ending,
                if p.rolled_over { " (rolled over)" } else { "" },
                p.flat_peak_rate
            );
        }
    }
    let _ = writeln!(m);
}

/// The Q3 section of REPORT.md (with the gates and the mechanism's numbers when measured).
pub fn markdown(
    cfg: &ExperimentConfig,
    s: &[SafeSummary],
    mech: Option<&Mechanism>,
    gates: &Gates,
) -> String {
    let mut m = String::new();
    let sc = &cfg.safe;
    let c = &sc.course;
    let _ = writeln!(
        m,
        "\n## Q3: uncertainty-aware deployment off-road\n\n\
         The terrain-aware PENN (the run's MLP with a {p}×{p} patch encoder, conv 1→{c1}→{c2}, kernel 3, stride 2) was \
         trained for {e} epochs on Ours' exploration transitions with every patch replaced by N(0, {sd:.3}²) noise; SMPPI, \
         T = {t}, K = {k}, target {v:.1} km/h, {n} trial(s) per method along a {len:.0} m route {wid:.0} m wide at the scenarios and {trail:.0} m \
         between them (edges and obstacles in M) through the scenarios {names}. 𝔘 is uncertainty sampling (eq. 5) in the paper's space of the \
         scaled next-state residual Δx̃ = ẋ·Δt/s (see Units).\n",
        p = sc.encoder.patch_cells,
        c1 = sc.encoder.conv1_channels,
        c2 = sc.encoder.conv2_channels,
        e = sc.train_epochs,
        sd = sc.map_noise_std,
        t = cfg.controller.table.smppi_horizon,
        k = sc.samples,
        v = sc.target_speed * 3.6,
        n = sc.trials,
        len = c.route().length,
        wid = c.width * c.scale,
        trail = c.trail_width * c.scale,
        names = c
            .scenarios
            .iter()
            .map(|x| x.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
    );
    gates_markdown(&mut m, gates);
    let _ = writeln!(
        m,
        "Mean / max over every 10 ms sample of every trial (paper's Table safe in brackets; the paper's vertical velocity \
         and vertical acceleration columns are shown beside ours swapped, matched by units: their magnitudes, 2.07 / 28.23 \
         for \"velocity\" and 0.13 / 1.09 for \"acceleration\", fit the other quantity):\n"
    );
    let _ = write!(
        m,
        "| Method | Reached the goal | Rollovers | Collisions | Other events (stuck, out of bounds) | Time up | Mean speed [m/s] |"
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
            let p = paper.map_or(String::new(), |p| {
                let (pm, px) = p[PAPER_COLUMN_FOR[i]];
                format!(" ({pm} / {px})")
            });
            let _ = write!(m, " {mean:.3} / {max:.2}{p} |");
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(
        m,
        "\n| Method | Large bumps crossed / trial | Moderate bumps or ridge / trial | Path per metre of route | Mean roll²+pitch² rate | Mean 𝔘 on the path |\n|---|---|---|---|---|---|"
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
    let _ = writeln!(
        m,
        "\nPer scenario, the share of each method's trials that drove onto its large bump / moderate bumps or ridge / rough \
         patch, that reached the end of its stretch, and the mean speed where they met its relief:\n"
    );
    let mut head = "| Method |".to_string();
    for x in &c.scenarios {
        let _ = write!(head, " {} |", x.name);
    }
    let _ = writeln!(m, "{head}\n|---|{}", "---|".repeat(c.scenarios.len()));
    for x in s {
        let _ = write!(m, "| {} |", x.method);
        for r in &x.scenarios {
            let speed = r
                .speed_at_relief
                .map_or("–".to_string(), |v| format!("{v:.1} m/s"));
            let _ = write!(
                m,
                " {:.0} / {:.0} / {:.0} %, reached {:.0} %, {speed} |",
                100.0 * r.large,
                100.0 * r.moderate,
                100.0 * r.rough,
                100.0 * r.reached
            );
        }
        let _ = writeln!(m);
    }
    let reached: usize = s.iter().map(|x| x.completed).sum();
    let trials: usize = s.iter().map(|x| x.trials).sum();
    if reached < trials {
        let _ = writeln!(
            m,
            "\n{reached} of {trials} trials reached the goal; the others ended as the first table says, so the motion \
             statistics and the claims compare the stretches each method drove, not the whole route."
        );
    }
    if let Some(k) = mech {
        mechanism_markdown(&mut m, cfg, k);
    }
    let _ = writeln!(
        m,
        "\nA trial drives onto a bump or ridge when its centre of gravity passes within half the radius of its top (its \
         upper three quarters in height), onto a rough patch when it enters the patch; large: at least {:.2} m high. Data: \
         `safe/table.csv`, per trial `safe/<method>/trial_NN.json`, the gates' runs in `safe/gates/`.",
        c.large_bump * c.scale
    );
    m
}

/// The mechanism's paragraph: 𝔘 per terrain against each method's ξ, and the draws' noise.
fn mechanism_markdown(m: &mut String, cfg: &ExperimentConfig, k: &Mechanism) {
    let get = |name: &str| k.class(name).map_or(0.0, |t| t.u);
    let (flat, large) = (get("flat"), get("large bump"));
    let _ = write!(
        m,
        "\n**The mechanism.** Driving along the route at {:.1} m/s, the trained model's 𝔘 (its expectation, aleatoric + \
         epistemic, in the paper's space of the scaled next-state residual) is {flat:.4} on flat ground and {large:.4} on \
         the large bumps; the table per terrain class, for both readings of the training noise, is in the Units section.",
        k.speed,
    );
    for sm in &cfg.safe.methods {
        if let UncertaintyTerm::Hybrid { threshold, .. } = sm.term {
            let xi = threshold as f64;
            let what = if xi < flat {
                "lies below 𝔘 on flat ground: the hard term is on nearly everywhere"
            } else if xi < large {
                "lies between flat ground and the large bumps: the hard term separates them"
            } else {
                "lies above 𝔘 on the large bumps: the hard term fires only through the draws' noise"
            };
            let _ = write!(m, " {}'s ξ = {threshold} {what}.", sm.method.name());
        }
    }
    if !k.draws.effective_share.is_empty() {
        let shares = k
            .draws
            .effective_share
            .iter()
            .map(|(n, f)| format!("{n} {:.1} %", 100.0 * f))
            .collect::<Vec<_>>()
            .join(", ");
        let _ = write!(
            m,
            " One draw per member (eq. 5, as the paper and the presets) makes 𝔘 noisy: on flat ground a single draw's \
             standard deviation is {:.2} of its mean, and K = {} identical rollouts of T = {} steps, each step its own \
             draw, keep an effective sample size of only {shares} of K from the uncertainty term's noise alone (a \
             noise-free 𝔘 would leave all K).",
            k.draws.relative_spread, cfg.safe.samples, cfg.controller.table.smppi_horizon
        );
    }
    let _ = writeln!(m);
}

/// Writes `safe/table.csv` and `safe/summary.json` for what exists.
///
/// # Errors
/// Failed writes.
pub fn write_outputs(store: &Store, s: &[SafeSummary]) -> Result<()> {
    write_bytes(&dir(store).join("table.csv"), table_csv(s).as_bytes())?;
    write_json(&dir(store).join("summary.json"), &s)
}

/// What safe's report read: the trials, the mechanism measured on the model, the gates.
pub struct SafeFound {
    /// Trials per method.
    pub trials: MethodTrials,
    /// 𝔘 per terrain class, if the model was trained.
    pub mechanism: Option<Mechanism>,
    /// The gate runs and their verdicts.
    pub gates: Gates,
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
    let gates = collect_gates(cfg, store)?;
    if !trials.is_empty() || gates.scripted.is_some() {
        write_json(&dir(store).join("gates.json"), &gates)?;
    }
    if !trials.is_empty() {
        write_outputs(store, &summary)?;
        r.claims.extend(claims(
            &summary,
            &trials,
            &gates,
            mechanism.as_ref(),
            cfg.safe.target_speed as f64,
        ));
        r.sections
            .push(markdown(cfg, &summary, mechanism.as_ref(), &gates));
        let world = course(cfg)?;
        figures::safe_paths(&store.figure("safe.svg"), cfg, &world, &trials)?;
        r.figure(
            "safe.svg",
            "Fig. safe: each method's trials along the off-road route, coloured by roll² + pitch² rate (max over 3 s, normalized by the maximum of all trials), with the scenarios' bumps, rough patches and obstacles",
        );
        figures::safe_uncertainty(&store.figure("safe_uncertainty.svg"), cfg, &trials)?;
        r.figure(
            "safe_uncertainty.svg",
            "𝔘 of the executed action along the route, per method (mean over trials in 2 m bins), against the thresholds ξ, scenarios shaded",
        );
        r.missing.extend(missing);
    } else if let Some(why) = read_json::<String>(&dir(store).join("skipped.json"))? {
        r.missing.push(format!("safe: not run — {why}"));
    } else {
        r.missing.push("safe: no trials yet".into());
    }
    r.summarize("safe", &summary)?;
    r.put(SafeFound {
        trials,
        mechanism,
        gates,
    });
    Ok(())
}

/// The gate runs found in `store`, judged against the configuration's bounds.
///
/// # Errors
/// An unreadable gate file.
pub fn collect_gates(cfg: &ExperimentConfig, store: &Store) -> Result<Gates> {
    let scripted: Option<ScriptedGate> = read_json(&scripted_gate_path(store))?;
    let mut runs = Vec::new();
    for g in [GateModel::Penn, GateModel::Bicycle] {
        let mut ts = Vec::new();
        for t in 0..cfg.safe.gates.trials {
            if let Some(x) = read_trial(&gate_trial_path(store, g, t))? {
                ts.push(x);
            }
        }
        let from_s = cfg.safe.course.lead_in * cfg.safe.course.scale;
        runs.push((!ts.is_empty()).then(|| FlatRuns::of(g.name(), &ts, from_s)));
    }
    let bicycle = runs.pop().flatten();
    let penn = runs.pop().flatten();
    Ok(Gates::judge(&cfg.safe.gates, scripted, penn, bicycle))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::GateConfig;
    use crate::phases::safe::gates::{FlatRuns, ScenarioPass};
    use crate::phases::safe::{Crossing, PathPoint};

    fn claim() -> Claim {
        Claim::new("Q3", "a claim", "ours".into(), "Welch".into(), Verdict::Supported)
    }

    fn runs(completed: usize, speed: f64) -> FlatRuns {
        FlatRuns {
            model: "PENN".into(),
            completed,
            trials: 5,
            mean_speed: speed,
            mean_speed_stretches: speed,
            endings: vec![],
        }
    }

    fn scripted(rate: f64) -> ScriptedGate {
        ScriptedGate {
            speed: 8.33,
            scenarios: vec![ScenarioPass {
                name: "#1".into(),
                has_bump: true,
                peak_roll_rate: rate,
                peak_pitch_rate: 0.0,
                peak_vertical_acceleration: 0.0,
                mean_speed: 8.0,
                rolled_over: false,
                ending: "goal".into(),
                flat_peak_rate: 0.2,
            }],
        }
    }

    #[test]
    fn a_failed_gate_makes_the_trial_claims_not_testable_with_its_numbers() {
        let g = GateConfig::paper();
        let mut cs = vec![claim(), claim()];
        gated(
            &mut cs,
            &Gates::judge(&g, Some(scripted(1.0)), Some(runs(5, 8.0)), Some(runs(5, 8.0))),
        );
        assert!(cs.iter().all(|c| c.verdict == Verdict::Supported));
        let failed = Gates::judge(&g, Some(scripted(1.0)), Some(runs(2, 8.0)), Some(runs(5, 8.0)));
        gated(&mut cs, &failed);
        assert!(cs.iter().all(|c| c.verdict == Verdict::NotTestable));
        assert!(
            cs[0].statistics.starts_with("Welch") && cs[0].statistics.contains("gate (b) failed"),
            "{}",
            cs[0].statistics
        );
        let mut cs = vec![claim()];
        gated(
            &mut cs,
            &Gates::judge(&g, None, Some(runs(5, 8.0)), Some(runs(5, 8.0))),
        );
        assert_eq!(cs[0].verdict, Verdict::NotEvaluated);
    }

    /// A trial that drove onto the large bumps of the scenarios in `large`, with a per-trial
    /// wobble `w` in its speed and motions (so the groups have spread).
    fn trial(method: Deployment, k: usize, large: &[usize], w: f64) -> SafeTrial {
        let motion = Motion {
            sum: 100.0 * (1.0 + w),
            max: 2.0 + w,
            count: 100,
        };
        SafeTrial {
            method,
            trial: k,
            completed: true,
            ending: Ending::Goal,
            time: 30.0,
            mean_speed: 7.0 + w,
            distance: 200.0,
            progress: 1.0,
            motions: [motion; 6],
            crossings: large
                .iter()
                .map(|&scenario| Crossing {
                    scenario,
                    class: TerrainClass::LargeBump,
                    height: 0.8,
                    speed: 7.0,
                })
                .collect(),
            path: (0..=200)
                .map(|i| PathPoint {
                    t: 0.1 * i as f64,
                    s: i as f32,
                    x: i as f32,
                    y: 0.0,
                    speed: 7.0,
                    impact: 0.1 * (1.0 + w) as f32,
                    uncertainty: 0.02,
                })
                .collect(),
        }
    }

    fn verdict_of(trials: &MethodTrials, starts: &str) -> Verdict {
        let cfg = ExperimentConfig::quick();
        let g = GateConfig::paper();
        let gates = Gates::judge(&g, Some(scripted(1.0)), Some(runs(5, 8.0)), Some(runs(5, 8.0)));
        let summary = summarize(&cfg, trials);
        claims(&summary, trials, &gates, None, 8.33)
            .into_iter()
            .find(|c| c.claim.starts_with(starts))
            .expect("the claim")
            .verdict
    }

    #[test]
    fn the_bump_claims_are_supported_by_a_difference_and_contradicted_by_its_absence() {
        let group = |m: Deployment, large: &[usize]| {
            let ts = (0..10)
                .map(|k| trial(m, k, large, 0.05 * k as f64))
                .collect::<Vec<_>>();
            (m, ts)
        };
        let methods = [
            Deployment::Un,
            Deployment::Np,
            Deployment::Hybrid,
            Deployment::Conservative,
        ];
        // The paper's picture: UN onto #1 and #5, the others onto neither.
        let paper: MethodTrials = methods
            .iter()
            .map(|&m| group(m, if m == Deployment::Un { &[0, 4] } else { &[] }))
            .collect();
        assert_eq!(verdict_of(&paper, "UN drives over"), Verdict::Supported);
        // Every method onto both: no difference, and the interval (a point at 0) rules out the
        // paper's 2 per trial.
        let same: MethodTrials = methods.iter().map(|&m| group(m, &[0, 4])).collect();
        assert_eq!(verdict_of(&same, "UN drives over"), Verdict::Contradicted);
        // Identical groups of motion and speed: Hybrid is neither slower nor on a longer path
        // by the stated sizes, and not smoother than UN by 10 %.
        assert_eq!(verdict_of(&same, "Hybrid slows down"), Verdict::Contradicted);
        assert_eq!(
            verdict_of(&same, "Hybrid and Conservative have lower"),
            Verdict::Contradicted
        );
        // Half the UN trials onto one bump, Hybrid onto none: 0.5 per trial with a wide
        // interval holds both 0 and 1 only with few trials; with ten it is supported (> 0).
        let mut half = same.clone();
        half[0].1 = (0..10)
            .map(|k| trial(Deployment::Un, k, if k % 2 == 0 { &[0] } else { &[] }, 0.0))
            .collect();
        half[2].1 = (0..10).map(|k| trial(Deployment::Hybrid, k, &[], 0.0)).collect();
        assert_eq!(verdict_of(&half, "UN drives over"), Verdict::Supported);
    }

    #[test]
    fn the_papers_columns_are_laid_beside_ours_by_units() {
        // Ours: vertical velocity first; the paper's column of 1.09 m/s peak lies beside it.
        let un = PAPER_TABLE[0].1;
        assert_eq!(un[PAPER_COLUMN_FOR[0]], (0.13, 1.09));
        assert_eq!(un[PAPER_COLUMN_FOR[1]], (2.07, 28.23));
        let mut rest = PAPER_COLUMN_FOR[2..].to_vec();
        rest.sort();
        assert_eq!(rest, vec![2, 3, 4, 5]);
    }
}
