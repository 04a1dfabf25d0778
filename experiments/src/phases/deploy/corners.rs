//! The race track's corners and how a lap takes them (the paper's "at the sharpest corners #3,
//! #7 and #8 … the vehicle should gently slow down before entering the corners and drift
//! continuously").
//!
//! Numbering: every curve of the centreline ([`curves`]) in driving order from the start line,
//! #1 first, as the paper numbers the eight curves of its track (three moderate, five sharp). Our
//! layout is our design (`vehicle_sim::world::TrackConfig::race`), so our #3, #7, #8 are not
//! the paper's: the three sharpest are the three of largest curvature of this track.

use crate::drive::Run;
use crate::phases::deploy::distance_along;
use serde::{Deserialize, Serialize};
use vehicle_sim::World;
use vehicle_sim::world::curves;

/// Length after a corner's end, at full scale, over which leaving the track still counts as
/// leaving it at that corner (its exit) [m].
pub const EXIT_LENGTH: f64 = 20.0;

/// A |β| at or above which a corner is taken drifting [rad] (the paper's "β around 0.2 rad, and
/// even around 0.3 rad" is the drifting it means; 0.1 is half its smaller value).
pub const DRIFT_SIDESLIP: f64 = 0.1;

/// One corner of the track.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Corner {
    /// Its number, #1 first in driving order.
    pub number: usize,
    /// Arc length where it starts and ends [m] (the end may pass the lap length).
    pub span: [f64; 2],
    /// Its tightest radius [m].
    pub radius: f64,
    /// Sharp (radius below 25 m at full scale).
    pub sharp: bool,
    /// One of the three of largest curvature.
    pub sharpest: bool,
}

/// The corners of the track of `world` (lengths scaled by `scale`).
pub fn corners(world: &World, scale: f64) -> Vec<Corner> {
    let line = world.centreline.as_ref().expect("a track");
    let cs = curves(line, scale);
    let mut order: Vec<usize> = (0..cs.len()).collect();
    order.sort_by(|&a, &b| cs[b].max_curvature.total_cmp(&cs[a].max_curvature));
    cs.iter()
        .enumerate()
        .map(|(i, c)| Corner {
            number: i + 1,
            span: [c.start, c.end],
            radius: 1.0 / c.max_curvature,
            sharp: c.sharp,
            sharpest: order.iter().take(3).any(|&j| j == i),
        })
        .collect()
}

/// How one lap attempt took one corner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CornerPass {
    /// The corner's number.
    pub corner: usize,
    /// Speed where the corner starts [m/s].
    pub entry_speed: f64,
    /// Lowest speed inside it [m/s].
    pub min_speed: f64,
    /// Largest |β| inside it [rad].
    pub max_abs_sideslip: f64,
    /// The attempt left the track inside the corner or within [`EXIT_LENGTH`] (scaled) after it.
    pub left_track: bool,
}

/// The corners of `corners` that the first lap of `run` reached, in driving order.
pub fn passes(world: &World, corners: &[Corner], scale: f64, run: &Run) -> Vec<CornerPass> {
    let line = world.centreline.as_ref().expect("a track");
    let Some(first) = run.samples.first() else {
        return Vec::new();
    };
    let (s0, _) = line.project(first.p[0] as f64, first.p[1] as f64);
    let samples: Vec<_> = run.samples.iter().chain(std::iter::once(&run.last)).collect();
    // Arc length of every sample, first lap only.
    let at: Vec<f64> = distance_along(world, samples.iter().copied())
        .into_iter()
        .map(|d| s0 + d)
        .collect();
    let end = at.last().copied().unwrap_or(s0);
    let off = matches!(run.ending.event(), Some(vehicle_sim::Event::OutOfBounds));
    let lap_end = s0 + line.length;
    let mut out = Vec::new();
    for c in corners {
        // The corner's span on this lap: shifted by a lap when it lies before the start.
        let shift = if c.span[1] < s0 { line.length } else { 0.0 };
        let (a, b) = (c.span[0] + shift, c.span[1] + shift);
        if a > lap_end {
            continue;
        }
        let inside: Vec<usize> = (0..samples.len()).filter(|&i| at[i] >= a && at[i] <= b).collect();
        let Some(&entry) = inside.first() else {
            continue;
        };
        out.push(CornerPass {
            corner: c.number,
            entry_speed: samples[entry].speed(),
            min_speed: inside
                .iter()
                .map(|&i| samples[i].speed())
                .fold(f64::INFINITY, f64::min),
            max_abs_sideslip: inside
                .iter()
                .map(|&i| samples[i].sideslip().abs())
                .fold(0.0, f64::max),
            left_track: off && end >= a && end <= b + EXIT_LENGTH * scale,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::{Ending, Sample};
    use std::sync::Arc;
    use vehicle_sim::world::TrackConfig;

    /// A run along the centreline at `speed`, with sideslip `beta` inside the corners, ending
    /// off the track at arc length `stop`.
    fn along_line(world: &World, cs: &[Corner], speed: f32, beta: f32, stop: f64) -> Run {
        let line = world.centreline.as_ref().unwrap();
        let mut samples = Vec::new();
        let mut s = 0.0;
        let mut t = 0.0;
        while s < stop {
            let (x, y, _) = line.pose_at(s);
            let inside = cs.iter().any(|c| s >= c.span[0] && s <= c.span[1]);
            let b = if inside { beta } else { 0.0 };
            samples.push(Sample {
                t,
                truth: [speed * b.cos(), -speed * b.sin(), 0.0],
                p: [x as f32, y as f32],
                ..Sample::default()
            });
            s += speed as f64 * 0.1;
            t += 0.1;
        }
        let last = *samples.last().unwrap();
        Run {
            samples,
            last,
            laps: Vec::new(),
            lap_steps: Vec::new(),
            ending: Ending::Event(vehicle_sim::Event::OutOfBounds),
        }
    }

    #[test]
    fn corners_are_numbered_in_driving_order_and_a_lap_is_measured_in_each() {
        let world = Arc::new(TrackConfig::race(0).build().unwrap());
        let cs = corners(&world, 1.0);
        assert_eq!(cs.len(), 8);
        assert_eq!(cs.iter().filter(|c| c.sharp).count(), 5);
        assert_eq!(cs.iter().filter(|c| c.sharpest).count(), 3);
        assert!(cs.windows(2).all(|w| w[0].span[0] < w[1].span[0]));
        // The three sharpest have the three smallest radii.
        let mut radii: Vec<f64> = cs.iter().map(|c| c.radius).collect();
        radii.sort_by(f64::total_cmp);
        for c in cs.iter().filter(|c| c.sharpest) {
            assert!(c.radius <= radii[2] + 1e-9);
        }
        // Off the track inside corner #5: #1–#5 measured, #5 is where it left.
        let stop = 0.5 * (cs[4].span[0] + cs[4].span[1]);
        let run = along_line(&world, &cs, 10.0, 0.15, stop);
        let p = passes(&world, &cs, 1.0, &run);
        assert_eq!(p.iter().map(|p| p.corner).collect::<Vec<_>>(), [1, 2, 3, 4, 5]);
        for x in &p {
            assert!((x.entry_speed - 10.0).abs() < 1e-4 && (x.min_speed - 10.0).abs() < 1e-4);
            assert!((x.max_abs_sideslip - 0.15).abs() < 1e-4, "{x:?}");
            assert_eq!(x.left_track, x.corner == 5, "{x:?}");
        }
    }
}
