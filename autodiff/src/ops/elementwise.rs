//! Binary elementwise ops with broadcasting (add, sub, mul, div) and the unary family
//! (neg, scalar ops, activations, exp/log, square/sqrt). Forward and backward side by side.

use super::broadcast::{broadcast_shape, sum_to, zip_map};
use crate::scalar::{sigmoid, softplus};
use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Var};
use rayon::prelude::*;

/// Below this many elements a unary op runs on the calling thread.
const PAR_MIN_ELEMENTS: usize = 1 << 12;

/// Elements per parallel task of a unary op.
const CHUNK: usize = 1 << 11;

#[derive(Clone, Copy)]
enum Binary {
    Add,
    Sub,
    Mul,
    Div,
}

impl Binary {
    fn name(self) -> &'static str {
        match self {
            Binary::Add => "add",
            Binary::Sub => "sub",
            Binary::Mul => "mul",
            Binary::Div => "div",
        }
    }
}

struct BinaryBackward(Binary);

impl<T: Float> Backward<T> for BinaryBackward {
    fn name(&self) -> &'static str {
        self.0.name()
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let (a, b, g) = (ctx.input(0), ctx.input(1), ctx.grad_output());
        let out = *g.shape();
        if ctx.wants_grad(0) {
            // ∂(a+b)/∂a = 1, ∂(a−b)/∂a = 1, ∂(ab)/∂a = b, ∂(a/b)/∂a = 1/b
            let ga = match self.0 {
                Binary::Add | Binary::Sub => g.clone(),
                Binary::Mul => zip_map(g, b, out, |g, b| g * b),
                Binary::Div => zip_map(g, b, out, |g, b| g / b),
            };
            ctx.accumulate(0, sum_to(ga, a.shape()));
        }
        if ctx.wants_grad(1) {
            // ∂(a+b)/∂b = 1, ∂(a−b)/∂b = −1, ∂(ab)/∂b = a, ∂(a/b)/∂b = −a/b² = −out/b
            let gb = match self.0 {
                Binary::Add => g.clone(),
                Binary::Sub => g.map(|g| -g),
                Binary::Mul => zip_map(g, a, out, |g, a| g * a),
                Binary::Div => {
                    let q = ctx.output();
                    let gq = zip_map(g, q, out, |g, q| -g * q);
                    zip_map(&gq, b, out, |gq, b| gq / b)
                }
            };
            ctx.accumulate(1, sum_to(gb, b.shape()));
        }
    }
}

/// A unary op: `deriv(x, y)` is dy/dx given the input x and the output y.
struct UnaryBackward<F> {
    name: &'static str,
    deriv: F,
}

impl<T: Float, F: Fn(T, T) -> T + Send + Sync> Backward<T> for UnaryBackward<F> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let (x, y, g) = (ctx.input(0), ctx.output(), ctx.grad_output());
        let acc = ctx.grad_mut(0);
        for (((a, &g), &x), &y) in acc
            .data_mut()
            .iter_mut()
            .zip(g.data())
            .zip(x.data())
            .zip(y.data())
        {
            *a += g * (self.deriv)(x, y);
        }
    }
}

impl<T: Float> Graph<T> {
    fn binary(&mut self, a: Var, b: Var, op: Binary, f: impl Fn(T, T) -> T) -> Var {
        let out = broadcast_shape(&self.shape(a), &self.shape(b), op.name());
        let value = zip_map(self.value(a), self.value(b), out, f);
        self.push_op(value, &[a, b], BinaryBackward(op))
    }

    fn unary(
        &mut self,
        a: Var,
        name: &'static str,
        f: impl Fn(T) -> T + Sync,
        deriv: impl Fn(T, T) -> T + Send + Sync + 'static,
    ) -> Var {
        // Element-wise, so fixed chunks in parallel give the bits of one pass.
        let mut value = self.alloc_any(self.value(a).dims());
        let src = self.value(a).data();
        let apply = |(dst, src): (&mut [T], &[T])| {
            for (d, &x) in dst.iter_mut().zip(src) {
                *d = f(x);
            }
        };
        if src.len() >= PAR_MIN_ELEMENTS {
            value
                .data_mut()
                .par_chunks_mut(CHUNK)
                .zip(src.par_chunks(CHUNK))
                .for_each(apply);
        } else {
            apply((value.data_mut(), src));
        }
        self.push_op(value, &[a], UnaryBackward { name, deriv })
    }

