//! Recurrent cells for every ensemble member at once: the GRU and LSTM cells that the appendix's
//! model ablation puts in place of the PENN's first layer.
//!
//! Two fused ensemble linear layers give all gate pre-activations (`x W_x + b_x` and
//! `h W_h + b_h`, the gates side by side in the last axis); one fused op then forms the gates and
//! the new state, forward and backward in one pass over the elements ([`Graph::gru_cell`],
//! [`Graph::lstm_cell`]), in place of the ~12 (GRU) and ~14 (LSTM) small element-wise ops of the
//! composed cells ([`Graph::gru_cell_composed`], [`Graph::lstm_cell_composed`]), which stay as
//! the reference: every value and gradient of a fused cell is the composed cell's, bit for bit
//! in f32 and f64 (each quantity is the same sequence of IEEE operations; tests), and both are
//! gradient-checked against finite differences. The fused op's output holds the new state and
//! the gates its backward needs (`[h', r, z, n]`, `[h', c', i, f, g, o, tanh c']`, so they live
//! in the graph's pooled memory), and the cell returns slices of it. The per-row functions
//! ([`gru_row`], [`lstm_row`] and their backwards) are public: penn's fused training step runs
//! them on its own row blocks. In f32 the gates' sigmoid and tanh are [`Float::sigmoid`] and
//! [`Float::tanh`], vectorizable polynomials. The price is measured in `experiments bench`
//! (`gru_train_epoch_s`, `lstm_train_epoch_s` beside `mlp_l2_train_epoch_s`, B = 1, 29 400
//! transitions).
//!
//! Shapes: `x` is `[B,N,I]` (or `[N,I]`, shared by the members), `h` and `c` are `[B,N,D]`,
//! `w_x` is `[B,I,G·D]`, `w_h` is `[B,D,G·D]`, `b_x`, `b_h` are `[B,G·D]`, with G = 3 gates for
//! the GRU and 4 for the LSTM.

use super::linear::Activation;
use crate::scalar::sigmoid;
use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Tensor, Var};

/// The weights of one recurrent cell, as graph variables (see the module docs for shapes).
#[derive(Clone, Copy, Debug)]
pub struct CellWeights {
    /// Input-to-gates weights `[B,I,G·D]`.
    pub w_x: Var,
    /// Input-side gate biases `[B,G·D]`.
    pub b_x: Var,
    /// Hidden-to-gates weights `[B,D,G·D]`.
    pub w_h: Var,
    /// Hidden-side gate biases `[B,G·D]`.
    pub b_h: Var,
}

/// Gate blocks of a GRU cell's pre-activations (r, z, n), in units of the hidden width D.
pub const GRU_GATES: usize = 3;
/// Width of a fused GRU cell's packed output `[h', r, z, n]`, in units of D.
pub const GRU_PACKED: usize = 4;
/// Gate blocks of an LSTM cell's pre-activations (i, f, g, o), in units of D.
pub const LSTM_GATES: usize = 4;
/// Width of a fused LSTM cell's packed output `[h', c', i, f, g, o, tanh c']`, in units of D.
pub const LSTM_PACKED: usize = 7;

/// One row of the fused GRU step ([`Graph::gru_cell`] runs exactly this per row): from the
/// row's x-side and h-side gate pre-activations `xr`, `hr` (`[3D]`) and its state `h` (`[D]`),
/// the packed row `[h', r, z, n]` (`[4D]`) in `o`.
pub fn gru_row<T: Float>(xr: &[T], hr: &[T], h: &[T], o: &mut [T]) {
    let d = h.len();
    // Gate blocks as slices of length D, so the loop has no bounds checks and vectorizes.
    let (xr, xz, xn) = thirds(xr, d);
    let (ar, az, an) = thirds(hr, d);
    let (oh, rest) = o[..4 * d].split_at_mut(d);
    let (or, rest) = rest.split_at_mut(d);
    let (oz, on) = rest.split_at_mut(d);
    // The composed cell's operations, each element's in its order, in two passes: the gates r
    // and z first, then n and h', which wait on r (see `lstm_row`).
    for j in 0..d {
        or[j] = sigmoid(xr[j] + ar[j]);
        oz[j] = sigmoid(xz[j] + az[j]);
    }
    for j in 0..d {
        let n = (xn[j] + or[j] * an[j]).tanh();
        let hmn = h[j] - n;
        (oh[j], on[j]) = (n + oz[j] * hmn, n);
    }
}

/// The three gate blocks of a GRU row, each `[D]`.
#[inline(always)]
fn thirds<T>(v: &[T], d: usize) -> (&[T], &[T], &[T]) {
    (&v[..d], &v[d..2 * d], &v[2 * d..3 * d])
}

