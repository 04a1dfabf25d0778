//! Closed tracks built from straights and circular arcs: the race track of Q2 (three moderate
//! and five sharp curves, counter-clockwise) and the appendix track (1016 m, two moderate and
//! four sharp curves). The paper does not publish their geometry; these layouts are our design,
//! seeded (radii and straights jittered), every size a config value.
//!
//! Construction: the curve sequence fixes the heading of every straight; all straights but two
//! get their (jittered) design length, and the remaining two are solved so the loop closes
//! exactly. Layouts whose solved straights are too short, or whose track would overlap itself,
//! are rejected and re-drawn from the seeded stream.

use super::{Centreline, OccupancyMap, Pose2, Region, World};
use crate::SimError;
use crate::obstacles::Obstacles;
use crate::terrain::Terrain;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which design.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrackLayout {
    /// Q2's race track: 3 moderate + 5 sharp curves.
    Race,
    /// The appendix track: 2 moderate + 4 sharp curves, scaled to `target_length`.
    Appendix,
}

/// Track generation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackConfig {
    /// Layout.
    pub layout: TrackLayout,
    /// Track width [m]. Default 8.
    pub width: f64,
    /// Road friction. Paper: 0.7.
    pub mu: f64,
    /// Scale of every length (1 for the Defender, 0.2 for the 1:5 robot; `quick` shrinks it).
    pub scale: f64,
    /// If set, the whole layout is scaled to this lap length [m] (the appendix's 1016 m).
    pub target_length: Option<f64>,
    /// Relative jitter of radii and straights. Default 0.1.
    pub jitter: f64,
    /// Cell of the map M [m].
    pub map_cell: f64,
    /// Margin inside the track edge where M = 1 [m]: the centre of gravity is kept this far
    /// from the edge. Default 1.5 m, the lateral half-extent of the Defender's footprint
    /// (4.64 m × 1.79 m) at 0.27 rad of heading off the track, hw·cos θ + hl·sin θ: with half
    /// its width (0.9 m) a vehicle that the cost lets drive along the band's edge puts a corner
    /// over the track's edge at any heading error.
    pub margin: f64,
    /// Width of a band inside the margin over which M rises linearly from 0 to 1 [m] (0: M is
    /// binary, 0 on the drivable band and 1 beyond it).
    #[serde(default)]
    pub ramp: f64,
    /// Seed of the jitter.
    pub seed: u64,
}

impl TrackConfig {
    /// The race track of Q2 at full scale.
    pub fn race(seed: u64) -> Self {
        TrackConfig {
            layout: TrackLayout::Race,
            width: 8.0,
            mu: 0.7,
            scale: 1.0,
            target_length: None,
            jitter: 0.1,
            map_cell: 0.25,
            margin: 1.5,
            ramp: 0.0,
            seed,
        }
    }

    /// The appendix track (1016 m).
    pub fn appendix(seed: u64) -> Self {
        TrackConfig {
            layout: TrackLayout::Appendix,
            target_length: Some(1016.0),
            ..Self::race(seed)
        }
    }

    /// This track with every length multiplied by `factor` (e.g. 0.2 for the 1:5 robot).
    pub fn scaled(&self, factor: f64) -> Self {
        let mut c = self.clone();
        let lengths = [
            &mut c.scale,
            &mut c.width,
            &mut c.map_cell,
            &mut c.margin,
            &mut c.ramp,
        ];
        for length in lengths.into_iter().chain(c.target_length.as_mut()) {
            *length *= factor;
        }
        c
    }

