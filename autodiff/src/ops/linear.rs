//! The fused ensemble linear layer of eq. (18)–(19), `o_b = act(z_b W_b + b_b)` for every
//! member b, as one op: one faer product per (member, row block), with the bias and the
//! activation applied in place while the block is still in cache, and a hand-written backward.
//! Equivalent to `ensemble_matmul` → `add` → `relu`, but with a third of the nodes and none of
//! their temporaries; training spends its time in the products.
//!
//! Work is split into a fixed set of (member, row block) tasks independent of the thread count,
//! and per-block weight-gradient partials are summed in block order, so results are
//! bit-identical with 1 or many threads.

use super::blocks::{PAR_MIN_MACS, ensemble_dims, for_each_chunk, gemm, rm, rm_mut};
use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Var};
use faer::Accum;

/// Activation applied by [`Graph::ensemble_linear`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Activation {
    /// o = z W + b.
    Identity,
    /// o = max(z W + b, 0).
    Relu,
}

/// Rows per task: members are split into row blocks of this size so 2 cores stay balanced with
/// B = 5 members (10 tasks instead of 5). A caller that runs the layer's blocks itself (penn's
/// fused training step) splits at the same rows, so its products are the same products.
pub const BLOCK_ROWS: usize = 128;

/// One (member, row block) of the forward, `out = act(x·w + bias)`: `x` `[len, I]`, `w` `[I, O]`,
/// `bias` `[O]`, `out` `[len, O]`. [`Graph::ensemble_linear`] runs exactly this per block.
pub fn block_forward<T: Float>(x: &[T], w: &[T], bias: &[T], activation: Activation, out: &mut [T]) {
    let no = bias.len();
    let (ni, len) = (w.len() / no, out.len() / no);
    gemm(
        rm_mut(out, len, no),
        Accum::Replace,
        rm(x, len, ni),
        rm(w, ni, no),
    );
    let relu = activation == Activation::Relu;
    for row in out.chunks_exact_mut(no) {
        for (v, &c) in row.iter_mut().zip(bias) {
            let s = *v + c;
            *v = if relu { s.max(T::ZERO) } else { s };
        }
    }
}

/// G' = G ⊙ act′ of a block from its output `y` (for ReLU act′ = 1[y > 0]), into `masked`.
pub fn block_mask<T: Float>(g: &[T], y: &[T], activation: Activation, masked: &mut [T]) {
    if activation == Activation::Relu {
        for ((m, &g), &y) in masked.iter_mut().zip(g).zip(y) {
            *m = if y > T::ZERO { g } else { T::ZERO };
        }
    } else {
        masked.copy_from_slice(g);
    }
}

/// A block's partials of ∂L/∂W = Xᵀ G' (into `pw`, `[I, O]`) and ∂L/∂b = Σ_rows G' (into `pb`,
/// `[O]`) from its input `x` `[len, I]` and masked gradient `masked` `[len, O]`.
pub fn block_weight_grad<T: Float>(x: &[T], masked: &[T], pw: &mut [T], pb: &mut [T]) {
    let no = pb.len();
    let (ni, len) = (pw.len() / no, masked.len() / no);
    pb.fill(T::ZERO);
    gemm(
        rm_mut(pw, ni, no),
        Accum::Replace,
        rm(x, len, ni).transpose(),
        rm(masked, len, no),
    );
    for row in masked.chunks_exact(no) {
        for (p, &v) in pb.iter_mut().zip(row) {
            *p += v;
        }
    }
}

/// A block's ∂L/∂X = G' Wᵀ into `dst` `[len, I]` from `masked` `[len, O]` and `w` `[I, O]`,
/// added to `dst` when `add` (else overwriting it).
pub fn block_input_grad<T: Float>(masked: &[T], w: &[T], outputs: usize, add: bool, dst: &mut [T]) {
    let (len, ni) = (masked.len() / outputs, w.len() / outputs);
    let accum = if add { Accum::Add } else { Accum::Replace };
    gemm(
        rm_mut(dst, len, ni),
        accum,
        rm(masked, len, outputs),
        rm(w, ni, outputs).transpose(),
    );
}

