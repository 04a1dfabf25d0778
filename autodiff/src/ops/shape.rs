//! Ops that move data without arithmetic: reshape, concat and slice along the last axis, stack
//! along a new leading axis, and row gather (the minibatch index select).

use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Tensor, Var};

struct ReshapeBackward;

impl<T: Float> Backward<T> for ReshapeBackward {
    fn name(&self) -> &'static str {
        "reshape"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        // The Jacobian of a reshape is the identity on the flat data.
        let g = ctx.grad_output().data();
        for (a, &g) in ctx.grad_mut(0).data_mut().iter_mut().zip(g) {
            *a += g;
        }
    }
}

struct ConcatBackward {
    widths: Vec<usize>,
}

impl<T: Float> Backward<T> for ConcatBackward {
    fn name(&self) -> &'static str {
        "concat"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        // Each input receives its own columns of the output gradient.
        let g = ctx.grad_output();
        let total = g.shape().last();
        let rows = g.numel() / total;
        let mut offset = 0;
        for (i, &w) in self.widths.iter().enumerate() {
            if ctx.wants_grad(i) {
                let acc = ctx.grad_mut(i).data_mut();
                for r in 0..rows {
                    let src = &g.data()[r * total + offset..][..w];
                    for (a, &s) in acc[r * w..][..w].iter_mut().zip(src) {
                        *a += s;
                    }
                }
            }
            offset += w;
        }
    }
}

struct StackBackward;

impl<T: Float> Backward<T> for StackBackward {
    fn name(&self) -> &'static str {
        "stack"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        // Input i receives block i of the output gradient.
        let g = ctx.grad_output().data();
        let len = ctx.input(0).numel();
        for i in 0..ctx.num_inputs() {
            if ctx.wants_grad(i) {
                let acc = ctx.grad_mut(i).data_mut();
                for (a, &s) in acc.iter_mut().zip(&g[i * len..][..len]) {
                    *a += s;
                }
            }
        }
    }
}

struct SliceBackward {
    start: usize,
}

impl<T: Float> Backward<T> for SliceBackward {
    fn name(&self) -> &'static str {
        "slice"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        // Zero outside the slice, identity inside.
        let g = ctx.grad_output();
        let w = g.shape().last();
        let total = ctx.input(0).shape().last();
        let rows = g.numel() / w.max(1);
        let acc = ctx.grad_mut(0).data_mut();
        for r in 0..rows {
            for (a, &s) in acc[r * total + self.start..][..w]
                .iter_mut()
                .zip(&g.data()[r * w..][..w])
            {
                *a += s;
            }
        }
    }
}

struct GatherRowsBackward {
    indices: Vec<usize>,
}

impl<T: Float> Backward<T> for GatherRowsBackward {
    fn name(&self) -> &'static str {
        "gather_rows"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        // Scatter-add: a row picked k times receives the sum of its k output gradients.
        let g = ctx.grad_output().data();
        let row = ctx.input(0).numel() / ctx.input(0).dims()[0];
        let acc = ctx.grad_mut(0).data_mut();
        for (k, &i) in self.indices.iter().enumerate() {
            for (a, &s) in acc[i * row..][..row].iter_mut().zip(&g[k * row..][..row]) {
                *a += s;
            }
        }
    }
}

impl<T: Float> Graph<T> {
    /// The same elements under new dimensions. ∂/∂a is the identity on the flat data.
    ///
    /// # Panics
    /// If the number of elements differs.
    #[track_caller]
    pub fn reshape(&mut self, a: Var, dims: &[usize]) -> Var {
        let value = self.value(a).clone().reshape(dims);
        self.push_op(value, &[a], ReshapeBackward)
    }

    /// Concatenation along the last axis; all other dimensions must agree.
    /// ∂/∂inputᵢ is the matching column block of the output gradient.
    ///
    /// # Panics
    /// If `inputs` is empty or the leading dimensions differ.
    #[track_caller]
    pub fn concat(&mut self, inputs: &[Var]) -> Var {
        assert!(!inputs.is_empty(), "concat of no tensors");
        let first = self.shape(inputs[0]);
        assert!(first.rank() >= 1, "concat of scalars");
        let lead = &first.dims()[..first.rank() - 1];
        let widths: Vec<usize> = inputs
            .iter()
            .map(|&v| {
                let s = self.shape(v);
                assert!(
                    s.rank() == first.rank() && &s.dims()[..s.rank() - 1] == lead,
                    "concat: shapes {first} and {s} differ outside the last axis"
                );
                s.last()
            })
            .collect();
        let total: usize = widths.iter().sum();
        let rows: usize = lead.iter().product();
        let mut data = Vec::with_capacity(rows * total);
        for r in 0..rows {
            for (&v, &w) in inputs.iter().zip(&widths) {
                data.extend_from_slice(&self.value(v).data()[r * w..][..w]);
            }
        }
        let mut dims = lead.to_vec();
        dims.push(total);
        let value = Tensor::from_vec(&dims, data);
        self.push_op(value, inputs, ConcatBackward { widths })
    }