    /// The design curves: (turn angle [deg], radius [m], moderate?) in driving order, and the
    /// design straight before each curve [m]. Turn angles sum to +360° (counter-clockwise).
    fn design(&self) -> (Vec<(f64, f64)>, Vec<f64>) {
        match self.layout {
            TrackLayout::Race => (
                vec![
                    (80.0, 55.0),  // 1 moderate
                    (100.0, 14.0), // 2 sharp
                    (-70.0, 16.0), // 3 sharp (right-hander)
                    (90.0, 45.0),  // 4 moderate
                    (110.0, 12.0), // 5 sharp
                    (-60.0, 40.0), // 6 moderate (right-hander)
                    (60.0, 15.0),  // 7 sharp
                    (50.0, 13.0),  // 8 sharp
                ],
                vec![90.0, 60.0, 45.0, 50.0, 70.0, 55.0, 45.0, 60.0],
            ),
            TrackLayout::Appendix => (
                vec![
                    (120.0, 45.0), // moderate
                    (90.0, 14.0),  // sharp
                    (-45.0, 16.0), // sharp
                    (90.0, 40.0),  // moderate
                    (60.0, 13.0),  // sharp
                    (45.0, 15.0),  // sharp
                ],
                vec![160.0, 120.0, 90.0, 130.0, 110.0, 120.0],
            ),
        }
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`SimError::InvalidWorld`] naming the first bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field: &str, problem: &str| {
            Err(SimError::InvalidWorld {
                field: field.into(),
                problem: problem.into(),
            })
        };
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !(pos(self.scale) && self.scale <= 100.0) {
            return bad("scale", "must be positive and at most 100");
        }
        if !(pos(self.width) && nonneg(self.margin) && self.width > 2.0 * self.margin) {
            return bad(
                "width",
                "needs a positive width, a margin ≥ 0 and width > 2·margin",
            );
        }
        if !nonneg(self.ramp) {
            return bad("ramp", "must be ≥ 0");
        }
        if !(pos(self.mu) && self.mu <= 3.0) {
            return bad("mu", "must be positive and at most 3");
        }
        if !(0.0..=0.5).contains(&self.jitter) {
            return bad(
                "jitter",
                "must lie in [0, 0.5] (relative change of radii and straights)",
            );
        }
        if self.target_length.is_some_and(|l| !(pos(l) && l <= 1e5)) {
            return bad("target_length", "must be positive and at most 100 km");
        }
        // A cell small enough that the map would not fit in memory is rejected by the
        // caller's memory estimate; here only its sign and finiteness.
        if !pos(self.map_cell) {
            return bad("map_cell", "must be positive");
        }
        Ok(())
    }

    /// Generates the centreline (sampled every ~0.5 m at full scale).
    ///
    /// # Errors
    /// [`SimError::InvalidWorld`] for invalid settings or a layout that 200 draws of the jitter
    /// could not close without overlap.
    pub fn centreline(&self) -> Result<Centreline, SimError> {
        self.validate()?;
        let (curves, straights) = self.design();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        for _attempt in 0..200 {
            let radii: Vec<f64> = curves
                .iter()
                .map(|&(_, r)| r * (1.0 + self.jitter * rng.random_range(-1.0..1.0)))
                .collect();
            let mut lens: Vec<f64> = straights
                .iter()
                .map(|&l| l * (1.0 + self.jitter * rng.random_range(-1.0..1.0)))
                .collect();
            let angles: Vec<f64> = curves.iter().map(|&(a, _)| a.to_radians()).collect();
            if let Some(line) = self.close(&angles, &radii, &mut lens) {
                return Ok(line);
            }
        }
        Err(SimError::InvalidWorld {
            field: "jitter".into(),
            problem: format!(
                "the {:?} layout could not be closed without overlap in 200 draws of jitter {}; use a smaller jitter or another seed",
                self.layout, self.jitter
            ),
        })
    }

    /// Solves two straights so the loop closes, samples the curve, checks overlap.
    fn close(&self, angles: &[f64], radii: &[f64], lens: &mut [f64]) -> Option<Centreline> {
        let n = angles.len();
        // Heading of straight i (before curve i); heading 0 for the first.
        let mut headings = Vec::with_capacity(n);
        let mut h = 0.0;
        for a in angles {
            headings.push(h);
            h += a;
        }
        // Displacement of all arcs.
        let mut arc = (0.0, 0.0);
        for i in 0..n {
            let (h0, a, r) = (headings[i], angles[i], radii[i]);
            // Arc from heading h0 turning by a at radius r (left for a > 0).
            let s = a.signum();
            let (cx, cy) = (-s * r * h0.sin(), s * r * h0.cos());
            let h1 = h0 + a;
            let (ex, ey) = (cx + s * r * h1.sin(), cy - s * r * h1.cos());
            arc.0 += ex;
            arc.1 += ey;
        }
        // Pick the pair of straights whose directions are most orthogonal.
        let mut best = None;
        for j in 0..n {
            for k in j + 1..n {
                let det =
                    (headings[j].cos() * headings[k].sin() - headings[j].sin() * headings[k].cos()).abs();
                if best.is_none_or(|(_, _, d)| det > d) {
                    best = Some((j, k, det));
                }
            }
        }
        let (j, k, _) = best?;
        let mut rest = (arc.0, arc.1);
        for i in 0..n {
            if i != j && i != k {
                rest.0 += lens[i] * headings[i].cos();
                rest.1 += lens[i] * headings[i].sin();
            }
        }
        // lens[j] u_j + lens[k] u_k = −rest
        let (uj, uk) = (
            (headings[j].cos(), headings[j].sin()),
            (headings[k].cos(), headings[k].sin()),
        );
        let det = uj.0 * uk.1 - uj.1 * uk.0;
        let lj = (-rest.0 * uk.1 + rest.1 * uk.0) / det;
        let lk = (-uj.0 * rest.1 + uj.1 * rest.0) / det;
        let min_straight = 2.0 * self.width / self.scale.max(1e-9);
        if lj < min_straight || lk < min_straight {
            return None;
        }
        lens[j] = lj;
        lens[k] = lk;
        // Sample.
        let step = 0.5;
        let mut pts = Vec::new();
        let (mut x, mut y) = (0.0, 0.0);
        for i in 0..n {
            let h0 = headings[i];
            let m = (lens[i] / step).ceil() as usize;
            for q in 0..m {
                let t = lens[i] * q as f64 / m as f64;
                pts.push((x + t * h0.cos(), y + t * h0.sin()));
            }
            x += lens[i] * h0.cos();
            y += lens[i] * h0.sin();
            let (a, r) = (angles[i], radii[i]);
            let s = a.signum();
            let (cx, cy) = (x - s * r * h0.sin(), y + s * r * h0.cos());
            let m = ((r * a.abs()) / step).ceil() as usize;
            for q in 0..m {
                let hq = h0 + a * q as f64 / m as f64;
                pts.push((cx + s * r * hq.sin(), cy - s * r * hq.cos()));
            }
            let h1 = h0 + a;
            x = cx + s * r * h1.sin();
            y = cy - s * r * h1.cos();
        }
        let scale = match self.target_length {
            Some(target) => {
                let line = Centreline::new(pts.clone());
                target / line.length
            }
            None => self.scale,
        };
        let pts: Vec<(f64, f64)> = pts.into_iter().map(|(x, y)| (x * scale, y * scale)).collect();
        let line = Centreline::new(pts);
        // Overlap check: points far apart along the track must be at least 1.5 widths apart.
        let w = self.width;
        let sparse: Vec<usize> = (0..line.points.len()).step_by(4).collect();
        for (ai, &a) in sparse.iter().enumerate() {
            for &b in &sparse[ai + 1..] {
                let ds = (line.s[b] - line.s[a]).abs();
                let ds = ds.min(line.length - ds);
                if ds > 3.0 * w {
                    let (p, q) = (line.points[a], line.points[b]);
                    if (p.0 - q.0).powi(2) + (p.1 - q.1).powi(2) < (1.5 * w).powi(2) {
                        return None;
                    }
                }
            }
        }
        Some(line)
    }

    /// Builds the world: flat ground, the track region, M, spawn at the start line.
    ///
    /// # Errors
    /// As [`TrackConfig::centreline`].
    pub fn build(&self) -> Result<World, SimError> {
        let line = self.centreline()?;
        let half = 0.5 * self.width;
        let (mut x0, mut y0, mut x1, mut y1) =
            (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for &(x, y) in &line.points {
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        let pad = self.width + 4.0 * self.map_cell;
        let mut map = OccupancyMap::filled(x0 - pad, y0 - pad, x1 + pad, y1 + pad, self.map_cell, 1.0);
        // Stamp the drivable band: discs of radius (half width − margin) along the centreline,
        // densely enough that consecutive discs overlap; with a ramp, M rises toward the band's
        // edge over its last `ramp` metres.
        let r = half - self.margin;
        let stride = (r * 0.25).max(self.map_cell);
        let mut s = 0.0;
        while s < line.length {
            let (x, y, _) = line.pose_at(s);
            map.stamp_ramp(x, y, r, self.ramp);
            s += stride;
        }
        let (sx, sy, yaw) = line.pose_at(0.0);
        Ok(World {
            name: match self.layout {
                TrackLayout::Race => "race_track".into(),
                TrackLayout::Appendix => "appendix_track".into(),
            },
            terrain: Terrain::flat(self.mu),
            obstacles: Obstacles::new(Vec::new()),
            region: Region::Track { half_width: half },
            map,
            centreline: Some(line),
            elevation: None,
            spawn: Pose2 { x: sx, y: sy, yaw },
        })
    }
}

/// A curve of a centreline: where it runs along the line and how sharp it is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// Arc length where it starts [m] (may exceed the lap length when it wraps).
    pub start: f64,
    /// Arc length where it ends [m] (> `start`).
    pub end: f64,
    /// Largest |curvature| inside [1/m].
    pub max_curvature: f64,
    /// Sharp (radius below 25 m at full scale) rather than moderate (25–80 m).
    pub sharp: bool,
}

