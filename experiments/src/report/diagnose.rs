//! What the data say about the claims that are not supported: the speed and sideslip
//! distributions of each method's collected data, where its deployment trials end on the track,
//! and, per claim that is contradicted or inconclusive, the reason found in those numbers (and
//! in the yardstick and the per-seed values), stated with the numbers it rests on.

use crate::analysis::claims::{Claim, rate};
use crate::analysis::stats::Verdict;
use crate::config::ExperimentConfig;
use crate::phases::deploy::Trial;
use crate::phases::deploy::report::Collected;
use crate::phases::explore::report::SeedSummary;
use crate::phases::yardstick::{CellScores, total};
use crate::render::markdown::{columns, table};
use mppi::strategy::Exploration;
use std::fmt::Write as _;
use vehicle_sim::world::curves;

/// Bin edges of the speed histogram [m/s].
pub const SPEED_EDGES: [f64; 5] = [0.0, 5.0, 10.0, 12.5, 15.0];

/// Bin edges of the |β| histogram [rad].
pub const BETA_EDGES: [f64; 5] = [0.0, 0.05, 0.1, 0.2, 0.3];

/// Fractions of `xs` in [e_k, e_{k+1}) and in [e_last, ∞).
fn histogram(xs: &[f64], edges: &[f64]) -> Vec<f64> {
    let mut h = vec![0.0; edges.len()];
    for &x in xs {
        let k = edges.iter().rposition(|&e| x >= e).unwrap_or(0);
        h[k] += 1.0;
    }
    let n = xs.len().max(1) as f64;
    h.iter_mut().for_each(|v| *v /= n);
    h
}

/// One method's collected data (every seed): speed and |β| of the true states.
pub struct DataShape {
    /// The method.
    pub method: Exploration,
    /// Fractions per [`SPEED_EDGES`] bin.
    pub speed: Vec<f64>,
    /// Fractions per [`BETA_EDGES`] bin.
    pub beta: Vec<f64>,
    /// Samples.
    pub samples: usize,
}

/// The data shapes of every method found.
pub fn data_shapes(cfg: &ExperimentConfig, c: &Collected) -> Vec<DataShape> {
    cfg.methods
        .iter()
        .filter_map(|&m| {
            let samples: Vec<&crate::drive::Sample> = c
                .explored
                .iter()
                .filter(|e| e.method == m)
                .flat_map(|e| e.runs.iter().flat_map(|r| r.samples.iter()))
                .collect();
            (!samples.is_empty()).then(|| {
                let speed: Vec<f64> = samples.iter().map(|s| s.speed()).collect();
                let beta: Vec<f64> = samples.iter().map(|s| s.sideslip().abs()).collect();
                DataShape {
                    method: m,
                    speed: histogram(&speed, &SPEED_EDGES),
                    beta: histogram(&beta, &BETA_EDGES),
                    samples: samples.len(),
                }
            })
        })
        .collect()
}

/// Where one method's failed trials ended: per place on the track, the count.
pub struct Endings {
    /// The method.
    pub method: Exploration,
    /// Failed trials per sharp curve (in driving order from the start line), within 20 m of it.
    pub sharp: Vec<usize>,
    /// Failed trials elsewhere in a moderate curve or on a straight.
    pub elsewhere: usize,
    /// Failed trials that left within the first 5 % of the lap.
    pub at_start: usize,
    /// Failed trials, and all trials.
    pub failed: usize,
    /// All trials.
    pub trials: usize,
}

/// Metres before a curve's start and after its end that count as "at" it.
const AT_CURVE: f64 = 20.0;

