//! Fig. direct_inference: lap completions, speed cost and sideslip per bin of models, and the
//! showcase laps coloured by speed.

use crate::drive::Run;
use crate::phases::deploy::Trial;
use crate::render::plot::{Key, color, err, svg_figure, with_legend};
use anyhow::Result;
use mppi::strategy::Exploration;
use plotters::prelude::*;
use std::path::Path;
use vehicle_sim::World;

/// Grouped bars per bin of `bin` iterations: `value(trials in bin)` per method.
pub(crate) fn binned_bars(
    path: &Path,
    title: &str,
    y_desc: &str,
    trials: &[(Exploration, Vec<Trial>)],
    bin: usize,
    iterations: usize,
    hit: impl Fn(&Trial) -> bool,
) -> Result<()> {
    svg_figure(path, (900, 450), |root| {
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
        let keys: Vec<(String, Key)> = trials
            .iter()
            .map(|(m, _)| (m.name().to_string(), Key::Bar(color(*m).to_rgba())))
            .collect();
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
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
            chart.draw_series(bins().map(bar)).map_err(err)?;
            // Wilson 95 % interval of each bin's rate.
            let whisker = |(b, k, n): (usize, usize, usize)| {
                let (lo, hi) = crate::analysis::stats::wilson(k, n);
                let x = x0(b) + w * 0.45;
                PathElement::new(vec![(x, lo), (x, hi)], BLACK.stroke_width(1))
            };
            chart.draw_series(bins().map(whisker)).map_err(err)?;
        }
        Ok(())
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
    pub(crate) fn title(self) -> &'static str {
        match self {
            TrialRate::LapCompletion => {
                "Lap completion rate per bin of exploration iterations (Wilson 95 % CI)"
            }
            TrialRate::SideslipViolation => "Trials that exceeded |β| > 0.3 rad (rate, Wilson 95 % CI)",
        }
    }

    pub(crate) fn y_desc(self) -> &'static str {
        match self {
            TrialRate::LapCompletion => "fraction of trials with a completed lap",
            TrialRate::SideslipViolation => "fraction of trials",
        }
    }

    pub(crate) fn hit(self, t: &Trial) -> bool {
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

/// Fig. direct_inference (d): the largest |β| of every trial against its model's exploration
/// iteration, per method (side by side within an iteration), with the Stable term's 0.3 rad.
pub fn max_sideslip(path: &Path, trials: &[(Exploration, Vec<Trial>)], iterations: usize) -> Result<()> {
    svg_figure(path, (900, 450), |root| {
        let top = trials
            .iter()
            .flat_map(|(_, ts)| ts.iter().map(|t| t.max_abs_sideslip))
            .fold(0.3f64, f64::max);
        let ymax = 1.1 * top;
        let n = trials.len().max(1) as f64;
        let mut keys: Vec<(String, Key)> = trials
            .iter()
            .map(|(m, _)| (m.name().to_string(), Key::Dot(color(*m).to_rgba())))
            .collect();
        keys.push(("0.3 rad".into(), Key::Dashed(BLACK.to_rgba())));
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
            .caption(
                "Largest |β| of each deployment trial (Stable's limit 0.3 rad dashed)",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..(iterations as f64 + 1.0), 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("exploration iteration of the deployed model")
            .y_desc("max |β| over the trial [rad]")
            .draw()
            .map_err(err)?;
        // The 0.3 rad limit, dashed: 20 dashes across.
        let span = iterations as f64 + 1.0;
        let dashes = (0..20).map(|i| {
            let x = i as f64 * span / 20.0;
            PathElement::new(
                vec![(x, 0.3), (x + 0.5 * span / 20.0, 0.3)],
                BLACK.stroke_width(1),
            )
        });
        chart.draw_series(dashes).map_err(err)?;
        for (mi, (m, ts)) in trials.iter().enumerate() {
            let c = color(*m);
            let dx = 0.6 * (mi as f64 / n - 0.5);
            chart
                .draw_series(
                    ts.iter()
                        .map(|t| Circle::new((t.iteration as f64 + dx, t.max_abs_sideslip), 3, c.filled())),
                )
                .map_err(err)?;
        }
        Ok(())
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
    svg_figure(path, (900, 450), |root| {
        let ymax = trials
            .iter()
            .flat_map(|(_, ts)| ts.iter().map(|t| t.speed_cost + t.speed_cost_ci95))
            .fold(1.0, f64::max)
            * 1.1;
        let keys: Vec<(String, Key)> = trials.iter().map(|(m, _)| Key::method(*m)).collect();
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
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
                .map_err(err)?;
        }
        Ok(())
    })
}

/// Fig. direct_inference (a): the track and the showcase laps coloured by speed; with
/// `reference`, that run's first lap dashed in black over them (Q4's oracle).
pub fn showcase(path: &Path, world: &World, run: &Run, laps: usize, reference: Option<&Run>) -> Result<()> {
    svg_figure(path, (930, 700), |root| {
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
        let speeds: Vec<f64> = run.samples.iter().map(|s| s.speed()).collect();
        let vmax = speeds.iter().copied().fold(1.0, f64::max);
        // Blue (slow) to red (fast).
        let hue = |v: f64| HSLColor(0.66 * (1.0 - v / vmax), 0.9, 0.45);
        let mut keys: Vec<(String, Key)> = [0.0, 0.5, 1.0]
            .map(|f| {
                (
                    format!("{:.1} m/s", f * vmax),
                    Key::Line(hue(f * vmax).to_rgba(), 3),
                )
            })
            .into();
        if reference.is_some() {
            keys.push(("oracle, 1st lap".into(), Key::Dashed(BLACK.to_rgba())));
        }
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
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
        for (w, pair) in run.samples.windows(2).enumerate() {
            let c = hue(speeds[w]);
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
        if let Some(r) = reference {
            // Its first lap: the samples up to its first lap time (all of them without a lap).
            let end = r.laps.first().copied().unwrap_or(f64::INFINITY);
            let pts: Vec<(f64, f64)> = r
                .samples
                .iter()
                .take_while(|s| s.t <= end)
                .map(|s| (s.p[0] as f64, s.p[1] as f64))
                .collect();
            chart
                .draw_series(DashedLineSeries::new(pts, 6, 4, BLACK.stroke_width(1)))
                .map_err(err)?;
        }
        Ok(())
    })
}
