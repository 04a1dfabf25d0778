//! Losses: mean squared error and the fused Gaussian negative log-likelihood of eq. (2) with
//! PETS-style soft bounds on the log-variance.

use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Tensor, Var};
use rayon::prelude::*;

/// Below this many elements the NLL's forward runs on the calling thread.
const PAR_MIN_ELEMENTS: usize = 1024;

/// The PETS soft clamp of a raw log-variance into (min, max):
/// `l₁ = max − softplus(max − raw)`, then `l = min + softplus(l₁ − min)`.
///
/// Smooth and monotone in `raw`; `l → raw` well inside the bounds, `l → max` above and
/// `l → min` below. Used by training ([`Graph::gaussian_nll`]); `penn`'s fast inference
/// evaluates the same formula in SIMD lanes in its own epilogue.
#[inline]
pub fn bounded_log_variance<T: Float>(raw: T, max: T, min: T) -> T {
    bounded_with_slopes(raw, max, min).0
}

/// softplus(z) and σ(z) from one exponential, e = e^{−|z|}:
/// softplus = max(z, 0) + ln(1 + e), σ = 1/(1 + e) for z ≥ 0, e/(1 + e) otherwise.
#[inline(always)]
fn softplus_and_sigmoid<T: Float>(z: T) -> (T, T) {
    let e = (-z.abs()).exp();
    let sp = z.max(T::ZERO) + e.ln_1p();
    let s = if z >= T::ZERO {
        T::ONE / (T::ONE + e)
    } else {
        e / (T::ONE + e)
    };
    (sp, s)
}

/// The bounded log-variance with the two sigmoids its derivatives need:
/// (lv, σ(max − raw), σ(l₁ − min)).
#[inline(always)]
fn bounded_with_slopes<T: Float>(raw: T, max: T, min: T) -> (T, T, T) {
    let (sp_hi, s_hi) = softplus_and_sigmoid(max - raw);
    let upper = max - sp_hi;
    let (sp_lo, s_lo) = softplus_and_sigmoid(upper - min);
    (min + sp_lo, s_hi, s_lo)
}

/// One element of [`Graph::gaussian_nll`]'s sum, `(μ − y)² e^{−lv} + lv` with
/// `lv = bounded_log_variance(raw, max, min)`, and the factors its gradient needs
/// (e^{−lv}, σ(max − raw), σ(l₁ − min)). The op evaluates exactly this per element.
#[inline(always)]
pub fn nll_element<T: Float>(mu: T, raw: T, y: T, max: T, min: T) -> (T, [T; 3]) {
    let (lv, s_hi, s_lo) = bounded_with_slopes(raw, max, min);
    let inv = (-lv).exp();
    let err = mu - y;
    (err * err * inv + lv, [inv, s_hi, s_lo])
}

/// The gradient of `scale` × one [`nll_element`] from its saved factors: (∂/∂μ, ∂/∂raw, ∂/∂max,
/// ∂/∂min), with ∂/∂y = −∂/∂μ:
///   ∂e/∂μ = 2(μ−y)e^{−lv}, ∂e/∂lv = 1 − (μ−y)²e^{−lv},
///   ∂lv/∂raw = σ(l₁−min)·σ(max−raw), ∂lv/∂max = σ(l₁−min)·(1−σ(max−raw)),
///   ∂lv/∂min = 1 − σ(l₁−min), with l₁ = max − softplus(max−raw).
#[inline(always)]
pub fn nll_element_grad<T: Float>(mu: T, y: T, [inv, s_hi, s_lo]: [T; 3], scale: T) -> [T; 4] {
    let err = mu - y;
    let d_lv = scale * (T::ONE - err * err * inv);
    [
        scale * (err + err) * inv,
        d_lv * s_lo * s_hi,
        d_lv * s_lo * (T::ONE - s_hi),
        d_lv * (T::ONE - s_lo),
    ]
}

/// [`Graph::mse`]'s value from its sum of squared differences over `elements` terms (summed
/// in element order): the sum divided by the count.
#[inline]
pub fn mse_value<T: Float>(sum: T, elements: usize) -> T {
    sum / T::from_f64(elements as f64)
}

/// The factor of [`Graph::mse`]'s gradient, `g · 2/n` for the loss's gradient `g` over `elements`
/// terms: ∂/∂a = factor · (a − b), ∂/∂b = −factor · (a − b).
#[inline]
pub fn mse_grad_scale<T: Float>(g: T, elements: usize) -> T {
    g * T::from_f64(2.0 / elements as f64)
}

