//! Fig. history: the RMSE per history length H beside the paper's.

use crate::render::plot::{Key, err, svg_figure, with_legend};
use anyhow::Result;
use plotters::prelude::*;
use std::path::Path;

/// Appendix, Table history as a plot: the total next-state RMSE against the history length H,
/// ours (against the observed and against the true next state) beside the paper's.
pub fn history(path: &Path, observed: &[(usize, f64)], truth: &[(usize, f64)], paper: &[f64]) -> Result<()> {
    svg_figure(path, (960, 420), |root| {
        let ours = observed.iter().chain(truth);
        let hmax = ours.clone().map(|p| p.0).chain([paper.len()]).max().unwrap_or(1) as f64;
        let ymax = ours.map(|p| p.1).chain(paper.iter().copied()).fold(0.0, f64::max) * 1.15;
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
        let keys: Vec<(String, Key)> = series
            .iter()
            .map(|(name, c, _)| (name.to_string(), Key::Line(c.to_rgba(), 2)))
            .collect();
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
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
        for (_, c, points) in series {
            chart
                .draw_series(LineSeries::new(points.clone(), c.stroke_width(2)))
                .map_err(err)?;
            chart
                .draw_series(points.into_iter().map(|p| Circle::new(p, 4, c.filled())))
                .map_err(err)?;
        }
        Ok(())
    })
}
