//! The training step of a PENN without a map encoder (eq. 2, 18–19; the appendix's GRU and LSTM
//! first layers; the NLL or the L2 loss) without the tape: every (member, row block) of the
//! minibatch runs its whole forward, its loss and its whole backward as one task, so a step is
//! one parallel pass instead of one per op (the tape's ops each split and join their own work,
//! and on a 2-core machine the joins and the serial code between them cost as much as the
//! products).
//!
//! The task runs the tape's own per-block functions (`autodiff::ops::linear::block_*`, the
//! recurrent cells' rows [`gru_row`] and [`lstm_row`] with their backwards,
//! [`autodiff::nll_element`]) on the tape's row blocks ([`BLOCK_ROWS`]), each on the values the
//! tape's ops would hand it (a gradient the tape accumulates into a zeroed buffer is `0 + v`
//! here too), and the partials are summed in the tape's order (for a recurrent layer's weights,
//! used once per step of the window: the last step first, as the tape's backward meets them).
//! So the loss and every gradient are the tape's bit for bit (the tests compare them, and the
//! tape's ops are checked against finite differences in f64). A step whose loss or gradients
//! are not finite is left to the tape, which names the op.

use crate::{FirstLayer, Penn};
use autodiff::ops::linear::{BLOCK_ROWS, block_forward, block_input_grad, block_mask, block_weight_grad};
use autodiff::ops::recurrent::{
    GRU_PACKED, LSTM_PACKED, gru_row, gru_row_backward, lstm_row, lstm_row_backward,
};
use autodiff::{
    Activation, GaussianNllOptions, Tensor, mse_grad_scale, mse_value, nll_element, nll_element_grad,
    nll_penalty_grad, nll_total,
};
use rayon::prelude::*;

/// One step's minibatch: member m trains on rows `orders[m][lo..lo + rows]` of the split's
/// standardized `inputs` (`[len, H·(n+m)]`) and `targets` (`[len, n]`).
pub(crate) struct Minibatch<'a> {
    pub inputs: &'a [f32],
    pub targets: &'a [f32],
    pub orders: &'a [Vec<usize>],
    pub lo: usize,
    pub rows: usize,
}

/// The loss a step minimizes, as the training loop puts it on the tape.
#[derive(Clone, Copy, Debug)]
pub(crate) enum StepLoss {
    /// [`autodiff::Graph::gaussian_nll`] of the members' means and log-variances.
    Nll(GaussianNllOptions),
    /// B × [`autodiff::Graph::mse`] of the members' means (each member's own mean loss; the
    /// log-variance bounds get no gradient).
    L2,
}

/// The buffers of the fused step, made once per training run.
pub(crate) struct FusedStep {
    net: Net,
    tasks: Vec<Task>,
    /// The step's gradients, in [`Penn::tensors`] order.
    grads: Vec<Tensor<f32>>,
}

/// The network's sizes.
struct Net {
    members: usize,
    history_dim: usize,
    state_dim: usize,
    /// (inputs, outputs) of each layer (for a recurrent first layer, its input side: one pair
    /// to the gates).
    dims: Vec<(usize, usize)>,
    /// Where each dense layer's weight partial starts in a task's `partial` (its bias partial
    /// follows; a recurrent first layer's partials are the cell's).
    offsets: Vec<usize>,
    /// The recurrent first layer, if any.
    cell: Option<Cell>,
}

/// A recurrent first layer's sizes.
#[derive(Clone, Copy)]
struct Cell {
    lstm: bool,
    /// Steps of the window, H.
    steps: usize,
    /// Inputs per step, n + m.
    pair: usize,
    /// Hidden width D.
    hidden: usize,
    /// Gate pre-activations per row, G·D.
    gates: usize,
    /// Packed output per row ([`GRU_PACKED`] or [`LSTM_PACKED`] times D).
    packed: usize,
}

impl Cell {
    /// One step's partials: x-side weights `[pair, G·D]` and bias, h-side weights `[D, G·D]`
    /// and bias.
    fn span(&self) -> usize {
        (self.pair + 1 + self.hidden + 1) * self.gates
    }
}

