//! The map **M** the controllers use (an f32 grid: 1 where the vehicle's CG must not be, 0
//! where it may be) and the static elevation map that robot-centred 2.5-D patches are sampled
//! from.

use crate::terrain::GridGeometry;
use serde::{Deserialize, Serialize};

/// An f32 occupancy grid, row-major (y rows, x columns), nearest-cell lookup; outside the grid
/// every value is 1 (forbidden).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OccupancyMap {
    /// Where the cells' centres lie.
    #[serde(flatten)]
    pub grid: GridGeometry,
    /// Values, `ny × nx`.
    pub data: Vec<f32>,
}

impl OccupancyMap {
    /// A grid covering [x0, x1] × [y0, y1] filled with `value`.
    pub fn filled(x0: f64, y0: f64, x1: f64, y1: f64, cell: f64, value: f32) -> Self {
        let grid = GridGeometry::covering(x0, y0, x1, y1, cell);
        OccupancyMap {
            grid,
            data: vec![value; grid.len()],
        }
    }

    /// M(x, y): the value of the cell containing (x, y), 1 outside the grid.
    #[inline]
    pub fn value(&self, x: f64, y: f64) -> f32 {
        let i = ((x - self.grid.x0) / self.grid.cell + 0.5).floor();
        let j = ((y - self.grid.y0) / self.grid.cell + 0.5).floor();
        if i < 0.0 || j < 0.0 || i >= self.grid.nx as f64 || j >= self.grid.ny as f64 {
            return 1.0;
        }
        self.data[j as usize * self.grid.nx + i as usize]
    }

    /// f32 version of [`OccupancyMap::value`] for the controllers' rollouts.
    #[inline]
    pub fn value_f32(&self, x: f32, y: f32) -> f32 {
        self.value(x as f64, y as f64)
    }

    /// Centre of cell (i, j).
    pub fn cell_centre(&self, i: usize, j: usize) -> (f64, f64) {
        self.grid.node(i, j)
    }

    /// The index box (i0, j0, i1, j1), inclusive, of the cells within `r` of (x, y).
    fn cells_around(&self, x: f64, y: f64, r: f64) -> (usize, usize, usize, usize) {
        self.grid.box_around(x, y, r)
    }

    /// Sets every cell whose centre lies within `r` of (x, y) to `value`.
    pub fn stamp_disc(&mut self, x: f64, y: f64, r: f64, value: f32) {
        let (i0, j0, i1, j1) = self.cells_around(x, y, r);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let (cx, cy) = self.cell_centre(i, j);
                if (cx - x).powi(2) + (cy - y).powi(2) <= r * r {
                    self.data[j * self.grid.nx + i] = value;
                }
            }
        }
    }

    /// Lowers every cell within `r` of (x, y) to at most its ramp value: 0 up to `r − ramp`,
    /// rising linearly to 1 at `r` (with `ramp` = 0, 0 everywhere within `r`).
    pub fn stamp_ramp(&mut self, x: f64, y: f64, r: f64, ramp: f64) {
        if ramp <= 0.0 {
            return self.stamp_disc(x, y, r, 0.0);
        }
        let (i0, j0, i1, j1) = self.cells_around(x, y, r);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let (cx, cy) = self.cell_centre(i, j);
                let d = ((cx - x).powi(2) + (cy - y).powi(2)).sqrt();
                if d <= r {
                    let v = ((d - (r - ramp)) / ramp).clamp(0.0, 1.0) as f32;
                    let cell = &mut self.data[j * self.grid.nx + i];
                    *cell = cell.min(v);
                }
            }
        }
    }
}

/// Terrain heights (and obstacle tops) on a 0.1 m grid, from which heading-aligned patches are
/// sampled bilinearly; outside the grid the height is 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ElevationMap {
    /// Where the nodes lie.
    #[serde(flatten)]
    pub grid: GridGeometry,
    /// Heights [m], `ny × nx`.
    pub heights: Vec<f32>,
}

impl ElevationMap {
    #[inline]
    fn node(&self, i: isize, j: isize) -> f32 {
        if i < 0 || j < 0 || i >= self.grid.nx as isize || j >= self.grid.ny as isize {
            0.0
        } else {
            self.heights[j as usize * self.grid.nx + i as usize]
        }
    }

    /// Bilinear height at (x, y).
    #[inline]
    pub fn height(&self, x: f32, y: f32) -> f32 {
        let fx = (x - self.grid.x0 as f32) / self.grid.cell as f32;
        let fy = (y - self.grid.y0 as f32) / self.grid.cell as f32;
        self.height_at_grid(fx, fy)
    }