/// [`Graph::gaussian_nll`]'s value from each member's sum of [`nll_element`]s over its
/// `elements` (N·D) terms: `Σ_b sum_b / (N·D) + c·(Σ max − Σ min)`, members in order.
pub fn nll_total<T: Float>(
    member_sums: impl IntoIterator<Item = T>,
    elements: usize,
    max: &[T],
    min: &[T],
    options: GaussianNllOptions,
) -> T {
    let mut total = T::ZERO;
    for member in member_sums {
        total += member / T::from_f64(elements as f64);
    }
    let spread: T = max.iter().copied().sum::<T>() - min.iter().copied().sum::<T>();
    total + T::from_f64(options.bound_penalty) * spread
}

/// Adds the bound penalty's gradient, ±c times the loss's gradient `g`, to the bounds' gradients.
pub fn nll_penalty_grad<T: Float>(g: T, options: GaussianNllOptions, d_max: &mut [T], d_min: &mut [T]) {
    let p = g * T::from_f64(options.bound_penalty);
    for v in d_max {
        *v += p;
    }
    for v in d_min {
        *v -= p;
    }
}

/// Options of [`Graph::gaussian_nll`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianNllOptions {
    /// Weight of the penalty `Σ max_logvar − Σ min_logvar` that keeps the learnable bounds
    /// tight (PETS and mbrl-lib use 0.01). 0 disables it.
    pub bound_penalty: f64,
}

impl Default for GaussianNllOptions {
    fn default() -> Self {
        GaussianNllOptions { bound_penalty: 0.01 }
    }
}

struct MseBackward;

impl<T: Float> Backward<T> for MseBackward {
    fn name(&self) -> &'static str {
        "mse"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        // ∂/∂a mean((a−b)²) = 2(a−b)/n, ∂/∂b = −2(a−b)/n
        let (a, b) = (ctx.input(0), ctx.input(1));
        let s = mse_grad_scale(ctx.grad_output().item(), a.numel());
        for side in 0..2 {
            if ctx.wants_grad(side) {
                let sign = if side == 0 { s } else { -s };
                let acc = ctx.grad_mut(side).data_mut();
                for ((g, &x), &y) in acc.iter_mut().zip(a.data()).zip(b.data()) {
                    *g += sign * (x - y);
                }
            }
        }
    }
}

/// Layout of the NLL inputs: B members, N samples, D output dimensions.
#[derive(Clone, Copy)]
struct NllLayout {
    b: usize,
    n: usize,
    d: usize,
    /// Target is `[N,D]`, shared by all members (else `[B,N,D]`).
    shared_target: bool,
    /// Bounds are `[B,D]`, one pair per member (else `[D]`, shared).
    member_bounds: bool,
}

impl NllLayout {
    #[inline]
    fn target_index(&self, b: usize, nd: usize) -> usize {
        if self.shared_target {
            nd
        } else {
            b * self.n * self.d + nd
        }
    }
    #[inline]
    fn bound_index(&self, b: usize, d: usize) -> usize {
        if self.member_bounds { b * self.d + d } else { d }
    }
}

struct GaussianNllBackward<T> {
    layout: NllLayout,
    options: GaussianNllOptions,
    /// Per element (e^{−lv}, σ(max − raw), σ(l₁ − min)), saved by the forward pass.
    saved: Vec<[T; 3]>,
}

impl<T: Float> Backward<T> for GaussianNllBackward<T> {
    fn name(&self) -> &'static str {
        "gaussian_nll"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let l = self.layout;
        let g = ctx.grad_output().item();
        let scale = g / T::from_f64((l.n * l.d) as f64);
        let (mu, y, max, min) = (
            ctx.input(0).data(),
            ctx.input(2).data(),
            ctx.input(3).data(),
            ctx.input(4).data(),
        );
        let len = l.b * l.n * l.d;
        // Per element, nll_element_grad; the bounds' gradients summed in element order.
        let mut d_mu = ctx.scratch_any(len);
        let mut d_raw = ctx.scratch_any(len);
        let mut d_max = vec![T::ZERO; max.len()];
        let mut d_min = vec![T::ZERO; min.len()];
        for b in 0..l.b {
            for nd in 0..l.n * l.d {
                let i = b * l.n * l.d + nd;
                let k = l.bound_index(b, nd % l.d);
                let [dm, dr, dhi, dlo] =
                    nll_element_grad(mu[i], y[l.target_index(b, nd)], self.saved[i], scale);
                d_mu[i] = dm;
                d_raw[i] = dr;
                d_max[k] += dhi;
                d_min[k] += dlo;
            }
        }
        nll_penalty_grad(g, self.options, &mut d_max, &mut d_min);
        if ctx.wants_grad(2) {
            let acc = ctx.grad_mut(2).data_mut();
            for b in 0..l.b {
                for nd in 0..l.n * l.d {
                    acc[l.target_index(b, nd)] -= d_mu[b * l.n * l.d + nd];
                }
            }
        }
        for (input, grad) in [(0, d_mu), (1, d_raw), (3, d_max), (4, d_min)] {
            if ctx.wants_grad(input) {
                let shape = ctx.input(input).dims().to_vec();
                ctx.accumulate(input, Tensor::from_vec(&shape, grad));
            } else {
                ctx.recycle(grad);
            }
        }
    }
}

