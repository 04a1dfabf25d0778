//! The training step of a dense PENN (eq. 2, 18–19) without the tape: every (member, row block)
//! of the minibatch runs its whole forward, its NLL and its whole backward as one task, so a
//! step is one parallel pass instead of one per op (the tape's ops each split and join their
//! own work, and on a 2-core machine the joins and the serial code between them cost as much
//! as the products).
//!
//! The task runs the tape's own per-block functions (`autodiff::ops::linear::block_*`,
//! [`autodiff::nll_element`]) on the tape's row blocks ([`BLOCK_ROWS`]), and the partials are
//! summed in the tape's order, so the loss and every gradient are the tape's bit for bit (the
//! tests compare them, and the tape's ops are checked against finite differences in f64). A
//! step whose loss or gradients are not finite is left to the tape, which names the op.

use crate::Penn;
use autodiff::ops::linear::{BLOCK_ROWS, block_forward, block_input_grad, block_mask, block_weight_grad};
use autodiff::{
    Activation, GaussianNllOptions, Tensor, nll_element, nll_element_grad, nll_penalty_grad, nll_total,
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
    /// (inputs, outputs) of each layer.
    dims: Vec<(usize, usize)>,
    /// Where each layer's weight partial starts in a task's `partial` (its bias partial follows).
    offsets: Vec<usize>,
}

/// One (member, row block)'s working memory, for up to [`BLOCK_ROWS`] rows.
struct Task {
    x: Vec<f32>,
    y: Vec<f32>,
    /// Every layer's output, `[rows, O_l]`.
    acts: Vec<Vec<f32>>,
    /// The gradient flowing back, and its masked copy (each `[rows, widest layer]`).
    grad: Vec<f32>,
    masked: Vec<f32>,
    /// Per element: its NLL term and its (∂/∂max, ∂/∂min) contributions.
    terms: Vec<f32>,
    bounds: Vec<[f32; 2]>,
    /// Per layer: the block's weight partial `[I, O]` then its bias partial `[O]`.
    partial: Vec<f32>,
}

impl FusedStep {
    /// The step for `model` at minibatches of up to `batch_size` rows per member; `None` for a
    /// model with a map encoder or a recurrent first layer (the tape trains those).
    pub fn new(model: &Penn, batch_size: usize) -> Option<Self> {
        if model.encoder().is_some() || model.recurrent.is_some() {
            return None;
        }
        let dims: Vec<(usize, usize)> = model
            .layers()
            .iter()
            .map(|l| (l.weight.dims()[1], l.weight.dims()[2]))
            .collect();
        let mut offsets = Vec::with_capacity(dims.len());
        let mut partial_len = 0;
        for &(ni, no) in &dims {
            offsets.push(partial_len);
            partial_len += ni * no + no;
        }
        let (members, hist, n) = (
            model.config().members,
            model.config().history_dim(),
            model.config().state_dim,
        );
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
            partial: vec![0.0; partial_len],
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
            },
            tasks,
            grads,
        })
    }

    /// The step's gradients (valid after a [`FusedStep::run`] that returned a loss).
    pub fn grads(&self) -> &[Tensor<f32>] {
        &self.grads
    }

    /// Forward, NLL and backward of one minibatch: the loss of [`autodiff::Graph::gaussian_nll`]
    /// (members summed), with the gradients in [`FusedStep::grads`]; `None` if the loss or a
    /// gradient is not finite.
    pub fn run(&mut self, model: &Penn, batch: &Minibatch<'_>, options: GaussianNllOptions) -> Option<f32> {
        let net = &self.net;
        let (b, n, rows) = (net.members, net.state_dim, batch.rows);
        let blocks = rows.div_ceil(BLOCK_ROWS).max(1);
        let (max_logvar, min_logvar) = model.logvar_bounds();
        let (hi, lo) = (max_logvar.data(), min_logvar.data());
        // The NLL's seed gradient is 1: each element's weight is 1/(N·n), as the op's.
        let scale = 1.0f32 / ((rows * n) as f64) as f32;
        let (tasks, _) = self.tasks.split_at_mut(b * blocks);
        tasks.par_iter_mut().enumerate().for_each(|(t, task)| {
            let (m, r0) = (t / blocks, (t % blocks) * BLOCK_ROWS);
            let len = BLOCK_ROWS.min(rows - r0);
            net.task(model, batch, (m, r0, len), (hi, lo, scale), task);
        });
        let block_len = |blk: usize| BLOCK_ROWS.min(rows - blk * BLOCK_ROWS);

        // The loss: each member's elements summed in order, as the op sums them.
        let tasks = &self.tasks;
        let member_sums = (0..b).map(|m| {
            let mut member = 0.0f32;
            for blk in 0..blocks {
                for &e in &tasks[m * blocks + blk].terms[..block_len(blk) * n] {
                    member += e;
                }
            }
            member
        });
        let total = nll_total(member_sums, rows * n, hi, lo, options);
        if !total.is_finite() {
            return None;
        }

        // The weight and bias gradients: each member's block partials in block order.
        let layers = net.dims.len();
        let (param_grads, bound_grads) = self.grads.split_at_mut(2 * layers);
        let tasks = &self.tasks;
        param_grads.par_iter_mut().enumerate().for_each(|(p, grad)| {
            let ((ni, no), off) = (net.dims[p / 2], net.offsets[p / 2]);
            let (at, width) = if p % 2 == 0 {
                (off, ni * no)
            } else {
                (off + ni * no, no)
            };
            for (m, acc) in grad.data_mut().chunks_exact_mut(width).enumerate() {
                acc.fill(0.0);
                for blk in 0..blocks {
                    let part = &tasks[m * blocks + blk].partial[at..][..width];
                    for (a, &v) in acc.iter_mut().zip(part) {
                        *a += v;
                    }
                }
            }
        });
        // The log-variance bounds: every element's contribution in element order, then the
        // penalty's gradient.
        let (d_max, d_min) = bound_grads.split_at_mut(1);
        let (d_max, d_min) = (d_max[0].data_mut(), d_min[0].data_mut());
        d_max.fill(0.0);
        d_min.fill(0.0);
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
        self.grads.iter().all(Tensor::all_finite).then_some(total)
    }
}

