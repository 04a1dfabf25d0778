//! Sums and means, over all elements or along one axis.

use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Tensor, Var};

/// Splits `dims` around `axis` into (outer, n, inner) element counts.
fn split_axis(dims: &[usize], axis: usize) -> (usize, usize, usize) {
    let outer = dims[..axis].iter().product();
    let inner = dims[axis + 1..].iter().product();
    (outer, dims[axis], inner)
}

struct SumAllBackward {
    scale: f64,
}

impl<T: Float> Backward<T> for SumAllBackward {
    fn name(&self) -> &'static str {
        if self.scale == 1.0 { "sum" } else { "mean" }
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let g = ctx.grad_output().item() * T::from_f64(self.scale);
        for a in ctx.grad_mut(0).data_mut() {
            *a += g;
        }
    }
}

struct SumAxisBackward {
    axis: usize,
    scale: f64,
}

impl<T: Float> Backward<T> for SumAxisBackward {
    fn name(&self) -> &'static str {
        if self.scale == 1.0 {
            "sum_axis"
        } else {
            "mean_axis"
        }
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let (outer, n, inner) = split_axis(ctx.input(0).dims(), self.axis);
        let g = ctx.grad_output().data();
        let s = T::from_f64(self.scale);
        let acc = ctx.grad_mut(0).data_mut();
        for o in 0..outer {
            for k in 0..n {
                let row = &mut acc[(o * n + k) * inner..][..inner];
                for (a, &g) in row.iter_mut().zip(&g[o * inner..][..inner]) {
                    *a += g * s;
                }
            }
        }
    }
}

impl<T: Float> Graph<T> {
    /// Σ of all elements, a scalar. ∂/∂aᵢ = 1.
    pub fn sum(&mut self, a: Var) -> Var {
        let value = Tensor::scalar(self.value(a).sum());
        self.push_op(value, &[a], SumAllBackward { scale: 1.0 })
    }

    /// Mean of all elements, a scalar. ∂/∂aᵢ = 1/n.
    pub fn mean(&mut self, a: Var) -> Var {
        let n = self.value(a).numel();
        let value = Tensor::scalar(self.value(a).sum() / T::from_f64(n as f64));
        self.push_op(
            value,
            &[a],
            SumAllBackward {
                scale: 1.0 / n as f64,
            },
        )
    }

    /// Σ along `axis`, which is removed from the shape. ∂/∂a[.., k, ..] = 1.
    ///
    /// # Panics
    /// If `axis` is out of range.
    #[track_caller]
    pub fn sum_axis(&mut self, a: Var, axis: usize) -> Var {
        self.reduce_axis(a, axis, false)
    }

    /// Mean along `axis`, which is removed from the shape. ∂/∂a[.., k, ..] = 1/n.
    ///
    /// # Panics
    /// If `axis` is out of range.
    #[track_caller]
    pub fn mean_axis(&mut self, a: Var, axis: usize) -> Var {
        self.reduce_axis(a, axis, true)
    }

    #[track_caller]
    fn reduce_axis(&mut self, a: Var, axis: usize, mean: bool) -> Var {
        let shape = self.shape(a);
        assert!(
            axis < shape.rank(),
            "reduce along axis {axis} of a tensor of shape {shape}"
        );
        let (outer, n, inner) = split_axis(shape.dims(), axis);
        let scale = if mean { 1.0 / n as f64 } else { 1.0 };
        let s = T::from_f64(scale);
        let x = self.value(a).data();
        let mut out = vec![T::ZERO; outer * inner];
        for o in 0..outer {
            let dst = &mut out[o * inner..][..inner];
            for k in 0..n {
                for (d, &v) in dst.iter_mut().zip(&x[(o * n + k) * inner..][..inner]) {
                    *d += v;
                }
            }
            for d in dst.iter_mut() {
                *d *= s;
            }
        }
        let mut dims = shape.dims().to_vec();
        dims.remove(axis);
        let value = Tensor::from_vec(&dims, out);
        self.push_op(value, &[a], SumAxisBackward { axis, scale })
    }
}

#[cfg(test)]
mod tests {
    use crate::testing::{check, uniform};
    use crate::{Graph, Tensor};

    #[test]
    fn reductions_match_finite_differences() {
        for dims in [&[2, 3, 4][..], &[1, 5], &[4]] {
            let x = uniform(dims, -1.0, 1.0, 4);
            check(|g, v| g.sum(v[0]), &[&x]);
            check(|g, v| g.mean(v[0]), &[&x]);
            for axis in 0..dims.len() {
                check(|g, v| g.sum_axis(v[0], axis), &[&x]);
                check(|g, v| g.mean_axis(v[0], axis), &[&x]);
            }
        }
    }

    #[test]
    fn axis_reduction_values() {
        let mut g = Graph::<f64>::untracked();
        let x = g.constant(Tensor::from_fn(&[2, 3], |i| i as f64));
        let s0 = g.sum_axis(x, 0);
        let m1 = g.mean_axis(x, 1);
        assert_eq!(g.value(s0).data(), &[3.0, 5.0, 7.0]);
        assert_eq!(g.value(m1).data(), &[1.0, 4.0]);
        assert_eq!(g.shape(m1).dims(), &[2]);
    }
}
