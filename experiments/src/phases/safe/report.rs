//! Q3's part of the report: Table safe, the five claims, the section and `safe/table.csv`.

use super::figures;
use super::{
    MECHANISM_DRAWS, MOTIONS, Mechanism, Motion, PAPER_TABLE, PathPoint, SafeTrial, course, dir, read_trial,
    trial_path,
};
use crate::analysis::claims::Claim;
use crate::analysis::stats::{MeanInterval, Verdict, sign_of_mean, welch_difference};
use crate::config::ExperimentConfig;
use crate::drive::Ending;
use crate::phases::phase::Report;
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::Result;
use mppi::UncertaintyTerm;
use mppi::strategy::Deployment;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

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
pub(crate) struct PerTrial {
    motions: Vec<[f64; 12]>,
    large: Vec<f64>,
    moderate: Vec<f64>,
    speed: Vec<f64>,
    detour: Vec<f64>,
    impact: Vec<f64>,
}

pub(crate) fn per_trial(cfg: &ExperimentConfig, ts: &[SafeTrial]) -> PerTrial {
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
pub(crate) fn larger(a: &[f64], b: &[f64]) -> (Verdict, MeanInterval) {
    let d = welch_difference(a, b);
    (sign_of_mean(&d), d)
}

/// The claims of Q3 with our numbers, decided by Welch 95 % intervals over the trials.
// Long because it holds Q3's five claims in the paper's order, each a short block over the
// shared per-trial numbers computed at its top.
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
