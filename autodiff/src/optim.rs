//! First-order optimizers over parameter tensors: Adam and SGD. Each keeps its configuration
//! (hyper-parameters) apart from its state (moments, step count), and updates parameters in place
//! given their gradients, in the same order every step.

use crate::{Float, Tensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Below this many parameters in all, an optimizer step runs on the calling thread.
const PAR_MIN_ELEMENTS: usize = 1 << 15;

/// Elements per parallel task of an optimizer step.
const CHUNK: usize = 1 << 13;

/// Adam's hyper-parameters (Kingma & Ba 2015), with PyTorch's defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Step size α. Default 1e-3, the paper's training rate.
    pub learning_rate: f64,
    /// Decay of the first-moment average β₁. Default 0.9.
    pub beta1: f64,
    /// Decay of the second-moment average β₂. Default 0.999.
    pub beta2: f64,
    /// ε added to √v̂ for stability. Default 1e-8.
    pub epsilon: f64,
    /// L2 weight decay λ added to the gradient (g + λθ, as `torch.optim.Adam`). Default 0.
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            learning_rate: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            weight_decay: 0.0,
        }
    }
}

/// Adam: `m ← β₁m + (1−β₁)g`, `v ← β₂v + (1−β₂)g²`,
/// `θ ← θ − α·m̂/(√v̂ + ε)` with the bias corrections `m̂ = m/(1−β₁ᵗ)`, `v̂ = v/(1−β₂ᵗ)`.
///
/// ```
/// use autodiff::{Adam, AdamConfig, Tensor};
/// let mut theta = Tensor::from_vec(&[1], vec![1.0f64]);
/// let mut adam = Adam::new(AdamConfig { learning_rate: 0.1, ..AdamConfig::default() });
/// for _ in 0..200 {
///     let g = theta.map(|t| 2.0 * (t - 3.0)); // ∇(θ − 3)²
///     adam.step(&mut [&mut theta], &[&g]);
/// }
/// assert!((theta.item() - 3.0).abs() < 1e-2);
/// ```
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Adam<T: Float> {
    /// Hyper-parameters.
    pub config: AdamConfig,
    first: Vec<Tensor<T>>,
    second: Vec<Tensor<T>>,
    steps: u64,
}

impl<T: Float> Adam<T> {
    /// An optimizer with zero moments; they take the parameters' shapes at the first step.
    pub fn new(config: AdamConfig) -> Self {
        Adam {
            config,
            first: Vec::new(),
            second: Vec::new(),
            steps: 0,
        }
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// One update of every parameter from its gradient.
    ///
    /// # Panics
    /// If the parameter and gradient lists differ in length or shapes, or change between steps.
    #[track_caller]
    pub fn step(&mut self, params: &mut [&mut Tensor<T>], grads: &[&Tensor<T>]) {
        check_pairs(params, grads);
        if self.first.is_empty() {
            self.first = params.iter().map(|p| Tensor::zeros(p.dims())).collect();
            self.second = self.first.clone();
        }
        assert_eq!(
            self.first.len(),
            params.len(),
            "Adam: {} parameters this step, {} before",
            params.len(),
            self.first.len()
        );
        self.steps += 1;
        let c = self.config;
        let t = self.steps as i32;
        let (b1, b2) = (T::from_f64(c.beta1), T::from_f64(c.beta2));
        let (one_b1, one_b2) = (T::ONE - b1, T::ONE - b2);
        // Fold both bias corrections into the step size: α_t = α·√(1−β₂ᵗ)/(1−β₁ᵗ), and
        // ε̂ = ε·√(1−β₂ᵗ), which is algebraically the update above.
        let bc2 = (1.0 - c.beta2.powi(t)).sqrt();
        let lr = T::from_f64(c.learning_rate * bc2 / (1.0 - c.beta1.powi(t)));
        let eps = T::from_f64(c.epsilon * bc2);
        let wd = T::from_f64(c.weight_decay);
        for (p, m) in params.iter().zip(&self.first) {
            assert_eq!(
                m.shape(),
                p.shape(),
                "Adam: parameter shape changed to {}",
                p.shape()
            );
        }
        // The update is element-wise, so splitting it into chunks run in parallel gives the
        // same bits as one pass.
        let update = |p: &mut [T], g: &[T], m: &mut [T], v: &mut [T]| {
            for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m).zip(v) {
                let g = g + wd * *p;
                *m = b1 * *m + one_b1 * g;
                *v = b2 * *v + one_b2 * g * g;
                *p -= lr * *m / (v.sqrt() + eps);
            }
        };
        let total: usize = params.iter().map(|p| p.numel()).sum();
        if total >= PAR_MIN_ELEMENTS {
            let tensors = params
                .par_iter_mut()
                .zip(grads)
                .zip(&mut self.first)
                .zip(&mut self.second);
            tensors.for_each(|(((p, g), m), v)| {
                p.data_mut()
                    .par_chunks_mut(CHUNK)
                    .zip(g.data().par_chunks(CHUNK))
                    .zip(m.data_mut().par_chunks_mut(CHUNK))
                    .zip(v.data_mut().par_chunks_mut(CHUNK))
                    .for_each(|(((p, g), m), v)| update(p, g, m, v));
            });
        } else {
            for (((p, g), m), v) in params
                .iter_mut()
                .zip(grads)
                .zip(&mut self.first)
                .zip(&mut self.second)
            {
                update(p.data_mut(), g.data(), m.data_mut(), v.data_mut());
            }
        }
    }
}