    /// a + b, broadcasting. ∂/∂a = 1, ∂/∂b = 1 (summed over broadcast dims).
    ///
    /// # Panics
    /// If the shapes cannot be broadcast together.
    #[track_caller]
    pub fn add(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, Binary::Add, |x, y| x + y)
    }

    /// a − b, broadcasting. ∂/∂a = 1, ∂/∂b = −1.
    ///
    /// # Panics
    /// If the shapes cannot be broadcast together.
    #[track_caller]
    pub fn sub(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, Binary::Sub, |x, y| x - y)
    }

    /// a ⊙ b, broadcasting. ∂/∂a = b, ∂/∂b = a.
    ///
    /// # Panics
    /// If the shapes cannot be broadcast together.
    #[track_caller]
    pub fn mul(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, Binary::Mul, |x, y| x * y)
    }

    /// a ⊘ b, broadcasting. ∂/∂a = 1/b, ∂/∂b = −a/b².
    ///
    /// # Panics
    /// If the shapes cannot be broadcast together.
    #[track_caller]
    pub fn div(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, Binary::Div, |x, y| x / y)
    }

    /// −a. ∂/∂a = −1.
    pub fn neg(&mut self, a: Var) -> Var {
        self.unary(a, "neg", |x| -x, |_, _| -T::ONE)
    }

    /// a + c for a constant scalar c. ∂/∂a = 1.
    pub fn add_scalar(&mut self, a: Var, c: T) -> Var {
        self.unary(a, "add_scalar", move |x| x + c, |_, _| T::ONE)
    }

    /// c·a for a constant scalar c. ∂/∂a = c.
    pub fn mul_scalar(&mut self, a: Var, c: T) -> Var {
        self.unary(a, "mul_scalar", move |x| x * c, move |_, _| c)
    }

    /// max(a, 0). ∂/∂a = 1 where a > 0, else 0 (the subgradient 0 at a = 0, as PyTorch).
    pub fn relu(&mut self, a: Var) -> Var {
        self.unary(
            a,
            "relu",
            |x| x.max(T::ZERO),
            |x, _| if x > T::ZERO { T::ONE } else { T::ZERO },
        )
    }

    /// σ(a) = 1/(1 + e^{−a}). ∂/∂a = σ(1 − σ).
    pub fn sigmoid(&mut self, a: Var) -> Var {
        self.unary(a, "sigmoid", sigmoid, |_, y| y * (T::ONE - y))
    }

    /// tanh(a). ∂/∂a = 1 − tanh².
    pub fn tanh(&mut self, a: Var) -> Var {
        self.unary(a, "tanh", |x| x.tanh(), |_, y| T::ONE - y * y)
    }

    /// eᵃ. ∂/∂a = eᵃ.
    pub fn exp(&mut self, a: Var) -> Var {
        self.unary(a, "exp", |x| x.exp(), |_, y| y)
    }

    /// ln a. ∂/∂a = 1/a.
    pub fn log(&mut self, a: Var) -> Var {
        self.unary(a, "log", |x| x.ln(), |x, _| T::ONE / x)
    }

    /// softplus(a) = ln(1 + eᵃ), computed stably. ∂/∂a = σ(a).
    pub fn softplus(&mut self, a: Var) -> Var {
        self.unary(a, "softplus", softplus, |x, _| sigmoid(x))
    }

    /// a². ∂/∂a = 2a.
    pub fn square(&mut self, a: Var) -> Var {
        self.unary(a, "square", |x| x * x, |x, _| x + x)
    }

    /// √a. ∂/∂a = 1/(2√a).
    pub fn sqrt(&mut self, a: Var) -> Var {
        self.unary(a, "sqrt", |x| x.sqrt(), |_, y| T::ONE / (y + y))
    }
}

#[cfg(test)]
mod tests {
    use super::{PAR_MIN_ELEMENTS, sigmoid};
    use crate::testing::{away_from_zero, check, uniform};
    use crate::{Graph, Tensor};

    /// Operand shape pairs: same shape, row-vector broadcast, per-member bias, batch 1, scalar-like.
    const PAIRS: [(&[usize], &[usize]); 6] = [
        (&[3, 4], &[3, 4]),
        (&[2, 3, 4], &[4]),
        (&[5, 3, 4], &[5, 1, 4]),
        (&[1, 4], &[4]),
        (&[3, 1], &[1, 5]),
        (&[2, 2, 3], &[1]),
    ];

