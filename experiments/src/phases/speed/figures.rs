//! The speed along the lap with each rollout model, chosen settings against before.

use crate::render::plot::{Key, err, svg_figure, with_legend};
use anyhow::Result;
use plotters::prelude::*;
use std::path::Path;

/// `figures/deploy_speed.svg`: speed along the lap for each model of the deployment-at-speed
/// study (its first lap), with the chosen settings (solid) and the settings before the fix
/// (dashed); the target speed drawn, the sharp curves shaded.
pub fn deploy_speed(path: &Path, study: &crate::phases::speed::Study, target: f64) -> Result<()> {
    use crate::config::ModelKind;
    use crate::phases::speed::{BEFORE, CHOSEN};
    svg_figure(path, (1250, 480), |root| {
        let vmax = study
            .models
            .iter()
            .flat_map(|t| t.trace.iter().map(|p| p[1] as f64))
            .fold(target, f64::max)
            * 1.1;
        let colour = |k: ModelKind| match k {
            ModelKind::Bicycle => RGBColor(44, 160, 44),
            ModelKind::Pooled => RGBColor(31, 119, 180),
            ModelKind::Scripted => RGBColor(214, 39, 40),
        };
        // Every model's first lap, with the settings before the fix (dashed) and chosen.
        let traces: Vec<_> = ModelKind::ALL
            .into_iter()
            .flat_map(|kind| [BEFORE.name, CHOSEN].map(|variant| (kind, variant)))
            .filter_map(|(kind, variant)| {
                study
                    .models
                    .iter()
                    .find(|t| t.model == kind && t.variant == variant && t.index == 0)
                    .map(|t| (kind, variant, t))
            })
            .collect();
        let mut keys = vec![
            (
                "sharp curves".to_string(),
                Key::Bar(RGBColor(200, 200, 200).to_rgba()),
            ),
            (format!("target {target:.1} m/s"), Key::Line(BLACK.to_rgba(), 1)),
        ];
        keys.extend(traces.iter().map(|(kind, variant, _)| {
            let c = colour(*kind);
            let key = if *variant == CHOSEN {
                Key::Line(c.to_rgba(), 2)
            } else {
                Key::Dashed(c.mix(0.6))
            };
            (format!("{} — {variant}", kind.label()), key)
        }));
        let plot = with_legend(root, &keys, 60)?;
        let mut chart = ChartBuilder::on(&plot)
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
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, target), (study.lap_length, target)],
                BLACK.stroke_width(1),
            ))
            .map_err(err)?;
        for (kind, variant, t) in traces {
            let c = colour(kind);
            let pts: Vec<(f64, f64)> = t
                .trace
                .iter()
                .map(|p| (p[0] as f64, p[1] as f64))
                .filter(|p| p.0 >= 0.0 && p.0 <= study.lap_length)
                .collect();
            if variant == CHOSEN {
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                    .map_err(err)?;
            } else {
                chart
                    .draw_series(DashedLineSeries::new(pts, 6, 4, c.mix(0.6).stroke_width(1)))
                    .map_err(err)?;
            }
        }
        Ok(())
    })
}
