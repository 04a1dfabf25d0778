//! Fig. safe: the trials' paths along the off-road route coloured by rotational impact, and 𝔘
//! along the route against the thresholds.

use super::SafeTrial;
use crate::config::ExperimentConfig;
use crate::render::plot::{Key, err, svg_figure, with_legend};
use anyhow::Result;
use mppi::strategy::Deployment;
use plotters::prelude::*;
use std::path::Path;
use vehicle_sim::World;
use vehicle_sim::obstacles::ObstacleKind;

/// The 3-s windowed maximum of each trial's rotational impact (centred window).
fn windowed_impact(cfg: &ExperimentConfig, t: &SafeTrial) -> Vec<f64> {
    let window = (3.0 / cfg.controller.table.dt as f64).round().max(1.0) as usize;
    let v: Vec<f64> = t.path.iter().map(|p| p.impact as f64).collect();
    (0..v.len())
        .map(|i| {
            v[i.saturating_sub(window / 2)..(i + window / 2 + 1).min(v.len())]
                .iter()
                .copied()
                .fold(0.0, f64::max)
        })
        .collect()
}

fn ring(x: f64, y: f64, rx: f64, ry: f64, n: usize) -> Vec<(f64, f64)> {
    (0..=n)
        .map(|k| {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            (x + rx * a.cos(), y + ry * a.sin())
        })
        .collect()
}