    /// Stacks equally shaped tensors along a new leading axis: `k` inputs of shape `S` give
    /// `[k, ..S]` (e.g. per-member features `[N, F]` into `[B, N, F]`). ∂/∂inputᵢ is block i of
    /// the output gradient.
    ///
    /// # Panics
    /// If `inputs` is empty, the shapes differ, or the result would exceed rank 4.
    #[track_caller]
    pub fn stack(&mut self, inputs: &[Var]) -> Var {
        assert!(!inputs.is_empty(), "stack of no tensors");
        let first = self.shape(inputs[0]);
        for &v in inputs {
            let s = self.shape(v);
            assert_eq!(s, first, "stack: shapes {first} and {s} differ");
        }
        let mut data = Vec::with_capacity(inputs.len() * first.numel());
        for &v in inputs {
            data.extend_from_slice(self.value(v).data());
        }
        let mut dims = vec![inputs.len()];
        dims.extend_from_slice(first.dims());
        let value = Tensor::from_vec(&dims, data);
        self.push_op(value, inputs, StackBackward)
    }

    /// Columns `start..end` of the last axis. ∂/∂a is the gradient placed in those columns.
    ///
    /// # Panics
    /// If the range is empty or exceeds the last dimension.
    #[track_caller]
    pub fn slice_last(&mut self, a: Var, start: usize, end: usize) -> Var {
        let shape = self.shape(a);
        let total = shape.last();
        assert!(
            shape.rank() >= 1 && start < end && end <= total,
            "slice {start}..{end} of the last axis of shape {shape}"
        );
        let w = end - start;
        let rows = shape.numel() / total;
        let x = self.value(a).data();
        let mut data = Vec::with_capacity(rows * w);
        for r in 0..rows {
            data.extend_from_slice(&x[r * total + start..][..w]);
        }
        let mut dims = shape.dims().to_vec();
        *dims.last_mut().expect("rank ≥ 1") = w;
        let value = Tensor::from_vec(&dims, data);
        self.push_op(value, &[a], SliceBackward { start })
    }

    /// Rows `indices` of `a` along axis 0 (with repeats), shape `[indices.len(), ..rest]`: the
    /// minibatch select. ∂/∂a scatters each output row's gradient back to its source row.
    ///
    /// # Panics
    /// If `a` is a scalar or an index is out of range.
    #[track_caller]
    pub fn gather_rows(&mut self, a: Var, indices: &[usize]) -> Var {
        let shape = self.shape(a);
        assert!(shape.rank() >= 1, "gather_rows of a scalar");
        let n = shape.dim(0);
        let row = shape.numel() / n.max(1);
        let x = self.value(a).data();
        let mut data = Vec::with_capacity(indices.len() * row);
        for &i in indices {
            assert!(i < n, "gather_rows: index {i} out of range for shape {shape}");
            data.extend_from_slice(&x[i * row..][..row]);
        }
        let mut dims = shape.dims().to_vec();
        dims[0] = indices.len();
        let value = Tensor::from_vec(&dims, data);
        let indices = if self.needs_grad(&[a]) {
            indices.to_vec()
        } else {
            Vec::new()
        };
        self.push_op(value, &[a], GatherRowsBackward { indices })
    }
}

#[cfg(test)]
mod tests {
    use crate::testing::{check, uniform};
    use crate::{Graph, Tensor};

    #[test]
    fn shape_ops_match_finite_differences() {
        let a = uniform(&[2, 3, 4], -1.0, 1.0, 5);
        let b = uniform(&[2, 3, 1], -1.0, 1.0, 6);
        let c = uniform(&[2, 3, 2], -1.0, 1.0, 7);
        check(|g, v| g.reshape(v[0], &[6, 4]), &[&a]);
        check(|g, v| g.concat(&[v[0], v[1], v[2]]), &[&a, &b, &c]);
        // The same input twice: gradients of both uses accumulate.
        check(|g, v| g.concat(&[v[0], v[1], v[0]]), &[&c, &b]);
        check(
            |g, v| g.stack(&[v[0], v[1], v[0]]),
            &[&a, &uniform(&[2, 3, 4], -1.0, 1.0, 9)],
        );
        check(|g, v| g.stack(&[v[0]]), &[&b]);
        check(|g, v| g.slice_last(v[0], 1, 3), &[&a]);
        check(|g, v| g.slice_last(v[0], 0, 4), &[&a]);
        check(|g, v| g.gather_rows(v[0], &[1, 0, 1, 1]), &[&a]);
        check(
            |g, v| g.gather_rows(v[0], &[3, 3, 0]),
            &[&uniform(&[5, 2], -1.0, 1.0, 8)],
        );
    }

    #[test]
    fn gather_and_slice_values() {
        let mut g = Graph::<f64>::untracked();
        let x = g.constant(Tensor::from_fn(&[3, 2], |i| i as f64));
        let r = g.gather_rows(x, &[2, 0]);
        let s = g.slice_last(x, 1, 2);
        assert_eq!(g.value(r).data(), &[4.0, 5.0, 0.0, 1.0]);
        assert_eq!(g.value(s).data(), &[1.0, 3.0, 5.0]);
    }

    #[test]
    #[should_panic(expected = "concat: shapes [2, 3] and [3, 3] differ outside the last axis")]
    fn concat_checks_leading_dims() {
        let mut g = Graph::<f64>::new();
        let a = g.constant(Tensor::zeros(&[2, 3]));
        let b = g.constant(Tensor::zeros(&[3, 3]));
        g.concat(&[a, b]);
    }
}