    /// The robot-centred, heading-aligned `cells × cells` patch at `spacing` [m] around (x, y)
    /// with heading `yaw`, relative to the height at the centre, written row-major into `out`
    /// (row index along the heading, from behind to ahead; column index from the vehicle's left
    /// to its right — an image seen from above with the vehicle pointing up). Node (r, q) is the
    /// bilinear height at forward offset −h + r·spacing and left offset h − q·spacing,
    /// h = (cells − 1)·spacing/2.
    ///
    /// The grid coordinates of every node are computed directly (not accumulated), and a patch
    /// whose four corners lie inside the map skips the per-lookup bounds test: the rollouts of
    /// Q3 fill one patch per sample and step, 175 000 per SMPPI step at K = 5000, T = 35.
    ///
    /// # Panics
    /// If `out.len() != cells²`.
    pub fn patch(&self, x: f32, y: f32, yaw: f32, cells: usize, spacing: f32, out: &mut [f32]) {
        assert_eq!(
            out.len(),
            cells * cells,
            "patch buffer of {} for {cells}² cells",
            out.len()
        );
        if cells == 0 {
            return;
        }
        let (s, c) = yaw.sin_cos();
        let half = 0.5 * (cells as f32 - 1.0) * spacing;
        let centre = self.height(x, y);
        let inv = 1.0 / self.grid.cell as f32;
        // Grid coordinates of node (r, q): g = g0 + r·dr + q·dq.
        let (fwd0, left0) = (-half, half);
        let gx0 = (x + c * fwd0 - s * left0 - self.grid.x0 as f32) * inv;
        let gy0 = (y + s * fwd0 + c * left0 - self.grid.y0 as f32) * inv;
        let (drx, dry) = (c * spacing * inv, s * spacing * inv);
        let (dqx, dqy) = (s * spacing * inv, -c * spacing * inv);
        let last = (cells - 1) as f32;
        // Inside with a cell of slack at the far edges: every node of the patch is a convex
        // combination of the corners, so its cell (i, j) and (i + 1, j + 1) are in the map even
        // after f32 rounding of its coordinates (which moves them by far less than a cell).
        let inside = self.grid.nx >= 3
            && self.grid.ny >= 3
            && [(0.0, 0.0), (last, 0.0), (0.0, last), (last, last)]
                .iter()
                .all(|&(r, q)| {
                    let gx = gx0 + r * drx + q * dqx;
                    let gy = gy0 + r * dry + q * dqy;
                    gx >= 0.0 && gy >= 0.0 && gx < (self.grid.nx - 2) as f32 && gy < (self.grid.ny - 2) as f32
                });
        let nx = self.grid.nx;
        let h = self.heights.as_slice();
        for r in 0..cells {
            let (rx, ry) = (gx0 + r as f32 * drx, gy0 + r as f32 * dry);
            let row = &mut out[r * cells..][..cells];
            if inside {
                for (q, v) in row.iter_mut().enumerate() {
                    // Non-negative up to rounding (`as` saturates −0.0… to 0): truncation is
                    // the floor.
                    let gx = rx + q as f32 * dqx;
                    let gy = ry + q as f32 * dqy;
                    let (i, j) = (gx as usize, gy as usize);
                    let (tx, ty) = (gx - i as f32, gy - j as f32);
                    let k = j * nx + i;
                    debug_assert!(k + nx + 1 < h.len());
                    // SAFETY: `inside` bounds every node's (i, j) by (nx − 2, ny − 2) (see
                    // above), so k + nx + 1 ≤ (ny − 2)·nx + nx − 1 < nx·ny = h.len().
                    let (h00, h10, h01, h11) = unsafe {
                        (
                            *h.get_unchecked(k),
                            *h.get_unchecked(k + 1),
                            *h.get_unchecked(k + nx),
                            *h.get_unchecked(k + nx + 1),
                        )
                    };
                    *v = (1.0 - ty) * ((1.0 - tx) * h00 + tx * h10) + ty * ((1.0 - tx) * h01 + tx * h11)
                        - centre;
                }
            } else {
                for (q, v) in row.iter_mut().enumerate() {
                    *v = self.height_at_grid(rx + q as f32 * dqx, ry + q as f32 * dqy) - centre;
                }
            }
        }
    }

    /// Bilinear height at grid coordinates (gx, gy), 0 outside the map.
    #[inline]
    fn height_at_grid(&self, fx: f32, fy: f32) -> f32 {
        let (i, j) = (fx.floor(), fy.floor());
        let (tx, ty) = (fx - i, fy - j);
        let (i, j) = (i as isize, j as isize);
        let h00 = self.node(i, j);
        let h10 = self.node(i + 1, j);
        let h01 = self.node(i, j + 1);
        let h11 = self.node(i + 1, j + 1);
        (1.0 - ty) * ((1.0 - tx) * h00 + tx * h10) + ty * ((1.0 - tx) * h01 + tx * h11)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The patch against the definition: node (r, q) is `height` at the rotated offset, minus
    /// the centre height — inside the map (the unchecked path) and across its edge.
    #[test]
    fn patch_nodes_are_the_bilinear_heights_at_their_offsets() {
        let (nx, ny) = (60, 40);
        let map = ElevationMap {
            grid: GridGeometry {
                x0: -3.0,
                y0: -2.0,
                cell: 0.1,
                nx,
                ny,
            },
            heights: (0..nx * ny)
                .map(|k| ((k % nx) as f32 * 0.37).sin() * 0.4 + ((k / nx) as f32 * 0.23).cos() * 0.3)
                .collect(),
        };
        let (cells, spacing) = (8, 0.1f32);
        let mut out = vec![0.0; cells * cells];
        for &(x, y, yaw) in &[(0.0f32, 0.0f32, 0.3f32), (-2.9, 1.8, 2.5), (1.0, -0.5, -1.2)] {
            map.patch(x, y, yaw, cells, spacing, &mut out);
            let (s, c) = yaw.sin_cos();
            let half = 0.5 * (cells as f32 - 1.0) * spacing;
            for r in 0..cells {
                for q in 0..cells {
                    let (fwd, left) = (-half + r as f32 * spacing, half - q as f32 * spacing);
                    let want = map.height(x + c * fwd - s * left, y + s * fwd + c * left) - map.height(x, y);
                    let got = out[r * cells + q];
                    assert!(
                        (got - want).abs() < 1e-5,
                        "({x}, {y}, {yaw}) node ({r}, {q}): {got} vs {want}"
                    );
                }
            }
        }
    }
}