/// One (member, row block)'s working memory, for up to [`BLOCK_ROWS`] rows.
struct Task {
    x: Vec<f32>,
    y: Vec<f32>,
    /// Every dense layer's output, `[rows, O_l]` (for a recurrent first layer, unused at 0).
    acts: Vec<Vec<f32>>,
    /// The gradient flowing back, and its masked copy (each `[rows, widest layer]`).
    grad: Vec<f32>,
    masked: Vec<f32>,
    /// Per element: its loss term and its (∂/∂max, ∂/∂min) contributions.
    terms: Vec<f32>,
    bounds: Vec<[f32; 2]>,
    /// The NLL's per-element inputs and output gradients, flat: μ, raw, max, min, ∂/∂μ, ∂/∂raw
    /// (`[rows·n]` each).
    elements: Vec<f32>,
    /// Per dense layer: the block's weight partial `[I, O]` then its bias partial `[O]`.
    partial: Vec<f32>,
    /// A recurrent first layer's memory.
    cell: Option<CellTask>,
}

/// A recurrent first layer's working memory for one task.
struct CellTask {
    /// Per step: its inputs `[rows, pair]`, x-side and h-side gate pre-activations
    /// `[rows, G·D]`, packed output.
    xs: Vec<Vec<f32>>,
    gx: Vec<Vec<f32>>,
    gh: Vec<Vec<f32>>,
    packed: Vec<Vec<f32>>,
    /// The states before each step and after the last, `[rows, D]` each (zero at 0, where the
    /// h side is its bias alone); the cell states for an LSTM.
    hs: Vec<Vec<f32>>,
    cs: Vec<Vec<f32>>,
    /// Backward: the gradients reaching h' and c', the gates' gradients, the state's.
    go_h: Vec<f32>,
    go_c: Vec<f32>,
    dgx: Vec<f32>,
    dgh: Vec<f32>,
    dh: Vec<f32>,
    dc: Vec<f32>,
    /// The masked (identity) gradients of the x-side and h-side products.
    mx: Vec<f32>,
    mh: Vec<f32>,
    /// Per step: [`Cell::span`] partials.
    partial: Vec<f32>,
}

impl CellTask {
    fn new(c: &Cell, rows: usize) -> Self {
        let per = |w: usize, n: usize| (0..n).map(|_| vec![0.0; rows * w]).collect::<Vec<_>>();
        CellTask {
            xs: per(c.pair, c.steps),
            gx: per(c.gates, c.steps),
            gh: per(c.gates, c.steps),
            packed: per(c.packed, c.steps),
            hs: per(c.hidden, c.steps + 1),
            cs: per(c.hidden, if c.lstm { c.steps + 1 } else { 0 }),
            go_h: vec![0.0; rows * c.hidden],
            go_c: vec![0.0; rows * c.hidden],
            dgx: vec![0.0; rows * c.gates],
            dgh: vec![0.0; rows * c.gates],
            dh: vec![0.0; rows * c.hidden],
            dc: vec![0.0; rows * c.hidden],
            mx: vec![0.0; rows * c.gates],
            mh: vec![0.0; rows * c.gates],
            partial: vec![0.0; c.steps * c.span()],
        }
    }
}

