//! The yardstick's figure: every saved model's one-step and 10-step RMSE per iteration.

use crate::render::plot::{Band, Key, banded_line, bands, err, last_iteration, svg_figure, with_legend};
use anyhow::Result;
use mppi::strategy::Exploration;
use plotters::prelude::*;
use std::path::Path;

/// The yardstick: one-step and 10-step prediction RMSE on the held-out driving set against
/// iteration, one line per method (mean over seeds, band min–max), two panels.
pub fn yardstick(
    path: &Path,
    cells: &[crate::phases::yardstick::CellScores],
    methods: &[Exploration],
) -> Result<()> {
    use crate::phases::yardstick::{HORIZON, Score, total};
    svg_figure(path, (1200, 460), |root| {
        let keys: Vec<(String, Key)> = methods.iter().map(|&m| Key::method(m)).collect();
        let panels = with_legend(root, &keys, 60)?.split_evenly((1, 2));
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
        }
        Ok(())
    })
}