/// The curves of a centreline in driving order, found as runs of curvature above 1/80 m⁻¹
/// (scaled) of one sign; a curve is sharp if its radius falls below 25 m (scaled).
pub fn curves(line: &Centreline, scale: f64) -> Vec<Curve> {
    let k = line.curvature();
    let n = k.len();
    // Start on a straight so no curve is split by the wrap-around.
    let start = (0..n).find(|&i| k[i].abs() * scale < 1.0 / 80.0).unwrap_or(0);
    let s_at = |i: usize| {
        let j = (start + i) % n;
        line.s[j] + if start + i >= n { line.length } else { 0.0 }
    };
    let mut out = Vec::new();
    let mut open: Option<(usize, f64, f64)> = None; // (first index, sign, max |κ|)
    for i in 0..=n {
        let ki = k[(start + i) % n] * scale;
        let curving = ki.abs() > 1.0 / 80.0 && i < n;
        match open {
            Some((i0, sign, max_k)) if curving && ki.signum() == sign => {
                open = Some((i0, sign, max_k.max(ki.abs())));
            }
            _ => {
                if let Some((i0, _, max_k)) = open.take() {
                    out.push(Curve {
                        start: s_at(i0),
                        end: s_at(i),
                        max_curvature: max_k / scale,
                        sharp: max_k > 1.0 / 25.0,
                    });
                }
                if curving {
                    open = Some((i, ki.signum(), ki.abs()));
                }
            }
        }
    }
    out
}