impl FusedStep {
    /// The step for `model` at minibatches of up to `batch_size` rows per member; `None` for a
    /// model with a map encoder (the tape trains those).
    pub fn new(model: &Penn, batch_size: usize) -> Option<Self> {
        if model.encoder().is_some() {
            return None;
        }
        let config = model.config();
        let dims: Vec<(usize, usize)> = model
            .layers()
            .iter()
            .map(|l| (l.weight.dims()[1], l.weight.dims()[2]))
            .collect();
        let cell = match (config.first_layer, &model.recurrent) {
            (FirstLayer::Dense, _) | (_, None) => None,
            (layer, Some(_)) => {
                let lstm = layer == FirstLayer::Lstm;
                let d = config.hidden[0];
                Some(Cell {
                    lstm,
                    steps: config.history,
                    pair: config.pair_dim(),
                    hidden: d,
                    gates: layer.gates() * d,
                    packed: if lstm { LSTM_PACKED } else { GRU_PACKED } * d,
                })
            }
        };
        let mut offsets = Vec::with_capacity(dims.len());
        let mut partial_len = 0;
        for (l, &(ni, no)) in dims.iter().enumerate() {
            offsets.push(partial_len);
            if l > 0 || cell.is_none() {
                partial_len += ni * no + no;
            }
        }
        let (members, hist, n) = (config.members, config.history_dim(), config.state_dim);
        let widest = dims.iter().map(|&(ni, no)| ni.max(no)).max().unwrap_or(0);
        let rows = BLOCK_ROWS.min(batch_size);
        let task = || Task {
            x: vec![0.0; rows * hist],
            y: vec![0.0; rows * n],
            acts: dims.iter().map(|&(_, no)| vec![0.0; rows * no]).collect(),
            grad: vec![0.0; rows * widest],
            masked: vec![0.0; rows * widest],
            terms: vec![0.0; rows * n],
            bounds: vec![[0.0; 2]; rows * n],
            elements: vec![0.0; 6 * rows * n],
            partial: vec![0.0; partial_len],
            cell: cell.as_ref().map(|c| CellTask::new(c, rows)),
        };
        let tasks = (0..members * batch_size.div_ceil(BLOCK_ROWS))
            .map(|_| task())
            .collect();
        let grads = model.tensors().iter().map(|t| Tensor::zeros(t.dims())).collect();
        Some(FusedStep {
            net: Net {
                members,
                history_dim: hist,
                state_dim: n,
                dims,
                offsets,
                cell,
            },
            tasks,
            grads,
        })
    }

    /// The step's gradients (valid after a [`FusedStep::run`] that returned a loss).
    pub fn grads(&self) -> &[Tensor<f32>] {
        &self.grads
    }

