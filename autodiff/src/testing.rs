//! Shared helpers of the unit tests: seeded random tensors and a gradient check that weights each
//! output entry differently (a plain sum would give every entry the same weight and hide
//! transposition or indexing errors in a backward).

use crate::{GradcheckOptions, Graph, Tensor, Var, gradcheck};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Uniform entries in [lo, hi), seeded.
pub fn uniform(dims: &[usize], lo: f64, hi: f64, seed: u64) -> Tensor<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Tensor::from_fn(dims, |_| rng.random_range(lo..hi))
}

/// Entries with |x| in [lo, hi) and random sign: keeps kinks (relu at 0) and poles (1/x) out of
/// the finite-difference stencil.
pub fn away_from_zero(dims: &[usize], lo: f64, hi: f64, seed: u64) -> Tensor<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Tensor::from_fn(dims, |_| {
        let m: f64 = rng.random_range(lo..hi);
        if rng.random::<bool>() { m } else { -m }
    })
}

/// L = Σ out ⊙ R for a fixed random R of out's shape.
pub fn weighted_sum(g: &mut Graph<f64>, out: Var, seed: u64) -> Var {
    let r = uniform(g.shape(out).dims(), -1.0, 1.0, seed ^ 0x5eed);
    let r = g.constant(r);
    let p = g.mul(out, r);
    g.sum(p)
}

/// Gradient check of `Σ f(inputs) ⊙ R`, panicking with the worst entry on failure.
#[track_caller]
pub fn check(f: impl Fn(&mut Graph<f64>, &[Var]) -> Var, inputs: &[&Tensor<f64>]) {
    let inputs: Vec<Tensor<f64>> = inputs.iter().map(|&t| t.clone()).collect();
    let report = gradcheck(
        |g, v| {
            let out = f(g, v);
            weighted_sum(g, out, 99)
        },
        &inputs,
        GradcheckOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(report.entries > 0);
}