impl Net {
    /// Member `m`'s rows `r0..r0 + len` of the minibatch: gather, forward, NLL, backward into
    /// the task's partials.
    fn task(
        &self,
        model: &Penn,
        batch: &Minibatch<'_>,
        (m, r0, len): (usize, usize, usize),
        (hi, lo, scale): (&[f32], &[f32], f32),
        t: &mut Task,
    ) {
        let (hist, n) = (self.history_dim, self.state_dim);
        for (r, &i) in batch.orders[m][batch.lo + r0..][..len].iter().enumerate() {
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
        for l in 0..=last {
            let (ni, no) = self.dims[l];
            let (w, b) = weights(l);
            let (before, rest) = t.acts.split_at_mut(l);
            let input = if l == 0 { &t.x[..] } else { &before[l - 1][..] };
            block_forward(&input[..len * ni], w, b, act(l), &mut rest[0][..len * no]);
        }
        // The NLL per element; the output's gradient is (∂/∂μ, ∂/∂raw) per row, each added to
        // zero as the tape's slices add into a zeroed accumulator.
        let out = &t.acts[last];
        for r in 0..len {
            for d in 0..n {
                let (mu, raw, y) = (out[r * 2 * n + d], out[r * 2 * n + n + d], t.y[r * n + d]);
                let (e, factors) = nll_element(mu, raw, y, hi[d], lo[d]);
                let [dm, dr, dh, dl] = nll_element_grad(mu, y, factors, scale);
                t.terms[r * n + d] = e;
                t.bounds[r * n + d] = [dh, dl];
                t.grad[r * 2 * n + d] = 0.0 + dm;
                t.grad[r * 2 * n + n + d] = 0.0 + dr;
            }
        }
        for l in (0..=last).rev() {
            let (ni, no) = self.dims[l];
            let (w, _) = weights(l);
            block_mask(
                &t.grad[..len * no],
                &t.acts[l][..len * no],
                act(l),
                &mut t.masked[..len * no],
            );
            let input = if l == 0 { &t.x[..] } else { &t.acts[l - 1][..] };
            let (pw, pb) = t.partial[self.offsets[l]..][..ni * no + no].split_at_mut(ni * no);
            block_weight_grad(&input[..len * ni], &t.masked[..len * no], pw, pb);
            if l > 0 {
                block_input_grad(&t.masked[..len * no], w, no, false, &mut t.grad[..len * ni]);
            }
        }
    }
}