/// Number of (moderate, sharp) curves of a centreline (see [`curves`]).
pub fn count_curves(line: &Centreline, scale: f64) -> (usize, usize) {
    let c = curves(line, scale);
    let sharp = c.iter().filter(|c| c.sharp).count();
    (c.len() - sharp, sharp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn race_track_has_three_moderate_and_five_sharp_curves_counter_clockwise() {
        for seed in 0..5 {
            let cfg = TrackConfig::race(seed);
            let line = cfg.centreline().unwrap();
            assert_eq!(count_curves(&line, 1.0), (3, 5), "seed {seed}");
            // Closed: the last point is one sample from the first.
            let (a, b) = (line.points[0], *line.points.last().unwrap());
            assert!(((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt() < 1.0);
            // Counter-clockwise: positive signed area.
            let area: f64 = (0..line.points.len())
                .map(|i| {
                    let (p, q) = (line.points[i], line.points[(i + 1) % line.points.len()]);
                    p.0 * q.1 - q.0 * p.1
                })
                .sum::<f64>()
                / 2.0;
            assert!(area > 0.0);
        }
    }

    #[test]
    fn appendix_track_is_1016_m_with_two_moderate_and_four_sharp_curves() {
        let line = TrackConfig::appendix(1).centreline().unwrap();
        assert!((line.length - 1016.0).abs() < 1.0, "{}", line.length);
        assert_eq!(count_curves(&line, 1.0), (2, 4));
    }

    #[test]
    fn map_is_free_on_the_centreline_and_forbidden_off_track() {
        let w = TrackConfig::race(2).build().unwrap();
        let line = w.centreline.as_ref().unwrap();
        for k in 0..100 {
            let (x, y, h) = line.pose_at(k as f64 * line.length / 100.0);
            assert_eq!(w.map.value(x, y), 0.0);
            // 6 m to the side is off an 8 m track; 3 m is inside the 1.5 m margin.
            assert_eq!(w.map.value(x - 6.0 * h.sin(), y + 6.0 * h.cos()), 1.0);
            assert_eq!(w.map.value(x - 3.0 * h.sin(), y + 3.0 * h.cos()), 1.0);
        }
        // With a ramp, M is 0 on the centreline, rises toward the band's edge, and is 1 beyond.
        let ramped = TrackConfig {
            ramp: 1.5,
            margin: 0.9,
            ..TrackConfig::race(2)
        }
        .build()
        .unwrap();
        let (x, y, h) = line.pose_at(100.0);
        let at = |d: f64| ramped.map.value(x - d * h.sin(), y + d * h.cos());
        assert_eq!(at(0.0), 0.0);
        // The band's edge is at 4 − 0.9 = 3.1 m; halfway up the ramp at 2.35 m (one cell of
        // quantization either way).
        assert!((at(2.35) - 0.5).abs() < 0.2, "{}", at(2.35));
        assert!(at(1.0) == 0.0 && at(6.0) == 1.0);
        let small = TrackConfig::race(2).scaled(0.2).centreline().unwrap();
        assert!((small.length / line.length - 0.2).abs() < 1e-9);
    }
}
