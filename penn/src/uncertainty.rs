//! Epistemic and total uncertainty of the ensemble's prediction for one input.
//!
//! Each member b predicts a diagonal Gaussian N(μ_b, diag v_b) with v_b = e^{lv_b}. The
//! functions take the members in whatever space the caller chooses; the inference engine
//! evaluates them in the paper's space, the scaled next-state residual Δx̃ = ẋ·Δt/s
//! ([`crate::ResidualSpace`]), where the paper's weights w_D, w₁ and thresholds ξ live. The JRD
//! is the same number in every space (see [`jrd`]); the variance measures scale with it.
//!
//! * [`jrd`] — the closed-form Jensen-Rényi divergence of order α = 2 of the uniform mixture,
//!   eq. (8)–(9) (Wang et al. 2009):
//!   `D = −ln[(1/B²) Σ_{i,j} 𝔇(E_i, E_j)] + (1/B) Σ_i ln 𝔇(E_i, E_i)`,
//!   `𝔇(E_i, E_j) = |Φ|^{−½} exp(−½ Δᵀ Φ⁻¹ Δ)`, Φ = Σ_i + Σ_j, Δ = μ_i − μ_j (the paper's
//!   "μ_i − μ_i" is a typo). The (2π)^{−d/2} factors of the Gaussian overlap integrals cancel
//!   between the two terms and are dropped; the sum is evaluated in log space (log-sum-exp).
//!   D = 0 when all members agree. It is ≥ 0 whenever the members share their covariance
//!   (Cauchy–Schwarz); with very different variances it can become slightly negative, because
//!   Rényi entropies of order α > 1 are not concave (see the tests for an example).
//! * [`uncertainty_sampling`] — eq. (5): one draw x̃_b ~ N(μ_b, Σ_b) per member, the unbiased
//!   variance of the B draws per component, summed over components. It mixes aleatoric noise
//!   (the Σ_b) with disagreement (the spread of the μ_b), which is why the paper prefers JRD for
//!   exploration and uses sampling for risk-averse deployment.
//! * [`mixture_variance`] — the variance of the uniform mixture eq. (3), summed over components:
//!   `(1/B) Σ_b v_b + (1/B) Σ_b (μ_b − μ̄)²`, a deterministic alternative to sampling (whose
//!   expectation is `(1/B) Σ v_b + (1/(B−1)) Σ (μ_b − μ̄)²`).
//!
//! The `*_lanes` versions evaluate the same formulas for 16 samples at once inside the inference
//! epilogue; the scalar versions (in f64) are the reference.

use crate::infer::lanes::{self, Lanes};

/// Closed-form α = 2 Jensen-Rényi divergence of B diagonal Gaussians with means `mean` and
/// log-variances `logvar`, both `[B][n]` row-major: the f64 reference, evaluated directly from
/// the formula of the module docs. See [`jrd_lanes`] for the fast f32 form.
///
/// Invariant under a per-component affine map y_d = a_d x_d + b_d of every member: each
/// 𝔇(E_i, E_j) is multiplied by Π_d |a_d|⁻¹ (Δ and √Φ both scale by a_d), so the log of the
/// mixture term and the mean log of the self terms shift by the same Σ_d ln |a_d| and cancel.
///
/// ```
/// // Two members that agree: D = 0. Moving them apart raises D.
/// let same = penn::uncertainty::jrd(&[0.0, 1.0, 0.0, 1.0], &[0.0; 4], 2, 2);
/// let apart = penn::uncertainty::jrd(&[0.0, 1.0, 3.0, 1.0], &[0.0; 4], 2, 2);
/// assert!(same.abs() < 1e-12 && apart > 0.5);
/// ```
pub fn jrd(mean: &[f64], logvar: &[f64], members: usize, n: usize) -> f64 {
    let log_overlap = |i: usize, j: usize| -> f64 {
        (0..n)
            .map(|d| {
                let phi = logvar[i * n + d].exp() + logvar[j * n + d].exp();
                let delta = mean[i * n + d] - mean[j * n + d];
                -0.5 * (phi.ln() + delta * delta / phi)
            })
            .sum()
    };
    let terms: Vec<f64> = (0..members)
        .flat_map(|i| (0..members).map(move |j| (i, j)))
        .map(|(i, j)| log_overlap(i, j))
        .collect();
    let max = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lse = max + terms.iter().map(|t| (t - max).exp()).sum::<f64>().ln();
    let b = members as f64;
    let self_terms: f64 = (0..members).map(|i| log_overlap(i, i)).sum::<f64>() / b;
    -(lse - (b * b).ln()) + self_terms
}

