//! Fig. volume and Fig. coverage.

use crate::analysis::hull::convex_hull;
use crate::drive::{Run, Sample};
use crate::phases::explore::Progress;
use crate::phases::explore::report::AT_SPEED;
use crate::render::plot::{
    Band, Key, banded_line, bands, color, err, last_iteration, svg_figure, with_legend,
};
use anyhow::Result;
use mppi::strategy::Exploration;
use plotters::prelude::*;
use std::path::Path;

/// Points drawn per panel of Fig. coverage at most (the β–r area in REPORT.md uses every
/// point).
pub(crate) const COVERAGE_POINTS: usize = 1500;

/// Fig. volume: hull volume against iteration, one line per method (log scale): the mean over
/// the seeds given, with a band from the smallest to the largest seed's volume.
pub fn hull_volume(path: &Path, runs: &[(Exploration, Vec<&Progress>)]) -> Result<()> {
    svg_figure(path, (900, 500), |root| {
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
        let keys: Vec<(String, Key)> = lines.iter().map(|(m, _)| Key::method(*m)).collect();
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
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
        Ok(())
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
                // The hull outlines the REPORT's areas measure: every sample (thin), the samples
                // at speed (thick, the β–r claim's).
                for (fast, width) in [(false, 1), (true, 3)] {
                    let ring = hull_ring(runs.iter().take(it).flat_map(|r| r.samples.iter()), fast);
                    let ring: Vec<(f64, f64)> = ring
                        .into_iter()
                        .map(|(b, r)| (b.clamp(-bmax, bmax), r.clamp(-rmax, rmax)))
                        .collect();
                    if ring.len() > 2 {
                        chart
                            .draw_series(std::iter::once(PathElement::new(
                                ring,
                                BLACK.mix(0.8).stroke_width(width),
                            )))
                            .map_err(err)?;
                    }
                }
            }
        }
        Ok(())
    })
}

/// The 2-D convex hull of (β, r) of `samples` (only those at |v| ≥ [`AT_SPEED`] when `fast`),
/// as a closed ring in order round its centroid.
fn hull_ring<'a>(samples: impl Iterator<Item = &'a Sample>, fast: bool) -> Vec<(f64, f64)> {
    let pts: Vec<f64> = samples
        .filter(|x| !fast || (x.truth[0] as f64).hypot(x.truth[1] as f64) >= AT_SPEED)
        .flat_map(|x| [x.sideslip(), x.truth[2] as f64])
        .collect();
    let hull = convex_hull(&pts, 2);
    let mut ring: Vec<(f64, f64)> = hull
        .vertices
        .iter()
        .map(|&i| (pts[2 * i], pts[2 * i + 1]))
        .collect();
    if ring.is_empty() {
        return ring;
    }
    let n = ring.len() as f64;
    let (cx, cy) = ring
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    ring.sort_by(|p, q| (p.1 - cy).atan2(p.0 - cx).total_cmp(&(q.1 - cy).atan2(q.0 - cx)));
    ring.push(ring[0]);
    ring
}
