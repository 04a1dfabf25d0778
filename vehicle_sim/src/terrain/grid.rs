//! A height raster with bilinear heights and bilinearly interpolated node gradients.

use serde::{Deserialize, Serialize};

/// Where a regular grid lies: node (i, j) at (x0 + i·cell, y0 + j·cell), `nx` columns by `ny`
/// rows, stored row-major (index j·nx + i). The one geometry under the terrain's
/// [`HeightGrid`] and the world's [`crate::world::ElevationMap`] and
/// [`crate::world::OccupancyMap`] (each keeps its own lookup: bilinear with clamped edges,
/// bilinear in f32 for the rollouts, nearest cell).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridGeometry {
    /// World x of node column 0 [m].
    pub x0: f64,
    /// World y of node row 0 [m].
    pub y0: f64,
    /// Node spacing [m].
    pub cell: f64,
    /// Node columns.
    pub nx: usize,
    /// Node rows.
    pub ny: usize,
}

impl GridGeometry {
    /// The grid of spacing `cell` from (x0, y0) covering [x0, x1] × [y0, y1].
    pub fn covering(x0: f64, y0: f64, x1: f64, y1: f64, cell: f64) -> Self {
        let nx = ((x1 - x0) / cell).ceil() as usize + 1;
        let ny = ((y1 - y0) / cell).ceil() as usize + 1;
        GridGeometry { x0, y0, cell, nx, ny }
    }

    /// Number of nodes, nx·ny.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// True for a grid without nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row-major index of node (i, j).
    #[inline]
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.nx + i
    }

    /// World position of node (i, j).
    #[inline]
    pub fn node(&self, i: usize, j: usize) -> (f64, f64) {
        (self.x0 + i as f64 * self.cell, self.y0 + j as f64 * self.cell)
    }

    /// The index box (i0, j0, i1, j1), inclusive, of the nodes within `r` of (x, y) along each
    /// axis, clipped to the grid.
    pub fn box_around(&self, x: f64, y: f64, r: f64) -> (usize, usize, usize, usize) {
        (
            ((x - r - self.x0) / self.cell).floor().max(0.0) as usize,
            ((y - r - self.y0) / self.cell).floor().max(0.0) as usize,
            (((x + r - self.x0) / self.cell).ceil() as usize).min(self.nx.saturating_sub(1)),
            (((y + r - self.y0) / self.cell).ceil() as usize).min(self.ny.saturating_sub(1)),
        )
    }
}

/// Heights on a regular grid, row-major (y rows, x columns), outside of which the height is that
/// of the nearest edge node.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "RawGrid")]
pub struct HeightGrid {
    /// Where the nodes lie.
    #[serde(flatten)]
    pub grid: GridGeometry,
    /// Heights [m], `ny × nx`.
    pub heights: Vec<f32>,
    /// Node gradients (∂h/∂x, ∂h/∂y) by central differences, `ny × nx`.
    #[serde(skip)]
    gradients: Vec<[f32; 2]>,
    /// 1/cell and the largest fractional indices keeping a cell inside the grid.
    #[serde(skip)]
    lookup: (f64, f64, f64),
}

/// The stored form of a grid: gradients are recomputed on load.
#[derive(Deserialize)]
struct RawGrid {
    #[serde(flatten)]
    grid: GridGeometry,
    heights: Vec<f32>,
}

impl From<RawGrid> for HeightGrid {
    fn from(r: RawGrid) -> Self {
        let g = r.grid;
        HeightGrid::new(g.x0, g.y0, g.cell, g.nx, g.ny, r.heights)
    }
}

impl HeightGrid {
    /// A grid from node heights; computes the node gradients.
    ///
    /// # Panics
    /// If `heights.len() != nx·ny` or the grid is smaller than 2 × 2.
    pub fn new(x0: f64, y0: f64, cell: f64, nx: usize, ny: usize, heights: Vec<f32>) -> Self {
        assert!(
            nx >= 2 && ny >= 2 && heights.len() == nx * ny,
            "height grid needs nx·ny ≥ 4 heights"
        );
        let mut g = HeightGrid {
            grid: GridGeometry { x0, y0, cell, nx, ny },
            heights,
            gradients: Vec::new(),
            lookup: (
                1.0 / cell,
                (nx - 1) as f64 * (1.0 - 1e-12),
                (ny - 1) as f64 * (1.0 - 1e-12),
            ),
        };
        g.compute_gradients();
        g
    }