/// Where the failed trials of each method ended (from each trial's progress along the lap).
///
/// # Errors
/// An invalid track configuration.
pub fn endings(cfg: &ExperimentConfig, c: &Collected) -> anyhow::Result<(Vec<Endings>, usize)> {
    let world = cfg.deploy.track.build()?;
    let line = world.centreline.as_ref().expect("a track");
    let length = line.length;
    let (s0, _) = line.project(world.spawn.x, world.spawn.y);
    // Sharp curves in driving order from the spawn.
    let mut sharp: Vec<(f64, f64)> = curves(line, 1.0)
        .iter()
        .filter(|k| k.sharp)
        .map(|k| ((k.start - s0).rem_euclid(length), (k.end - s0).rem_euclid(length)))
        .collect();
    sharp.sort_by(|a, b| a.0.total_cmp(&b.0));
    let out = c
        .trials
        .iter()
        .map(|(m, ts)| {
            let failed: Vec<&Trial> = ts.iter().filter(|t| !t.completed).collect();
            let mut e = Endings {
                method: *m,
                sharp: vec![0; sharp.len()],
                elsewhere: 0,
                at_start: 0,
                failed: failed.len(),
                trials: ts.len(),
            };
            for t in failed {
                let d = t.progress * length;
                if t.progress < 0.05 {
                    e.at_start += 1;
                } else if let Some(k) = sharp.iter().position(|&(a, b)| {
                    let b = if b < a { b + length } else { b };
                    d >= a - AT_CURVE && d <= b + AT_CURVE
                }) {
                    e.sharp[k] += 1;
                } else {
                    e.elsewhere += 1;
                }
            }
            e
        })
        .collect();
    Ok((out, sharp.len()))
}

/// The REPORT.md section: the data's shape, the trials' endings, and a reason per claim that
/// is not supported.
pub fn markdown(
    cfg: &ExperimentConfig,
    c: &Collected,
    per_seed: &[SeedSummary],
    yard: &[CellScores],
    claims: &[Claim],
    safe: &[(mppi::strategy::Deployment, Vec<crate::phases::safe::SafeTrial>)],
    wheeled: &[crate::phases::wheeled::DomainSummary],
) -> anyhow::Result<String> {
    let mut m = String::new();
    let shapes = data_shapes(cfg, c);
    let (ends, n_sharp) = endings(cfg, c)?;
    if shapes.is_empty() && ends.is_empty() {
        return Ok(m);
    }
    let _ = writeln!(m, "\n## What the data show\n");
    if !shapes.is_empty() {
        let _ = writeln!(
            m,
            "Speed |v| of the collected data (true states, every seed; deployment targets {:.1} m/s), fraction of samples:\n",
            cfg.deploy.target_speed
        );
        let head = columns(&["Method", "Samples"], bin_names(&SPEED_EDGES, "m/s"));
        let fractions = |f: &[f64]| f.iter().map(|f| format!("{f:.3}")).collect::<Vec<_>>();
        let speed = shapes.iter().map(|s| {
            let cells = [s.method.name().to_string(), s.samples.to_string()];
            cells.into_iter().chain(fractions(&s.speed)).collect()
        });
        table(&mut m, &head, speed);
        let _ = writeln!(m, "\nSideslip |β| of the same data, fraction of samples:\n");
        let head = columns(&["Method"], bin_names(&BETA_EDGES, "rad"));
        let beta = shapes.iter().map(|s| {
            let cells = [s.method.name().to_string()];
            cells.into_iter().chain(fractions(&s.beta)).collect()
        });
        table(&mut m, &head, beta);
    }
    if !ends.is_empty() {
        let _ = writeln!(
            m,
            "\nWhere the deployment trials that did not complete a lap ended (within {AT_CURVE:.0} m of a sharp curve, in driving order; \
             in the first 5 % of the lap; elsewhere):\n"
        );
        let mut head = columns(
            &["Method", "Failed / trials", "First 5 %"],
            (1..=n_sharp).map(|k| format!("sharp {k}")),
        );
        head.push("Elsewhere".into());
        let rows = ends.iter().map(|e| {
            let mut row = vec![
                e.method.name().to_string(),
                format!("{}/{}", e.failed, e.trials),
                e.at_start.to_string(),
            ];
            row.extend(e.sharp.iter().map(|k| k.to_string()));
            row.push(e.elsewhere.to_string());
            row
        });
        table(&mut m, &head, rows);
    }
    let reasons: Vec<(String, String)> = claims
        .iter()
        .filter(|k| matches!(k.verdict, Verdict::Contradicted | Verdict::Inconclusive))
        .filter(|k| matches!(k.experiment.as_str(), "Q1" | "Q2"))
        .map(|k| (k.claim.clone(), reason(cfg, k, c, per_seed, &shapes, &ends, yard)))
        .collect();
    if !reasons.is_empty() {
        let _ = writeln!(m, "\n### Why the Q1/Q2 claims that are not supported fail\n");
        for (claim, why) in reasons {
            let _ = writeln!(m, "- *{claim}*: {why}");
        }
    }
    let others = other_reasons(claims, safe, wheeled);
    if !others.is_empty() {
        let _ = writeln!(m, "\n### Q3, Q4 and the appendix\n");
        for line in others {
            let _ = writeln!(m, "- {line}");
        }
    }
    Ok(m)
}

