//! SVG figures mirroring the paper's: Fig. volume, Fig. coverage, and the four panels of
//! Fig. direct_inference (lap completions, speed cost with 95 % CI, |β| > 0.3 violations, the
//! last Ours model's laps coloured by speed).

use crate::drive::Run;
use crate::phases::deploy::Trial;
use crate::phases::explore::Progress;
use crate::store::write_bytes;
use anyhow::{Context, Result};
use mppi::strategy::Exploration;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use vehicle_sim::World;

/// Points drawn per panel of Fig. coverage at most (the β–r area in REPORT.md uses every
/// point).
const COVERAGE_POINTS: usize = 1500;

fn color(m: Exploration) -> RGBColor {
    match m {
        Exploration::Ours => RGBColor(214, 39, 40),
        Exploration::Us => RGBColor(31, 119, 180),
        Exploration::Jdrx => RGBColor(44, 160, 44),
        Exploration::Rn => RGBColor(255, 127, 14),
    }
}

/// Writes a drawn figure atomically (the file is the old one or the whole new one, never a
/// torn or empty SVG), naming it in the error.
/// Draws an SVG figure of `size` pixels with `draw` on a white root and writes it to `path`.
fn svg_figure(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<()>,
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root)?;
        root.present().map_err(err)?;
    }
    write_bytes(path, svg.as_bytes()).with_context(|| format!("writing figure {}", path.display()))
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing a figure: {e}")
}

/// The legend box of the labelled series.
fn legend<'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, CT>,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)
}

/// A point of a line with its band: (iteration, mean, min, max).
type Band = (usize, f64, f64, f64);

/// Per iteration (1-based), the mean, min and max over the series (one per seed) that reached
/// it, of the values `keep` accepts.
fn bands(series: &[Vec<f64>], keep: impl Fn(f64) -> bool) -> Vec<Band> {
    let last = series.iter().map(Vec::len).max().unwrap_or(0);
    (0..last)
        .filter_map(|k| {
            let v: Vec<f64> = series
                .iter()
                .filter_map(|s| s.get(k).copied())
                .filter(|&x| keep(x))
                .collect();
            (!v.is_empty()).then(|| {
                (
                    k + 1,
                    v.iter().sum::<f64>() / v.len() as f64,
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                )
            })
        })
        .collect()
}

/// The last iteration any banded line reaches (1 if none).
fn last_iteration(lines: &[(Exploration, Vec<Band>)]) -> usize {
    lines
        .iter()
        .flat_map(|(_, l)| l.iter().map(|p| p.0))
        .max()
        .unwrap_or(1)
}

/// A method's mean line, labelled, over its min–max band (drawn when `band` and there are two
/// points).
fn banded_line<'a, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<plotters::coord::types::RangedCoordusize, Y>>,
    m: Exploration,
    pts: &[Band],
    band: bool,
) -> Result<()>
where
    Y: Ranged<ValueType = f64>,
{
    let c = color(m);
    if band && pts.len() >= 2 {
        let mut poly: Vec<(usize, f64)> = pts.iter().map(|p| (p.0, p.3)).collect();
        poly.extend(pts.iter().rev().map(|p| (p.0, p.2)));
        chart
            .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.15).filled())))
            .map_err(err)?;
    }
    chart
        .draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), c.stroke_width(2)))
        .map_err(err)?
        .label(m.name())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    Ok(())
}

