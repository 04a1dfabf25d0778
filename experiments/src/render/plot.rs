//! The plotting kit every phase's figures share: the methods' colours, atomic SVG writes,
//! legends, and lines with 95 % bands over seeds.

use crate::store::write_bytes;
use anyhow::{Context, Result};
use mppi::strategy::Exploration;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// The colour of a method in every figure.
pub fn color(m: Exploration) -> RGBColor {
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
pub fn svg_figure(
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

pub fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing a figure: {e}")
}

/// The legend box of the labelled series.
pub fn legend<'a, CT: plotters::coord::CoordTranslate>(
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
pub type Band = (usize, f64, f64, f64);

/// Per iteration (1-based), the mean, min and max over the series (one per seed) that reached
/// it, of the values `keep` accepts.
pub fn bands(series: &[Vec<f64>], keep: impl Fn(f64) -> bool) -> Vec<Band> {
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
pub fn last_iteration(lines: &[(Exploration, Vec<Band>)]) -> usize {
    lines
        .iter()
        .flat_map(|(_, l)| l.iter().map(|p| p.0))
        .max()
        .unwrap_or(1)
}

/// A method's mean line, labelled, over its min–max band (drawn when `band` and there are two
/// points).
pub fn banded_line<'a, Y>(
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
