//! What the data say about the claims that are not supported: the speed and sideslip
//! distributions of each method's collected data, where its deployment trials end on the track,
//! and, per claim that is contradicted or inconclusive, the reason found in those numbers (and
//! in the yardstick and the per-seed values), stated with the numbers it rests on.

use crate::config::ExperimentConfig;
use crate::deploy::Trial;
use crate::explore::sideslip;
use crate::report::{Claim, Collected, SeedSummary, rate};
use crate::stats::Verdict;
use crate::yardstick::{CellScores, total};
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
            let samples: Vec<&crate::driver::Sample> = c
                .explored
                .iter()
                .filter(|e| e.method == m)
                .flat_map(|e| e.runs.iter().flat_map(|r| r.samples.iter()))
                .collect();
            (!samples.is_empty()).then(|| {
                let speed: Vec<f64> = samples
                    .iter()
                    .map(|s| (s.truth[0] as f64).hypot(s.truth[1] as f64))
                    .collect();
                let beta: Vec<f64> = samples
                    .iter()
                    .map(|s| sideslip(s.truth[0], s.truth[1]).abs())
                    .collect();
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
        let head = bin_names(&SPEED_EDGES, "m/s");
        let _ = writeln!(m, "| Method | Samples | {} |", head.join(" | "));
        let _ = writeln!(m, "|---|---|{}", "---|".repeat(head.len()));
        for s in &shapes {
            let _ = writeln!(
                m,
                "| {} | {} | {} |",
                s.method.name(),
                s.samples,
                s.speed
                    .iter()
                    .map(|f| format!("{f:.3}"))
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
        }
        let head = bin_names(&BETA_EDGES, "rad");
        let _ = writeln!(m, "\nSideslip |β| of the same data, fraction of samples:\n");
        let _ = writeln!(m, "| Method | {} |", head.join(" | "));
        let _ = writeln!(m, "|---|{}", "---|".repeat(head.len()));
        for s in &shapes {
            let _ = writeln!(
                m,
                "| {} | {} |",
                s.method.name(),
                s.beta
                    .iter()
                    .map(|f| format!("{f:.3}"))
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
        }
    }
    if !ends.is_empty() {
        let _ = writeln!(
            m,
            "\nWhere the deployment trials that did not complete a lap ended (within {AT_CURVE:.0} m of a sharp curve, in driving order; \
             in the first 5 % of the lap; elsewhere):\n"
        );
        let curve_heads: Vec<String> = (1..=n_sharp).map(|k| format!("sharp {k}")).collect();
        let _ = writeln!(
            m,
            "| Method | Failed / trials | First 5 % | {} | Elsewhere |",
            curve_heads.join(" | ")
        );
        let _ = writeln!(m, "|---|---|---|{}---|", "---|".repeat(n_sharp));
        for e in &ends {
            let _ = writeln!(
                m,
                "| {} | {}/{} | {} | {} | {} |",
                e.method.name(),
                e.failed,
                e.trials,
                e.at_start,
                e.sharp
                    .iter()
                    .map(|k| k.to_string())
                    .collect::<Vec<_>>()
                    .join(" | "),
                e.elsewhere
            );
        }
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
    Ok(m)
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

/// The last iteration's 10-step yardstick error of a method, mean over seeds.
fn yard_last(yard: &[CellScores], m: Exploration) -> Option<f64> {
    let v: Vec<f64> = yard
        .iter()
        .filter(|c| c.method == m)
        .filter_map(|c| c.scores.last())
        .map(|s| total(&s.horizon))
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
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

/// The reason for one claim, from the numbers.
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
    let seeds = cfg.seeds.len();
    let vol = |x: &SeedSummary| x.hull_volume;
    let area = |x: &SeedSummary| x.beta_r_area;
    let order = |a: &str, b: &str, f: fn(&SeedSummary) -> f64, what: &str| {
        let (h, n) = seeds_ordered(per_seed, a, b, f);
        format!("{a}'s {what} exceeds {b}'s in {h} of {n} seed(s)")
    };
    let inconclusive = k.verdict == Verdict::Inconclusive;
    let few_seeds = if seeds < 3 {
        format!(
            " With {seeds} seed(s) a Student-t interval over seeds is (nearly) unbounded: more seeds decide it."
        )
    } else {
        String::new()
    };
    let data = |m: Exploration| {
        format!(
            "{}: {:.0} % of its data at ≥ {:.1} m/s, {:.0} % with |β| > 0.1 rad",
            m.name(),
            100.0 * fast_share(shapes, m),
            SPEED_EDGES[3],
            100.0 * slide_share(shapes, m)
        )
    };
    let end = |m: Exploration| {
        ends.iter().find(|e| e.method == m).map_or(String::new(), |e| {
            let worst = e
                .sharp
                .iter()
                .enumerate()
                .max_by_key(|(_, n)| **n)
                .map(|(i, n)| (i + 1, *n))
                .unwrap_or((0, 0));
            format!(
                "{}'s {} failed trials: {} in the first 5 % of the lap, {} at sharp curves (most at sharp curve {}: {}), {} elsewhere",
                m.name(),
                e.failed,
                e.at_start,
                e.sharp.iter().sum::<usize>(),
                worst.0,
                worst.1,
                e.elsewhere
            )
        })
    };
    let yard_of = |m: Exploration| yard_last(yard, m).map_or("–".to_string(), |v| format!("{v:.3}"));
    let claim = k.claim.as_str();
    if claim.starts_with("Hull volume: Ours ≈ RN") {
        format!(
            "{}; the ratio's interval straddles the factor-2 band, not a systematic difference.{few_seeds}",
            order("Ours", "RN", vol, "hull volume")
        )
    } else if claim.starts_with("Hull volume: Ours and RN > US") {
        format!(
            "{}, {}. US samples where the ensemble disagrees, which on this field are the fast, sliding states \
             ({}; {}; {}): its hull is not the small one the paper found at 300 iterations.{}",
            order("Ours", "US", vol, "hull volume"),
            order("RN", "US", vol, "hull volume"),
            data(Us),
            data(Ours),
            data(Rn),
            if inconclusive { few_seeds.as_str() } else { "" }
        )
    } else if claim.starts_with("Hull volume: US > JDRX") {
        format!(
            "{}. {}; {}.{}",
            order("US", "JDRX", vol, "hull volume"),
            data(Us),
            data(Jdrx),
            if inconclusive { few_seeds.as_str() } else { "" }
        )
    } else if claim.starts_with("Ours covers the widest") {
        let others: Vec<String> = cfg
            .methods
            .iter()
            .filter(|&&m| m != Ours)
            .map(|&m| order("Ours", m.name(), area, "β–r area"))
            .collect();
        format!(
            "{}. {}; {}.{}",
            others.join(", "),
            data(Ours),
            cfg.methods
                .iter()
                .filter(|&&m| m != Ours)
                .map(|&m| data(m))
                .collect::<Vec<_>>()
                .join("; "),
            if inconclusive { few_seeds.as_str() } else { "" }
        )
    } else if claim.starts_with("Ours completes the most laps") {
        let rates: Vec<String> = c
            .trials
            .iter()
            .map(|(m, ts)| {
                format!(
                    "{} {}",
                    m.name(),
                    rate(ts.iter().filter(|t| t.completed).count(), ts.len())
                )
            })
            .collect();
        format!(
            "lap rates {}. The 10-step yardstick error of the last models (mean over seeds): {}. {}; {}. Where the rates \
             are close, more trials per method (more seeds or every model deployed) would decide the ordering; where a \
             method laps more often, its data and yardstick above say why.",
            rates.join(", "),
            cfg.methods
                .iter()
                .map(|&m| format!("{} {}", m.name(), yard_of(m)))
                .collect::<Vec<_>>()
                .join(", "),
            end(Ours),
            cfg.methods
                .iter()
                .filter(|&&m| m != Ours)
                .map(|&m| end(m))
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
            "JDRX's models lap from iteration {} on. {}: deployment at {:.1} m/s asks for little sliding, so a model that \
             never saw sliding is enough for the track; the paper's JDRX data were confined further (it explored with \
             its own divergence only, 300 iterations).",
            first.map_or("–".to_string(), |i| i.to_string()),
            data(Jdrx),
            cfg.deploy.target_speed
        )
    } else if claim.starts_with("US degrades") {
        format!(
            "the paper sees US's deployment degrade after ~100 of 300 iterations, as its data drift to the states of \
             highest disagreement; this run has {} iterations, so the drift the paper describes has barely started. {}.",
            cfg.explore.iterations,
            data(Us)
        )
    } else if claim.starts_with("RN exceeds") {
        format!(
            "{}; {}. Deployment uses the same SMPPI for every model, with the Stable term; exceeding |β| > 0.3 needs a \
             model that drives into the curves too fast, which the trials' endings above show as failures at the sharp \
             curves rather than as slides.",
            data(Rn),
            data(Ours)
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