    /// Samples `f(x, y)` at every node.
    pub fn from_fn(x0: f64, y0: f64, cell: f64, nx: usize, ny: usize, f: impl Fn(f64, f64) -> f64) -> Self {
        let grid = GridGeometry { x0, y0, cell, nx, ny };
        let mut h = Vec::with_capacity(grid.len());
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = grid.node(i, j);
                h.push(f(x, y) as f32);
            }
        }
        Self::new(x0, y0, cell, nx, ny, h)
    }

    fn compute_gradients(&mut self) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let h = |i: usize, j: usize| self.heights[j * nx + i] as f64;
        let mut g = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let (il, ir) = (i.saturating_sub(1), (i + 1).min(nx - 1));
                let (jl, jr) = (j.saturating_sub(1), (j + 1).min(ny - 1));
                let gx = (h(ir, j) - h(il, j)) / ((ir - il) as f64 * self.grid.cell);
                let gy = (h(i, jr) - h(i, jl)) / ((jr - jl) as f64 * self.grid.cell);
                g.push([gx as f32, gy as f32]);
            }
        }
        self.gradients = g;
    }

    /// Cell indices and fractions for (x, y), clamped to the grid.
    #[inline]
    fn locate(&self, x: f64, y: f64) -> (usize, usize, f64, f64) {
        let fx = ((x - self.grid.x0) / self.grid.cell).clamp(0.0, (self.grid.nx - 1) as f64);
        let fy = ((y - self.grid.y0) / self.grid.cell).clamp(0.0, (self.grid.ny - 1) as f64);
        let i = (fx as usize).min(self.grid.nx - 2);
        let j = (fy as usize).min(self.grid.ny - 2);
        (i, j, fx - i as f64, fy - j as f64)
    }

    /// Bilinear height.
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let (i, j, tx, ty) = self.locate(x, y);
        let k = j * self.grid.nx + i;
        let h = &self.heights;
        let (h00, h10, h01, h11) = (
            h[k] as f64,
            h[k + 1] as f64,
            h[k + self.grid.nx] as f64,
            h[k + self.grid.nx + 1] as f64,
        );
        (1.0 - ty) * ((1.0 - tx) * h00 + tx * h10) + ty * ((1.0 - tx) * h01 + tx * h11)
    }

    /// Bilinear height and bilinearly interpolated node gradient (continuous across cells).
    #[inline]
    pub fn height_grad(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (i, j, tx, ty) = self.locate(x, y);
        let k = j * self.grid.nx + i;
        let w = [(1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty];
        let idx = [k, k + 1, k + self.grid.nx, k + self.grid.nx + 1];
        let (mut h, mut gx, mut gy) = (0.0, 0.0, 0.0);
        for (w, &n) in w.iter().zip(&idx) {
            h += w * self.heights[n] as f64;
            gx += w * self.gradients[n][0] as f64;
            gy += w * self.gradients[n][1] as f64;
        }
        (h, gx, gy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_a_plane_exactly_and_gradients_are_continuous() {
        let g = HeightGrid::from_fn(-1.0, -2.0, 0.1, 30, 40, |x, y| 0.5 + 0.2 * x - 0.1 * y);
        for &(x, y) in &[(0.03, 0.07), (1.234, -0.5), (0.5, 0.5)] {
            let (h, gx, gy) = g.height_grad(x, y);
            assert!((h - (0.5 + 0.2 * x - 0.1 * y)).abs() < 1e-6);
            assert!((gx - 0.2).abs() < 1e-5 && (gy + 0.1).abs() < 1e-5);
        }
        // On a curved surface the interpolated gradient has no jump at a cell edge.
        let c = HeightGrid::from_fn(0.0, 0.0, 0.1, 50, 50, |x, y| (x * 2.0).sin() * (y * 3.0).cos());
        let e = 1e-9;
        let (_, a, _) = c.height_grad(1.0 - e, 1.23);
        let (_, b, _) = c.height_grad(1.0 + e, 1.23);
        assert!((a - b).abs() < 1e-6);
    }
}