/// The backward of [`gru_row`]: from the packed row `o`, the gradient `go` of h' (`[D]`), the
/// h-side pre-activations `hr` and the state `h`, the gradients of the x-side pre-activations
/// (`[3D]`), of the h-side ones (`[3D]`) and of h (`[D]`), written (not added) to `grads`.
pub fn gru_row_backward<T: Float>(
    o: &[T],
    go: &[T],
    hr: &[T],
    h: &[T],
    (dx, dhh, dh): (&mut [T], &mut [T], &mut [T]),
) {
    let d = h.len();
    let (_, or, oz) = thirds(o, d);
    let on = &o[3 * d..4 * d];
    let (go, an, dh) = (&go[..d], &hr[2 * d..3 * d], &mut dh[..d]);
    let (dxr, rest) = dx[..3 * d].split_at_mut(d);
    let (dxz, dxn) = rest.split_at_mut(d);
    let (dhr, rest) = dhh[..3 * d].split_at_mut(d);
    let (dhz, dhnn) = rest.split_at_mut(d);
    for j in 0..d {
        let (r, z, n) = (or[j], oz[j], on[j]);
        let gj = go[j];
        // The composed chain's backward, op by op (see `gru_cell_composed`).
        let dhmn = gj * z;
        let dn = gj + (-dhmn);
        let dz = gj * (h[j] - n);
        let dan = dn * (T::ONE - n * n);
        let dr = dan * an[j];
        let dhn = dan * r;
        let daz = dz * (z * (T::ONE - z));
        let dar = dr * (r * (T::ONE - r));
        (dxr[j], dxz[j], dxn[j]) = (dar, daz, dan);
        (dhr[j], dhz[j], dhnn[j]) = (dar, daz, dhn);
        dh[j] = dhmn;
    }
}

/// One row of the fused LSTM step ([`Graph::lstm_cell`] runs exactly this per row): from the
/// row's x-side and h-side gate pre-activations `xr`, `hr` (`[4D]`) and its cell state `c`
/// (`[D]`), the packed row `[h', c', i, f, g, o, tanh c']` (`[7D]`) in `o`.
pub fn lstm_row<T: Float>(xr: &[T], hr: &[T], c: &[T], o: &mut [T]) {
    let d = c.len();
    let ([xi, xf, xg, xo], [hi, hf, hg, ho]) = (quarters(xr, d), quarters(hr, d));
    let mut out = o[..7 * d].chunks_exact_mut(d);
    let mut next = || out.next().expect("seven blocks");
    let (oh, oc, oi, of, og, oo, otc) = (next(), next(), next(), next(), next(), next(), next());
    // The composed cell's operations, each element's in its order, in two passes: the gates
    // first, then the state and its tanh, which wait on them. (In one pass each element's tanh(c')
    // waits out its gates' latency; two passes give the cores independent work.)
    for j in 0..d {
        oi[j] = sigmoid(xi[j] + hi[j]);
        of[j] = sigmoid(xf[j] + hf[j]);
        og[j] = (xg[j] + hg[j]).tanh();
        oo[j] = sigmoid(xo[j] + ho[j]);
    }
    for j in 0..d {
        let c_next = of[j] * c[j] + oi[j] * og[j];
        let tc = c_next.tanh();
        (oh[j], oc[j], otc[j]) = (oo[j] * tc, c_next, tc);
    }
}

/// The four gate blocks of an LSTM row, each `[D]`.
#[inline(always)]
fn quarters<T>(v: &[T], d: usize) -> [&[T]; 4] {
    [&v[..d], &v[d..2 * d], &v[2 * d..3 * d], &v[3 * d..4 * d]]
}

