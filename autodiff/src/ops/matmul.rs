//! Matrix products through faer, on views of our row-major storage (transposes are free
//! views, never copies): the 2-D product and the ensemble batched product of eq. (18)–(19).
//!
//! Parallelism: the batched product splits its work into a fixed set of (member, row-block)
//! tasks run by rayon, each a sequential faer product. The split never depends on the thread
//! count, so results are bit-identical with 1 or many threads.

use super::blocks::{PAR_MIN_MACS, ensemble_dims, for_each_chunk, gemm, rm, rm_mut};
use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Tensor, Var};
use faer::Accum;
use faer::reborrow::ReborrowMut;

/// Row blocks per member when parallel (fixed, independent of the thread count).
const ROW_BLOCKS: usize = 2;

/// Rows per block when splitting `n` rows of a member into [`ROW_BLOCKS`] blocks.
fn block_rows(n: usize) -> usize {
    n.div_ceil(ROW_BLOCKS).max(1)
}

struct MatmulBackward;

impl<T: Float> Backward<T> for MatmulBackward {
    fn name(&self) -> &'static str {
        "matmul"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let (a, b, g) = (ctx.input(0), ctx.input(1), ctx.grad_output());
        let (m, k, n) = (a.dims()[0], a.dims()[1], b.dims()[1]);
        if ctx.wants_grad(0) {
            // ∂L/∂A = G Bᵀ
            let ga = ctx.grad_mut(0);
            gemm(
                rm_mut(ga.data_mut(), m, k),
                Accum::Add,
                rm(g.data(), m, n),
                rm(b.data(), k, n).transpose(),
            );
        }
        if ctx.wants_grad(1) {
            // ∂L/∂B = Aᵀ G
            let gb = ctx.grad_mut(1);
            gemm(
                rm_mut(gb.data_mut(), k, n),
                Accum::Add,
                rm(a.data(), m, k).transpose(),
                rm(g.data(), m, n),
            );
        }
    }
}

/// Batched product `[B,N,I] × [B,I,O]`, or the shared-input case `[N,I] × [B,I,O]`.
struct BmmBackward {
    shared_input: bool,
}

impl<T: Float> Backward<T> for BmmBackward {
    fn name(&self) -> &'static str {
        "ensemble_matmul"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let (x, w, g) = (ctx.input(0), ctx.input(1), ctx.grad_output());
        let (nb, ni, no) = (w.dims()[0], w.dims()[1], w.dims()[2]);
        let n = g.dims()[1];
        let parallel = nb * n * ni * no >= PAR_MIN_MACS;
        let (xd, wd, gd) = (x.data(), w.data(), g.data());
        if ctx.wants_grad(0) {
            let gx = ctx.grad_mut(0).data_mut();
            let rows = block_rows(n);
            if self.shared_input {
                // ∂L/∂X = Σ_b G_b W_bᵀ, summed over members in a fixed order per row block.
                let task = |blk: usize, dst: &mut [T]| {
                    let r0 = blk * rows;
                    let len = dst.len() / ni;
                    let mut dst = rm_mut(dst, len, ni);
                    for b in 0..nb {
                        let gb = rm(&gd[(b * n + r0) * no..][..len * no], len, no);
                        let wb = rm(&wd[b * ni * no..][..ni * no], ni, no);
                        gemm(dst.rb_mut(), Accum::Add, gb, wb.transpose());
                    }
                };
                for_each_chunk(gx, rows * ni, parallel, task);
            } else {
                // ∂L/∂X_b = G_b W_bᵀ
                let task = |b: usize, gxb: &mut [T]| {
                    let wb = rm(&wd[b * ni * no..][..ni * no], ni, no);
                    for (blk, dst) in gxb.chunks_mut(rows * ni).enumerate() {
                        let len = dst.len() / ni;
                        let gb = rm(&gd[(b * n + blk * rows) * no..][..len * no], len, no);
                        gemm(rm_mut(dst, len, ni), Accum::Add, gb, wb.transpose());
                    }
                };
                for_each_chunk(gx, n * ni, parallel, task);
            }
        }
        if ctx.wants_grad(1) {
            // ∂L/∂W_b = X_bᵀ G_b
            let gw = ctx.grad_mut(1).data_mut();
            let shared = self.shared_input;
            let task = |b: usize, gwb: &mut [T]| {
                let xb = if shared { xd } else { &xd[b * n * ni..][..n * ni] };
                let gb = rm(&gd[b * n * no..][..n * no], n, no);
                gemm(rm_mut(gwb, ni, no), Accum::Add, rm(xb, n, ni).transpose(), gb);
            };
            for_each_chunk(gw, ni * no, parallel, task);
        }
    }
}

impl<T: Float> Graph<T> {
    /// Matrix product `[M,K] × [K,N] → [M,N]`. ∂/∂A = G Bᵀ, ∂/∂B = Aᵀ G.
    ///
    /// # Panics
    /// If either input is not 2-D or the inner dimensions differ.
    #[track_caller]
    pub fn matmul(&mut self, a: Var, b: Var) -> Var {
        let (sa, sb) = (self.shape(a), self.shape(b));
        assert!(
            sa.rank() == 2 && sb.rank() == 2 && sa.dim(1) == sb.dim(0),
            "matmul: shapes {sa} and {sb} do not multiply"
        );
        let (m, k, n) = (sa.dim(0), sa.dim(1), sb.dim(1));
        let mut out = Tensor::zeros(&[m, n]);
        gemm(
            rm_mut(out.data_mut(), m, n),
            Accum::Replace,
            rm(self.value(a).data(), m, k),
            rm(self.value(b).data(), k, n),
        );
        self.push_op(out, &[a, b], MatmulBackward)
    }

