//! The paper's space: the fixed state scale s and the scaled next-state residual Δx̃.
//!
//! The network predicts ẋ (standardized by its training split, see [`crate::Normalizer`]); the
//! paper's numbers live elsewhere. The first author's PENN package (GitHub
//! `tkkim-robot/safe_control`, `position_control/probabilistic_ensemble_nn/`: `module/module.py`
//! `normalize`, `dynamics/nn_sto_ens.py`) divides the state by a fixed scale,
//! s = (10 m/s, 5 m/s, 1 rad/s) for (v_x, v_y, r), and its network outputs the next scaled state
//! as a residual of the newest one; its JRD, its uncertainty-sampling thresholds (ξ = 0.02 and
//! 0.15) and its appendix RMSEs are all taken over that residual
//!
//! `Δx̃ = (x_{t+1} − x_t) / s = ẋ · Δt / s`  (per component),
//!
//! so a mean maps by the factor c = Δt / s and a variance by c². [`ResidualSpace`] is the one
//! owner of that map. The Jensen-Rényi divergence is invariant under any per-component affine
//! map (both of its terms shift by the same log-Jacobian, see the tests of
//! [`crate::uncertainty`]), so it is the same number in every space; uncertainty sampling and
//! the mixture variance are not, and [`crate::InferenceEngine`] evaluates them here.

use crate::PennConfig;

/// The paper's fixed state scale s of (v_x [m/s], v_y [m/s], r [rad/s]).
pub const PAPER_STATE_SCALE: [f64; 3] = [10.0, 5.0, 1.0];

/// The map from ẋ to the scaled next-state residual Δx̃ = ẋ · Δt / s of one model.
#[derive(Clone, Debug, PartialEq)]
pub struct ResidualSpace {
    /// c_d = Δt / s_d per state component.
    factor: Vec<f64>,
}

impl ResidualSpace {
    /// The space of a model with this configuration (its `dt` and `state_scale`).
    pub fn of(config: &PennConfig) -> Self {
        ResidualSpace {
            factor: config.state_scale.iter().map(|s| config.dt / s).collect(),
        }
    }

    /// c_d = Δt / s_d per component: Δx̃_d = c_d · ẋ_d.
    pub fn factor(&self) -> &[f64] {
        &self.factor
    }

    /// Δx̃_d of a rate ẋ_d (or of an error of ẋ_d).
    #[inline]
    pub fn residual(&self, d: usize, rate: f64) -> f64 {
        self.factor[d] * rate
    }

    /// The variance of Δx̃_d from a variance of ẋ_d.
    #[inline]
    pub fn variance(&self, d: usize, rate_variance: f64) -> f64 {
        self.factor[d] * self.factor[d] * rate_variance
    }

    /// The factor from the model's standardized output z_d (ẋ_d = σ_d z_d + m_d, σ = the
    /// normalizer's `target_std`) to Δx̃_d, up to the shift c_d m_d that no variance sees:
    /// c_d σ_d.
    pub fn from_standardized(&self, target_std: &[f64]) -> Vec<f64> {
        self.factor.iter().zip(target_std).map(|(c, s)| c * s).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_space_divides_the_step_by_the_fixed_scale() {
        let space = ResidualSpace::of(&PennConfig::paper());
        assert_eq!(space.factor(), &[0.01, 0.02, 0.1]);
        // 6 m/s² of v̇_x over 0.1 s is 0.6 m/s, 0.06 of the 10 m/s scale.
        assert!((space.residual(0, 6.0) - 0.06).abs() < 1e-15);
        // The authors' r noise, 0.06 rad/s, is 0.6 rad/s² of finite-difference rate: 0.06 again.
        assert!((space.variance(2, 0.36) - 0.0036).abs() < 1e-15);
        assert_eq!(space.from_standardized(&[2.0, 3.0, 4.0]), vec![0.02, 0.06, 0.4]);
    }
}