/// The backward of [`lstm_row`]: from the packed row `o`, the gradients of h' and c' (`[D]`
/// each) and the cell state `c`, the gradient of the gate pre-activations (`[4D]`, the same for
/// either side) and of c (`[D]`), written (not added) to `grads`.
pub fn lstm_row_backward<T: Float>(
    o: &[T],
    (go_h, go_c): (&[T], &[T]),
    c: &[T],
    (da, dc): (&mut [T], &mut [T]),
) {
    let d = c.len();
    let [_, _, oi, of] = quarters(o, d);
    let (og, oo, otc) = (&o[4 * d..5 * d], &o[5 * d..6 * d], &o[6 * d..7 * d]);
    let (go_h, go_c, dc) = (&go_h[..d], &go_c[..d], &mut dc[..d]);
    let mut grads = da[..4 * d].chunks_exact_mut(d);
    let mut next = || grads.next().expect("four blocks");
    let (dai, daf, dag, dao) = (next(), next(), next(), next());
    for j in 0..d {
        let (i, f, gg, og, tc) = (oi[j], of[j], og[j], oo[j], otc[j]);
        // The composed chain's backward, op by op (see `lstm_cell_composed`): ∂h' and ∂c' as
        // the slices of the output gathered them, tanh(c')'s share added to ∂c'.
        let (dhn, dcn_in) = (go_h[j], go_c[j]);
        let do_ = dhn * tc;
        let dtc = dhn * og;
        let dcn = dcn_in + dtc * (T::ONE - tc * tc);
        let di = dcn * gg;
        let dg = dcn * i;
        let df = dcn * c[j];
        dc[j] = dcn * f;
        dai[j] = di * (i * (T::ONE - i));
        daf[j] = df * (f * (T::ONE - f));
        dag[j] = dg * (T::ONE - gg * gg);
        dao[j] = do_ * (og * (T::ONE - og));
    }
}

/// The fused GRU gates: inputs (x-side pre-activations, h-side pre-activations, h), output
/// `[h', r, z, n]` along the last axis.
struct GruBackward;

impl<T: Float> Backward<T> for GruBackward {
    fn name(&self) -> &'static str {
        "gru_gates"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let (gh, h, out, g) = (ctx.input(1), ctx.input(2), ctx.output(), ctx.grad_output());
        let d = h.shape().last();
        let rows = h.numel() / d.max(1);
        let (mut dgx, mut dgh, mut dh) = (
            ctx.scratch(rows * 3 * d),
            ctx.scratch(rows * 3 * d),
            ctx.scratch(rows * d),
        );
        for row in 0..rows {
            gru_row_backward(
                &out.data()[row * GRU_PACKED * d..][..GRU_PACKED * d],
                &g.data()[row * GRU_PACKED * d..][..d],
                &gh.data()[row * 3 * d..][..3 * d],
                &h.data()[row * d..][..d],
                (
                    &mut dgx[row * 3 * d..][..3 * d],
                    &mut dgh[row * 3 * d..][..3 * d],
                    &mut dh[row * d..][..d],
                ),
            );
        }
        for (i, buf) in [(0, dgx), (1, dgh), (2, dh)] {
            if ctx.wants_grad(i) {
                let acc = ctx.grad_mut(i).data_mut();
                for (a, &v) in acc.iter_mut().zip(&buf) {
                    *a += v;
                }
            }
            ctx.recycle(buf);
        }
    }
}

/// The fused LSTM gates: inputs (x-side pre-activations, h-side pre-activations, c), output
/// `[h', c', i, f, g, o, tanh c']` along the last axis.
struct LstmBackward;

impl<T: Float> Backward<T> for LstmBackward {
    fn name(&self) -> &'static str {
        "lstm_gates"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let (c, out, g) = (ctx.input(2), ctx.output(), ctx.grad_output());
        let d = c.shape().last();
        let rows = c.numel() / d.max(1);
        let (mut da, mut dc) = (ctx.scratch(rows * 4 * d), ctx.scratch(rows * d));
        for row in 0..rows {
            let go = &g.data()[row * LSTM_PACKED * d..][..2 * d];
            lstm_row_backward(
                &out.data()[row * LSTM_PACKED * d..][..LSTM_PACKED * d],
                (&go[..d], &go[d..]),
                &c.data()[row * d..][..d],
                (&mut da[row * 4 * d..][..4 * d], &mut dc[row * d..][..d]),
            );
        }
        for (i, buf) in [(0, &da), (1, &da), (2, &dc)] {
            if ctx.wants_grad(i) {
                let acc = ctx.grad_mut(i).data_mut();
                for (a, &v) in acc.iter_mut().zip(buf.iter()) {
                    *a += v;
                }
            }
        }
        ctx.recycle(da);
        ctx.recycle(dc);
    }
}

impl<T: Float> Graph<T> {
    /// Checks a cell's shapes (`gates` gate blocks in `w_h`, `c` shaped like `h`) and returns
    /// the hidden width D and the gate pre-activations (`x W_x + b_x`, `h W_h + b_h`), each
    /// `[B,N,G·D]`.
    #[track_caller]
    fn cell_inputs(
        &mut self,
        cell: &str,
        gates: usize,
        x: Var,
        h: Var,
        c: Option<Var>,
        w: &CellWeights,
    ) -> (usize, Var, Var) {
        let d = self.shape(h).last();
        assert_eq!(
            self.shape(w.w_h).last(),
            gates * d,
            "{cell}: w_h must be [B,D,{gates}D] for h of width {d}"
        );
        if let Some(c) = c {
            assert_eq!(
                self.shape(c),
                self.shape(h),
                "{cell}: c and h must have the same shape"
            );
        }
        let from_x = self.ensemble_linear(x, w.w_x, w.b_x, Activation::Identity);
        let from_h = self.ensemble_linear(h, w.w_h, w.b_h, Activation::Identity);
        (d, from_x, from_h)
    }

