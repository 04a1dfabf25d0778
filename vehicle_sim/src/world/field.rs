//! The exploration field of Q1: large, flat, μ = 0.7, with a boundary.

use super::{OccupancyMap, Pose2, Region, World};
use crate::obstacles::Obstacles;
use crate::terrain::Terrain;
use serde::{Deserialize, Serialize};

/// Size and friction of the exploration field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldConfig {
    /// Side of the square field [m]. Default 200 (30 s at 50 km/h is 417 m of driving, so the
    /// vehicle must turn to stay inside: the Track cost matters).
    pub size: f64,
    /// Road friction. Paper: 0.7.
    pub mu: f64,
    /// Cell of the map M [m].
    pub map_cell: f64,
    /// Margin inside the boundary where M = 1 [m] (≈ half the vehicle's length, so the whole body
    /// stays inside at any heading).
    pub margin: f64,
    /// Width of a band inside the margin over which M rises linearly from 0 to 1 [m] (0: M is
    /// binary). A controller inside a binary band sees every sample equally forbidden and has no
    /// way back; the ramp points it inward.
    #[serde(default)]
    pub ramp: f64,
}

impl Default for FieldConfig {
    fn default() -> Self {
        FieldConfig {
            size: 200.0,
            mu: 0.7,
            map_cell: 0.5,
            margin: 2.5,
            ramp: 0.0,
        }
    }
}

impl FieldConfig {
    /// Open flat ground: a 4 km square of friction `mu` with a coarse (20 m) map, for
    /// manoeuvres and physics tests that must never reach a boundary.
    pub fn open_ground(mu: f64) -> Self {
        FieldConfig {
            size: 4000.0,
            mu,
            map_cell: 20.0,
            ..FieldConfig::default()
        }
    }

    /// The field for a 1:5 robot: every length divided by 5.
    pub fn scaled(&self, factor: f64) -> Self {
        let mut c = self.clone();
        for length in [&mut c.size, &mut c.map_cell, &mut c.margin, &mut c.ramp] {
            *length *= factor;
        }
        c
    }

    /// Builds the field centred at the origin, spawning at its centre heading +x.
    pub fn build(&self) -> World {
        let h = 0.5 * self.size;
        let pad = 4.0 * self.map_cell + self.margin;
        let mut map = OccupancyMap::filled(-h - pad, -h - pad, h + pad, h + pad, self.map_cell, 1.0);
        for j in 0..map.grid.ny {
            for i in 0..map.grid.nx {
                let (x, y) = map.cell_centre(i, j);
                // Depth into the ramp, measured from its inner edge.
                let depth = x.abs().max(y.abs()) - (h - self.margin - self.ramp);
                if x.abs() <= h - self.margin && y.abs() <= h - self.margin {
                    map.data[j * map.grid.nx + i] = if self.ramp > 0.0 {
                        (depth / self.ramp).clamp(0.0, 1.0) as f32
                    } else {
                        0.0
                    };
                }
            }
        }
        World {
            name: "exploration_field".into(),
            terrain: Terrain::flat(self.mu),
            obstacles: Obstacles::new(Vec::new()),
            region: Region::Rectangle {
                min: (-h, -h),
                max: (h, h),
            },
            map,
            centreline: None,
            elevation: None,
            spawn: Pose2::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_rises_linearly_to_the_hard_margin() {
        let w = FieldConfig {
            size: 100.0,
            margin: 2.0,
            ramp: 10.0,
            map_cell: 0.5,
            ..FieldConfig::default()
        }
        .build();
        // Free inside, 0 → 1 over x ∈ [38, 48], forbidden beyond, outside the map too.
        for (x, want) in [
            (0.0, 0.0),
            (37.5, 0.0),
            (43.0, 0.5),
            (45.5, 0.75),
            (48.5, 1.0),
            (60.0, 1.0),
        ] {
            assert!(
                (w.map.value(x, 0.0) - want).abs() < 0.051,
                "M({x}, 0) = {}, want {want}",
                w.map.value(x, 0.0)
            );
            assert_eq!(w.map.value(x, 0.0), w.map.value(0.0, -x), "symmetric");
        }
        // Without a ramp M stays binary.
        let b = FieldConfig {
            size: 100.0,
            ..FieldConfig::default()
        }
        .build();
        assert!(b.map.data.iter().all(|&v| v == 0.0 || v == 1.0));
    }
}
