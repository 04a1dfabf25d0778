//! Parameter initialization.

use crate::{Float, Tensor};
use rand::{Rng, RngExt};

/// Eq. (17): every entry drawn from U(−√(1/n_in), +√(1/n_in)), where `fan_in` = n_in is the
/// size of the layer input. Used for both weights and biases, independently per ensemble
/// member (the only difference between members, as the paper notes).
///
/// Values are drawn in `f64` and rounded, so an `f32` and an `f64` tensor drawn from equal RNG
/// states agree to `f32` rounding.
///
/// # Panics
/// If `fan_in` is 0.
#[track_caller]
pub fn uniform_fan_in<T: Float, R: Rng + ?Sized>(dims: &[usize], fan_in: usize, rng: &mut R) -> Tensor<T> {
    assert!(fan_in > 0, "uniform_fan_in: fan_in must be positive");
    let bound = (1.0 / fan_in as f64).sqrt();
    Tensor::from_fn(dims, |_| T::from_f64(rng.random_range(-bound..bound)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn values_are_bounded_and_spread_like_a_uniform() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let t: Tensor<f64> = uniform_fan_in(&[200, 100], 25, &mut rng);
        let bound = 0.2;
        assert!(t.data().iter().all(|&x| x.abs() < bound));
        let n = t.numel() as f64;
        let mean = t.sum() / n;
        let var = t.data().iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        // U(−a, a): mean 0, variance a²/3 = 0.01333…; 20 000 draws → s.e. of the mean ≈ 8e-4.
        assert!(mean.abs() < 4e-3, "mean {mean}");
        assert!((var - bound * bound / 3.0).abs() < 5e-4, "variance {var}");
    }

    #[test]
    fn same_seed_same_values() {
        let a: Tensor<f32> = uniform_fan_in(&[3, 4], 4, &mut ChaCha8Rng::seed_from_u64(1));
        let b: Tensor<f32> = uniform_fan_in(&[3, 4], 4, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(a, b);
    }
}