    /// [`Graph::cell_inputs`] from the zero state: `x W_x + b_x`, and for h = 0 the h side's
    /// bias alone, `b_h` over the rows (an ensemble linear layer of no inputs, so its gradient is
    /// summed over the same row blocks and W_h gets none), with the zero state `[B,N,D]`.
    #[track_caller]
    fn zero_state_inputs(
        &mut self,
        cell: &str,
        gates: usize,
        x: Var,
        w: &CellWeights,
    ) -> (usize, Var, Var, Var) {
        let (sw, sx) = (self.shape(w.w_h), self.shape(w.w_x));
        let (b, d) = (sw.dim(0), sw.dim(1));
        assert_eq!(
            sw.last(),
            gates * d,
            "{cell}: w_h must be [B,D,{gates}D], got {sw}"
        );
        let rows = {
            let s = self.shape(x);
            s.dims()[s.rank().max(2) - 2]
        };
        assert!(sx.rank() == 3, "{cell}: w_x must be [B,I,{gates}D], got {sx}");
        let zero = self.constant(Tensor::zeros(&[b, rows, d]));
        let none = self.constant(Tensor::zeros(&[b, rows, 0]));
        let no_weights = self.constant(Tensor::zeros(&[b, 0, gates * d]));
        let from_x = self.ensemble_linear(x, w.w_x, w.b_x, Activation::Identity);
        let from_h = self.ensemble_linear(none, no_weights, w.b_h, Activation::Identity);
        (d, from_x, from_h, zero)
    }

    /// A fused cell's packed output, `[B,N,width·D]` for the state `[B,N,D]`: `row(x-side,
    /// h-side, state, out)` fills each row from its `gates·D` pre-activations of either side and
    /// its state.
    fn fused_rows(
        &self,
        (gx, gh, state): (Var, Var, Var),
        gates: usize,
        width: usize,
        row: impl Fn(&[T], &[T], &[T], &mut [T]),
    ) -> Tensor<T> {
        let d = self.shape(state).last();
        let mut dims = self.shape(state).dims().to_vec();
        *dims.last_mut().expect("rank ≥ 1") = width * d;
        let mut value = self.alloc_any(&dims);
        let (xa, ha, sv) = (
            self.value(gx).data(),
            self.value(gh).data(),
            self.value(state).data(),
        );
        for (r, o) in value.data_mut().chunks_exact_mut(width * d).enumerate() {
            let g = gates * d;
            row(&xa[r * g..][..g], &ha[r * g..][..g], &sv[r * d..][..d], o);
        }
        value
    }

    /// One GRU step (Cho et al. 2014, in the formulation of PyTorch's `nn.GRU`), gates in the
    /// order (r, z, n):
    ///
    /// `r = σ(x W_xr + b_xr + h W_hr + b_hr)`, `z = σ(x W_xz + b_xz + h W_hz + b_hz)`,
    /// `n = tanh(x W_xn + b_xn + r ⊙ (h W_hn + b_hn))`, `h' = (1 − z) ⊙ n + z ⊙ h`.
    ///
    /// Returns h' `[B,N,D]`.
    ///
    /// # Panics
    /// If the shapes do not line up (see the module docs).
    #[track_caller]
    pub fn gru_cell(&mut self, x: Var, h: Var, w: &CellWeights) -> Var {
        let (d, gx, gh) = self.cell_inputs("gru_cell", GRU_GATES, x, h, None, w);
        self.gru_gates(d, gx, gh, h)
    }

    /// [`Graph::gru_cell`] from the zero state h = 0 `[B,N,D]` (the first step of a window):
    /// the h side's pre-activations are its bias alone, without the product of zeros.
    ///
    /// # Panics
    /// If the shapes do not line up (see the module docs).
    #[track_caller]
    pub fn gru_cell_from_zero(&mut self, x: Var, w: &CellWeights) -> Var {
        let (d, gx, gh, h) = self.zero_state_inputs("gru_cell", GRU_GATES, x, w);
        self.gru_gates(d, gx, gh, h)
    }