/// The yardstick: one-step and 10-step prediction RMSE on the held-out driving set against
/// iteration, one line per method (mean over seeds, band min–max), two panels.
pub fn yardstick(
    path: &Path,
    cells: &[crate::phases::yardstick::CellScores],
    methods: &[Exploration],
) -> Result<()> {
    use crate::phases::yardstick::{HORIZON, Score, total};
    svg_figure(path, (1100, 460), |root| {
        let panels = root.split_evenly((1, 2));
        let titles = [
            "one step ahead".to_string(),
            format!("{HORIZON} steps ahead (the MPPI horizon)"),
        ];
        let picks: [fn(&Score) -> f64; 2] = [|s| total(&s.one_step), |s| total(&s.horizon)];
        for ((area, f), title) in panels.iter().zip(picks).zip(titles) {
            let lines: Vec<(Exploration, Vec<Band>)> = methods
                .iter()
                .map(|&m| {
                    let series: Vec<Vec<f64>> = cells
                        .iter()
                        .filter(|c| c.method == m)
                        .map(|c| c.scores.iter().map(f).collect())
                        .collect();
                    (m, bands(&series, f64::is_finite))
                })
                .filter(|(_, b)| !b.is_empty())
                .collect();
            let iters = last_iteration(&lines);
            let hi = lines
                .iter()
                .flat_map(|(_, l)| l.iter().map(|p| p.3))
                .fold(1e-6, f64::max);
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("RMSE of (vx, vy, r) on held-out driving, {title}"),
                    ("sans-serif", 16),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0..iters + 1, 0.0..hi * 1.1)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("exploration iteration of the model")
                .y_desc("pooled RMSE [SI]")
                .draw()
                .map_err(err)?;
            for (m, pts) in &lines {
                banded_line(&mut chart, *m, pts, true)?;
            }
            legend(&mut chart)?;
        }
        Ok(())
    })
}

