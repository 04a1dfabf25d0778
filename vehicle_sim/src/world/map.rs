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
        self.patch_with(x, y, yaw, cells, spacing, out, true);
    }

    /// [`ElevationMap::patch`], with the vectorized row gather or (`simd` false, the reference
    /// the tests compare it with) without.
    #[allow(clippy::too_many_arguments)] // the patch's pose and size, and the switch
    fn patch_with(&self, x: f32, y: f32, yaw: f32, cells: usize, spacing: f32, out: &mut [f32], simd: bool) {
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
        // The lookups index in 32 bits (vectorized below).
        let inside = inside && self.heights.len() < i32::MAX as usize;
        for r in 0..cells {
            let (rx, ry) = (gx0 + r as f32 * drx, gy0 + r as f32 * dry);
            let row = &mut out[r * cells..][..cells];
            if inside {
                self.row_inside((rx, ry, dqx, dqy), centre, row, simd);
            } else {
                for (q, v) in row.iter_mut().enumerate() {
                    *v = self.height_at_grid(rx + q as f32 * dqx, ry + q as f32 * dqy) - centre;
                }
            }
        }
    }

    /// One row of a patch whose nodes all lie inside the map (with a cell of slack, and fewer
    /// than 2³¹ heights): node q at grid coordinates (rx + q·dqx, ry + q·dqy), bilinear, minus
    /// `centre`. With AVX2 (and `simd`) eight nodes at a time by gathers, each the same IEEE
    /// operations as the scalar loop (no fused multiply-adds), so the values are its bits.
    #[inline]
    fn row_inside(&self, (rx, ry, dqx, dqy): (f32, f32, f32, f32), centre: f32, row: &mut [f32], simd: bool) {
        let (nx, h) = (self.grid.nx, self.heights.as_slice());
        // SAFETY: AVX2 is enabled for the whole build (the `cfg`); the caller's `inside` bounds
        // every node's cell and its neighbours inside `h` (see `row_inside_avx2`).
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        let done = if simd {
            unsafe { row_inside_avx2(h, nx, (rx, ry, dqx, dqy), centre, row) }
        } else {
            0
        };
        #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
        let done = {
            let _ = simd;
            0
        };
        for (q, v) in row.iter_mut().enumerate().skip(done) {
            // Non-negative up to rounding (`as` truncates −0.0… to 0): truncation is the floor.
            let gx = rx + q as f32 * dqx;
            let gy = ry + q as f32 * dqy;
            let (i, j) = (gx as i32, gy as i32);
            let (tx, ty) = (gx - i as f32, gy - j as f32);
            let k = (j as u32 * nx as u32 + i as u32) as usize;
            debug_assert!(k + nx + 1 < h.len());
            // SAFETY: `inside` bounds every node's (i, j) by (nx − 2, ny − 2) (see `patch`), so
            // k + nx + 1 ≤ (ny − 2)·nx + nx − 1 < nx·ny = h.len().
            let (h00, h10, h01, h11) = unsafe {
                (
                    *h.get_unchecked(k),
                    *h.get_unchecked(k + 1),
                    *h.get_unchecked(k + nx),
                    *h.get_unchecked(k + nx + 1),
                )
            };
            *v = (1.0 - ty) * ((1.0 - tx) * h00 + tx * h10) + ty * ((1.0 - tx) * h01 + tx * h11) - centre;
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

/// Eight nodes at a time of [`ElevationMap::row_inside`]'s row, by AVX2 gathers; returns how
/// many nodes it filled (a multiple of 8; the scalar loop does the rest).
///
/// # Safety
/// AVX2 must be available, and every node of the row must lie inside the map with a cell of
/// slack (so its four lookups k, k + 1, k + nx, k + nx + 1 are below `h.len()` < 2³¹).
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[target_feature(enable = "avx2")]
unsafe fn row_inside_avx2(
    h: &[f32],
    nx: usize,
    (rx, ry, dqx, dqy): (f32, f32, f32, f32),
    centre: f32,
    row: &mut [f32],
) -> usize {
    use std::arch::x86_64::*;
    let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
    let (vrx, vry, vdqx, vdqy) = (
        _mm256_set1_ps(rx),
        _mm256_set1_ps(ry),
        _mm256_set1_ps(dqx),
        _mm256_set1_ps(dqy),
    );
    let (one, vc, vnx) = (
        _mm256_set1_ps(1.0),
        _mm256_set1_ps(centre),
        _mm256_set1_epi32(nx as i32),
    );
    let (down, order) = (
        _mm_set1_epi32(nx as i32),
        _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7),
    );
    let full = row.len() / 8 * 8;
    for (c, out) in row[..full].chunks_exact_mut(8).enumerate() {
        // q as f32 for the eight nodes (exact: q < 2²⁴), then the scalar loop's operations.
        let q = _mm256_add_ps(_mm256_set1_ps((c * 8) as f32), lanes);
        let gx = _mm256_add_ps(vrx, _mm256_mul_ps(q, vdqx));
        let gy = _mm256_add_ps(vry, _mm256_mul_ps(q, vdqy));
        let (i, j) = (_mm256_cvttps_epi32(gx), _mm256_cvttps_epi32(gy));
        let tx = _mm256_sub_ps(gx, _mm256_cvtepi32_ps(i));
        let ty = _mm256_sub_ps(gy, _mm256_cvtepi32_ps(j));
        let k = _mm256_add_epi32(_mm256_mullo_epi32(j, vnx), i);
        // Each node's two neighbours along x are adjacent in memory: one 64-bit gather lane
        // fetches both, four nodes per gather. Gathers take nodes (0, 1, 4, 5) and (2, 3, 6, 7),
        // so that the even/odd split of each pair of gathers (within 128-bit halves) puts the
        // nodes back in order.
        let k = _mm256_permutevar8x32_epi32(k, order);
        let (ka, kb) = (_mm256_castsi256_si128(k), _mm256_extracti128_si256::<1>(k));
        let (ka1, kb1) = (_mm_add_epi32(ka, down), _mm_add_epi32(kb, down));
        let p = h.as_ptr() as *const i64;
        // SAFETY: the caller guarantees every k + {0, 1, nx, nx + 1} indexes `h`, so the eight
        // bytes at k and at k + nx are inside it.
        let [a0, b0, a1, b1] =
            unsafe { [ka, kb, ka1, kb1].map(|idx| _mm256_castsi256_ps(_mm256_i32gather_epi64::<4>(p, idx))) };
        let (h00, h10) = (
            _mm256_shuffle_ps::<0x88>(a0, b0),
            _mm256_shuffle_ps::<0xDD>(a0, b0),
        );
        let (h01, h11) = (
            _mm256_shuffle_ps::<0x88>(a1, b1),
            _mm256_shuffle_ps::<0xDD>(a1, b1),
        );
        let (mx, my) = (_mm256_sub_ps(one, tx), _mm256_sub_ps(one, ty));
        let near = _mm256_add_ps(_mm256_mul_ps(mx, h00), _mm256_mul_ps(tx, h10));
        let far = _mm256_add_ps(_mm256_mul_ps(mx, h01), _mm256_mul_ps(tx, h11));
        let v = _mm256_add_ps(_mm256_mul_ps(my, near), _mm256_mul_ps(ty, far));
        // SAFETY: `out` holds 8 f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), _mm256_sub_ps(v, vc)) };
    }
    full
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vectorized row gather gives the scalar loop's bits, for rows of a multiple of 8
    /// nodes and not, at headings all round, on a rough random map.
    #[test]
    fn the_vectorized_patch_is_the_scalar_patch_bit_for_bit() {
        let (nx, ny) = (300, 200);
        let map = ElevationMap {
            grid: GridGeometry {
                x0: -10.0,
                y0: -5.0,
                cell: 0.1,
                nx,
                ny,
            },
            heights: (0..nx * ny)
                .map(|k| ((k * 7919 % 1000) as f32 * 0.001 - 0.5) * ((k % nx) as f32 * 0.05).sin())
                .collect(),
        };
        for cells in [32, 13, 8, 1] {
            let (mut fast, mut slow) = (vec![0.0; cells * cells], vec![0.0; cells * cells]);
            for n in 0..200 {
                let t = n as f32;
                let (x, y, yaw) = (-5.0 + 0.1 * t, 0.05 * t - 2.0, 0.37 * t);
                map.patch_with(x, y, yaw, cells, 0.1, &mut fast, true);
                map.patch_with(x, y, yaw, cells, 0.1, &mut slow, false);
                let same = fast.iter().zip(&slow).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "cells {cells}, pose {n}");
                map.patch(x, y, yaw, cells, 0.1, &mut slow);
                assert_eq!(fast, slow);
            }
        }
    }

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