/// Uncertainty sampling, eq. (5), given one standard-normal draw per member and component
/// (`normals` `[B][n]`): x̃ = μ + √v·ε, unbiased variance over members, summed over components.
pub fn uncertainty_sampling(mean: &[f32], logvar: &[f32], normals: &[f32], members: usize, n: usize) -> f64 {
    if members < 2 {
        return 0.0;
    }
    (0..n)
        .map(|d| {
            let x: Vec<f64> = (0..members)
                .map(|b| {
                    mean[b * n + d] as f64
                        + (0.5 * logvar[b * n + d] as f64).exp() * normals[b * n + d] as f64
                })
                .collect();
            let m = x.iter().sum::<f64>() / members as f64;
            x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (members - 1) as f64
        })
        .sum()
}

/// Variance of the uniform mixture, summed over components (see the module docs).
pub fn mixture_variance(mean: &[f32], logvar: &[f32], members: usize, n: usize) -> f64 {
    let b = members as f64;
    (0..n)
        .map(|d| {
            let mu: f64 = (0..members).map(|m| mean[m * n + d] as f64).sum::<f64>() / b;
            (0..members)
                .map(|m| (logvar[m * n + d] as f64).exp() + (mean[m * n + d] as f64 - mu).powi(2))
                .sum::<f64>()
                / b
        })
        .sum()
}

/// [`jrd`] for 16 samples at once in f32; `mu`, `lv` hold one lane vector per (member,
/// component) and `var` their variances `lanes::exp(lv)` (the epilogue has them already).
///
/// The overlap terms are formed relative to the diagonal ones, so nothing large cancels. With
/// d_i = ln 𝔇_ii = −½ Σ_d (ln 2 + l_id) and l = ln v,
///
/// `ln 𝔇_ij = ½ (d_i + d_j) − ½ q_ij`, `q_ij = Σ_d [ln cosh((l_id − l_jd)/2) + Δ_d²/φ_d] ≥ 0`,
///
/// (since (v_i + v_j)/(2√(v_i v_j)) = cosh(Δl/2)), and with m = max_i d_i,
///
/// `D = (1/B) Σ_i (d_i − m) − ln[(1/B²) (Σ_i e^{d_i − m} + 2 Σ_{i<j} e^{½(d_i − m) + ½(d_j − m) − ½ q_ij})]`.
///
/// The log-sum-exp needs no pass for its maximum: every off-diagonal term is at most the larger
/// diagonal one (q_ij ≥ 0, which the computation keeps by clamping ln cosh at 0). Identical
/// members give exactly 0 (every difference is 0, the sum is B² exactly); members sharing a
/// covariance give d_i = m and every term ≤ 1, so D ≥ 0 up to the rounding of the last ln.
#[inline]
pub(crate) fn jrd_lanes<V: Lanes>(mu: &[V], lv: &[V], var: &[V], members: usize, n: usize) -> V {
    let (zero, one, half) = (V::splat(0.0), V::splat(1.0), V::splat(0.5));
    let ln_two = lanes::ln(V::splat(2.0));
    // ln 2 as the ln cosh below computes it, so that it cancels exactly at Δl = 0.
    let ln_1p_one = lanes::ln_1p_unit(one);
    // d_i = −½ Σ_d (ln 2 + l_id), then relative to their maximum.
    let mut rel = [zero; 16];
    let mut max = V::splat(f32::NEG_INFINITY);
    for i in 0..members {
        let mut a = zero;
        for d in 0..n {
            a = a.add(ln_two.add(lv[i * n + d]));
        }
        rel[i] = a.mul(V::splat(-0.5));
        max = max.max(rel[i]);
    }
    let mut self_sum = zero;
    for r in &mut rel[..members] {
        *r = r.sub(max);
        self_sum = self_sum.add(*r);
    }
    let mut sum = zero;
    for i in 0..members {
        sum = sum.add(lanes::exp(rel[i]));
        for j in i + 1..members {
            let mut q = zero;
            for d in 0..n {
                // ln cosh(a) = a + ln(1 + e^{−2a}) − ln 2 for a = |Δl|/2 ≥ 0; exactly 0 at a = 0.
                let a = lv[i * n + d].sub(lv[j * n + d]).mul(half).abs();
                let e = lanes::exp(zero.sub(a.add(a)));
                let ln_cosh = a.add(lanes::ln_1p_unit(e)).sub(ln_1p_one).max(zero);
                let phi = var[i * n + d].add(var[j * n + d]);
                let delta = mu[i * n + d].sub(mu[j * n + d]);
                q = q.add(ln_cosh).add(delta.mul(delta).div(phi));
            }
            // Off-diagonal terms appear twice, (i, j) and (j, i).
            let log_term = rel[i].add(rel[j]).sub(q).mul(half);
            sum = sum.add(V::splat(2.0).mul(lanes::exp(log_term)));
        }
    }
    let b = members as f32;
    self_sum
        .mul(V::splat(1.0 / b))
        .sub(lanes::ln(sum.div(V::splat(b * b))))
}

