//! A centreline with arc length — closed for the tracks, open for the off-road route: projection
//! of a position, lateral offset, and lap progress.

use serde::{Deserialize, Serialize};

/// A polyline with cumulative arc length: closed (the last point connects to the first,
/// counter-clockwise for the paper's tracks) or open (a route from its first point to its last).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Centreline {
    /// Points (x, y) [m].
    pub points: Vec<(f64, f64)>,
    /// Arc length at each point [m].
    pub s: Vec<f64>,
    /// Total length [m] (of a closed line, including the closing segment).
    pub length: f64,
    /// Whether the last point connects to the first (laps are counted only then).
    #[serde(default = "closed_by_default")]
    pub closed: bool,
}

fn closed_by_default() -> bool {
    true
}

impl Centreline {
    /// From points of a closed curve (not repeating the first at the end).
    ///
    /// # Panics
    /// With fewer than 3 points.
    pub fn new(points: Vec<(f64, f64)>) -> Self {
        assert!(points.len() >= 3, "a closed centreline needs at least 3 points");
        Self::with_ends(points, true)
    }

    /// An open route from its first point to its last.
    ///
    /// # Panics
    /// With fewer than 2 points.
    pub fn open(points: Vec<(f64, f64)>) -> Self {
        assert!(points.len() >= 2, "a route needs at least 2 points");
        Self::with_ends(points, false)
    }

    fn with_ends(points: Vec<(f64, f64)>, closed: bool) -> Self {
        let n = points.len();
        let mut s = Vec::with_capacity(n);
        let mut acc = 0.0;
        for i in 0..n {
            s.push(acc);
            if closed || i + 1 < n {
                let (a, b) = (points[i], points[(i + 1) % n]);
                acc += ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
            }
        }
        Centreline {
            points,
            s,
            length: acc,
            closed,
        }
    }

    /// Segments of the line: n of a closed line, n − 1 of an open one.
    fn segments(&self) -> usize {
        self.points.len() - usize::from(!self.closed)
    }

    /// Closest point: (arc length s, signed lateral offset, positive to the left of the
    /// direction of travel).
    pub fn project(&self, x: f64, y: f64) -> (f64, f64) {
        self.project_onto(x, y, 0..self.segments())
    }

    /// [`Centreline::project`] onto the segments in `segments` only (segment i runs from point
    /// i to point i + 1): the closest point of that part of the line.
    pub fn project_onto(&self, x: f64, y: f64, segments: std::ops::Range<usize>) -> (f64, f64) {
        let n = self.points.len();
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for i in segments.start..segments.end.min(self.segments()) {
            let (a, b) = (self.points[i], self.points[(i + 1) % n]);
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let len2 = dx * dx + dy * dy;
            let t = (((x - a.0) * dx + (y - a.1) * dy) / len2).clamp(0.0, 1.0);
            let (px, py) = (a.0 + t * dx, a.1 + t * dy);
            let d2 = (x - px).powi(2) + (y - py).powi(2);
            if d2 < best.0 {
                let side = dx * (y - a.1) - dy * (x - a.0);
                best = (d2, self.s[i] + t * len2.sqrt(), d2.sqrt() * side.signum());
            }
        }
        (best.1, best.2)
    }

    /// Position and heading at arc length `s` (wrapped on a closed line, clamped to the ends of
    /// an open one).
    pub fn pose_at(&self, s: f64) -> (f64, f64, f64) {
        let s = if self.closed {
            s.rem_euclid(self.length)
        } else {
            s.clamp(0.0, self.length)
        };
        let i = (self.s.partition_point(|&v| v <= s).saturating_sub(1)).min(self.segments() - 1);
        let n = self.points.len();
        let (a, b) = (self.points[i], self.points[(i + 1) % n]);
        let seg = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let t = (s - self.s[i]) / seg;
        (
            a.0 + t * (b.0 - a.0),
            a.1 + t * (b.1 - a.1),
            (b.1 - a.1).atan2(b.0 - a.0),
        )
    }

