//! The paper's worlds, generated from seeds with every size a config value: the exploration
//! field, the race track, the off-road course, the appendix track, and their 1:5 versions.
//!
//! Each world provides the terrain, its obstacles, the map **M** for the controllers (an f32
//! grid that is 1 where the vehicle's centre of gravity must not be: outside the field or the
//! track, or within reach of an obstacle — inflated by the vehicle's half width so a CG-only
//! cost keeps the whole body clear), a centreline with arc length — closed on tracks (lap
//! counting), open along the off-road route — and the static 0.1 m elevation map for the
//! terrain-aware model.

mod centreline;
mod field;
mod map;
mod offroad;
mod track;

pub use centreline::{Centreline, LapCounter};
pub use field::FieldConfig;
pub use map::{ElevationMap, OccupancyMap};
pub use offroad::{Feature, OffroadConfig, PlacedRelief, Scenario, TerrainClass};
pub use track::{Curve, TrackConfig, TrackLayout, count_curves, curves};

use crate::obstacles::Obstacles;
use crate::terrain::{GridGeometry, Terrain};
use serde::{Deserialize, Serialize};

/// A planar pose (x, y, yaw).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// x [m].
    pub x: f64,
    /// y [m].
    pub y: f64,
    /// Heading [rad].
    pub yaw: f64,
}

/// Where the vehicle may drive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Region {
    /// An axis-aligned rectangle (the exploration field).
    Rectangle {
        /// Lower-left corner (x, y) [m].
        min: (f64, f64),
        /// Upper-right corner [m].
        max: (f64, f64),
    },
    /// Within `half_width` of the centreline (the tracks).
    Track {
        /// Half of the track width [m].
        half_width: f64,
    },
    /// Within a half width of the centreline that varies along it (the off-road route):
    /// piecewise linear in arc length between `(s, half width)` knots in increasing s,
    /// constant beyond the first and the last.
    Route {
        /// The knots [m].
        half_widths: Vec<(f64, f64)>,
    },
}

impl Region {
    /// The half width at arc length `s` of a track or route (None for a rectangle).
    pub fn half_width_at(&self, s: f64) -> Option<f64> {
        match self {
            Region::Rectangle { .. } => None,
            Region::Track { half_width } => Some(*half_width),
            Region::Route { half_widths: k } => {
                let (first, last) = (k.first()?, k.last()?);
                if s <= first.0 {
                    return Some(first.1);
                }
                if s >= last.0 {
                    return Some(last.1);
                }
                let i = k.partition_point(|p| p.0 <= s).clamp(1, k.len() - 1);
                let ((s0, h0), (s1, h1)) = (k[i - 1], k[i]);
                let w = if s1 > s0 { (s - s0) / (s1 - s0) } else { 1.0 };
                Some(h0 + w * (h1 - h0))
            }
        }
    }
}

/// A world: terrain, obstacles, drivable region, map M, optional centreline and elevation map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct World {
    /// Name for reports.
    pub name: String,
    /// Ground.
    pub terrain: Terrain,
    /// Trees, bushes, pillars.
    pub obstacles: Obstacles,
    /// The drivable region (events use the vehicle's footprint against it).
    pub region: Region,
    /// The controllers' map M.
    pub map: OccupancyMap,
    /// Centreline of a track (laps are counted along it).
    pub centreline: Option<Centreline>,
    /// Heights at 0.1 m for elevation patches (obstacles as columns).
    pub elevation: Option<ElevationMap>,
    /// Start pose.
    pub spawn: Pose2,
}

impl World {
    /// Whether a ground-plane point is inside the drivable region.
    pub fn inside(&self, x: f64, y: f64) -> bool {
        match &self.region {
            Region::Rectangle { min, max } => x >= min.0 && x <= max.0 && y >= min.1 && y <= max.1,
            Region::Track { .. } | Region::Route { .. } => match &self.centreline {
                Some(c) => {
                    let (s, d) = c.project(x, y);
                    d.abs() <= self.region.half_width_at(s).unwrap_or(f64::INFINITY)
                }
                None => true,
            },
        }
    }

    /// Builds the elevation map at `cell` over the terrain's rectangle `[x0, x1] × [y0, y1]`,
    /// with obstacles as columns of their height.
    pub fn build_elevation(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, cell: f64) {
        let grid = GridGeometry::covering(x0, y0, x1, y1, cell);
        let mut heights = Vec::with_capacity(grid.len());
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let (x, y) = grid.node(i, j);
                heights.push(self.terrain.height(x, y) as f32);
            }
        }
        for c in &self.obstacles.cylinders {
            let (i0, j0, i1, j1) = grid.box_around(c.x, c.y, c.radius);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let (px, py) = grid.node(i, j);
                    if (px - c.x).powi(2) + (py - c.y).powi(2) <= c.radius * c.radius {
                        heights[grid.index(i, j)] += c.height as f32;
                    }
                }
            }
        }
        self.elevation = Some(ElevationMap { grid, heights });
    }
}
