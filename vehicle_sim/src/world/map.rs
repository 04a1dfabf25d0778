//! The map **M** the controllers use (an f32 grid: 1 where the vehicle's CG must not be, 0
//! where it may be) and the static elevation map that robot-centred 2.5-D patches are sampled
//! from.

use serde::{Deserialize, Serialize};

/// An f32 occupancy grid, row-major (y rows, x columns), nearest-cell lookup; outside the grid
/// every value is 1 (forbidden).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OccupancyMap {
    /// World x of cell column 0's centre [m].
    pub x0: f64,
    /// World y of cell row 0's centre [m].
    pub y0: f64,
    /// Cell size [m].
    pub cell: f64,
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
    /// Values, `ny × nx`.
    pub data: Vec<f32>,
}

impl OccupancyMap {
    /// A grid covering [x0, x1] × [y0, y1] filled with `value`.
    pub fn filled(x0: f64, y0: f64, x1: f64, y1: f64, cell: f64, value: f32) -> Self {
        let nx = ((x1 - x0) / cell).ceil() as usize + 1;
        let ny = ((y1 - y0) / cell).ceil() as usize + 1;
        OccupancyMap {
            x0,
            y0,
            cell,
            nx,
            ny,
            data: vec![value; nx * ny],
        }
    }

    /// M(x, y): the value of the cell containing (x, y), 1 outside the grid.
    #[inline]
    pub fn value(&self, x: f64, y: f64) -> f32 {
        let i = ((x - self.x0) / self.cell + 0.5).floor();
        let j = ((y - self.y0) / self.cell + 0.5).floor();
        if i < 0.0 || j < 0.0 || i >= self.nx as f64 || j >= self.ny as f64 {
            return 1.0;
        }
        self.data[j as usize * self.nx + i as usize]
    }

    /// f32 version of [`OccupancyMap::value`] for the controllers' rollouts.
    #[inline]
    pub fn value_f32(&self, x: f32, y: f32) -> f32 {
        self.value(x as f64, y as f64)
    }

    /// Centre of cell (i, j).
    pub fn cell_centre(&self, i: usize, j: usize) -> (f64, f64) {
        (self.x0 + i as f64 * self.cell, self.y0 + j as f64 * self.cell)
    }

    /// The index box (i0, j0, i1, j1), inclusive, of the cells within `r` of (x, y).
    fn cells_around(&self, x: f64, y: f64, r: f64) -> (usize, usize, usize, usize) {
        (
            ((x - r - self.x0) / self.cell).floor().max(0.0) as usize,
            ((y - r - self.y0) / self.cell).floor().max(0.0) as usize,
            (((x + r - self.x0) / self.cell).ceil() as usize).min(self.nx.saturating_sub(1)),
            (((y + r - self.y0) / self.cell).ceil() as usize).min(self.ny.saturating_sub(1)),
        )
    }

    /// Sets every cell whose centre lies within `r` of (x, y) to `value`.
    pub fn stamp_disc(&mut self, x: f64, y: f64, r: f64, value: f32) {
        let (i0, j0, i1, j1) = self.cells_around(x, y, r);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let (cx, cy) = self.cell_centre(i, j);
                if (cx - x).powi(2) + (cy - y).powi(2) <= r * r {
                    self.data[j * self.nx + i] = value;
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
                    let cell = &mut self.data[j * self.nx + i];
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
    /// World x of node 0 [m].
    pub x0: f64,
    /// World y of node 0 [m].
    pub y0: f64,
    /// Node spacing [m].
    pub cell: f64,
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
    /// Heights [m], `ny × nx`.
    pub heights: Vec<f32>,
}

impl ElevationMap {
    #[inline]
    fn node(&self, i: isize, j: isize) -> f32 {
        if i < 0 || j < 0 || i >= self.nx as isize || j >= self.ny as isize {
            0.0
        } else {
            self.heights[j as usize * self.nx + i as usize]
        }
    }

    /// Bilinear height at (x, y).
    #[inline]
    pub fn height(&self, x: f32, y: f32) -> f32 {
        let fx = (x - self.x0 as f32) / self.cell as f32;
        let fy = (y - self.y0 as f32) / self.cell as f32;
        let (i, j) = (fx.floor(), fy.floor());
        let (tx, ty) = (fx - i, fy - j);
        let (i, j) = (i as isize, j as isize);
        let h00 = self.node(i, j);
        let h10 = self.node(i + 1, j);
        let h01 = self.node(i, j + 1);
        let h11 = self.node(i + 1, j + 1);
        (1.0 - ty) * ((1.0 - tx) * h00 + tx * h10) + ty * ((1.0 - tx) * h01 + tx * h11)
    }

    /// The robot-centred, heading-aligned `cells × cells` patch at `spacing` [m] around (x, y)
    /// with heading `yaw`, relative to the height at the centre, written row-major into `out`
    /// (row index along the heading, from behind to ahead; column index from right to left, as
    /// an image seen from above with the vehicle pointing up).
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
        let (s, c) = yaw.sin_cos();
        let half = 0.5 * (cells as f32 - 1.0) * spacing;
        let centre = self.height(x, y);
        for r in 0..cells {
            let fwd = -half + r as f32 * spacing;
            for q in 0..cells {
                let left = half - q as f32 * spacing;
                let wx = x + c * fwd - s * left;
                let wy = y + s * fwd + c * left;
                out[r * cells + q] = self.height(wx, wy) - centre;
            }
        }
    }
}