/// One line per experiment among Q3, Q4 and the appendix whose claims are not all supported:
/// what their trials did.
fn other_reasons(
    claims: &[Claim],
    safe: &[(mppi::strategy::Deployment, Vec<crate::phases::safe::SafeTrial>)],
    wheeled: &[crate::phases::wheeled::DomainSummary],
) -> Vec<String> {
    let failing = |exp: &str| {
        claims
            .iter()
            .filter(|k| k.experiment == exp)
            .any(|k| matches!(k.verdict, Verdict::Contradicted | Verdict::Inconclusive))
    };
    let mut out = Vec::new();
    let trials: Vec<&crate::phases::safe::SafeTrial> = safe.iter().flat_map(|(_, ts)| ts).collect();
    if failing("Q3") && !trials.is_empty() {
        let n = trials.len();
        let done = trials.iter().filter(|t| t.completed).count();
        let collisions = trials.iter().filter(|t| t.collision()).count();
        let rollovers = trials.iter().filter(|t| t.rollover()).count();
        let bumps: usize = trials.iter().map(|t| t.large_bumps() + t.moderate_bumps()).sum();
        let (lo, hi) = trials
            .iter()
            .map(|t| t.progress)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p), b.max(p))
            });
        let per = safe.iter().map(|(_, ts)| ts.len()).min().unwrap_or(0);
        out.push(format!(
            "*Q3*: {done} of {n} trials reach the goal; {collisions} end in a collision, {rollovers} in a rollover, \
             the others leave the route, after {:.0}–{:.0} % of it; {bumps} bump or ridge crossings in all trials. With \
             {per} trials per strategy the Welch intervals have few degrees of freedom, and where no trial crosses a \
             bump the bump and motion claims have nothing to compare.",
            100.0 * lo,
            100.0 * hi
        ));
    }
    if failing("Q4") {
        for w in wheeled {
            out.push(format!(
                "*Q4, {}*: the hull grows {:.0}×; the last model completes {} of {} laps at a mean {:.2} m/s (target \
                 {:.2}), ending {}; deployed models lap {} of {} times, {} off-track endings in all; the oracle {}.",
                w.domain.name(),
                w.hull_last / w.hull_first.max(f64::MIN_POSITIVE),
                w.showcase_laps,
                w.showcase_requested,
                w.mean_speed,
                15.0 / 3.6,
                w.ending,
                w.deployed_laps,
                w.deployed,
                w.off_track,
                w.oracle.as_ref().map_or("has not run".into(), |g| format!(
                    "(the controller over the fitted bicycle) completes {} of {} at {:.2} m/s",
                    g.laps, g.requested, g.mean_speed
                ))
            ));
        }
    }
    if failing("Appendix") {
        for k in claims.iter().filter(|k| {
            k.experiment == "Appendix" && matches!(k.verdict, Verdict::Contradicted | Verdict::Inconclusive)
        }) {
            let how = if k.verdict == Verdict::Contradicted {
                "an interval lies below 0: that model predicts significantly worse than the claim says"
            } else {
                "an interval contains 0: at this dataset size the compared models predict alike"
            };
            out.push(format!("*Appendix, {}*: {} — {how}.", k.claim, k.statistics));
        }
    }
    out
}

fn bin_names(edges: &[f64], unit: &str) -> Vec<String> {
    (0..edges.len())
        .map(|k| match edges.get(k + 1) {
            Some(hi) => format!("{}–{hi} {unit}", edges[k]),
            None => format!("≥ {} {unit}", edges[k]),
        })
        .collect()
}