    /// The fused GRU gates on the pre-activations: h' `[B,N,D]`.
    fn gru_gates(&mut self, d: usize, gx: Var, gh: Var, h: Var) -> Var {
        let value = self.fused_rows((gx, gh, h), GRU_GATES, GRU_PACKED, gru_row);
        let packed = self.push_op(value, &[gx, gh, h], GruBackward);
        self.slice_last(packed, 0, d)
    }

    /// [`Graph::gru_cell`] composed from the element-wise ops (the reference the fused cell is
    /// tested against, value and gradient).
    ///
    /// # Panics
    /// If the shapes do not line up (see the module docs).
    #[track_caller]
    pub fn gru_cell_composed(&mut self, x: Var, h: Var, w: &CellWeights) -> Var {
        let (d, gx, gh) = self.cell_inputs("gru_cell", 3, x, h, None, w);
        let (xr, xz, xn) = (
            self.slice_last(gx, 0, d),
            self.slice_last(gx, d, 2 * d),
            self.slice_last(gx, 2 * d, 3 * d),
        );
        let (hr, hz, hn) = (
            self.slice_last(gh, 0, d),
            self.slice_last(gh, d, 2 * d),
            self.slice_last(gh, 2 * d, 3 * d),
        );
        let ar = self.add(xr, hr);
        let r = self.sigmoid(ar);
        let az = self.add(xz, hz);
        let z = self.sigmoid(az);
        let rn = self.mul(r, hn);
        let an = self.add(xn, rn);
        let n = self.tanh(an);
        // h' = n + z ⊙ (h − n)
        let hmn = self.sub(h, n);
        let zh = self.mul(z, hmn);
        self.add(n, zh)
    }

    /// One LSTM step (Hochreiter & Schmidhuber 1997, with the forget gate of Gers et al. 2000, as
    /// PyTorch's `nn.LSTM`), gates in the order (i, f, g, o), each pre-activation
    /// `x W_x· + b_x· + h W_h· + b_h·`:
    ///
    /// `i = σ(·)`, `f = σ(·)`, `g = tanh(·)`, `o = σ(·)`, `c' = f ⊙ c + i ⊙ g`, `h' = o ⊙ tanh(c')`.
    ///
    /// Returns (h', c'), each `[B,N,D]`.
    ///
    /// # Panics
    /// If the shapes do not line up (see the module docs).
    #[track_caller]
    pub fn lstm_cell(&mut self, x: Var, h: Var, c: Var, w: &CellWeights) -> (Var, Var) {
        let (d, gx, gh) = self.cell_inputs("lstm_cell", LSTM_GATES, x, h, Some(c), w);
        self.lstm_gates(d, gx, gh, c)
    }

    /// [`Graph::lstm_cell`] from the zero state h = c = 0 `[B,N,D]` (the first step of a
    /// window): the h side's pre-activations are its bias alone, without the product of zeros.
    ///
    /// # Panics
    /// If the shapes do not line up (see the module docs).
    #[track_caller]
    pub fn lstm_cell_from_zero(&mut self, x: Var, w: &CellWeights) -> (Var, Var) {
        let (d, gx, gh, c) = self.zero_state_inputs("lstm_cell", LSTM_GATES, x, w);
        self.lstm_gates(d, gx, gh, c)
    }

    /// The fused LSTM gates on the pre-activations: (h', c'), each `[B,N,D]`.
    fn lstm_gates(&mut self, d: usize, gx: Var, gh: Var, c: Var) -> (Var, Var) {
        let value = self.fused_rows((gx, gh, c), LSTM_GATES, LSTM_PACKED, lstm_row);
        let packed = self.push_op(value, &[gx, gh, c], LstmBackward);
        (self.slice_last(packed, 0, d), self.slice_last(packed, d, 2 * d))
    }

