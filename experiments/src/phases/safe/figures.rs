//! Fig. safe: the trials' paths on the off-road course coloured by rotational impact, and 𝔘
//! along the course.

use crate::render::plot::{err, legend, svg_figure};
use anyhow::Result;
use plotters::prelude::*;
use std::path::Path;
use vehicle_sim::World;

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