/// In how many seeds `a`'s value exceeds `b`'s (of the seeds where both finished).
fn seeds_ordered(per_seed: &[SeedSummary], a: &str, b: &str, f: fn(&SeedSummary) -> f64) -> (usize, usize) {
    let mut k = (0, 0);
    for x in per_seed.iter().filter(|x| x.method == a) {
        if let Some(y) = per_seed.iter().find(|y| y.method == b && y.seed == x.seed) {
            k.1 += 1;
            k.0 += (f(x) > f(y)) as usize;
        }
    }
    k
}

/// Share of a method's data at or above the deployment target speed.
fn fast_share(shapes: &[DataShape], m: Exploration) -> f64 {
    shapes
        .iter()
        .find(|s| s.method == m)
        .map_or(0.0, |s| s.speed[3..].iter().sum())
}

/// Share of a method's data with |β| above 0.1 rad.
fn slide_share(shapes: &[DataShape], m: Exploration) -> f64 {
    shapes
        .iter()
        .find(|s| s.method == m)
        .map_or(0.0, |s| s.beta[2..].iter().sum())
}

/// The 10-step yardstick error of a method's models at iteration `i` (1-based), mean over
/// seeds.
fn yard_at(yard: &[CellScores], m: Exploration, i: usize) -> Option<f64> {
    let v: Vec<f64> = yard
        .iter()
        .filter(|c| c.method == m)
        .filter_map(|c| c.scores.get(i.saturating_sub(1)))
        .map(|s| total(&s.horizon))
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// "more" / "less" / "as much" comparing a with b (within 10 % counts as the same).
fn compared(a: f64, b: f64) -> &'static str {
    if a > 1.1 * b {
        "more"
    } else if a < b / 1.1 {
        "less"
    } else {
        "about as much"
    }
}