    /// Ensemble batched product, eq. (19): `o_b = z_b W_b` for every member b.
    ///
    /// `x` is `[B,N,I]` (one input batch per member) or `[N,I]` (the same input for all
    /// members, broadcast); `w` is `[B,I,O]`; the result is `[B,N,O]`.
    /// ∂/∂X_b = G_b W_bᵀ (summed over b for a shared input), ∂/∂W_b = X_bᵀ G_b.
    ///
    /// # Panics
    /// If the shapes do not line up.
    #[track_caller]
    pub fn ensemble_matmul(&mut self, x: Var, w: Var) -> Var {
        let (sx, sw) = (self.shape(x), self.shape(w));
        let (nb, n, ni, no, shared_input) = ensemble_dims("ensemble_matmul", &sx, &sw);
        let mut out = Tensor::zeros(&[nb, n, no]);
        let (xd, wd) = (self.value(x).data(), self.value(w).data());
        let rows = block_rows(n);
        let task = |b: usize, ob: &mut [T]| {
            let xb = if shared_input {
                xd
            } else {
                &xd[b * n * ni..][..n * ni]
            };
            let wb = rm(&wd[b * ni * no..][..ni * no], ni, no);
            for (blk, dst) in ob.chunks_mut(rows * no).enumerate() {
                let len = dst.len() / no;
                let xr = rm(&xb[blk * rows * ni..][..len * ni], len, ni);
                gemm(rm_mut(dst, len, no), Accum::Replace, xr, wb);
            }
        };
        for_each_chunk(out.data_mut(), n * no, nb * n * ni * no >= PAR_MIN_MACS, task);
        self.push_op(out, &[x, w], BmmBackward { shared_input })
    }
}

#[cfg(test)]
mod tests {
    use crate::testing::{check, uniform};
    use crate::{Graph, Tensor};

    #[test]
    fn matmul_matches_finite_differences() {
        for (m, k, n) in [(3, 5, 2), (1, 4, 3), (4, 1, 4), (6, 6, 6)] {
            let a = uniform(&[m, k], -1.0, 1.0, 10);
            let b = uniform(&[k, n], -1.0, 1.0, 11);
            check(|g, v| g.matmul(v[0], v[1]), &[&a, &b]);
        }
    }

    #[test]
    fn ensemble_matmul_matches_finite_differences() {
        // (B, N, I, O); the last case is large enough to take the parallel path.
        for (b, n, i, o) in [(3, 4, 5, 2), (1, 1, 3, 2), (5, 2, 3, 6), (2, 64, 16, 32)] {
            let x = uniform(&[b, n, i], -1.0, 1.0, 12);
            let shared = uniform(&[n, i], -1.0, 1.0, 13);
            let w = uniform(&[b, i, o], -1.0, 1.0, 14);
            check(|g, v| g.ensemble_matmul(v[0], v[1]), &[&x, &w]);
            check(|g, v| g.ensemble_matmul(v[0], v[1]), &[&shared, &w]);
        }
    }

    #[test]
    fn ensemble_matmul_equals_per_member_matmul() {
        let x = uniform(&[3, 70, 9], -1.0, 1.0, 15);
        let w = uniform(&[3, 9, 40], -1.0, 1.0, 16);
        let mut g = Graph::<f64>::untracked();
        let (xv, wv) = (g.constant(x.clone()), g.constant(w.clone()));
        let y = g.ensemble_matmul(xv, wv);
        for b in 0..3 {
            let xb = g.constant(Tensor::from_vec(&[70, 9], x.data()[b * 630..][..630].to_vec()));
            let wb = g.constant(Tensor::from_vec(&[9, 40], w.data()[b * 360..][..360].to_vec()));
            let yb = g.matmul(xb, wb);
            let batched = &g.value(y).data()[b * 2800..][..2800];
            for (p, q) in batched.iter().zip(g.value(yb).data()) {
                assert!((p - q).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn matmul_hand_value() {
        // [1 2; 3 4]·[5; 6] = [17; 39]; with L = Σ out, ∂L/∂A = 1·Bᵀ = [5 6; 5 6].
        let mut g = Graph::<f64>::new();
        let a = g.param(Tensor::from_vec(&[2, 2], vec![1.0, 2.0, 3.0, 4.0]));
        let b = g.constant(Tensor::from_vec(&[2, 1], vec![5.0, 6.0]));
        let c = g.matmul(a, b);
        assert_eq!(g.value(c).data(), &[17.0, 39.0]);
        let l = g.sum(c);
        let grads = g.backward(l).unwrap();
        assert_eq!(grads.get(a).unwrap().data(), &[5.0, 6.0, 5.0, 6.0]);
    }

    #[test]
    #[should_panic(expected = "matmul: shapes [2, 3] and [2, 3] do not multiply")]
    fn mismatched_inner_dims_panic() {
        let mut g = Graph::<f64>::new();
        let a = g.constant(Tensor::zeros(&[2, 3]));
        g.matmul(a, a);
    }
}