    /// Forward, loss and backward of one minibatch: the loss the training loop's tape computes
    /// (members summed), with the gradients in [`FusedStep::grads`]; `None` if the loss or a
    /// gradient is not finite.
    pub fn run(&mut self, model: &Penn, batch: &Minibatch<'_>, loss: StepLoss) -> Option<f32> {
        let net = &self.net;
        let (b, n, rows) = (net.members, net.state_dim, batch.rows);
        let blocks = rows.div_ceil(BLOCK_ROWS).max(1);
        let (max_logvar, min_logvar) = model.logvar_bounds();
        let (hi, lo) = (max_logvar.data(), min_logvar.data());
        let scale = match loss {
            // The NLL's seed gradient is 1: each element's weight is 1/(N·n), as the op's.
            StepLoss::Nll(_) => 1.0f32 / ((rows * n) as f64) as f32,
            // The loss is B·mse: the mse's gradient is 0 + 1·B, its factor 2/(B·N·n) of that.
            StepLoss::L2 => mse_grad_scale(0.0 + 1.0 * b as f32, b * rows * n),
        };
        let (tasks, _) = self.tasks.split_at_mut(b * blocks);
        tasks.par_iter_mut().enumerate().for_each(|(t, task)| {
            let (m, r0) = (t / blocks, (t % blocks) * BLOCK_ROWS);
            let len = BLOCK_ROWS.min(rows - r0);
            net.task(model, batch, (m, r0, len), (hi, lo, scale, loss), task);
        });
        let block_len = |blk: usize| BLOCK_ROWS.min(rows - blk * BLOCK_ROWS);

        // The loss: each member's elements summed in order, as the op sums them.
        let tasks = &self.tasks;
        let member_terms = |m: usize| {
            (0..blocks).flat_map(move |blk| {
                tasks[m * blocks + blk].terms[..block_len(blk) * n]
                    .iter()
                    .copied()
            })
        };
        let total = match loss {
            StepLoss::Nll(options) => {
                let member_sums = (0..b).map(|m| member_terms(m).fold(0.0f32, |s, e| s + e));
                nll_total(member_sums, rows * n, hi, lo, options)
            }
            StepLoss::L2 => {
                // One sum over every member's elements in order, as `mse` sums its input.
                let sum: f32 = (0..b).flat_map(member_terms).sum();
                mse_value(sum, b * rows * n) * b as f32
            }
        };
        if !total.is_finite() {
            return None;
        }

        // The weight and bias gradients: each member's block partials in block order (a
        // recurrent layer's per step, the last step first).
        let layers = net.dims.len();
        let cell_params = if net.cell.is_some() { 2 } else { 0 };
        let (param_grads, bound_grads) = self.grads.split_at_mut(2 * layers + cell_params);
        let tasks = &self.tasks;
        param_grads.par_iter_mut().enumerate().for_each(|(p, grad)| {
            let cell = net.cell.as_ref().filter(|_| p < 2 || p >= 2 * layers);
            let (at, width) = match cell {
                Some(c) => {
                    let g = c.gates;
                    match p {
                        0 => (0, c.pair * g),
                        1 => (c.pair * g, g),
                        q if q == 2 * layers => ((c.pair + 1) * g, c.hidden * g),
                        _ => ((c.pair + 1 + c.hidden) * g, g),
                    }
                }
                None => {
                    let ((ni, no), off) = (net.dims[p / 2], net.offsets[p / 2]);
                    if p % 2 == 0 {
                        (off, ni * no)
                    } else {
                        (off + ni * no, no)
                    }
                }
            };
            for (m, acc) in grad.data_mut().chunks_exact_mut(width).enumerate() {
                acc.fill(0.0);
                let mut add = |part: &[f32]| {
                    for (a, &v) in acc.iter_mut().zip(&part[at..][..width]) {
                        *a += v;
                    }
                };
                match cell {
                    Some(c) => {
                        // W_h has no share in the first step, which starts from the zero state.
                        let first = usize::from(p == 2 * layers);
                        for step in (first..c.steps).rev() {
                            for blk in 0..blocks {
                                let ct = tasks[m * blocks + blk].cell.as_ref().expect("a cell task");
                                add(&ct.partial[step * c.span()..][..c.span()]);
                            }
                        }
                    }
                    None => {
                        for blk in 0..blocks {
                            add(&tasks[m * blocks + blk].partial);
                        }
                    }
                }
            }
        });
        // The log-variance bounds: every element's contribution in element order, then the
        // penalty's gradient (none under L2: the bounds are not in its graph).
        let (d_max, d_min) = bound_grads.split_at_mut(1);
        let (d_max, d_min) = (d_max[0].data_mut(), d_min[0].data_mut());
        d_max.fill(0.0);
        d_min.fill(0.0);
        if let StepLoss::Nll(options) = loss {
            for m in 0..b {
                for blk in 0..blocks {
                    let task = &self.tasks[m * blocks + blk];
                    for (i, &[dh, dl]) in task.bounds[..block_len(blk) * n].iter().enumerate() {
                        d_max[i % n] += dh;
                        d_min[i % n] += dl;
                    }
                }
            }
            nll_penalty_grad(1.0, options, d_max, d_min);
        }
        self.grads.iter().all(Tensor::all_finite).then_some(total)
    }
}

/// How many rows ahead a task's gather prefetches.
const PREFETCH_AHEAD: usize = 8;