/// Layer dimensions: `members` B, `rows` N, `inputs` I, `outputs` O.
#[derive(Clone, Copy)]
struct Dims {
    members: usize,
    rows: usize,
    inputs: usize,
    outputs: usize,
    shared_input: bool,
}

impl Dims {
    fn blocks_per_member(&self) -> usize {
        self.rows.div_ceil(BLOCK_ROWS).max(1)
    }
    fn parallel(&self) -> bool {
        self.members * self.rows * self.inputs * self.outputs >= PAR_MIN_MACS
    }
    /// Input rows of member `b`, rows `r0..r0+len`.
    fn x_block<'a, T>(&self, x: &'a [T], b: usize, r0: usize, len: usize) -> &'a [T] {
        let base = if self.shared_input {
            0
        } else {
            b * self.rows * self.inputs
        };
        &x[base + r0 * self.inputs..][..len * self.inputs]
    }
}

/// Runs `f(member, first_row, rows_chunk)` over `data` laid out `[B, N, width]`, split per member
/// into blocks of [`BLOCK_ROWS`] rows (never straddling members), in parallel when worthwhile.
fn for_each_block<T: Send>(
    data: &mut [T],
    d: Dims,
    width: usize,
    f: impl Fn(usize, usize, &mut [T]) + Sync + Send,
) {
    let member = d.rows * width;
    let f = &f;
    for_each_chunk(data, member, d.parallel(), |b, m| {
        for_each_chunk(m, BLOCK_ROWS * width, d.parallel(), |blk, c| {
            f(b, blk * BLOCK_ROWS, c)
        });
    });
}

struct EnsembleLinearBackward {
    dims: Dims,
    activation: Activation,
}

impl<T: Float> Backward<T> for EnsembleLinearBackward {
    fn name(&self) -> &'static str {
        "ensemble_linear"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let d = self.dims;
        let (x, w, y, g) = (
            ctx.input(0).data(),
            ctx.input(1).data(),
            ctx.output().data(),
            ctx.grad_output().data(),
        );
        let (ni, no) = (d.inputs, d.outputs);
        // G' = G ⊙ act'(pre-activation); for ReLU act' = 1[y > 0], read off the output.
        let mut masked = ctx.scratch_any(g.len());
        for_each_chunk(&mut masked, BLOCK_ROWS * no, d.parallel(), |blk, m| {
            let at = blk * BLOCK_ROWS * no;
            block_mask(&g[at..][..m.len()], &y[at..][..m.len()], self.activation, m);
        });
        let blocks = d.blocks_per_member();
        let block_of = |task: usize| (task / blocks, (task % blocks) * BLOCK_ROWS);