/// Fig. safe: one panel per method — the route's edges, the scenarios' numbers, the bumps and
/// ridges (ellipses at their full extent, shaded by height, darker is higher), the rough
/// patches (hatched), the obstacles (trees dark green, bushes light green, pillars brown), and
/// the method's trials coloured by the rotational impact p² + q² (the maximum over a 3 s
/// window, normalized by the maximum of all trials; light yellow 0 … dark purple 1).
pub fn safe_paths(
    path: &Path,
    cfg: &ExperimentConfig,
    world: &World,
    trials: &[(Deployment, Vec<SafeTrial>)],
) -> Result<()> {
    let c = &cfg.safe.course;
    let len = c.length();
    let half = 0.5 * c.width * c.scale;
    let (y0, y1) = (
        -half - 3.0 * c.scale,
        c.bend_shift * c.scale + half + 3.0 * c.scale,
    );
    let relief = c.relief();
    let hmax = relief
        .iter()
        .filter(|r| r.bump.is_some())
        .map(|r| r.height)
        .fold(1e-9, f64::max);
    let windowed: Vec<Vec<Vec<f64>>> = trials
        .iter()
        .map(|(_, ts)| ts.iter().map(|t| windowed_impact(cfg, t)).collect())
        .collect();
    let top = windowed.iter().flatten().flatten().copied().fold(1e-12, f64::max);
    let panel_h = ((860.0 * (y1 - y0) / len).round() as u32).clamp(120, 400) + 55;
    let route = world.centreline.clone().expect("the course has a route");
    svg_figure(path, (1000, panel_h * trials.len().max(1) as u32 + 60), |root| {
        root.draw(&Text::new(
            format!(
                "path colour: roll² + pitch² rate, 3 s max, / {top:.3} rad²/s² (light 0 … dark 1); grey ellipses: bumps and ridges (darker is higher, up to {hmax:.1} m); hatched: rough patches"
            ),
            (15, 10),
            ("sans-serif", 13),
        ))
        .map_err(err)?;
        root.draw(&Text::new(
            "green: trees and bushes, brown: pillars; thin black lines: the route's edges",
            (15, 30),
            ("sans-serif", 13),
        ))
        .map_err(err)?;
        let (_, body) = root.split_vertically(60);
        for (panel, ((m, ts), impacts)) in body
            .split_evenly((trials.len().max(1), 1))
            .iter()
            .zip(trials.iter().zip(&windowed))
        {
            let done = ts.iter().filter(|t| t.completed).count();
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{}: {done}/{} trials reached the goal", m.name(), ts.len()),
                    ("sans-serif", 15),
                )
                .margin(6)
                .x_label_area_size(22)
                .y_label_area_size(36)
                .build_cartesian_2d(0.0..len, y0..y1)
                .map_err(err)?;
            chart.configure_mesh().disable_mesh().draw().map_err(err)?;
            for side in [-1.0, 1.0] {
                let edge: Vec<(f64, f64)> = route
                    .points
                    .iter()
                    .zip(&route.s)
                    .step_by(4)
                    .map(|(&(x, y), &at)| (x, y + side * world.region.half_width_at(at).unwrap_or(half)))
                    .collect();
                chart
                    .draw_series(std::iter::once(PathElement::new(edge, BLACK.stroke_width(1))))
                    .map_err(err)?;
            }
            for r in &relief {
                if let Some(b) = &r.bump {
                    let g = (225.0 - 150.0 * (b.height / hmax)) as u8;
                    // A ridge's ellipse reaches far beyond the route: drawn to its edges.
                    let (ry, clip) = (b.radius.min(half), b.radius > half);
                    let mut pts = ring(b.x, b.y, b.radius * b.stretch, ry, 40);
                    if clip {
                        pts = vec![
                            (b.x - b.radius * b.stretch, b.y - half),
                            (b.x + b.radius * b.stretch, b.y - half),
                            (b.x + b.radius * b.stretch, b.y + half),
                            (b.x - b.radius * b.stretch, b.y + half),
                        ];
                    }
                    chart
                        .draw_series(std::iter::once(Polygon::new(pts, RGBColor(g, g, g).filled())))
                        .map_err(err)?;
                }
                if let Some([cx, cy, hx, hy]) = r.rectangle {
                    let mut x = cx - hx;
                    while x < cx + hx {
                        let x2 = (x + 2.0 * hy).min(cx + hx);
                        let y2 = cy - hy + (x2 - x);
                        chart
                            .draw_series(std::iter::once(PathElement::new(
                                vec![(x, cy - hy), (x2, y2)],
                                RGBColor(150, 110, 60).stroke_width(1),
                            )))
                            .map_err(err)?;
                        x += 0.8 * c.scale;
                    }
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(cx - hx, cy - hy), (cx + hx, cy + hy)],
                            RGBColor(150, 110, 60).stroke_width(1),
                        )))
                        .map_err(err)?;
                }
            }
            for o in &world.obstacles.cylinders {
                if o.y < y0 || o.y > y1 {
                    continue;
                }
                let col = match o.kind {
                    ObstacleKind::Tree => RGBColor(34, 110, 34),
                    ObstacleKind::Bush => RGBColor(120, 180, 80),
                    ObstacleKind::Pillar => RGBColor(140, 90, 40),
                };
                let r = o.radius.max(0.25 * c.scale);
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        ring(o.x, o.y, r, r, 16),
                        col.filled(),
                    )))
                    .map_err(err)?;
            }
            for (i, sc) in c.scenarios.iter().enumerate() {
                let (x, y) = c.stretch_start(i);
                let label = sc.name.split_whitespace().next().unwrap_or("").to_string();
                chart
                    .draw_series(std::iter::once(Text::new(
                        label,
                        (x + 0.5 * c.stretch * c.scale, y + half + 0.3 * c.scale),
                        ("sans-serif", 13).into_font().color(&BLACK),
                    )))
                    .map_err(err)?;
            }
            for (t, imp) in ts.iter().zip(impacts) {
                for (w, pair) in t.path.windows(2).enumerate() {
                    let v = (imp[w] / top).clamp(0.0, 1.0);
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

/// 𝔘 of the executed action against the arc length along the route, per method (the mean over
/// the method's trials in 2 m bins), with the thresholds ξ as dashed lines and the scenarios'
/// stretches marked.
pub fn safe_uncertainty(
    path: &Path,
    cfg: &ExperimentConfig,
    trials: &[(Deployment, Vec<SafeTrial>)],
) -> Result<()> {
    let bin = 2.0 * cfg.safe.course.scale;
    let series: Vec<(String, Vec<(f64, f64)>)> = trials
        .iter()
        .map(|(m, ts)| {
            let mut sums: Vec<(f64, usize)> = Vec::new();
            for p in ts.iter().flat_map(|t| &t.path) {
                let i = (p.s as f64 / bin).max(0.0) as usize;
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
    let c = &cfg.safe.course;
    let xmax = c.length();
    let xis = super::thresholds(cfg);
    let ymax = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .chain(xis.iter().map(|&x| x as f64))
        .fold(1e-6, f64::max)
        * 1.25;
    let colours = [
        RGBColor(214, 39, 40),
        RGBColor(255, 127, 14),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
    ];
    svg_figure(path, (1120, 460), |root| {
        let keys: Vec<(String, Key)> = series
            .iter()
            .enumerate()
            .map(|(k, (name, _))| (name.clone(), Key::Line(colours[k % colours.len()].to_rgba(), 2)))
            .collect();
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
            .caption("𝔘 of the executed action along the route", ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..xmax, 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("arc length along the route [m]")
            .y_desc("𝔘 (uncertainty sampling, Δx̃ space)")
            .draw()
            .map_err(err)?;
        for (sc, (s0, s1)) in c.scenarios.iter().zip(c.stretch_arcs()) {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(s0, 0.0), (s1, ymax)],
                    RGBColor(235, 235, 235).filled(),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    sc.name.clone(),
                    (s0 + 0.5 * c.scale, ymax * 0.97),
                    ("sans-serif", 12),
                )))
                .map_err(err)?;
        }
        for &xi32 in &xis {
            let xi = xi32 as f64;
            let dashes: Vec<_> = (0..(xmax / (2.0 * c.scale)) as usize)
                .step_by(2)
                .map(|k| {
                    let a = k as f64 * 2.0 * c.scale;
                    PathElement::new(
                        vec![(a, xi), ((a + 2.0 * c.scale).min(xmax), xi)],
                        BLACK.stroke_width(1),
                    )
                })
                .collect();
            chart.draw_series(dashes).map_err(err)?;
            chart
                // Past the goal, where no path runs.
                .draw_series(std::iter::once(Text::new(
                    format!("ξ = {xi32}"),
                    (xmax * 0.9, xi + ymax * 0.035),
                    ("sans-serif", 12),
                )))
                .map_err(err)?;
        }
        for (k, (_, pts)) in series.iter().enumerate() {
            let col = colours[k % colours.len()];
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                .map_err(err)?;
        }
        Ok(())
    })
}