/// Fig. volume: hull volume against iteration, one line per method (log scale): the mean over
/// the seeds given, with a band from the smallest to the largest seed's volume.
pub fn hull_volume(path: &Path, runs: &[(Exploration, Vec<&Progress>)]) -> Result<()> {
    svg_figure(path, (800, 500), |root| {
        let lines: Vec<(Exploration, Vec<Band>)> = runs
            .iter()
            .map(|(m, ps)| {
                let series: Vec<Vec<f64>> = ps
                    .iter()
                    .map(|p| p.rows.iter().map(|r| r.hull_volume).collect())
                    .collect();
                (*m, bands(&series, |v| v > 0.0))
            })
            .collect();
        let iters = last_iteration(&lines);
        let (lo, hi) = lines
            .iter()
            .flat_map(|(_, l)| l.iter())
            .fold((f64::INFINITY, 1e-9f64), |(lo, hi), p| (lo.min(p.2), hi.max(p.3)));
        let lo = lo.max(1e-9);
        let seeds = runs.iter().map(|(_, ps)| ps.len()).max().unwrap_or(1);
        let caption = if seeds > 1 {
            format!(
                "Convex-hull volume of the collected (vx, vy, r, δ, v_des): mean of {seeds} seeds, band min–max"
            )
        } else {
            "Convex-hull volume of the collected (vx, vy, r, δ, v_des)".to_string()
        };
        let mut chart = ChartBuilder::on(root)
            .caption(caption, ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(0..iters + 1, (lo * 0.5..hi * 2.0).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("exploration iteration")
            .y_desc("hull volume [(m/s)²·(rad/s)·rad·(m/s)]")
            .draw()
            .map_err(err)?;
        for (m, pts) in &lines {
            banded_line(&mut chart, *m, pts, seeds > 1)?;
        }
        legend(&mut chart)
    })
}

/// Fig. coverage: β–r scatter of all data collected up to each shown iteration, a row per
/// method.
pub fn coverage(path: &Path, data: &[(Exploration, Vec<Run>)], iterations: &[usize]) -> Result<()> {
    let (rows, cols) = (data.len().max(1), iterations.len().max(1));
    svg_figure(path, (260 * cols as u32 + 40, 230 * rows as u32 + 40), |root| {
        let (bmax, rmax) = data
            .iter()
            .flat_map(|(_, runs)| runs.iter().flat_map(|r| r.samples.iter()))
            .fold((0.35f64, 0.5f64), |(b, r), s| {
                (b.max(s.sideslip().abs()), r.max(s.truth[2].abs() as f64))
            });
        let (bmax, rmax) = (bmax.min(1.5), rmax.min(3.0));
        let panels = root.split_evenly((rows, cols));
        for (ri, (m, runs)) in data.iter().enumerate() {
            for (ci, &it) in iterations.iter().enumerate() {
                let area = &panels[ri * cols + ci];
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{} · iteration {it}", m.name()), ("sans-serif", 14))
                    .margin(6)
                    .x_label_area_size(30)
                    .y_label_area_size(40)
                    .build_cartesian_2d(-bmax..bmax, -rmax..rmax)
                    .map_err(err)?;
                chart
                    .configure_mesh()
                    .x_desc("β [rad]")
                    .y_desc("r [rad/s]")
                    .x_labels(5)
                    .y_labels(5)
                    .draw()
                    .map_err(err)?;
                let c = color(*m);
                // At most COVERAGE_POINTS per panel: an even stride keeps the file small and the
                // shape of the cloud.
                let n: usize = runs.iter().take(it).map(|r| r.samples.len()).sum();
                let stride = n.div_ceil(COVERAGE_POINTS).max(1);
                let pts = runs
                    .iter()
                    .take(it)
                    .flat_map(|r| r.samples.iter())
                    .step_by(stride)
                    .map(|s| {
                        (
                            s.sideslip().clamp(-bmax, bmax),
                            (s.truth[2] as f64).clamp(-rmax, rmax),
                        )
                    });
                chart
                    .draw_series(pts.map(|p| Circle::new(p, 1, c.mix(0.5).filled())))
                    .map_err(err)?;
            }
        }
        Ok(())
    })
}

/// Grouped bars per bin of `bin` iterations: `value(trials in bin)` per method.
fn binned_bars(
    path: &Path,
    title: &str,
    y_desc: &str,
    trials: &[(Exploration, Vec<Trial>)],
    bin: usize,
    iterations: usize,
    hit: impl Fn(&Trial) -> bool,
) -> Result<()> {
    svg_figure(path, (800, 450), |root| {
        let bins = iterations.div_ceil(bin).max(1);
        // Per method and bin: (k, n).
        let values: Vec<Vec<(usize, usize)>> = trials
            .iter()
            .map(|(_, ts)| {
                (0..bins)
                    .map(|b| {
                        let inside: Vec<&Trial> =
                            ts.iter().filter(|t| (t.iteration - 1) / bin == b).collect();
                        (inside.iter().filter(|t| hit(t)).count(), inside.len())
                    })
                    .collect()
            })
            .collect();
        let ymax = 1.05;
        let n = trials.len().max(1) as f64;
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..bins as f64, 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(format!("exploration iterations (bins of {bin})"))
            .y_desc(y_desc)
            .x_labels(bins + 1)
            .x_label_formatter(&|x| format!("{}", (*x as usize) * bin))
            .draw()
            .map_err(err)?;
        for (mi, ((m, _), vals)) in trials.iter().zip(&values).enumerate() {
            let c = color(*m);
            let w = 0.8 / n;
            let x0 = |b: usize| b as f64 + 0.1 + mi as f64 * w;
            // The bins with trials: (bin, trials with the event, trials).
            let bins = || {
                vals.iter()
                    .enumerate()
                    .filter(|(_, v)| v.1 > 0)
                    .map(|(b, &(k, n))| (b, k, n))
            };
            let bar = |(b, k, n): (usize, usize, usize)| {
                Rectangle::new([(x0(b), 0.0), (x0(b) + w * 0.9, k as f64 / n as f64)], c.filled())
            };
            chart
                .draw_series(bins().map(bar))
                .map_err(err)?
                .label(m.name())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], c.filled()));
            // Wilson 95 % interval of each bin's rate.
            let whisker = |(b, k, n): (usize, usize, usize)| {
                let (lo, hi) = crate::analysis::stats::wilson(k, n);
                let x = x0(b) + w * 0.45;
                PathElement::new(vec![(x, lo), (x, hi)], BLACK.stroke_width(1))
            };
            chart.draw_series(bins().map(whisker)).map_err(err)?;
        }
        legend(&mut chart)
    })
}

/// A per-trial event whose rate [`binned_rates`] draws.
#[derive(Clone, Copy, Debug)]
pub enum TrialRate {
    /// Fig. direct_inference (b): trials that completed a lap.
    LapCompletion,
    /// Fig. direct_inference (d): trials whose |β| exceeded 0.3 rad.
    SideslipViolation,
}

