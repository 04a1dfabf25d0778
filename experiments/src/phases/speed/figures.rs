//! The speed along the lap with each rollout model, chosen settings against before.

use crate::render::plot::{err, svg_figure};
use anyhow::Result;
use plotters::prelude::*;
use std::path::Path;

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