impl<T: Float> Graph<T> {
    /// Mean squared error `mean((a − b)²)`, a scalar. ∂/∂a = 2(a−b)/n.
    ///
    /// # Panics
    /// If the shapes differ.
    #[track_caller]
    pub fn mse(&mut self, a: Var, b: Var) -> Var {
        let (sa, sb) = (self.shape(a), self.shape(b));
        assert_eq!(sa, sb, "mse: shapes {sa} and {sb} differ");
        let n = sa.numel();
        let s: T = self
            .value(a)
            .data()
            .iter()
            .zip(self.value(b).data())
            .map(|(&x, &y)| (x - y) * (x - y))
            .sum();
        let value = Tensor::scalar(mse_value(s, n));
        self.push_op(value, &[a, b], MseBackward)
    }

    /// The ensemble Gaussian NLL of eq. (2) with PETS soft log-variance bounds, fused:
    ///
    /// `L = Σ_b mean_{n,d} [ (μ_bnd − y_nd)² e^{−lv_bnd} + lv_bnd ] + c·(Σ max − Σ min)`,
    /// `lv = bounded_log_variance(raw, max, min)` (see [`bounded_log_variance`]).
    ///
    /// Per element this is exactly eq. (2)'s quadratic form plus log-determinant of a diagonal
    /// Gaussian; relative to the true negative log-likelihood it **drops the factor ½ and the
    /// constant ½·log 2π**, and it averages over samples and dimensions instead of summing
    /// (a constant scale). Members are summed, so each member's gradient is that of its own
    /// mean loss.
    ///
    /// Shapes: `mean`, `raw_logvar` `[B,N,D]`; `target` `[B,N,D]` (per-member minibatches) or
    /// `[N,D]` (shared); `max_logvar`, `min_logvar` `[D]` (shared by members, as PETS) or
    /// `[B,D]`. All five inputs receive gradients if they require them.
    ///
    /// # Panics
    /// If the shapes do not match.
    #[track_caller]
    pub fn gaussian_nll(
        &mut self,
        mean: Var,
        raw_logvar: Var,
        target: Var,
        max_logvar: Var,
        min_logvar: Var,
        options: GaussianNllOptions,
    ) -> Var {
        let (sm, sr, st) = (self.shape(mean), self.shape(raw_logvar), self.shape(target));
        let (sx, sn) = (self.shape(max_logvar), self.shape(min_logvar));
        assert!(sm.rank() == 3, "gaussian_nll: mean must be [B,N,D], got {sm}");
        assert_eq!(sm, sr, "gaussian_nll: mean {sm} and raw log-variance {sr} differ");
        let (b, n, d) = (sm.dim(0), sm.dim(1), sm.dim(2));
        let shared_target = st.rank() == 2;
        assert!(
            st == sm || (shared_target && st.dims() == [n, d]),
            "gaussian_nll: target {st} does not match mean {sm}"
        );
        assert_eq!(sx, sn, "gaussian_nll: bounds {sx} and {sn} differ");
        let member_bounds = sx.rank() == 2;
        assert!(
            sx.dims() == [d] || sx.dims() == [b, d],
            "gaussian_nll: bounds {sx} must be [{d}] or [{b}, {d}] for mean {sm}"
        );
        let layout = NllLayout {
            b,
            n,
            d,
            shared_target,
            member_bounds,
        };
        let (mu, raw, y) = (
            self.value(mean).data(),
            self.value(raw_logvar).data(),
            self.value(target).data(),
        );
        let (hi, lo) = (self.value(max_logvar).data(), self.value(min_logvar).data());
        let record = self.needs_grad(&[mean, raw_logvar, target, max_logvar, min_logvar]);
        // Member m's sum over its elements, in element order, saving the backward's factors.
        let member_sum = |m: usize, mut saved: Option<&mut [[T; 3]]>| {
            let mut member = T::ZERO;
            for nd in 0..n * d {
                let i = m * n * d + nd;
                let k = layout.bound_index(m, nd % d);
                let (e, factors) = nll_element(mu[i], raw[i], y[layout.target_index(m, nd)], hi[k], lo[k]);
                member += e;
                if let Some(s) = saved.as_deref_mut() {
                    s[nd] = factors;
                }
            }
            member
        };
        // Members in parallel (each sum keeps its order, and they are added in member order,
        // so the bits do not depend on the thread count).
        let parallel = b > 1 && b * n * d >= PAR_MIN_ELEMENTS;
        let mut saved = vec![[T::ZERO; 3]; if record { b * n * d } else { 0 }];
        let members: Vec<T> = match (record && n * d > 0, parallel) {
            (true, true) => saved
                .par_chunks_mut(n * d)
                .enumerate()
                .map(|(m, s)| member_sum(m, Some(s)))
                .collect(),
            (true, false) => saved
                .chunks_mut(n * d)
                .enumerate()
                .map(|(m, s)| member_sum(m, Some(s)))
                .collect(),
            (false, true) => (0..b).into_par_iter().map(|m| member_sum(m, None)).collect(),
            (false, false) => (0..b).map(|m| member_sum(m, None)).collect(),
        };
        let total = nll_total(members, n * d, hi, lo, options);
        let op = GaussianNllBackward {
            layout,
            options,
            saved,
        };
        self.push_op(
            Tensor::scalar(total),
            &[mean, raw_logvar, target, max_logvar, min_logvar],
            op,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{check, uniform};
    use crate::{GradcheckOptions, gradcheck};

    #[test]
    fn mse_matches_finite_differences() {
        let a = uniform(&[4, 3], -1.0, 1.0, 50);
        let b = uniform(&[4, 3], -1.0, 1.0, 51);
        check(|g, v| g.mse(v[0], v[1]), &[&a, &b]);
    }

    #[test]
    fn gaussian_nll_matches_finite_differences() {
        // (B, N, D, shared target, per-member bounds); raw log-variances range past the bounds
        // so both softplus clamps are exercised.
        // The last case has enough elements (1080) for the members to run in parallel.
        for (b, n, d, shared, member) in [
            (3, 4, 2, false, false),
            (2, 5, 3, true, false),
            (1, 1, 1, false, false),
            (5, 3, 3, false, true),
            (3, 120, 3, false, false),
        ] {
            let mean = uniform(&[b, n, d], -1.0, 1.0, 60);
            let raw = uniform(&[b, n, d], -6.0, 3.0, 61);
            let target = if shared {
                uniform(&[n, d], -1.0, 1.0, 62)
            } else {
                uniform(&[b, n, d], -1.0, 1.0, 62)
            };
            let bounds: &[usize] = if member { &[b, d] } else { &[d] };
            let max = uniform(bounds, 0.0, 1.0, 63);
            let min = uniform(bounds, -4.0, -2.0, 64);
            let options = GaussianNllOptions { bound_penalty: 0.01 };
            gradcheck(
                |g, v| g.gaussian_nll(v[0], v[1], v[2], v[3], v[4], options),
                &[mean, raw, target, max, min],
                GradcheckOptions::default(),
            )
            .unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn gaussian_nll_hand_value() {
        // One member, one sample, one dimension, bounds far away so lv ≈ raw = ln 4 (σ² = 4):
        // L = (μ−y)²/σ² + ln σ² = 9/4 + ln 4; ∂L/∂μ = 2(μ−y)/σ² = 1.5; ∂L/∂raw ≈ 1 − 9/4 = −1.25.
        let mut g = Graph::<f64>::new();
        let mu = g.param(Tensor::from_vec(&[1, 1, 1], vec![4.0]));
        let raw = g.param(Tensor::from_vec(&[1, 1, 1], vec![4f64.ln()]));
        let y = g.constant(Tensor::from_vec(&[1, 1], vec![1.0]));
        let hi = g.constant(Tensor::from_vec(&[1], vec![40.0]));
        let lo = g.constant(Tensor::from_vec(&[1], vec![-40.0]));
        let l = g.gaussian_nll(mu, raw, y, hi, lo, GaussianNllOptions { bound_penalty: 0.0 });
        assert!((g.value(l).item() - (2.25 + 4f64.ln())).abs() < 1e-12);
        let grads = g.backward(l).unwrap();
        assert!((grads.get(mu).unwrap().item() - 1.5).abs() < 1e-12);
        assert!((grads.get(raw).unwrap().item() + 1.25).abs() < 1e-12);
    }

    #[test]
    fn bounded_log_variance_stays_inside_the_bounds() {
        for raw in [-1e3, -10.0, -3.0, 0.0, 0.4, 5.0, 1e3] {
            let l = bounded_log_variance(raw, 0.5f64, -10.0);
            // The lower clamp is applied last, so the upper bound holds up to its softplus tail
            // ln(1 + e^{−(max−min)}).
            let slack = (-(0.5f64 + 10.0)).exp().ln_1p();
            assert!(l >= -10.0 && l <= 0.5 + slack + 1e-12, "raw {raw} → {l}");
        }
        // Strictly inside for moderate raw values; nearly the identity well inside.
        assert!(bounded_log_variance(5.0, 0.5f64, -10.0) < 0.5);
        assert!(bounded_log_variance(-12.0, 0.5f64, -10.0) > -10.0);
        assert!((bounded_log_variance(-4.0, 0.5f64, -10.0) + 4.0).abs() < 0.02);
    }
}