/// [`uncertainty_sampling`] for 16 samples at once, each component's variance multiplied by
/// `weight[d]` (the squared factor of a per-component scale: the variance of c·x is c² times
/// that of x, so the members need not be rescaled).
#[inline]
pub(crate) fn sampling_variance_lanes<V: Lanes>(
    mu: &[V],
    lv: &[V],
    eps: &[V],
    weight: &[f32],
    members: usize,
    n: usize,
) -> V {
    if members < 2 {
        return V::splat(0.0);
    }
    let mut total = V::splat(0.0);
    for d in 0..n {
        let mut x = [V::splat(0.0); 16];
        let mut mean = V::splat(0.0);
        for (m, xm) in x.iter_mut().enumerate().take(members) {
            let i = m * n + d;
            *xm = mu[i].add(lanes::exp(lv[i].mul(V::splat(0.5))).mul(eps[i]));
            mean = mean.add(*xm);
        }
        mean = mean.mul(V::splat(1.0 / members as f32));
        let w = V::splat(weight[d] / (members - 1) as f32);
        for xm in &x[..members] {
            let e = xm.sub(mean);
            total = total.mul_add(e, e.mul(w));
        }
    }
    total
}

/// [`mixture_variance`] for 16 samples at once from the members' means `mu` and variances
/// `var` (`lanes::exp` of the log-variances), each component's variance multiplied by
/// `weight[d]` (as [`sampling_variance_lanes`]).
#[inline]
pub(crate) fn mixture_variance_lanes<V: Lanes>(
    mu: &[V],
    var: &[V],
    weight: &[f32],
    members: usize,
    n: usize,
) -> V {
    let inv_b = V::splat(1.0 / members as f32);
    let mut total = V::splat(0.0);
    for d in 0..n {
        let w = V::splat(weight[d] / members as f32);
        let mut mean = V::splat(0.0);
        for m in 0..members {
            mean = mean.add(mu[m * n + d]);
        }
        mean = mean.mul(inv_b);
        for m in 0..members {
            let i = m * n + d;
            let e = mu[i].sub(mean);
            total = total.add(var[i].mul_add(e, e).mul(w));
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn f64s(x: &[f32]) -> Vec<f64> {
        x.iter().map(|&v| v as f64).collect()
    }

    /// The fast JRD of 16 ensembles (one per lane), `[16][B·n]` each.
    fn jrd_fast<V: Lanes>(means: &[Vec<f32>], lvs: &[Vec<f32>], b: usize, n: usize) -> [f32; 16] {
        let gather = |xs: &[Vec<f32>], i: usize| {
            let mut a = [0.0f32; 16];
            for (l, x) in xs.iter().enumerate() {
                a[l] = x[i];
            }
            V::load(&a)
        };
        let mu: Vec<V> = (0..b * n).map(|i| gather(means, i)).collect();
        let lv: Vec<V> = (0..b * n).map(|i| gather(lvs, i)).collect();
        let var: Vec<V> = lv.iter().map(|&l| lanes::exp(l)).collect();
        jrd_lanes(&mu, &lv, &var, b, n).to_array()
    }

    fn check_fast_jrd<V: Lanes>() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut worst_shared = f32::INFINITY;
        for round in 0..2000 {
            // Wide log-variances (−12 … 2, as a confident model's) make the log-overlap terms
            // of size 15–30 that cancelled in the direct form.
            let mut wide = |shared: bool| {
                let (m, _) = random_ensemble(&mut rng, 5, 3, false);
                let per_dim: Vec<f32> = (0..3).map(|_| rng.random_range(-12.0..2.0)).collect();
                let lv: Vec<f32> = if shared {
                    (0..15).map(|i| per_dim[i % 3]).collect()
                } else {
                    (0..15).map(|_| rng.random_range(-12.0..2.0)).collect()
                };
                (m, lv)
            };
            let (mut ms, mut ls) = (Vec::new(), Vec::new());
            for _ in 0..16 {
                let (m, l) = wide(true);
                ms.push(m);
                ls.push(l);
            }
            // Shared covariance: never below −1e-7.
            for (l, &d) in jrd_fast::<V>(&ms, &ls, 5, 3).iter().enumerate() {
                worst_shared = worst_shared.min(d);
                assert!(d >= -1e-7, "round {round} lane {l}: {d}");
            }
            // Identical members: exactly 0.
            let ident_m: Vec<Vec<f32>> = ms.iter().map(|m| m[..3].repeat(5)).collect();
            let ident_l: Vec<Vec<f32>> = ls.iter().map(|l| l[..3].repeat(5)).collect();
            assert_eq!(
                jrd_fast::<V>(&ident_m, &ident_l, 5, 3),
                [0.0; 16],
                "round {round}"
            );
            // General ensembles: the f64 reference to f32 accuracy of the terms.
            if round % 10 == 0 {
                let (mut ms, mut ls) = (Vec::new(), Vec::new());
                for _ in 0..16 {
                    let (m, l) = wide(false);
                    ms.push(m);
                    ls.push(l);
                }
                let fast = jrd_fast::<V>(&ms, &ls, 5, 3);
                for l in 0..16 {
                    let want = jrd(&f64s(&ms[l]), &f64s(&ls[l]), 5, 3);
                    assert!(
                        (fast[l] as f64 - want).abs() < 2e-5 * want.abs().max(1.0),
                        "round {round} lane {l}: {} vs {want}",
                        fast[l]
                    );
                }
            }
        }
        assert!(worst_shared >= -1e-7, "{worst_shared}");
    }

    #[test]
    fn fast_jrd_is_exact_at_zero_never_negative_for_a_shared_covariance_and_matches_f64() {
        check_fast_jrd::<lanes::Vf>();
        check_fast_jrd::<lanes::Portable>();
    }

    fn random_ensemble(rng: &mut ChaCha8Rng, b: usize, n: usize, shared_var: bool) -> (Vec<f32>, Vec<f32>) {
        let mean: Vec<f32> = (0..b * n).map(|_| rng.random_range(-2.0..2.0)).collect();
        let lv: Vec<f32> = if shared_var {
            let per_dim: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0..1.0)).collect();
            (0..b * n).map(|i| per_dim[i % n]).collect()
        } else {
            (0..b * n).map(|_| rng.random_range(-2.0..1.0)).collect()
        };
        (mean, lv)
    }

    #[test]
    fn jrd_is_invariant_under_a_per_component_scale_and_shift() {
        // The map from ẋ (or its standardized form) to the paper's Δx̃ = ẋ·Δt/s is
        // y_d = a_d x_d + b_d per component: every member's mean maps by it, every variance by
        // a_d². The divergence must not move.
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        for _ in 0..500 {
            let (m, lv) = random_ensemble(&mut rng, 5, 3, false);
            let (m, lv) = (f64s(&m), f64s(&lv));
            let a: Vec<f64> = (0..3).map(|_| 10f64.powf(rng.random_range(-3.0..2.0))).collect();
            let shift: Vec<f64> = (0..3).map(|_| rng.random_range(-5.0..5.0)).collect();
            let scaled_mean: Vec<f64> = m
                .iter()
                .enumerate()
                .map(|(i, v)| a[i % 3] * v + shift[i % 3])
                .collect();
            let scaled_lv: Vec<f64> = lv
                .iter()
                .enumerate()
                .map(|(i, l)| l + 2.0 * a[i % 3].ln())
                .collect();
            let (before, after) = (jrd(&m, &lv, 5, 3), jrd(&scaled_mean, &scaled_lv, 5, 3));
            assert!(
                (before - after).abs() < 1e-12,
                "JRD {before} before, {after} after scaling by {a:?}"
            );
        }
    }

    #[test]
    fn weighted_lane_variances_equal_the_scalar_ones_of_the_scaled_members() {
        // Weighting each component's variance by c² is rescaling the members by c.
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        let c = [0.01f64, 0.02, 0.1];
        let weight = c.map(|v| (v * v) as f32);
        for _ in 0..50 {
            let (m, lv) = random_ensemble(&mut rng, 5, 3, false);
            let eps: Vec<f32> = (0..15).map(|_| StandardNormal.sample(&mut rng)).collect();
            let splat = |x: &[f32]| x.iter().map(|&v| lanes::Portable::splat(v)).collect::<Vec<_>>();
            let scaled_m: Vec<f32> = m
                .iter()
                .enumerate()
                .map(|(i, v)| (c[i % 3] * *v as f64) as f32)
                .collect();
            let scaled_lv: Vec<f32> = lv
                .iter()
                .enumerate()
                .map(|(i, l)| (*l as f64 + 2.0 * c[i % 3].ln()) as f32)
                .collect();
            let fast =
                sampling_variance_lanes(&splat(&m), &splat(&lv), &splat(&eps), &weight, 5, 3).to_array()[0];
            let slow = uncertainty_sampling(&scaled_m, &scaled_lv, &eps, 5, 3);
            assert!(
                (fast as f64 - slow).abs() <= 1e-4 * slow + 1e-9,
                "sampling {fast} vs {slow}"
            );
            let var: Vec<f32> = lv
                .iter()
                .map(|&l| lanes::exp(lanes::Portable::splat(l)).to_array()[0])
                .collect();
            let fast = mixture_variance_lanes(&splat(&m), &splat(&var), &weight, 5, 3).to_array()[0];
            let slow = mixture_variance(&scaled_m, &scaled_lv, 5, 3);
            assert!(
                (fast as f64 - slow).abs() <= 1e-4 * slow + 1e-9,
                "mixture {fast} vs {slow}"
            );
        }
    }

    #[test]
    fn jrd_is_zero_for_identical_members() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let (m, lv) = random_ensemble(&mut rng, 1, 3, false);
            let mean: Vec<f32> = m.iter().cycle().take(15).copied().collect();
            let logvar: Vec<f32> = lv.iter().cycle().take(15).copied().collect();
            assert!(jrd(&f64s(&mean), &f64s(&logvar), 5, 3).abs() < 1e-12);
        }
    }

    #[test]
    fn jrd_is_never_negative_for_members_sharing_a_covariance() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..2000 {
            let (m, lv) = random_ensemble(&mut rng, 5, 3, true);
            assert!(jrd(&f64s(&m), &f64s(&lv), 5, 3) >= -1e-12);
        }
    }

    #[test]
    fn jrd_of_order_two_can_be_negative_for_very_different_variances() {
        // Same mean, σ = 0.01 vs σ = 1 (1-D): H₂ of the mixture exceeds the mean of the members'
        // H₂ by ≈ 0.95 nats, so D ≈ −0.95. Documented, not a bug: Rényi entropies of order > 1
        // are not concave.
        let d = jrd(&[0.0, 0.0], &[2.0 * 0.01f64.ln(), 0.0], 2, 1);
        assert!((d + 0.95).abs() < 0.01, "{d}");
    }

    #[test]
    fn jrd_is_invariant_to_member_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (m, lv) = random_ensemble(&mut rng, 5, 3, false);
        let d = jrd(&f64s(&m), &f64s(&lv), 5, 3);
        let perm = [3, 0, 4, 1, 2];
        let pm: Vec<f32> = perm.iter().flat_map(|&b| m[b * 3..][..3].to_vec()).collect();
        let pl: Vec<f32> = perm.iter().flat_map(|&b| lv[b * 3..][..3].to_vec()).collect();
        assert!((jrd(&f64s(&pm), &f64s(&pl), 5, 3) - d).abs() < 1e-12);
    }

    /// Monte-Carlo estimate of H₂(mixture) − mean H₂(member), with H₂(p) = −ln E_p[p(x)], and its
    /// standard error by the delta method.
    fn jrd_monte_carlo(
        mean: &[f32],
        lv: &[f32],
        b: usize,
        n: usize,
        draws: usize,
        rng: &mut ChaCha8Rng,
    ) -> (f64, f64) {
        let density = |i: usize, x: &[f64]| -> f64 {
            (0..n)
                .map(|d| {
                    let v = (lv[i * n + d] as f64).exp();
                    let e = x[d] - mean[i * n + d] as f64;
                    (-0.5 * e * e / v).exp() / (2.0 * std::f64::consts::PI * v).sqrt()
                })
                .product()
        };
        let draw = |i: usize, rng: &mut ChaCha8Rng| -> Vec<f64> {
            (0..n)
                .map(|d| {
                    let z: f64 = StandardNormal.sample(rng);
                    mean[i * n + d] as f64 + (0.5 * lv[i * n + d] as f64).exp() * z
                })
                .collect()
        };
        // E[X] and Var[X] of the estimator's mean.
        let stats = |xs: &[f64]| {
            let m = xs.iter().sum::<f64>() / xs.len() as f64;
            let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64;
            (m, v / xs.len() as f64)
        };
        let mix: Vec<f64> = (0..draws)
            .map(|_| {
                let i = rng.random_range(0..b);
                let x = draw(i, rng);
                (0..b).map(|j| density(j, &x)).sum::<f64>() / b as f64
            })
            .collect();
        let (mm, mv) = stats(&mix);
        let mut estimate = -mm.ln();
        let mut var = mv / (mm * mm);
        for i in 0..b {
            let own: Vec<f64> = (0..draws).map(|_| density(i, &draw(i, rng))).collect();
            let (m, v) = stats(&own);
            estimate += m.ln() / b as f64;
            var += v / (m * m) / (b * b) as f64;
        }
        (estimate, var.sqrt())
    }

    #[test]
    fn jrd_matches_a_monte_carlo_estimate_within_three_standard_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for case in 0..4 {
            let (m, lv) = random_ensemble(&mut rng, 5, 3, case % 2 == 0);
            let closed = jrd(&f64s(&m), &f64s(&lv), 5, 3);
            let (mc, se) = jrd_monte_carlo(&m, &lv, 5, 3, 200_000, &mut rng);
            assert!(
                (closed - mc).abs() < 3.0 * se,
                "case {case}: closed {closed}, MC {mc} ± {se}"
            );
        }
    }

    #[test]
    fn sampling_averages_to_its_expectation() {
        // E[s²] = (1/B) Σ v_b + (1/(B−1)) Σ (μ_b − μ̄)², per dimension.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (m, lv) = random_ensemble(&mut rng, 5, 3, false);
        let draws = 100_000;
        let samples: Vec<f64> = (0..draws)
            .map(|_| {
                let eps: Vec<f32> = (0..15).map(|_| StandardNormal.sample(&mut rng)).collect();
                uncertainty_sampling(&m, &lv, &eps, 5, 3)
            })
            .collect();
        let mean = samples.iter().sum::<f64>() / draws as f64;
        let sd = (samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / (draws - 1) as f64).sqrt();
        let expected: f64 = (0..3)
            .map(|d| {
                let mu = (0..5).map(|b| m[b * 3 + d] as f64).sum::<f64>() / 5.0;
                (0..5).map(|b| (lv[b * 3 + d] as f64).exp()).sum::<f64>() / 5.0
                    + (0..5).map(|b| (m[b * 3 + d] as f64 - mu).powi(2)).sum::<f64>() / 4.0
            })
            .sum();
        assert!(
            (mean - expected).abs() < 3.0 * sd / (draws as f64).sqrt(),
            "{mean} vs {expected}"
        );
    }

    #[test]
    fn mixture_variance_of_identical_members_is_their_variance() {
        let mv = mixture_variance(&[1.0, 2.0, 1.0, 2.0], &[0.0, 1.0, 0.0, 1.0], 2, 2);
        assert!((mv - (1.0 + 1f64.exp())).abs() < 1e-12);
    }
}