/// The reason for one claim, from the numbers.
// Long because it holds one branch per Q1/Q2 claim, each reading the data that decides it;
// the branches share the per-seed orderings and the yardstick lookups defined at its top.
fn reason(
    cfg: &ExperimentConfig,
    k: &Claim,
    c: &Collected,
    per_seed: &[SeedSummary],
    shapes: &[DataShape],
    ends: &[Endings],
    yard: &[CellScores],
) -> String {
    use Exploration::*;
    let seeds = per_seed
        .iter()
        .map(|x| x.seed)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let vol = |x: &SeedSummary| x.hull_volume;
    let area = |x: &SeedSummary| x.beta_r_area;
    // Orderings per seed, and whether every compared pair agrees across seeds.
    let agree = std::cell::Cell::new(true);
    let order = |a: &str, b: &str, f: fn(&SeedSummary) -> f64, what: &str| {
        let (h, n) = seeds_ordered(per_seed, a, b, f);
        agree.set(agree.get() && (h == n || h == 0));
        format!("{a}'s {what} exceeds {b}'s in {h} of {n} seed(s)")
    };
    let spread = |_: ()| {
        if k.verdict != Verdict::Inconclusive {
            String::new()
        } else if seeds < 3 {
            format!(" {seeds} seed(s) give no usable interval over seeds; more seeds decide it.")
        } else if agree.get() {
            format!(
                " Each ordering is the same in all {seeds} seeds, but the seed-to-seed spread of the ratio is large for \
                 {seeds} seeds (the t quantile with {} degrees of freedom is {:.1}): more seeds would decide it.",
                seeds - 1,
                crate::analysis::stats::student_t_975((seeds - 1) as f64)
            )
        } else {
            " The ordering differs between seeds: at this scale the seed decides it.".to_string()
        }
    };
    let data = |m: Exploration| {
        format!(
            "{} {:.0} % of samples at ≥ {:.1} m/s and {:.0} % at |β| > 0.1 rad",
            m.name(),
            100.0 * fast_share(shapes, m),
            SPEED_EDGES[3],
            100.0 * slide_share(shapes, m)
        )
    };
    // How a's data compare with b's, in words and numbers.
    let versus = |a: Exploration, b: Exploration| {
        format!(
            "{a} has {} fast data and {} sliding data than {b} ({}; {})",
            compared(fast_share(shapes, a), fast_share(shapes, b)),
            compared(slide_share(shapes, a), slide_share(shapes, b)),
            data(a),
            data(b),
            a = a.name(),
            b = b.name()
        )
    };
    let end = |m: Exploration| {
        ends.iter().find(|e| e.method == m).map_or(String::new(), |e| {
            let at_curves: usize = e.sharp.iter().sum();
            let worst = e
                .sharp
                .iter()
                .enumerate()
                .max_by_key(|(_, n)| **n)
                .map_or((0, 0), |(i, n)| (i + 1, *n));
            format!(
                "{} of {}'s {} failed trials end at sharp curves (most at sharp curve {}: {}), {} in the first 5 % of the lap, {} elsewhere",
                at_curves,
                m.name(),
                e.failed,
                worst.0,
                worst.1,
                e.at_start,
                e.elsewhere
            )
        })
    };
    let lap_rate = |m: Exploration| {
        c.trials.iter().find(|(x, _)| *x == m).map(|(_, ts)| {
            (
                ts.iter().filter(|t| t.completed).count(),
                ts.len(),
                ts.iter().filter(|t| t.completed).count() as f64 / ts.len().max(1) as f64,
            )
        })
    };
    let last = cfg.explore.iterations;
    let yard_text = |m: Exploration| match (yard_at(yard, m, 1), yard_at(yard, m, last)) {
        (Some(a), Some(b)) => format!(
            "{} 10-step yardstick error {a:.3} at iteration 1 → {b:.3} at {last}",
            m.name()
        ),
        _ => format!("{}: no yardstick", m.name()),
    };
    let claim = k.claim.as_str();
    if claim.starts_with("Hull volume: Ours ≈ RN") {
        let o = order("Ours", "RN", vol, "hull volume");
        format!("{o}; {}.{}", versus(Ours, Rn), spread(()))
    } else if claim.starts_with("Hull volume: Ours and RN > US") {
        let (o1, o2) = (
            order("Ours", "US", vol, "hull volume"),
            order("RN", "US", vol, "hull volume"),
        );
        format!(
            "{o1}, {o2}. {}; {}.{}",
            versus(Us, Ours),
            versus(Us, Rn),
            spread(())
        )
    } else if claim.starts_with("Hull volume: US > JDRX") {
        let o = order("US", "JDRX", vol, "hull volume");
        format!("{o}; {}.{}", versus(Us, Jdrx), spread(()))
    } else if claim.starts_with("Ours covers the widest") {
        let others: Vec<Exploration> = cfg.methods.iter().copied().filter(|&m| m != Ours).collect();
        let fast = claim.contains("at speed");
        let (f, what): (fn(&SeedSummary) -> f64, &str) = if fast {
            (|x| x.beta_r_area_at_speed, "β–r area at speed")
        } else {
            (area, "β–r area")
        };
        let orders: Vec<String> = others.iter().map(|&m| order("Ours", m.name(), f, what)).collect();
        format!(
            "{}. {}.{}",
            orders.join(", "),
            others
                .iter()
                .map(|&m| versus(Ours, m))
                .collect::<Vec<_>>()
                .join("; "),
            spread(())
        )
    } else if claim.starts_with("Ours completes the most laps") {
        let best = cfg
            .methods
            .iter()
            .copied()
            .filter(|&m| m != Ours)
            .filter_map(|m| lap_rate(m).map(|r| (m, r)))
            .max_by(|a, b| a.1.2.total_cmp(&b.1.2));
        let Some((b, (bk, bn, _))) = best else {
            return "no other method was deployed".into();
        };
        let (ok, on, _) = lap_rate(Ours).unwrap_or((0, 0, 0.0));
        let model = match (yard_at(yard, Ours, last), yard_at(yard, b, last)) {
            (Some(x), Some(y)) => format!(
                "Ours' last models predict held-out driving {} {b}'s (10-step RMSE {x:.3} vs {y:.3})",
                if x < y / 1.05 {
                    "better than"
                } else if x > 1.05 * y {
                    "worse than"
                } else {
                    "as well as"
                },
                b = b.name()
            ),
            _ => "no yardstick to compare the models".into(),
        };
        // The deployment drives at the target speed: the share of data near it is the
        // difference between the two data sets that the task sees first.
        let (fo, fb) = (fast_share(shapes, Ours), fast_share(shapes, b));
        let speed = if bk * on > ok * bn && fb > 1.1 * fo {
            format!(
                " {} collected {:.1}× Ours' share of data at or above the deployment's {:.1} m/s, the speed at which \
                 the curves are entered: the likely reason it laps more often.",
                b.name(),
                fb / fo.max(1e-9),
                SPEED_EDGES[3]
            )
        } else {
            String::new()
        };
        format!(
            "the closest competitor is {} with {} laps against Ours' {}. {model}; {}. {}; {}.{speed}",
            b.name(),
            rate(bk, bn),
            rate(ok, on),
            versus(Ours, b),
            end(Ours),
            end(b)
        )
    } else if claim.starts_with("Ours has the lowest speed cost") {
        let cost = |m: Exploration| {
            c.trials
                .iter()
                .find(|(x, _)| *x == m)
                .map_or(String::new(), |(_, ts)| {
                    let done: Vec<f64> = ts.iter().filter(|t| t.completed).map(|t| t.speed_cost).collect();
                    let failed: Vec<f64> = ts.iter().filter(|t| !t.completed).map(|t| t.speed_cost).collect();
                    let mean = |v: &[f64], what: &str| match v.len() {
                        0 => format!("no {what}"),
                        n => format!("{:.1} over its {n} {what}", v.iter().sum::<f64>() / n as f64),
                    };
                    format!(
                        "{}: {}, {}",
                        m.name(),
                        mean(&done, "completed laps"),
                        mean(&failed, "failed trials")
                    )
                })
        };
        format!(
            "the speed cost per trial (m²/s²) — {}: a trial that leaves the track ends slow or stopped, so the cost \
             follows the completion rate as much as the speed on a lap.",
            cfg.methods
                .iter()
                .map(|&m| cost(m))
                .collect::<Vec<_>>()
                .join("; ")
        )
    } else if claim.starts_with("JDRX completes no lap") {
        let first = c
            .trials
            .iter()
            .find(|(m, _)| *m == Jdrx)
            .and_then(|(_, ts)| ts.iter().filter(|t| t.completed).map(|t| t.iteration).min());
        format!(
            "JDRX's models complete laps from iteration {} on; {}; {}: JDRX's data reach the speeds of the {:.1} m/s \
             target that the laps need.",
            first.map_or("–".to_string(), |i| i.to_string()),
            versus(Jdrx, Ours),
            yard_text(Jdrx),
            cfg.deploy.target_speed
        )
    } else if claim.starts_with("US degrades") {
        let third = (last as f64 / 3.0).round() as usize;
        let trend = match (yard_at(yard, Us, third.max(1)), yard_at(yard, Us, last)) {
            (Some(a), Some(b)) => format!(
                "US's 10-step yardstick error goes from {a:.3} at iteration {third} to {b:.3} at {last} ({})",
                if b > 1.05 * a {
                    "its models get worse at predicting held-out driving"
                } else if b < a / 1.05 {
                    "its models keep improving"
                } else {
                    "no change"
                }
            ),
            _ => "no yardstick for US".into(),
        };
        format!(
            "{trend}; {}. The paper's degradation appears after ~100 of 300 iterations; this run has {last} \
             (ARCHITECTURE.md: the study scale), so its last third corresponds to the paper's first ~{} iterations.",
            data(Us),
            last
        )
    } else if claim.starts_with("RN exceeds") {
        let max_beta = |m: Exploration| {
            c.trials.iter().find(|(x, _)| *x == m).map_or(0.0, |(_, ts)| {
                ts.iter().map(|t| t.max_abs_sideslip).fold(0.0, f64::max)
            })
        };
        format!(
            "the largest |β| of any trial is {:.2} rad for RN and {:.2} rad for Ours: deployment with the Stable term \
             rarely reaches 0.3 rad with either model. {}; {}.",
            max_beta(Rn),
            max_beta(Ours),
            versus(Rn, Ours),
            end(Rn)
        )
    } else {
        "no rule for this claim".to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_put_each_value_in_its_bin_and_sum_to_one() {
        let h = histogram(&[0.0, 4.9, 5.0, 11.0, 12.5, 30.0], &SPEED_EDGES);
        assert_eq!(h.len(), 5);
        let n = 6.0;
        assert_eq!(h, vec![2.0 / n, 1.0 / n, 1.0 / n, 1.0 / n, 1.0 / n]);
        assert!((h.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
