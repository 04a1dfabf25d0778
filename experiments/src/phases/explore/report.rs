//! Q1's part of the report: every exploration cell read back, its numbers per seed, the
//! hull-volume and β–r claims from the per-seed ratios, Fig. volume and Fig. coverage.

use super::figures;
use crate::analysis::claims::{Claim, all_of};
use crate::analysis::hull::convex_hull;
use crate::analysis::stats::{MeanInterval, Verdict, mean_interval, sign_of_mean};
use crate::config::ExperimentConfig;
use crate::drive::Run;
use crate::phases::explore::{Progress, write_iterations_csv};
use crate::phases::phase::Report;
use crate::store::{Store, read_json};
use anyhow::{Context, Result};
use mppi::strategy::Exploration;
use serde::{Deserialize, Serialize};

/// What explore's report read: every exploration cell found and its Q1 numbers.
pub struct Explorations {
    /// The cells found, seed by seed, method by method.
    pub cells: Vec<Explored>,
    /// Their numbers (deployment columns empty).
    pub per_seed: Vec<SeedSummary>,
}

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

/// Reads every exploration cell of `cfg` in `store` (with its episodes), and names the cells
/// short of their iterations.
///
/// # Errors
/// A file that exists but cannot be read or parsed.
pub fn collect(cfg: &ExperimentConfig, store: &Store) -> Result<(Vec<Explored>, Vec<String>)> {
    let mut explored = Vec::new();
    let mut missing = Vec::new();
    for (seed, m) in cfg.explore_cells() {
        match super::read_progress(cfg, store, seed, m)? {
            Some(p) => {
                if p.finished < cfg.explore.iterations {
                    missing.push(format!(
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
                explored.push(Explored {
                    seed,
                    method: m,
                    progress: p,
                    runs,
                });
            }
            None => missing.push(format!("explore {} seed {seed}: not started", m.name())),
        }
    }
    Ok((explored, missing))
}

/// The speed floor of the β–r claim [m/s]: the paper's point is drifting data "with β around
/// 0.2 rad, and even around 0.3 rad" taken at speed; below 5 m/s (a third of the exploration's
/// 50 km/h target, under the race track's slowest corner speed) a large β is a skid from
/// standstill or crawling, which every method collects at its start.
pub const AT_SPEED: f64 = 5.0;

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
    /// The same over the samples at speed, |v| ≥ [`AT_SPEED`] [rad·rad/s].
    #[serde(default)]
    pub beta_r_area_at_speed: f64,
    /// Samples at speed, and of them the shares with |β| in [0.1, 0.2) and [0.2, 0.3] rad.
    #[serde(default)]
    pub at_speed: (usize, f64, f64),
    /// Largest |β| collected [rad].
    pub max_abs_sideslip: f64,
    /// Deployment trials of this cell's models (deploy's report).
    pub trials: usize,
    /// Of those, completed laps.
    pub laps: usize,
}

/// Each finished or unfinished exploration cell's Q1 numbers (its deployment columns are
/// filled in by deploy's report).
pub fn seed_summaries(explored: &[Explored]) -> Vec<SeedSummary> {
    explored
        .iter()
        .map(|e| {
            let br: Vec<f64> = e
                .runs
                .iter()
                .flat_map(|r| r.samples.iter())
                .flat_map(|x| [x.sideslip(), x.truth[2] as f64])
                .collect();
            let fast: Vec<f64> = e
                .runs
                .iter()
                .flat_map(|r| r.samples.iter())
                .filter(|x| (x.truth[0] as f64).hypot(x.truth[1] as f64) >= AT_SPEED)
                .flat_map(|x| [x.sideslip(), x.truth[2] as f64])
                .collect();
            let n_fast = fast.len() / 2;
            let share = |lo: f64, hi: f64| {
                let k = fast
                    .chunks_exact(2)
                    .filter(|p| (lo..hi).contains(&p[0].abs()))
                    .count();
                k as f64 / n_fast.max(1) as f64
            };
            let last = e.progress.rows.last();
            SeedSummary {
                trials: 0,
                laps: 0,
                seed: e.seed,
                method: e.method.name().into(),
                iterations: e.progress.finished,
                transitions: last.map_or(0, |r| r.transitions),
                hull_volume: last.map_or(0.0, |r| r.hull_volume),
                beta_r_area: convex_hull(&br, 2).volume,
                beta_r_area_at_speed: if n_fast >= 3 {
                    convex_hull(&fast, 2).volume
                } else {
                    0.0
                },
                at_speed: (n_fast, share(0.1, 0.2), share(0.2, 0.3 + 1e-12)),
                max_abs_sideslip: br.chunks_exact(2).map(|p| p[0].abs()).fold(0.0, f64::max),
            }
        })
        .collect()
}

/// A per-seed Q1 quantity.
type SeedQuantity = fn(&SeedSummary) -> f64;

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

/// Q1's claims, from the per-seed ratios of the cells that finished.
pub fn claims(cfg: &ExperimentConfig, per_seed: &[SeedSummary]) -> Vec<Claim> {
    use Exploration::*;
    let explored = |m: Exploration| {
        per_seed
            .iter()
            .find(|x| x.method == m.name() && x.iterations == cfg.explore.iterations)
    };
    let mut out = Vec::new();
    let mut push = |exp: &str, claim: &str, ours: String, stats: String, v: Verdict| {
        out.push(Claim::new(exp, claim, ours, stats, v));
    };
    let na = "not evaluated: cells missing";
    let vol = |x: &SeedSummary| x.hull_volume;
    let area = |x: &SeedSummary| x.beta_r_area;
    let area_fast = |x: &SeedSummary| x.beta_r_area_at_speed;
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
    let others: Vec<Exploration> = cfg.methods.iter().copied().filter(|&m| m != Ours).collect();
    let rows: [(String, SeedQuantity); 2] = [
        (
            format!(
                "Ours covers the widest β–r region at speed (2-D hull of (β, r) over samples at |v| ≥ {AT_SPEED} m/s)"
            ),
            area_fast,
        ),
        (
            "Ours covers the widest β–r region, every sample (2-D hull of (β, r))".to_string(),
            area,
        ),
    ];
    for (claim, f) in rows {
        if explored(Ours).is_some() && !others.is_empty() && others.iter().all(|&m| explored(m).is_some()) {
            let mut texts = Vec::new();
            let mut vs = Vec::new();
            let mut n = 0;
            for &m in &others {
                let (r, mi) = seed_ratios(cfg, per_seed, Ours, m, f);
                texts.push(format!("Ours/{} {}", m.name(), ratio_text(&r, &mi)));
                vs.push(sign_of_mean(&mi));
                n = mi.n;
            }
            push(
                "Q1",
                &claim,
                texts.join("; "),
                format!(
                    "t interval of the mean log area ratio over {n} seed(s): supported if every one lies above 1"
                ),
                all_of(&vs),
            );
        } else {
            push("Q1", &claim, na.into(), "–".into(), Verdict::NotEvaluated);
        }
    }
    out
}

/// Writes every cell's `iterations.csv`, Fig. volume and Fig. coverage, and adds Q1's claims;
/// shares [`Explorations`].
///
/// # Errors
/// Unreadable cells or unwritable files.
pub fn report(r: &mut Report) -> Result<()> {
    let (cfg, store) = (r.cfg, r.store);
    let (cells, missing) = collect(cfg, store)?;
    r.missing.extend(missing);
    for e in &cells {
        write_iterations_csv(store, e.seed, e.method, &e.progress, true)?;
    }
    let per_seed = seed_summaries(&cells);
    r.claims.extend(claims(cfg, &per_seed));
    if !cells.is_empty() {
        let progress: Vec<(Exploration, Vec<&Progress>)> = cfg
            .methods
            .iter()
            .map(|&m| {
                let ps = cells.iter().filter(|e| e.method == m).map(|e| &e.progress);
                (m, ps.collect())
            })
            .filter(|(_, ps): &(Exploration, Vec<&Progress>)| !ps.is_empty())
            .collect();
        // Fig. coverage shows the first seed's data, as the paper shows one run.
        let runs: Vec<(Exploration, Vec<Run>)> = cells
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
        r.figure(
            "hull_volume.svg",
            "Fig. volume: 5-D hull volume of the collected (x, u) per iteration",
        );
        r.figure(
            "coverage.svg",
            "Fig. coverage: β–r of the data collected up to the shown iterations; thin outline: the hull of every sample, thick: of the samples at |v| ≥ 5 m/s (the β–r claims' areas)",
        );
    }
    r.put(Explorations { cells, per_seed });
    Ok(())
}