        if ctx.wants_grad(1) || ctx.wants_grad(2) {
            // Per (member, block) partials of ∂L/∂W_b = X_bᵀ G'_b and ∂L/∂b_b = Σ_rows G'_b.
            let mut partial = ctx.scratch_any(d.members * blocks * (ni * no + no));
            for_each_chunk(&mut partial, ni * no + no, d.parallel(), |task, out| {
                let (b, r0) = block_of(task);
                let len = BLOCK_ROWS.min(d.rows - r0);
                let gb = &masked[(b * d.rows + r0) * no..][..len * no];
                let (pw, pb) = out.split_at_mut(ni * no);
                block_weight_grad(d.x_block(x, b, r0, len), gb, pw, pb);
            });
            for (wanted, input, offset, width) in [
                (ctx.wants_grad(1), 1, 0, ni * no),
                (ctx.wants_grad(2), 2, ni * no, no),
            ] {
                if !wanted {
                    continue;
                }
                // Each member's partials are added in block order (members in parallel).
                let acc = ctx.grad_mut(input).data_mut();
                for_each_chunk(acc, width, d.parallel(), |b, acc| {
                    for p in partial[b * blocks * (ni * no + no)..]
                        .chunks_exact(ni * no + no)
                        .take(blocks)
                    {
                        for (a, &v) in acc.iter_mut().zip(&p[offset..][..width]) {
                            *a += v;
                        }
                    }
                });
            }
            ctx.recycle(partial);
        }
        if ctx.wants_grad(0) {
            // ∂L/∂X_b = G'_b W_bᵀ (summed over members, in order, for a shared input).
            let (gx, fresh) = ctx.grad_for_write(0);
            let gx = gx.data_mut();
            if d.shared_input {
                for_each_chunk(gx, BLOCK_ROWS * ni, d.parallel(), |blk, dst| {
                    let (r0, len) = (blk * BLOCK_ROWS, dst.len() / ni);
                    for b in 0..d.members {
                        let gb = &masked[(b * d.rows + r0) * no..][..len * no];
                        block_input_grad(gb, &w[b * ni * no..][..ni * no], no, b > 0 || !fresh, dst);
                    }
                });
            } else {
                for_each_block(gx, d, ni, |b, r0, dst| {
                    let len = dst.len() / ni;
                    let gb = &masked[(b * d.rows + r0) * no..][..len * no];
                    block_input_grad(gb, &w[b * ni * no..][..ni * no], no, !fresh, dst);
                });
            }
        }
        ctx.recycle(masked);
    }
}