    /// [`Graph::lstm_cell`] composed from the element-wise ops (the reference the fused cell is
    /// tested against, value and gradient).
    ///
    /// # Panics
    /// If the shapes do not line up (see the module docs).
    #[track_caller]
    pub fn lstm_cell_composed(&mut self, x: Var, h: Var, c: Var, w: &CellWeights) -> (Var, Var) {
        let (d, gx, gh) = self.cell_inputs("lstm_cell", 4, x, h, Some(c), w);
        let a = self.add(gx, gh);
        let ai = self.slice_last(a, 0, d);
        let i = self.sigmoid(ai);
        let af = self.slice_last(a, d, 2 * d);
        let f = self.sigmoid(af);
        let ag = self.slice_last(a, 2 * d, 3 * d);
        let g = self.tanh(ag);
        let ao = self.slice_last(a, 3 * d, 4 * d);
        let o = self.sigmoid(ao);
        let fc = self.mul(f, c);
        let ig = self.mul(i, g);
        let c_next = self.add(fc, ig);
        let tc = self.tanh(c_next);
        let h_next = self.mul(o, tc);
        (h_next, c_next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Tensor;
    use crate::testing::{check, uniform};

    /// Scalar reference of one GRU step for member `b`, row `r`, straight from the equations.
    #[allow(clippy::too_many_arguments)] // the cell's six inputs and its two widths
    fn gru_reference(
        x: &[f64],
        h: &[f64],
        wx: &[f64],
        bx: &[f64],
        wh: &[f64],
        bh: &[f64],
        i: usize,
        d: usize,
    ) -> Vec<f64> {
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        let pre = |k: usize| {
            let px: f64 = (0..i).map(|a| x[a] * wx[a * 3 * d + k]).sum::<f64>() + bx[k];
            let ph: f64 = (0..d).map(|a| h[a] * wh[a * 3 * d + k]).sum::<f64>() + bh[k];
            (px, ph)
        };
        (0..d)
            .map(|j| {
                let (xr, hr) = pre(j);
                let (xz, hz) = pre(d + j);
                let (xn, hn) = pre(2 * d + j);
                let (r, z) = (sig(xr + hr), sig(xz + hz));
                let n = (xn + r * hn).tanh();
                (1.0 - z) * n + z * h[j]
            })
            .collect()
    }

    #[test]
    fn gru_cell_matches_its_equations() {
        let (b, n, i, d) = (2, 3, 4, 5);
        let x = uniform(&[b, n, i], -1.0, 1.0, 1);
        let h = uniform(&[b, n, d], -1.0, 1.0, 2);
        let wx = uniform(&[b, i, 3 * d], -0.5, 0.5, 3);
        let bx = uniform(&[b, 3 * d], -0.5, 0.5, 4);
        let wh = uniform(&[b, d, 3 * d], -0.5, 0.5, 5);
        let bh = uniform(&[b, 3 * d], -0.5, 0.5, 6);
        let mut g = Graph::<f64>::untracked();
        let v: Vec<Var> = [&x, &h, &wx, &bx, &wh, &bh]
            .iter()
            .map(|t| g.constant((*t).clone()))
            .collect();
        let w = CellWeights {
            w_x: v[2],
            b_x: v[3],
            w_h: v[4],
            b_h: v[5],
        };
        let out = g.gru_cell(v[0], v[1], &w);
        let got = g.value(out).data();
        for m in 0..b {
            for r in 0..n {
                let want = gru_reference(
                    &x.data()[(m * n + r) * i..][..i],
                    &h.data()[(m * n + r) * d..][..d],
                    &wx.data()[m * i * 3 * d..][..i * 3 * d],
                    &bx.data()[m * 3 * d..][..3 * d],
                    &wh.data()[m * d * 3 * d..][..d * 3 * d],
                    &bh.data()[m * 3 * d..][..3 * d],
                    i,
                    d,
                );
                for j in 0..d {
                    assert!((got[(m * n + r) * d + j] - want[j]).abs() < 1e-12);
                }
            }
        }
    }

    /// Runs `steps` steps of a cell from h₀ (and c₀) over the sequence `xs` `[steps][B,N,I]`
    /// (shared `[N,I]` when `shared`) and returns the last hidden state.
    fn unroll(g: &mut Graph<f64>, v: &[Var], steps: usize, lstm: bool) -> Var {
        let w = CellWeights {
            w_x: v[2],
            b_x: v[3],
            w_h: v[4],
            b_h: v[5],
        };
        let (mut h, mut c) = (v[1], v[6]);
        for t in 0..steps {
            let ix = g.shape(v[0]).last() / steps;
            let x = g.slice_last(v[0], t * ix, (t + 1) * ix);
            if lstm {
                (h, c) = g.lstm_cell(x, h, c, &w);
            } else {
                h = g.gru_cell(x, h, &w);
            }
        }
        if lstm { g.add(h, c) } else { h }
    }

    fn gradient_check(lstm: bool) {
        let gates = if lstm { 4 } else { 3 };
        // (members, rows, inputs per step, width, steps, shared input)
        for &(b, n, i, d, steps, shared) in &[
            (1, 1, 2, 3, 1, false),
            (2, 3, 3, 2, 1, false),
            (2, 1, 2, 3, 3, false),
            (3, 2, 2, 2, 4, true),
        ] {
            let seed = (b * 100 + n * 10 + steps) as u64;
            let x = if shared {
                uniform(&[n, i * steps], -1.0, 1.0, seed)
            } else {
                uniform(&[b, n, i * steps], -1.0, 1.0, seed)
            };
            let h0 = uniform(&[b, n, d], -0.8, 0.8, seed + 1);
            let wx = uniform(&[b, i, gates * d], -0.7, 0.7, seed + 2);
            let bx = uniform(&[b, gates * d], -0.5, 0.5, seed + 3);
            let wh = uniform(&[b, d, gates * d], -0.7, 0.7, seed + 4);
            let bh = uniform(&[b, gates * d], -0.5, 0.5, seed + 5);
            let c0 = uniform(&[b, n, d], -0.8, 0.8, seed + 6);
            check(
                |g, v| unroll(g, v, steps, lstm),
                &[&x, &h0, &wx, &bx, &wh, &bh, &c0],
            );
        }
    }

    /// `steps` steps of the fused or the composed cell over params cast to `T`; the loss
    /// `Σ out ⊙ R` and every input's gradient.
    fn fused_and_composed<T: Float>(lstm: bool, fused: bool, shared: bool) -> (Vec<T>, Vec<Vec<T>>) {
        let (b, n, i, d, steps) = (2, 5, 3, 4, 4);
        let gates = if lstm { 4 } else { 3 };
        let x = if shared {
            uniform(&[n, i * steps], -1.5, 1.5, 11)
        } else {
            uniform(&[b, n, i * steps], -1.5, 1.5, 11)
        };
        let inputs = [
            x,
            uniform(&[b, n, d], -0.8, 0.8, 12),
            uniform(&[b, i, gates * d], -0.9, 0.9, 13),
            uniform(&[b, gates * d], -0.5, 0.5, 14),
            uniform(&[b, d, gates * d], -0.9, 0.9, 15),
            uniform(&[b, gates * d], -0.5, 0.5, 16),
            uniform(&[b, n, d], -0.8, 0.8, 17),
            uniform(&[b, n, d], -1.0, 1.0, 18),
        ];
        let mut g = Graph::<T>::new();
        let v: Vec<Var> = inputs.iter().map(|t| g.param(t.cast())).collect();
        let w = CellWeights {
            w_x: v[2],
            b_x: v[3],
            w_h: v[4],
            b_h: v[5],
        };
        let (mut h, mut c) = (v[1], v[6]);
        for t in 0..steps {
            let xt = g.slice_last(v[0], t * i, (t + 1) * i);
            (h, c) = match (lstm, fused) {
                (true, true) => g.lstm_cell(xt, h, c, &w),
                (true, false) => g.lstm_cell_composed(xt, h, c, &w),
                (false, true) => (g.gru_cell(xt, h, &w), c),
                (false, false) => (g.gru_cell_composed(xt, h, &w), c),
            };
        }
        let out = if lstm { g.add(h, c) } else { h };
        let weighted = g.mul(out, v[7]);
        let loss = g.sum(weighted);
        let value = g.value(out).data().to_vec();
        let grads = g.backward(loss).unwrap();
        let wanted = if lstm { 7 } else { 6 };
        (
            value,
            v[..wanted]
                .iter()
                .map(|&p| grads.get(p).unwrap().data().to_vec())
                .collect(),
        )
    }

    /// The fused cells give the composed cells' values and gradients bit for bit, in f32 and
    /// f64, with per-member and shared inputs.
    #[test]
    fn fused_cells_equal_the_composed_cells_bit_for_bit() {
        fn same<T: Float>(lstm: bool, shared: bool) {
            let (fv, fg) = fused_and_composed::<T>(lstm, true, shared);
            let (cv, cg) = fused_and_composed::<T>(lstm, false, shared);
            assert!(fv.iter().zip(&cv).all(|(a, b)| a == b), "values, lstm {lstm}");
            for (k, (a, b)) in fg.iter().zip(&cg).enumerate() {
                assert_eq!(a.len(), b.len());
                assert!(
                    a.iter().zip(b).all(|(x, y)| x == y),
                    "gradient of input {k}, lstm {lstm}, shared {shared}"
                );
            }
        }
        for (lstm, shared) in [(false, false), (true, false), (false, true), (true, true)] {
            same::<f32>(lstm, shared);
            same::<f64>(lstm, shared);
        }
    }

    /// The cells from the zero state give the cells' values from an explicit zero state, and
    /// their gradients match finite differences (W_h gets none, b_h its share).
    #[test]
    fn cells_from_zero_are_the_cells_at_zero_state() {
        let (b, n, i, d) = (2, 3, 2, 3);
        for (lstm, shared) in [(false, false), (true, false), (false, true), (true, true)] {
            let gates = if lstm { 4 } else { 3 };
            let x = if shared {
                uniform(&[n, i], -1.0, 1.0, 31)
            } else {
                uniform(&[b, n, i], -1.0, 1.0, 31)
            };
            let wx = uniform(&[b, i, gates * d], -0.7, 0.7, 33);
            let bx = uniform(&[b, gates * d], -0.5, 0.5, 34);
            let wh = uniform(&[b, d, gates * d], -0.7, 0.7, 35);
            let bh = uniform(&[b, gates * d], -0.5, 0.5, 36);
            let run = |g: &mut Graph<f64>, v: &[Var], from_zero: bool| {
                let w = CellWeights {
                    w_x: v[1],
                    b_x: v[2],
                    w_h: v[3],
                    b_h: v[4],
                };
                let zero = g.constant(Tensor::zeros(&[b, n, d]));
                match (lstm, from_zero) {
                    (true, true) => {
                        let (h, c) = g.lstm_cell_from_zero(v[0], &w);
                        g.add(h, c)
                    }
                    (true, false) => {
                        let (h, c) = g.lstm_cell(v[0], zero, zero, &w);
                        g.add(h, c)
                    }
                    (false, true) => g.gru_cell_from_zero(v[0], &w),
                    (false, false) => g.gru_cell(v[0], zero, &w),
                }
            };
            let mut g = Graph::<f64>::untracked();
            let v: Vec<Var> = [&x, &wx, &bx, &wh, &bh]
                .iter()
                .map(|t| g.constant((*t).clone()))
                .collect();
            let (a, z) = (run(&mut g, &v, true), run(&mut g, &v, false));
            assert!(g.value(a).max_abs_diff(g.value(z)) < 1e-15, "lstm {lstm}");
            check(|g, v| run(g, v, true), &[&x, &wx, &bx, &wh, &bh]);
        }
    }

    #[test]
    fn composed_cells_match_finite_differences() {
        let (b, n, i, d) = (2, 3, 2, 3);
        for lstm in [false, true] {
            let gates = if lstm { 4 } else { 3 };
            let x = uniform(&[b, n, i], -1.0, 1.0, 21);
            let h0 = uniform(&[b, n, d], -0.8, 0.8, 22);
            let wx = uniform(&[b, i, gates * d], -0.7, 0.7, 23);
            let bx = uniform(&[b, gates * d], -0.5, 0.5, 24);
            let wh = uniform(&[b, d, gates * d], -0.7, 0.7, 25);
            let bh = uniform(&[b, gates * d], -0.5, 0.5, 26);
            let c0 = uniform(&[b, n, d], -0.8, 0.8, 27);
            check(
                |g, v| {
                    let w = CellWeights {
                        w_x: v[2],
                        b_x: v[3],
                        w_h: v[4],
                        b_h: v[5],
                    };
                    if lstm {
                        let (h, c) = g.lstm_cell_composed(v[0], v[1], v[6], &w);
                        g.add(h, c)
                    } else {
                        g.gru_cell_composed(v[0], v[1], &w)
                    }
                },
                &[&x, &h0, &wx, &bx, &wh, &bh, &c0],
            );
        }
    }

    #[test]
    fn gru_cell_gradients_match_finite_differences() {
        gradient_check(false);
    }

    #[test]
    fn lstm_cell_gradients_match_finite_differences() {
        gradient_check(true);
    }

    #[test]
    fn lstm_with_open_forget_and_closed_input_gates_keeps_its_cell() {
        // Biases +30 on f, −30 on i: c' = c; o closed (−30): h' = 0.
        let d = 2;
        let mut bx = vec![0.0; 4 * d];
        bx[..d].fill(-30.0);
        bx[d..2 * d].fill(30.0);
        bx[3 * d..].fill(-30.0);
        let mut g = Graph::<f64>::untracked();
        let x = g.constant(Tensor::from_vec(&[1, 1, 1], vec![0.7]));
        let h = g.constant(Tensor::from_vec(&[1, 1, d], vec![0.3, -0.2]));
        let c = g.constant(Tensor::from_vec(&[1, 1, d], vec![1.5, -2.0]));
        let w = CellWeights {
            w_x: g.constant(Tensor::zeros(&[1, 1, 4 * d])),
            b_x: g.constant(Tensor::from_vec(&[1, 4 * d], bx)),
            w_h: g.constant(Tensor::zeros(&[1, d, 4 * d])),
            b_h: g.constant(Tensor::zeros(&[1, 4 * d])),
        };
        let (h1, c1) = g.lstm_cell(x, h, c, &w);
        for (a, b) in g.value(c1).data().iter().zip([1.5, -2.0]) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(g.value(h1).data().iter().all(|v| v.abs() < 1e-12));
    }
}