/// Hints the cache lines of `row` into L1 (a hint only: no value changes, and it cannot fault).
#[inline(always)]
fn prefetch(row: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for line in row.chunks(16) {
        // SAFETY: a prefetch never faults, and the address is inside `row`.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(line.as_ptr().cast());
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = row;
}

/// [`nll_element`] and [`nll_element_grad`] of every element of one block, from flat inputs
/// (μ, raw, y, max, min), into its terms, its bounds' contributions and the output gradients
/// (∂/∂μ, ∂/∂raw).
#[inline(never)]
fn nll_elements(
    [mu, raw, y, hi, lo]: [&[f32]; 5],
    scale: f32,
    (terms, bounds): (&mut [f32], &mut [[f32; 2]]),
    [dmu, draw]: [&mut [f32]; 2],
) {
    let inputs = mu.iter().zip(raw).zip(y).zip(hi.iter().zip(lo));
    let outputs = terms
        .iter_mut()
        .zip(bounds.iter_mut())
        .zip(dmu.iter_mut().zip(draw.iter_mut()));
    for ((((&mu, &raw), &y), (&hi, &lo)), ((term, bounds), (dm, dr))) in inputs.zip(outputs) {
        let (e, factors) = nll_element(mu, raw, y, hi, lo);
        let [gm, gr, dh, dl] = nll_element_grad(mu, y, factors, scale);
        (*term, *bounds, *dm, *dr) = (e, [dh, dl], gm, gr);
    }
}

impl Net {
    /// Member `m`'s rows `r0..r0 + len` of the minibatch: gather, forward, loss, backward into
    /// the task's partials.
    fn task(
        &self,
        model: &Penn,
        batch: &Minibatch<'_>,
        (m, r0, len): (usize, usize, usize),
        (hi, lo, scale, loss): (&[f32], &[f32], f32, StepLoss),
        t: &mut Task,
    ) {
        let (hist, n) = (self.history_dim, self.state_dim);
        let rows = &batch.orders[m][batch.lo + r0..][..len];
        for (r, &i) in rows.iter().enumerate() {
            // The rows are scattered over the split: ask for the one a few rows ahead now.
            if let Some(&ahead) = rows.get(r + PREFETCH_AHEAD) {
                prefetch(&batch.inputs[ahead * hist..][..hist]);
                prefetch(&batch.targets[ahead * n..][..n]);
            }
            t.x[r * hist..][..hist].copy_from_slice(&batch.inputs[i * hist..][..hist]);
            t.y[r * n..][..n].copy_from_slice(&batch.targets[i * n..][..n]);
        }
        let layers = model.layers();
        let last = layers.len() - 1;
        let weights = |l: usize| {
            let (ni, no) = self.dims[l];
            let (w, b) = (layers[l].weight.data(), layers[l].bias.data());
            (&w[m * ni * no..][..ni * no], &b[m * no..][..no])
        };
        let act = |l: usize| {
            if l < last {
                Activation::Relu
            } else {
                Activation::Identity
            }
        };
        // The dense layers start after a recurrent first layer, whose last state feeds them.
        let first = match (&self.cell, t.cell.as_mut()) {
            (Some(c), Some(ct)) => {
                self.cell_forward(model, c, m, (&t.x, len), ct);
                1
            }
            _ => 0,
        };
        for l in first..=last {
            let (ni, no) = self.dims[l];
            let (w, b) = weights(l);
            let (before, rest) = t.acts.split_at_mut(l);
            let input = layer_input(&t.x, before, t.cell.as_ref(), l, first);
            block_forward(&input[..len * ni], w, b, act(l), &mut rest[0][..len * no]);
        }
        // The loss per element; the output's gradient is (∂/∂μ, ∂/∂raw) per row, each added to
        // zero as the tape's slices add into a zeroed accumulator.
        let out = &t.acts[last];
        match loss {
            StepLoss::Nll(_) => {
                // Each element's inputs laid out flat (r·n + d), so that the element loop, whose
                // exponentials and logarithms are branch-free polynomials, vectorizes.
                let e = &mut t.elements;
                let (mu, rest) = e.split_at_mut(len * n);
                let (raw, rest) = rest.split_at_mut(len * n);
                let (bhi, rest) = rest.split_at_mut(len * n);
                let (blo, rest) = rest.split_at_mut(len * n);
                let (dmu, rest) = rest.split_at_mut(len * n);
                let draw = &mut rest[..len * n];
                for (r, o) in out[..len * 2 * n].chunks_exact(2 * n).enumerate() {
                    mu[r * n..][..n].copy_from_slice(&o[..n]);
                    raw[r * n..][..n].copy_from_slice(&o[n..]);
                    bhi[r * n..][..n].copy_from_slice(&hi[..n]);
                    blo[r * n..][..n].copy_from_slice(&lo[..n]);
                }
                let flat = [&*mu, raw, &t.y[..len * n], bhi, blo];
                nll_elements(
                    flat,
                    scale,
                    (&mut t.terms[..len * n], &mut t.bounds[..len * n]),
                    [&mut *dmu, &mut *draw],
                );
                for (r, g) in t.grad[..len * 2 * n].chunks_exact_mut(2 * n).enumerate() {
                    for d in 0..n {
                        g[d] = 0.0 + dmu[r * n + d];
                        g[n + d] = 0.0 + draw[r * n + d];
                    }
                }
            }
            StepLoss::L2 => {
                for r in 0..len {
                    for d in 0..n {
                        let (mu, y) = (out[r * 2 * n + d], t.y[r * n + d]);
                        t.terms[r * n + d] = (mu - y) * (mu - y);
                        t.bounds[r * n + d] = [0.0; 2];
                        t.grad[r * 2 * n + d] = 0.0 + scale * (mu - y);
                        // The raw log-variance is not in the L2 graph: its gradient stays 0.
                        t.grad[r * 2 * n + n + d] = 0.0;
                    }
                }
            }
        }
        for l in (first..=last).rev() {
            let (ni, no) = self.dims[l];
            let (w, _) = weights(l);
            block_mask(
                &t.grad[..len * no],
                &t.acts[l][..len * no],
                act(l),
                &mut t.masked[..len * no],
            );
            let input = layer_input(&t.x, &t.acts[..l], t.cell.as_ref(), l, first);
            let (pw, pb) = t.partial[self.offsets[l]..][..ni * no + no].split_at_mut(ni * no);
            block_weight_grad(&input[..len * ni], &t.masked[..len * no], pw, pb);
            if l > 0 {
                block_input_grad(&t.masked[..len * no], w, no, false, &mut t.grad[..len * ni]);
            }
        }
        if let (Some(c), Some(ct)) = (&self.cell, t.cell.as_mut()) {
            let d = c.hidden;
            self.cell_backward(model, c, m, (&t.grad[..len * d], len), ct);
        }
    }

    /// Member `m`'s weights of the recurrent layer: (x-side W, b, h-side W, b).
    fn cell_weights<'a>(&self, model: &'a Penn, c: &Cell, m: usize) -> [&'a [f32]; 4] {
        let (wx, bx) = (&model.layers()[0].weight, &model.layers()[0].bias);
        let r = model.recurrent.as_ref().expect("a recurrent layer");
        let g = c.gates;
        [
            &wx.data()[m * c.pair * g..][..c.pair * g],
            &bx.data()[m * g..][..g],
            &r.weight.data()[m * c.hidden * g..][..c.hidden * g],
            &r.bias.data()[m * g..][..g],
        ]
    }

    /// The cell over the window's steps, oldest first, from zero state, as
    /// `Penn::recurrent_layer` puts it on the tape: per step the x-side and h-side products
    /// and the fused gates.
    fn cell_forward(&self, model: &Penn, c: &Cell, m: usize, (x, len): (&[f32], usize), ct: &mut CellTask) {
        let [wx, bx, wh, bh] = self.cell_weights(model, c, m);
        let (hist, d, g, p) = (self.history_dim, c.hidden, c.gates, c.packed);
        ct.hs[0][..len * d].fill(0.0);
        if c.lstm {
            ct.cs[0][..len * d].fill(0.0);
        }
        for step in 0..c.steps {
            let xs = &mut ct.xs[step][..len * c.pair];
            for (r, dst) in xs.chunks_exact_mut(c.pair).enumerate() {
                dst.copy_from_slice(&x[r * hist + step * c.pair..][..c.pair]);
            }
            block_forward(xs, wx, bx, Activation::Identity, &mut ct.gx[step][..len * g]);
            // From the zero state the h side is its bias alone (a product of no inputs).
            let (h, w) = if step == 0 {
                (&[][..], &[][..])
            } else {
                (&ct.hs[step][..len * d], wh)
            };
            block_forward(h, w, bh, Activation::Identity, &mut ct.gh[step][..len * g]);
            let packed = &mut ct.packed[step][..len * p];
            for (r, o) in packed.chunks_exact_mut(p).enumerate() {
                let (xr, hr) = (&ct.gx[step][r * g..][..g], &ct.gh[step][r * g..][..g]);
                if c.lstm {
                    lstm_row(xr, hr, &ct.cs[step][r * d..][..d], o);
                } else {
                    gru_row(xr, hr, &ct.hs[step][r * d..][..d], o);
                }
            }
            // The next step's states, as the tape slices them off the packed output.
            for (r, o) in packed.chunks_exact(p).enumerate() {
                ct.hs[step + 1][r * d..][..d].copy_from_slice(&o[..d]);
                if c.lstm {
                    ct.cs[step + 1][r * d..][..d].copy_from_slice(&o[d..2 * d]);
                }
            }
        }
    }

    /// The cell's backward from the gradient `g_last` of its last state: per step, the last
    /// first, the gates' backward, the two products' weight partials and the gradient reaching
    /// the step's state, in the tape's order (for a GRU the gates' share of ∂h first, then the
    /// h-side product's added; for an LSTM the product's alone, ∂c from the gates).
    fn cell_backward(
        &self,
        model: &Penn,
        c: &Cell,
        m: usize,
        (g_last, len): (&[f32], usize),
        ct: &mut CellTask,
    ) {
        let [_, _, wh, _] = self.cell_weights(model, c, m);
        let (d, g, p, span) = (c.hidden, c.gates, c.packed, c.span());
        // The slices of the last step's packed output: h' gets the dense layers' gradient, an
        // LSTM's c' none (its slice is not used).
        for (o, &v) in ct.go_h[..len * d].iter_mut().zip(g_last) {
            *o = 0.0 + v;
        }
        ct.go_c[..len * d].fill(0.0);
        for step in (0..c.steps).rev() {
            let packed = &ct.packed[step];
            for r in 0..len {
                let o = &packed[r * p..][..p];
                if c.lstm {
                    lstm_row_backward(
                        o,
                        (&ct.go_h[r * d..][..d], &ct.go_c[r * d..][..d]),
                        &ct.cs[step][r * d..][..d],
                        (&mut ct.dgx[r * g..][..g], &mut ct.dc[r * d..][..d]),
                    );
                } else {
                    gru_row_backward(
                        o,
                        &ct.go_h[r * d..][..d],
                        &ct.gh[step][r * g..][..g],
                        &ct.hs[step][r * d..][..d],
                        (
                            &mut ct.dgx[r * g..][..g],
                            &mut ct.dgh[r * g..][..g],
                            &mut ct.dh[r * d..][..d],
                        ),
                    );
                }
            }
            // Each product's gradient, accumulated into zero; the identity activation's mask
            // copies it. An LSTM's gates give both sides the same gradient: `mx` serves both.
            for (m, &v) in ct.mx[..len * g].iter_mut().zip(&ct.dgx[..len * g]) {
                *m = 0.0 + v;
            }
            if !c.lstm {
                for (m, &v) in ct.mh[..len * g].iter_mut().zip(&ct.dgh[..len * g]) {
                    *m = 0.0 + v;
                }
            }
            let mh = if c.lstm { &ct.mx } else { &ct.mh };
            let part = &mut ct.partial[step * span..][..span];
            let (pwx, rest) = part.split_at_mut(c.pair * g);
            let (pbx, rest) = rest.split_at_mut(g);
            let (pwh, pbh) = rest.split_at_mut(d * g);
            block_weight_grad(&ct.xs[step][..len * c.pair], &ct.mx[..len * g], pwx, pbx);
            if step == 0 {
                // From the zero state: the bias's partial alone (W_h's slot stays unused).
                block_weight_grad(&[], &mh[..len * g], &mut [], pbh);
                break;
            }
            block_weight_grad(&ct.hs[step][..len * d], &mh[..len * g], pwh, pbh);
            // The gradient of this step's state, the previous step's h' (and c'), as the
            // previous step's slices receive it.
            let dh = &mut ct.dh[..len * d];
            if c.lstm {
                block_input_grad(&mh[..len * g], wh, g, false, dh);
                for (o, &v) in ct.go_c[..len * d].iter_mut().zip(&ct.dc[..len * d]) {
                    *o = 0.0 + (0.0 + v);
                }
            } else {
                for v in dh.iter_mut() {
                    *v += 0.0;
                }
                block_input_grad(&mh[..len * g], wh, g, true, dh);
            }
            for (o, &v) in ct.go_h[..len * d].iter_mut().zip(&ct.dh[..len * d]) {
                *o = 0.0 + v;
            }
        }
    }
}

/// The input of dense layer `l`: the minibatch's rows, the last layer's output, or (for the
/// first dense layer after a recurrent one) the cell's last state.
fn layer_input<'a>(
    x: &'a [f32],
    before: &'a [Vec<f32>],
    cell: Option<&'a CellTask>,
    l: usize,
    first: usize,
) -> &'a [f32] {
    match (l, cell) {
        (0, _) => x,
        (1, Some(ct)) if first == 1 => &ct.hs[ct.hs.len() - 1],
        _ => &before[l - 1],
    }
}