/// Stochastic gradient descent with optional heavy-ball momentum:
/// `u ← μu + g`, `θ ← θ − α u` (PyTorch's convention).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Sgd<T: Float> {
    /// Step size α.
    pub learning_rate: f64,
    /// Momentum μ ∈ [0, 1); 0 is plain gradient descent.
    pub momentum: f64,
    velocity: Vec<Tensor<T>>,
}

impl<T: Float> Sgd<T> {
    /// An optimizer with zero velocity.
    pub fn new(learning_rate: f64, momentum: f64) -> Self {
        Sgd {
            learning_rate,
            momentum,
            velocity: Vec::new(),
        }
    }

    /// One update of every parameter from its gradient.
    ///
    /// # Panics
    /// If the parameter and gradient lists differ in length or shapes.
    #[track_caller]
    pub fn step(&mut self, params: &mut [&mut Tensor<T>], grads: &[&Tensor<T>]) {
        check_pairs(params, grads);
        if self.velocity.is_empty() {
            self.velocity = params.iter().map(|p| Tensor::zeros(p.dims())).collect();
        }
        let (lr, mu) = (T::from_f64(self.learning_rate), T::from_f64(self.momentum));
        for ((p, g), u) in params.iter_mut().zip(grads).zip(&mut self.velocity) {
            for ((p, &g), u) in p.data_mut().iter_mut().zip(g.data()).zip(u.data_mut()) {
                *u = mu * *u + g;
                *p -= lr * *u;
            }
        }
    }
}