impl<T: Float> Graph<T> {
    /// Fused ensemble linear layer, eq. (18)–(19): `o_b = act(z_b W_b + b_b)` for each member b.
    ///
    /// `x` is `[B,N,I]` (one batch per member) or `[N,I]` (shared by all members); `w` is
    /// `[B,I,O]`; `bias` is `[B,O]`; the result is `[B,N,O]`. With G' = G ⊙ act′:
    /// ∂/∂W_b = X_bᵀ G'_b, ∂/∂b_b = Σₙ G'_b, ∂/∂X_b = G'_b W_bᵀ (summed over b if shared).
    ///
    /// # Panics
    /// If the shapes do not line up.
    #[track_caller]
    pub fn ensemble_linear(&mut self, x: Var, w: Var, bias: Var, activation: Activation) -> Var {
        let (sx, sw, sb) = (self.shape(x), self.shape(w), self.shape(bias));
        let (nb, rows, ni, no, shared_input) = ensemble_dims("ensemble_linear", &sx, &sw);
        assert!(
            sb.dims() == [nb, no],
            "ensemble_linear: bias {sb} must be [{nb}, {no}] for weights {sw}"
        );
        let dims = Dims {
            members: nb,
            rows,
            inputs: ni,
            outputs: no,
            shared_input,
        };
        let mut out = self.alloc_any(&[nb, dims.rows, no]);
        {
            let (xd, wd, bd) = (
                self.value(x).data(),
                self.value(w).data(),
                self.value(bias).data(),
            );
            for_each_block(out.data_mut(), dims, no, |b, r0, dst| {
                let len = dst.len() / no;
                let (wb, bb) = (&wd[b * ni * no..][..ni * no], &bd[b * no..][..no]);
                block_forward(dims.x_block(xd, b, r0, len), wb, bb, activation, dst);
            });
        }
        self.push_op(out, &[x, w, bias], EnsembleLinearBackward { dims, activation })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Tensor;
    use crate::testing::{check, uniform};

    /// (B, N, I, O): non-square, batch 1, one member, and a case with several row blocks
    /// (N = 300 > BLOCK_ROWS, not a multiple of it) on the parallel path.
    const CASES: [(usize, usize, usize, usize); 4] =
        [(3, 4, 5, 2), (1, 1, 3, 2), (5, 2, 3, 6), (2, 300, 6, 7)];

    #[test]
    fn ensemble_linear_matches_finite_differences() {
        for (k, (b, n, i, o)) in CASES.into_iter().enumerate() {
            let seed = 70 + 10 * k as u64;
            // Central differences across the ReLU kink are meaningless, so this check holds only
            // while no pre-activation lies within the finite-difference step of 0: with these
            // seeds none does.
            let x = uniform(&[b, n, i], -1.0, 1.0, seed);
            let shared = uniform(&[n, i], -1.0, 1.0, seed + 1);
            let w = uniform(&[b, i, o], -1.0, 1.0, seed + 2);
            let bias = uniform(&[b, o], -1.0, 1.0, seed + 3);
            for act in [Activation::Identity, Activation::Relu] {
                check(|g, v| g.ensemble_linear(v[0], v[1], v[2], act), &[&x, &w, &bias]);
                check(
                    |g, v| g.ensemble_linear(v[0], v[1], v[2], act),
                    &[&shared, &w, &bias],
                );
            }
        }
    }

    #[test]
    fn input_used_twice_accumulates_both_gradients() {
        // The first backward writes a fresh accumulator with Accum::Replace, the second adds.
        let x = uniform(&[3, 4, 5], -1.0, 1.0, 1);
        let w1 = uniform(&[3, 5, 2], -1.0, 1.0, 2);
        let w2 = uniform(&[3, 5, 2], -1.0, 1.0, 3);
        let b = uniform(&[3, 2], -1.0, 1.0, 4);
        for shared in [false, true] {
            let x = if shared {
                uniform(&[4, 5], -1.0, 1.0, 5)
            } else {
                x.clone()
            };
            check(
                |g, v| {
                    let p = g.ensemble_linear(v[0], v[1], v[3], Activation::Identity);
                    let q = g.ensemble_linear(v[0], v[2], v[3], Activation::Relu);
                    g.add(p, q)
                },
                &[&x, &w1, &w2, &b],
            );
        }
    }

    #[test]
    fn reset_graph_reproduces_gradients_exactly() {
        let x = uniform(&[200, 6], -1.0, 1.0, 6);
        let w = uniform(&[5, 6, 7], -1.0, 1.0, 7);
        let b = uniform(&[5, 7], -1.0, 1.0, 8);
        let mut g = Graph::<f64>::new();
        let run = |g: &mut Graph<f64>| {
            g.reset();
            let (xv, wv, bv) = (g.param_copy(&x), g.param_copy(&w), g.param_copy(&b));
            let y = g.ensemble_linear(xv, wv, bv, Activation::Relu);
            let l = g.sum(y);
            let grads = g.backward(l).unwrap();
            let out: Vec<Tensor<f64>> = [xv, wv, bv]
                .iter()
                .map(|&v| grads.get(v).unwrap().clone())
                .collect();
            g.recycle(grads);
            out
        };
        let first = run(&mut g);
        let second = run(&mut g);
        assert_eq!(first, second);
    }

    #[test]
    fn ensemble_linear_equals_the_composed_ops() {
        for (b, n, i, o) in CASES {
            let x = uniform(&[n, i], -1.0, 1.0, 1);
            let w = uniform(&[b, i, o], -1.0, 1.0, 2);
            let bias = uniform(&[b, o], -1.0, 1.0, 3);
            let mut g = Graph::<f64>::untracked();
            let (xv, wv) = (g.constant(x), g.constant(w));
            let bv = g.constant(bias.clone());
            let fused = g.ensemble_linear(xv, wv, bv, Activation::Relu);
            let p = g.ensemble_matmul(xv, wv);
            let b3 = g.constant(bias.reshape(&[b, 1, o]));
            let s = g.add(p, b3);
            let composed = g.relu(s);
            assert!(g.value(fused).max_abs_diff(g.value(composed)) < 1e-12);
        }
    }

    #[test]
    #[should_panic(expected = "ensemble_linear: bias [3, 2] must be [3, 4] for weights [3, 5, 4]")]
    fn bias_shape_is_checked() {
        let mut g = Graph::<f64>::new();
        let x = g.constant(Tensor::zeros(&[2, 5]));
        let w = g.constant(Tensor::zeros(&[3, 5, 4]));
        let b = g.constant(Tensor::zeros(&[3, 2]));
        g.ensemble_linear(x, w, b, Activation::Identity);
    }
}