    /// Signed curvature [1/m] at every point (positive turning left), by the turning angle over
    /// the neighbouring segments (0 at the ends of an open line).
    pub fn curvature(&self) -> Vec<f64> {
        let n = self.points.len();
        (0..n)
            .map(|i| {
                if !self.closed && (i == 0 || i + 1 == n) {
                    return 0.0;
                }
                let (p, c, q) = (
                    self.points[(i + n - 1) % n],
                    self.points[i],
                    self.points[(i + 1) % n],
                );
                let h1 = (c.1 - p.1).atan2(c.0 - p.0);
                let h2 = (q.1 - c.1).atan2(q.0 - c.0);
                let mut d = h2 - h1;
                while d > std::f64::consts::PI {
                    d -= 2.0 * std::f64::consts::PI;
                }
                while d < -std::f64::consts::PI {
                    d += 2.0 * std::f64::consts::PI;
                }
                let ds = 0.5
                    * (((c.0 - p.0).powi(2) + (c.1 - p.1).powi(2)).sqrt()
                        + ((q.0 - c.0).powi(2) + (q.1 - c.1).powi(2)).sqrt());
                d / ds
            })
            .collect()
    }
}

/// Counts laps from successive projections: progress is unwrapped across the start line, and a
/// lap completes each time it passes another full length (driving backwards undoes progress).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LapCounter {
    last_s: Option<f64>,
    /// Unwrapped progress along the centreline [m].
    pub progress: f64,
    /// Completed laps.
    pub laps: usize,
    /// Time of the last lap completion (or of the start) [s].
    pub lap_start: f64,
}

impl LapCounter {
    /// Updates with the arc length `s` at time `t`; returns the lap time when a lap completes.
    pub fn update(&mut self, line: &Centreline, s: f64, t: f64) -> Option<f64> {
        let len = line.length;
        if let Some(prev) = self.last_s {
            let mut ds = s - prev;
            if ds > 0.5 * len {
                ds -= len;
            } else if ds < -0.5 * len {
                ds += len;
            }
            self.progress += ds;
        }
        self.last_s = Some(s);
        if self.progress >= (self.laps + 1) as f64 * len {
            self.laps += 1;
            let lap = t - self.lap_start;
            self.lap_start = t;
            return Some(lap);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(r: f64, n: usize) -> Centreline {
        Centreline::new(
            (0..n)
                .map(|i| {
                    let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                    (r * a.cos(), r * a.sin())
                })
                .collect(),
        )
    }

    #[test]
    fn projection_and_curvature_of_a_circle() {
        let c = circle(50.0, 720);
        assert!((c.length - 2.0 * std::f64::consts::PI * 50.0).abs() < 0.1);
        let (s, off) = c.project(0.0, 45.0);
        assert!((s - c.length / 4.0).abs() < 0.5, "{s}");
        // Inside a counter-clockwise circle is to the left.
        assert!((off - 5.0).abs() < 0.01, "{off}");
        assert!(c.curvature().iter().all(|&k| (k - 0.02).abs() < 1e-4));
    }

    #[test]
    fn an_open_route_projects_onto_its_own_segments_only() {
        // An L: along x to (10, 0), then up to (10, 10); closing it would add the diagonal.
        let points: Vec<(f64, f64)> = (0..=10)
            .map(|i| (i as f64, 0.0))
            .chain((1..=10).map(|j| (10.0, j as f64)))
            .collect();
        let route = Centreline::open(points);
        assert!(!route.closed);
        assert!((route.length - 20.0).abs() < 1e-12);
        // (4, 6) lies 6 m from both legs; the diagonal a closed line would add passes 1.41 m
        // from it.
        let (s, off) = route.project(4.0, 6.0);
        assert!((off.abs() - 6.0).abs() < 1e-9, "{s} {off}");
        // Past the end, the pose stays at the end.
        let (x, y, h) = route.pose_at(25.0);
        assert!((x - 10.0).abs() < 1e-12 && (y - 10.0).abs() < 1e-12);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(route.curvature()[0], 0.0);
        assert!(route.curvature()[10] > 0.5, "the corner turns left");
    }

    #[test]
    fn laps_count_forward_progress_only() {
        let c = circle(10.0, 360);
        let mut lc = LapCounter::default();
        let mut laps = 0;
        for k in 0..=2 * 360 + 5 {
            let s = (k as f64 * c.length / 360.0).rem_euclid(c.length);
            if lc.update(&c, s, k as f64).is_some() {
                laps += 1;
            }
        }
        assert_eq!(laps, 2);
        // Backwards then forwards across the line does not count.
        let mut lc = LapCounter::default();
        for s in [1.0, 0.5, c.length - 1.0, 0.5, 2.0] {
            assert!(lc.update(&c, s, 0.0).is_none());
        }
    }
}