impl TrialRate {
    fn title(self) -> &'static str {
        match self {
            TrialRate::LapCompletion => {
                "Lap completion rate per bin of exploration iterations (Wilson 95 % CI)"
            }
            TrialRate::SideslipViolation => "Trials that exceeded |β| > 0.3 rad (rate, Wilson 95 % CI)",
        }
    }

    fn y_desc(self) -> &'static str {
        match self {
            TrialRate::LapCompletion => "fraction of trials with a completed lap",
            TrialRate::SideslipViolation => "fraction of trials",
        }
    }

    fn hit(self, t: &Trial) -> bool {
        match self {
            TrialRate::LapCompletion => t.completed,
            TrialRate::SideslipViolation => t.sideslip_violation,
        }
    }
}

/// Fig. direct_inference (b) and (d): the rate of `rate`'s event per bin of `bin` exploration
/// iterations, per method, with its Wilson interval.
pub fn binned_rates(
    path: &Path,
    rate: TrialRate,
    trials: &[(Exploration, Vec<Trial>)],
    bin: usize,
    iterations: usize,
) -> Result<()> {
    binned_bars(path, rate.title(), rate.y_desc(), trials, bin, iterations, |t| {
        rate.hit(t)
    })
}

/// Fig. direct_inference (c): mean speed cost per model with its 95 % CI band (with several
/// seeds, both averaged over the seeds' models of the same iteration).
pub fn speed_cost(path: &Path, trials: &[(Exploration, Vec<Trial>)], iterations: usize) -> Result<()> {
    let trials: Vec<(Exploration, Vec<Trial>)> = trials
        .iter()
        .map(|(m, ts)| {
            let mut iters: Vec<usize> = ts.iter().map(|t| t.iteration).collect();
            iters.sort_unstable();
            iters.dedup();
            let mean = iters
                .into_iter()
                .map(|i| {
                    let same: Vec<&Trial> = ts.iter().filter(|t| t.iteration == i).collect();
                    let k = same.len() as f64;
                    let mut t = same[0].clone();
                    t.speed_cost = same.iter().map(|t| t.speed_cost).sum::<f64>() / k;
                    t.speed_cost_ci95 = same.iter().map(|t| t.speed_cost_ci95).sum::<f64>() / k;
                    t
                })
                .collect();
            (*m, mean)
        })
        .collect();
    let trials = &trials[..];
    svg_figure(path, (800, 450), |root| {
        let ymax = trials
            .iter()
            .flat_map(|(_, ts)| ts.iter().map(|t| t.speed_cost + t.speed_cost_ci95))
            .fold(1.0, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Speed cost per deployed model (mean ± 95 % CI)",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..(iterations as f64 + 1.0), 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("exploration iteration of the model")
            .y_desc("speed cost [m²/s²]")
            .draw()
            .map_err(err)?;
        for (m, ts) in trials {
            let c = color(*m);
            let mut band: Vec<(f64, f64)> = ts
                .iter()
                .map(|t| (t.iteration as f64, t.speed_cost + t.speed_cost_ci95))
                .collect();
            band.extend(
                ts.iter()
                    .rev()
                    .map(|t| (t.iteration as f64, (t.speed_cost - t.speed_cost_ci95).max(0.0))),
            );
            if band.len() >= 3 {
                chart
                    .draw_series(std::iter::once(Polygon::new(band, c.mix(0.2).filled())))
                    .map_err(err)?;
            }
            chart
                .draw_series(LineSeries::new(
                    ts.iter().map(|t| (t.iteration as f64, t.speed_cost)),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(m.name())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        legend(&mut chart)
    })
}

/// Fig. direct_inference (a): the track and the showcase laps coloured by speed.
pub fn showcase(path: &Path, world: &World, run: &Run, laps: usize) -> Result<()> {
    svg_figure(path, (800, 700), |root| {
        let line = world.centreline.as_ref().expect("a track");
        let half = match world.region {
            vehicle_sim::world::Region::Track { half_width } => half_width,
            _ => 0.0,
        };
        let (mut x0, mut y0, mut x1, mut y1) =
            (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for &(x, y) in &line.points {
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        let pad = 2.0 * half + 5.0;
        let span = (x1 - x0).max(y1 - y0) + 2.0 * pad;
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Last Ours model, {} of {laps} laps counter-clockwise, coloured by speed",
                    run.laps.len()
                ),
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(cx - span / 2.0..cx + span / 2.0, cy - span / 2.0..cy + span / 2.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()
            .map_err(err)?;
        let edge = |side: f64| {
            let n = line.points.len();
            (0..=n)
                .map(|i| {
                    let (x, y, h) = line.pose_at(line.s[i % n]);
                    (x - side * half * h.sin(), y + side * half * h.cos())
                })
                .collect::<Vec<_>>()
        };
        for side in [-1.0, 1.0] {
            chart
                .draw_series(LineSeries::new(edge(side), BLACK.stroke_width(1)))
                .map_err(err)?;
        }
        let speeds: Vec<f64> = run.samples.iter().map(|s| s.speed()).collect();
        let vmax = speeds.iter().copied().fold(1.0, f64::max);
        for (w, pair) in run.samples.windows(2).enumerate() {
            let v = speeds[w] / vmax;
            let c = HSLColor(0.66 * (1.0 - v), 0.9, 0.45);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![
                        (pair[0].p[0] as f64, pair[0].p[1] as f64),
                        (pair[1].p[0] as f64, pair[1].p[1] as f64),
                    ],
                    c.stroke_width(2),
                )))
                .map_err(err)?;
        }
        root.draw(&Text::new(
            format!("blue: 0 m/s … red: {vmax:.1} m/s"),
            (60, 60),
            ("sans-serif", 14),
        ))
        .map_err(err)
    })
}

/// `figures/deploy_speed.svg`: speed along the lap for each model of the deployment-at-speed
/// study (its first lap), with the chosen settings (solid) and the settings before the fix
/// (dashed); the target speed drawn, the sharp curves shaded.
pub fn deploy_speed(path: &Path, study: &crate::phases::speed::Study, target: f64) -> Result<()> {
    use crate::config::ModelKind;
    use crate::phases::speed::{BEFORE, CHOSEN};
    svg_figure(path, (900, 480), |root| {
        let vmax = study
            .models
            .iter()
            .flat_map(|t| t.trace.iter().map(|p| p[1] as f64))
            .fold(target, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Speed along the race track: SMPPI over three rollout models",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..study.lap_length, 0.0..vmax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("distance along the lap [m]")
            .y_desc("speed [m/s]")
            .draw()
            .map_err(err)?;
        chart
            .draw_series(study.sharp_curves.iter().map(|c| {
                Rectangle::new(
                    [(c[0], 0.0), (c[1].min(study.lap_length), vmax)],
                    RGBColor(200, 200, 200).mix(0.4).filled(),
                )
            }))
            .map_err(err)?
            .label("sharp curves")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], RGBColor(200, 200, 200).filled()));
        chart
            .draw_series(LineSeries::new(
                [(0.0, target), (study.lap_length, target)],
                BLACK.stroke_width(1),
            ))
            .map_err(err)?
            .label(format!("target {target:.1} m/s"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        let colour = |k: ModelKind| match k {
            ModelKind::Bicycle => RGBColor(44, 160, 44),
            ModelKind::Pooled => RGBColor(31, 119, 180),
            ModelKind::Scripted => RGBColor(214, 39, 40),
        };
        for kind in ModelKind::ALL {
            for variant in [BEFORE.name, CHOSEN] {
                let Some(t) = study
                    .models
                    .iter()
                    .find(|t| t.model == kind && t.variant == variant && t.index == 0)
                else {
                    continue;
                };
                let c = colour(kind);
                let pts: Vec<(f64, f64)> = t
                    .trace
                    .iter()
                    .map(|p| (p[0] as f64, p[1] as f64))
                    .filter(|p| p.0 >= 0.0 && p.0 <= study.lap_length)
                    .collect();
                let label = format!("{} — {variant}", kind.label());
                if variant == CHOSEN {
                    chart
                        .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                        .map_err(err)?
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
                } else {
                    chart
                        .draw_series(DashedLineSeries::new(pts, 6, 4, c.mix(0.6).stroke_width(1)))
                        .map_err(err)?
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.mix(0.6)));
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        Ok(())
    })
}

/// Fig. safe: one panel per method — the course's corridor, its bumps (ellipses at half their
/// radius, shaded by height), its obstacles, and the method's trials coloured by the rotational
/// impact p² + q² (the maximum over a 3 s window, normalized by the maximum of all trials;
/// darker is rougher).
pub fn safe_paths(
    path: &Path,
    cfg: &crate::config::ExperimentConfig,
    world: &World,
    trials: &[(mppi::strategy::Deployment, Vec<crate::phases::safe::SafeTrial>)],
) -> Result<()> {
    let c = &cfg.safe.course;
    let (len, wid) = (c.length * c.scale, c.width * c.scale);
    let bumps = c.bumps();
    let hmax = bumps.iter().map(|b| b.height).fold(1e-9, f64::max);
    let window = (3.0 / cfg.controller.table.dt as f64).round().max(1.0) as usize;
    // The 3-s windowed maximum of every trial, then the normalization over all of them.
    let windowed: Vec<Vec<Vec<f64>>> = trials
        .iter()
        .map(|(_, ts)| {
            ts.iter()
                .map(|t| {
                    let v: Vec<f64> = t.path.iter().map(|p| p.impact as f64).collect();
                    (0..v.len())
                        .map(|i| {
                            v[i.saturating_sub(window / 2)..(i + window / 2 + 1).min(v.len())]
                                .iter()
                                .copied()
                                .fold(0.0, f64::max)
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let top = windowed.iter().flatten().flatten().copied().fold(1e-12, f64::max);
    let panel_h = ((800.0 * wid / len).round() as u32).clamp(120, 400) + 60;
    svg_figure(path, (900, panel_h * trials.len().max(1) as u32 + 40), |root| {
        root.draw(&Text::new(
            format!("roll² + pitch² rate, 3 s max, normalized by {top:.3} rad²/s²: light 0 … dark 1"),
            (20, 12),
            ("sans-serif", 14),
        ))
        .map_err(err)?;
        let (_, body) = root.split_vertically(40);
        for (panel, ((m, ts), impacts)) in body
            .split_evenly((trials.len().max(1), 1))
            .iter()
            .zip(trials.iter().zip(&windowed))
        {
            let done = ts.iter().filter(|t| t.completed).count();
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{}: {done}/{} trials reached the end", m.name(), ts.len()),
                    ("sans-serif", 15),
                )
                .margin(8)
                .x_label_area_size(25)
                .y_label_area_size(40)
                .build_cartesian_2d(0.0..len, -wid / 2.0..wid / 2.0)
                .map_err(err)?;
            chart.configure_mesh().disable_mesh().draw().map_err(err)?;
            for b in &bumps {
                let g = (235.0 - 150.0 * (b.height / hmax)) as u8;
                let ring: Vec<(f64, f64)> = (0..=32)
                    .map(|k| {
                        let a = k as f64 / 32.0 * std::f64::consts::TAU;
                        (
                            b.x + 0.5 * b.radius * b.stretch * a.cos(),
                            b.y + 0.5 * b.radius * a.sin(),
                        )
                    })
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(ring, RGBColor(g, g, g).filled())))
                    .map_err(err)?;
            }
            for o in &world.obstacles.cylinders {
                let col = match o.kind {
                    vehicle_sim::obstacles::ObstacleKind::Tree => RGBColor(34, 110, 34),
                    vehicle_sim::obstacles::ObstacleKind::Bush => RGBColor(120, 180, 80),
                    _ => RGBColor(140, 90, 40),
                };
                let ring: Vec<(f64, f64)> = (0..=16)
                    .map(|k| {
                        let a = k as f64 / 16.0 * std::f64::consts::TAU;
                        (o.x + o.radius * a.cos(), o.y + o.radius * a.sin())
                    })
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(ring, col.filled())))
                    .map_err(err)?;
            }
            for (t, imp) in ts.iter().zip(impacts) {
                for (w, pair) in t.path.windows(2).enumerate() {
                    let v = (imp[w] / top).clamp(0.0, 1.0);
                    // Light yellow (smooth) to dark purple (rough).
                    let col = RGBColor(
                        (250.0 - 170.0 * v) as u8,
                        (220.0 - 210.0 * v) as u8,
                        (60.0 + 40.0 * v) as u8,
                    );
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![
                                (pair[0].x as f64, pair[0].y as f64),
                                (pair[1].x as f64, pair[1].y as f64),
                            ],
                            col.stroke_width(2),
                        )))
                        .map_err(err)?;
                }
            }
        }
        Ok(())
    })
}

/// 𝔘 of the executed action against the position along the course, per method: the mean over
/// the method's trials in 2 m bins of x.
pub fn safe_uncertainty(
    path: &Path,
    trials: &[(mppi::strategy::Deployment, Vec<crate::phases::safe::SafeTrial>)],
) -> Result<()> {
    let bin = 2.0f64;
    let series: Vec<(String, Vec<(f64, f64)>)> = trials
        .iter()
        .map(|(m, ts)| {
            let mut sums: Vec<(f64, usize)> = Vec::new();
            for p in ts.iter().flat_map(|t| &t.path) {
                let i = (p.x as f64 / bin).max(0.0) as usize;
                if sums.len() <= i {
                    sums.resize(i + 1, (0.0, 0));
                }
                sums[i].0 += p.uncertainty as f64;
                sums[i].1 += 1;
            }
            let pts = sums
                .iter()
                .enumerate()
                .filter(|(_, s)| s.1 > 0)
                .map(|(i, s)| ((i as f64 + 0.5) * bin, s.0 / s.1 as f64))
                .collect();
            (m.name().to_string(), pts)
        })
        .collect();
    let xmax = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .fold(10.0, f64::max);
    let ymax = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .fold(1e-6, f64::max);
    let colours = [
        RGBColor(214, 39, 40),
        RGBColor(255, 127, 14),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
    ];
    svg_figure(path, (900, 420), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("𝔘 of the executed action along the course", ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..xmax, 0.0..ymax * 1.05)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("x along the course [m]")
            .y_desc("𝔘 (uncertainty sampling)")
            .draw()
            .map_err(err)?;
        for (k, (name, pts)) in series.iter().enumerate() {
            let col = colours[k % colours.len()];
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        }
        legend(&mut chart)
    })
}

/// Appendix, Table history as a plot: the total next-state RMSE against the history length H,
/// ours (against the observed and against the true next state) beside the paper's.
pub fn history(path: &Path, observed: &[(usize, f64)], truth: &[(usize, f64)], paper: &[f64]) -> Result<()> {
    svg_figure(path, (700, 420), |root| {
        let ours = observed.iter().chain(truth);
        let hmax = ours.clone().map(|p| p.0).chain([paper.len()]).max().unwrap_or(1) as f64;
        let ymax = ours.map(|p| p.1).chain(paper.iter().copied()).fold(0.0, f64::max) * 1.15;
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Total next-state RMSE against the history length H",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(0.5..hmax + 0.5, 0.0..ymax.max(1e-3))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("history length H")
            .y_desc("total RMSE")
            .draw()
            .map_err(err)?;
        let points = |s: &[(usize, f64)]| s.iter().map(|&(h, v)| (h as f64, v)).collect::<Vec<_>>();
        type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);
        let series: [Series; 3] = [
            (
                "ours, vs the observed next state",
                RGBColor(31, 119, 180),
                points(observed),
            ),
            (
                "ours, vs the true next state",
                RGBColor(214, 39, 40),
                points(truth),
            ),
            (
                "paper",
                RGBColor(150, 150, 150),
                paper
                    .iter()
                    .enumerate()
                    .map(|(i, &v)| ((i + 1) as f64, v))
                    .collect(),
            ),
        ];
        for (name, c, points) in series {
            chart
                .draw_series(LineSeries::new(points.clone(), c.stroke_width(2)))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            chart
                .draw_series(points.into_iter().map(|p| Circle::new(p, 4, c.filled())))
                .map_err(err)?;
        }
        legend(&mut chart)
    })
}
