//! Shared helpers of the workspace's end-to-end tests (`tests/e2e/`): seeded random streams and
//! tolerances, so every test states its numbers in one vocabulary.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A reproducible random stream for a test, named by its seed.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Relative agreement expected between an `f32` computation and its `f64` reference after a few
/// layers of accumulation (f32 ε ≈ 1.2e-7, times depth and width).
pub const F32_REL_TOL: f64 = 1e-4;

/// |a − b| ≤ atol + rtol·|b|.
pub fn close(a: f64, b: f64, rtol: f64, atol: f64) -> bool {
    (a - b).abs() <= atol + rtol * b.abs()
}

/// Asserts |got / want − 1| < rel; the panic names `what` and both values.
#[track_caller]
pub fn assert_rel(got: f64, want: f64, rel: f64, what: &str) {
    assert!(
        (got / want - 1.0).abs() < rel,
        "{what}: {got} vs {want}, beyond the relative tolerance {rel}"
    );
}
