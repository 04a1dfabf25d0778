//! The plotting kit every phase's figures share: the methods' colours, atomic SVG writes,
//! legends, and lines with 95 % bands over seeds.

use crate::store::write_bytes;
use anyhow::{Context, Result};
use mppi::strategy::Exploration;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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

/// How a legend entry's key is drawn.
#[derive(Clone, Copy, Debug)]
pub enum Key {
    /// A line of this colour and width.
    Line(RGBAColor, u32),
    /// A dashed line.
    Dashed(RGBAColor),
    /// A filled box (bars, bands).
    Bar(RGBAColor),
    /// A filled dot (scatter points).
    Dot(RGBAColor),
}

impl Key {
    /// A method's line in the banded-line figures.
    pub fn method(m: Exploration) -> (String, Key) {
        (m.name().to_string(), Key::Line(color(m).to_rgba(), 2))
    }
}

/// Width of the legend strip for `entries` [px]: the longest label at the legend's font.
fn legend_width(entries: &[(String, Key)]) -> u32 {
    let longest = entries.iter().map(|(l, _)| l.chars().count()).max().unwrap_or(0);
    36 + 7 * longest as u32
}

/// Splits `root` into the plot (left) and a legend strip (right) wide enough for `entries`,
/// draws the entries down the strip from `top` pixels, and returns the plot's area: the legend
/// lies outside every plot area, so it never covers data.
///
/// # Errors
/// A failed draw.
pub fn with_legend<'a>(
    root: &DrawingArea<SVGBackend<'a>, Shift>,
    entries: &[(String, Key)],
    top: i32,
) -> Result<DrawingArea<SVGBackend<'a>, Shift>> {
    let (w, _) = root.dim_in_pixel();
    let strip = legend_width(entries).min(w / 2);
    let (plot, legend) = root.split_horizontally(w - strip);
    let font = TextStyle::from(("sans-serif", 14).into_font());
    for (k, (label, key)) in entries.iter().enumerate() {
        let y = top + 20 * k as i32;
        let (x0, x1) = (8, 28);
        match *key {
            Key::Line(c, width) => {
                legend.draw(&PathElement::new(vec![(x0, y), (x1, y)], c.stroke_width(width)))
            }
            Key::Dashed(c) => legend
                .draw(&PathElement::new(vec![(x0, y), (x0 + 7, y)], c.stroke_width(2)))
                .and_then(|_| legend.draw(&PathElement::new(vec![(x0 + 13, y), (x1, y)], c.stroke_width(2)))),
            Key::Bar(c) => legend.draw(&Rectangle::new([(x0, y - 5), (x1, y + 5)], c.filled())),
            Key::Dot(c) => legend.draw(&Circle::new(((x0 + x1) / 2, y), 4, c.filled())),
        }
        .map_err(err)?;
        legend
            .draw(&Text::new(
                label.clone(),
                (x1 + 6, y),
                font.clone().pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(err)?;
    }
    Ok(plot)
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

/// A method's mean line over its min–max band (drawn when `band` and there are two points);
/// its legend entry is [`Key::method`].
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
        .map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every legend element (keys and labels) is drawn right of the plot's area, which is the
    /// only area the figures draw data in.
    #[test]
    fn the_legend_lies_right_of_the_plot_area() {
        let entries: Vec<(String, Key)> = [
            Key::method(Exploration::Ours),
            (
                "a longer label than any method's".into(),
                Key::Dashed(BLACK.to_rgba()),
            ),
            ("bars".into(), Key::Bar(RED.to_rgba())),
            ("points".into(), Key::Dot(BLUE.to_rgba())),
        ]
        .into();
        let mut svg = String::new();
        let plot_width;
        {
            let root = SVGBackend::with_string(&mut svg, (800, 400)).into_drawing_area();
            let plot = with_legend(&root, &entries, 60).unwrap();
            plot_width = plot.dim_in_pixel().0 as f64;
            assert!(
                plot_width >= 400.0,
                "the plot keeps most of the figure: {plot_width}"
            );
            root.present().unwrap();
        }
        // Every x coordinate the SVG holds (x=, cx=, points=) lies in the legend strip.
        let mut xs = Vec::new();
        for part in svg.split(['<', '>']) {
            for attr in [" x=\"", " cx=\""] {
                for (k, _) in part.match_indices(attr) {
                    let rest = &part[k + attr.len()..];
                    let v = &rest[..rest.find('"').unwrap()];
                    xs.push(v.parse::<f64>().unwrap_or_else(|_| panic!("{v:?} in {part}")));
                }
            }
            if let Some(k) = part.find("points=\"") {
                let rest = &part[k + 8..];
                for pair in rest[..rest.find('"').unwrap()].split_whitespace() {
                    xs.push(pair.split(',').next().unwrap().parse().unwrap());
                }
            }
        }
        assert!(xs.len() >= 2 * entries.len(), "{svg}");
        assert!(xs.iter().all(|&x| x >= plot_width), "{xs:?} vs {plot_width}");
    }
}