#[track_caller]
fn check_pairs<T: Float>(params: &[&mut Tensor<T>], grads: &[&Tensor<T>]) {
    assert_eq!(
        params.len(),
        grads.len(),
        "optimizer: {} parameters but {} gradients",
        params.len(),
        grads.len()
    );
    for (p, g) in params.iter().zip(grads) {
        assert_eq!(
            p.shape(),
            g.shape(),
            "optimizer: parameter {} and gradient {} differ",
            p.shape(),
            g.shape()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f(θ) = ½ θᵀ A θ − bᵀθ with A SPD; minimum at A⁻¹b.
    #[test]
    fn adam_converges_on_a_convex_quadratic() {
        let a = [[3.0, 0.5, 0.0], [0.5, 2.0, 0.3], [0.0, 0.3, 1.0]];
        let b = [1.0, -2.0, 0.5];
        let mut theta = Tensor::<f64>::zeros(&[3]);
        let mut adam = Adam::new(AdamConfig {
            learning_rate: 0.05,
            ..AdamConfig::default()
        });
        for _ in 0..3000 {
            let t = theta.data().to_vec();
            let g = Tensor::from_fn(&[3], |i| (0..3).map(|j| a[i][j] * t[j]).sum::<f64>() - b[i]);
            adam.step(&mut [&mut theta], &[&g]);
        }
        // Check A θ = b.
        let t = theta.data();
        for i in 0..3 {
            let r: f64 = (0..3).map(|j| a[i][j] * t[j]).sum::<f64>() - b[i];
            assert!(r.abs() < 1e-6, "residual {r} at row {i}, θ = {t:?}");
        }
        assert_eq!(adam.steps(), 3000);
    }

    #[test]
    fn adam_first_step_moves_by_the_learning_rate() {
        // With bias correction, step 1 is −α·g/(|g| + ε) ≈ −α·sign(g).
        let mut theta = Tensor::from_vec(&[2], vec![1.0f64, 1.0]);
        let g = Tensor::from_vec(&[2], vec![0.3, -40.0]);
        let mut adam = Adam::new(AdamConfig::default());
        adam.step(&mut [&mut theta], &[&g]);
        assert!((theta.data()[0] - (1.0 - 1e-3)).abs() < 1e-9);
        assert!((theta.data()[1] - (1.0 + 1e-3)).abs() < 1e-9);
    }

    #[test]
    fn adam_in_parallel_chunks_equals_the_sequential_update() {
        // One Adam over a parameter set large enough for the parallel path against one Adam per
        // 1000-element piece (each below the threshold, so sequential): three steps, same bits.
        let n = 3 * PAR_MIN_ELEMENTS / 2 + 7;
        let value = |i: usize, step: usize| ((i * 7919 + step * 104_729) % 2001) as f32 / 1000.0 - 1.0;
        let config = AdamConfig {
            weight_decay: 0.01,
            ..AdamConfig::default()
        };
        let mut whole = [
            Tensor::from_vec(&[n - 100], vec![0.5; n - 100]),
            Tensor::from_vec(&[100], vec![0.5; 100]),
        ];
        let mut pieces: Vec<Tensor<f32>> = (0..n)
            .step_by(1000)
            .map(|i| Tensor::from_vec(&[(n - i).min(1000)], vec![0.5; (n - i).min(1000)]))
            .collect();
        let mut adam_whole = Adam::new(config);
        let mut adam_pieces: Vec<Adam<f32>> = pieces.iter().map(|_| Adam::new(config)).collect();
        for step in 0..3 {
            let g: Vec<f32> = (0..n).map(|i| value(i, step)).collect();
            let grads = [
                Tensor::from_vec(&[n - 100], g[..n - 100].to_vec()),
                Tensor::from_vec(&[100], g[n - 100..].to_vec()),
            ];
            let mut params: Vec<&mut Tensor<f32>> = whole.iter_mut().collect();
            adam_whole.step(&mut params, &grads.iter().collect::<Vec<_>>());
            for (k, (p, adam)) in pieces.iter_mut().zip(&mut adam_pieces).enumerate() {
                let gk = Tensor::from_vec(p.dims(), g[k * 1000..][..p.numel()].to_vec());
                adam.step(&mut [p], &[&gk]);
            }
        }
        let joined: Vec<f32> = whole.iter().flat_map(|t| t.data().to_vec()).collect();
        let split: Vec<f32> = pieces.iter().flat_map(|t| t.data().to_vec()).collect();
        assert_eq!(joined, split);
        assert!(joined.iter().any(|&v| v != 0.5));
    }

    #[test]
    fn sgd_with_momentum_converges() {
        let mut theta = Tensor::from_vec(&[1], vec![5.0f64]);
        let mut sgd = Sgd::new(0.1, 0.5);
        for _ in 0..200 {
            let g = theta.map(|t| 2.0 * (t + 1.0));
            sgd.step(&mut [&mut theta], &[&g]);
        }
        assert!((theta.item() + 1.0).abs() < 1e-8);
    }
}