    #[test]
    fn binary_ops_match_finite_differences() {
        for (k, (sa, sb)) in PAIRS.iter().enumerate() {
            let a = uniform(sa, -2.0, 2.0, k as u64);
            let b = uniform(sb, -2.0, 2.0, 100 + k as u64);
            let nz = away_from_zero(sb, 0.5, 2.0, 200 + k as u64);
            check(|g, v| g.add(v[0], v[1]), &[&a, &b]);
            check(|g, v| g.sub(v[0], v[1]), &[&a, &b]);
            check(|g, v| g.mul(v[0], v[1]), &[&a, &b]);
            check(|g, v| g.div(v[0], v[1]), &[&a, &nz]);
            // Broadcast on the left operand too.
            check(|g, v| g.mul(v[1], v[0]), &[&a, &b]);
            check(|g, v| g.div(v[1], v[0]), &[&away_from_zero(sa, 0.5, 2.0, 7), &b]);
        }
    }

    #[test]
    fn unary_ops_match_finite_differences() {
        for dims in [&[3, 4][..], &[1, 5], &[2, 3, 2, 2]] {
            let x = uniform(dims, -3.0, 3.0, 1);
            let pos = uniform(dims, 0.2, 3.0, 2);
            let nz = away_from_zero(dims, 0.05, 3.0, 3);
            check(|g, v| g.neg(v[0]), &[&x]);
            check(|g, v| g.add_scalar(v[0], 1.5), &[&x]);
            check(|g, v| g.mul_scalar(v[0], -0.7), &[&x]);
            check(|g, v| g.relu(v[0]), &[&nz]);
            check(|g, v| g.sigmoid(v[0]), &[&x]);
            check(|g, v| g.tanh(v[0]), &[&x]);
            check(|g, v| g.exp(v[0]), &[&x]);
            check(|g, v| g.log(v[0]), &[&pos]);
            check(|g, v| g.softplus(v[0]), &[&x]);
            check(|g, v| g.square(v[0]), &[&x]);
            check(|g, v| g.sqrt(v[0]), &[&pos]);
        }
    }

    #[test]
    fn large_unary_ops_in_parallel_chunks_equal_the_scalar_function() {
        // Above the parallel threshold, with a short last chunk: every element is f(x) exactly.
        let x = uniform(&[3, PAR_MIN_ELEMENTS + 123], -3.0, 3.0, 9);
        let mut g = Graph::<f64>::untracked();
        let v = g.constant(x.clone());
        let (s, t) = (g.sigmoid(v), g.tanh(v));
        assert_eq!(*g.value(s), x.map(sigmoid));
        assert_eq!(*g.value(t), x.map(|x| x.tanh()));
    }

    #[test]
    fn hand_derived_values() {
        let mut g = Graph::<f64>::new();
        let x = g.param(Tensor::from_vec(&[1], vec![0.0]));
        let y = g.param(Tensor::from_vec(&[1], vec![3.0]));
        let z = g.param(Tensor::from_vec(&[1], vec![2.0]));
        let s = g.sigmoid(x); // σ'(0) = σ(0)(1 − σ(0)) = 1/4
        let sp = g.softplus(x); // softplus'(0) = σ(0) = 1/2
        let q = g.div(y, z); // ∂(y/z)/∂y = 1/z = 1/2, ∂/∂z = −y/z² = −3/4
        let r = g.relu(y); // relu'(3) = 1
        let t1 = g.add(s, sp);
        let t2 = g.add(q, r);
        let l = g.add(t1, t2);
        let loss = g.sum(l);
        let grads = g.backward(loss).unwrap();
        assert!((grads.get(x).unwrap().item() - 0.75).abs() < 1e-15);
        assert!((grads.get(y).unwrap().item() - 1.5).abs() < 1e-15);
        assert!((grads.get(z).unwrap().item() + 0.75).abs() < 1e-15);
        assert!((g.value(sp).item() - 2f64.ln()).abs() < 1e-15);
    }

    #[test]
    fn softplus_is_stable_at_extremes() {
        let mut g = Graph::<f32>::new();
        let x = g.param(Tensor::from_vec(&[2], vec![-200.0, 200.0]));
        let s = g.softplus(x);
        assert_eq!(g.value(s).data(), &[0.0, 200.0]);
        let loss = g.sum(s);
        let grads = g.backward(loss).unwrap();
        assert_eq!(grads.get(x).unwrap().data(), &[0.0, 1.0]);
    }

    #[test]
    #[should_panic(expected = "mul: shapes [2, 3] and [2] cannot be broadcast together")]
    fn mismatched_shapes_panic_naming_both() {
        let mut g = Graph::<f64>::new();
        let a = g.constant(Tensor::zeros(&[2, 3]));
        let b = g.constant(Tensor::zeros(&[2]));
        g.mul(a, b);
    }
}
