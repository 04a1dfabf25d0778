//! The paper's cost terms (Experiments A–C), batched over samples:
//!
//! * Track = γᵗ · 10000 · M(p_x, p_y), γ = 0.9 — a hard penalty where the map M says the vehicle
//!   must not be, discounted along the horizon;
//! * Speed = (√(v_x² + v_y²) − v_target)²;
//! * Stable = 10000 · I(|β| > 0.3), β = −atan(v_y/|v_x|);
//! * information gain −w_D·D (eq. 12, D the JRD or uncertainty sampling of the step);
//! * Naive w₁·𝔘 (eq. 14) and Hybrid w₁·𝔘 + w₂·I(𝔘 > ξ) (eq. 15) uncertainty penalties;
//!
//! combined as q = α₁ Track + α₂ Speed + α₃ Stable (eq. 11) plus the uncertainty term. The
//! quadratic control cost lives in the samplers.
//!
//! States are `[x, y, ψ, v_x, v_y, r]` per sample ([`state`]).

use crate::traits::Cost;
use serde::{Deserialize, Serialize};

/// Indices of the rollout state vector.
pub mod state {
    /// World x [m].
    pub const X: usize = 0;
    /// World y [m].
    pub const Y: usize = 1;
    /// Heading ψ [rad].
    pub const YAW: usize = 2;
    /// Body longitudinal velocity v_x [m/s].
    pub const VX: usize = 3;
    /// Body lateral velocity v_y [m/s].
    pub const VY: usize = 4;
    /// Yaw rate r [rad/s].
    pub const R: usize = 5;
    /// Values per sample.
    pub const DIM: usize = 6;
}

/// The map M: 1 where the vehicle must not be, 0 where it may (values in between are allowed).
pub trait CostMap: Sync {
    /// M(x, y).
    fn value(&self, x: f32, y: f32) -> f32;
}

/// A map that allows everything (for tests and open spaces).
pub struct NoMap;

impl CostMap for NoMap {
    fn value(&self, _x: f32, _y: f32) -> f32 {
        0.0
    }
}

/// How uncertainty enters the cost.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum UncertaintyTerm {
    /// Not at all (uncertainty-neutral).
    None,
    /// Information gain −w_D·D, eq. (12) (exploration: Ours with JRD, US with sampling).
    InfoGain {
        /// w_D (paper: 100).
        weight: f32,
    },
    /// Naive penalty w₁·𝔘, eq. (14).
    Naive {
        /// w₁ (paper: 1000).
        weight: f32,
    },
    /// Hybrid penalty w₁·𝔘 + w₂·I(𝔘 > ξ), eq. (15).
    Hybrid {
        /// w₁ (paper: 1000 for Hybrid, 0 for Conservative).
        weight: f32,
        /// w₂ (paper: 10000).
        hard_weight: f32,
        /// ξ (paper: 0.15 for Hybrid, 0.02 for Conservative).
        threshold: f32,
    },
}

/// Weights and constants of the task cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskCostConfig {
    /// α₁ of Track.
    pub track_weight: f32,
    /// α₂ of Speed.
    pub speed_weight: f32,
    /// α₃ of Stable (0 during exploration).
    pub stable_weight: f32,
    /// v_target [m/s] (exploration 50 km/h, race track 45 km/h, off-road 30 km/h).
    pub target_speed: f32,
    /// γ of Track's discount γᵗ (paper: 0.9).
    pub track_discount: f32,
    /// Track's penalty (paper: 10000).
    pub track_penalty: f32,
    /// Stable's penalty (paper: 10000).
    pub stable_penalty: f32,
    /// |β| limit of Stable [rad] (paper: 0.3).
    pub sideslip_limit: f32,
    /// The uncertainty term.
    pub uncertainty: UncertaintyTerm,
    /// Penalty per step while the heading points backwards along the course (cos ψ < 0, the
    /// course running toward +x, its bends within ±17°). Not one of the paper's terms: the off-road
    /// route is up to 16 m wide, room to turn round in; 0 switches it off.
    #[serde(default)]
    pub wrong_way_penalty: f32,
}

impl TaskCostConfig {
    /// Exploration (Q1): Track + Speed at 50 km/h, with the given uncertainty term.
    pub fn exploration(uncertainty: UncertaintyTerm) -> Self {
        TaskCostConfig {
            track_weight: 1.0,
            speed_weight: 1.0,
            stable_weight: 0.0,
            target_speed: 50.0 / 3.6,
            track_discount: 0.9,
            track_penalty: 10_000.0,
            stable_penalty: 10_000.0,
            sideslip_limit: 0.3,
            uncertainty,
            wrong_way_penalty: 0.0,
        }
    }

    /// Deployment (Q2, Q3): Track + Speed + Stable at `target_speed`.
    pub fn deployment(target_speed: f32, uncertainty: UncertaintyTerm) -> Self {
        TaskCostConfig {
            stable_weight: 1.0,
            target_speed,
            ..Self::exploration(uncertainty)
        }
    }
}

/// The paper's task cost over a map M.
pub struct TaskCost<M> {
    /// Weights and constants.
    pub config: TaskCostConfig,
    /// The map M.
    pub map: M,
    discount: Vec<f32>,
}

impl<M: CostMap> TaskCost<M> {
    /// A cost for horizons up to `horizon` steps.
    pub fn new(config: TaskCostConfig, map: M, horizon: usize) -> Self {
        let discount = (0..horizon.max(1))
            .map(|t| config.track_discount.powi(t as i32))
            .collect();
        TaskCost {
            config,
            map,
            discount,
        }
    }

    /// The running cost of one state at step t with uncertainty u (without the control cost).
    #[inline]
    pub fn state_cost(&self, t: usize, s: &[f32], u: f32) -> f32 {
        let c = &self.config;
        let mut q = 0.0;
        if c.track_weight != 0.0 {
            q += c.track_weight
                * self.discount[t.min(self.discount.len() - 1)]
                * c.track_penalty
                * self.map.value(s[state::X], s[state::Y]);
        }
        let (vx, vy) = (s[state::VX], s[state::VY]);
        let speed = (vx * vx + vy * vy).sqrt() - c.target_speed;
        q += c.speed_weight * speed * speed;
        if c.stable_weight != 0.0 {
            let beta = -(vy / vx.abs().max(1e-3)).atan();
            if beta.abs() > c.sideslip_limit {
                q += c.stable_weight * c.stable_penalty;
            }
        }
        if c.wrong_way_penalty != 0.0 && s[state::YAW].cos() < 0.0 {
            q += c.wrong_way_penalty;
        }
        q + match c.uncertainty {
            UncertaintyTerm::None => 0.0,
            UncertaintyTerm::InfoGain { weight } => -weight * u,
            UncertaintyTerm::Naive { weight } => weight * u,
            UncertaintyTerm::Hybrid {
                weight,
                hard_weight,
                threshold,
            } => weight * u + if u.abs() > threshold { hard_weight } else { 0.0 },
        }
    }
}

impl<M: CostMap> Cost for TaskCost<M> {
    fn running(&self, t: usize, states: &[f32], _actions: &[f32], uncertainty: &[f32], cost: &mut [f32]) {
        for ((c, s), &u) in cost
            .iter_mut()
            .zip(states.chunks_exact(state::DIM))
            .zip(uncertainty)
        {
            *c += self.state_cost(t, s, u);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct HalfPlane;
    impl CostMap for HalfPlane {
        fn value(&self, x: f32, _y: f32) -> f32 {
            if x > 10.0 { 1.0 } else { 0.0 }
        }
    }

    #[test]
    fn terms_have_the_papers_values() {
        let cost = TaskCost::new(
            TaskCostConfig::deployment(
                10.0,
                UncertaintyTerm::Hybrid {
                    weight: 1000.0,
                    hard_weight: 10_000.0,
                    threshold: 0.15,
                },
            ),
            HalfPlane,
            35,
        );
        // In the forbidden half at t = 2: 0.9² · 10000; speed 12 vs 10: 4; β = 0.
        let s = [11.0, 0.0, 0.0, 12.0, 0.0, 0.0];
        assert!((cost.state_cost(2, &s, 0.0) - (8100.0 + 4.0)).abs() < 1e-2);
        // Sliding: |β| = atan(5/10) > 0.3 adds Stable's 10000; the speed is √125.
        let s = [0.0, 0.0, 0.0, 10.0, 5.0, 0.0];
        let want = 10_000.0 + (125f32.sqrt() - 10.0).powi(2);
        assert!((cost.state_cost(0, &s, 0.0) - want).abs() < 1e-2);
        // Uncertainty 0.1: soft part only; 0.2: the hard penalty too.
        let s = [0.0, 0.0, 0.0, 10.0, 0.0, 0.0];
        assert!((cost.state_cost(0, &s, 0.1) - 100.0).abs() < 1e-3);
        assert!((cost.state_cost(0, &s, 0.2) - 10_200.0).abs() < 1e-2);
        let explore = TaskCost::new(
            TaskCostConfig::exploration(UncertaintyTerm::InfoGain { weight: 100.0 }),
            NoMap,
            10,
        );
        let s = [0.0, 0.0, 0.0, 50.0 / 3.6, 0.0, 0.0];
        assert!((explore.state_cost(0, &s, 0.5) + 50.0).abs() < 1e-3);
    }

    #[test]
    fn every_term_grows_with_what_it_penalizes() {
        use rand::{RngExt, SeedableRng};
        struct Ramp;
        impl CostMap for Ramp {
            fn value(&self, x: f32, _y: f32) -> f32 {
                (x / 10.0).clamp(0.0, 1.0)
            }
        }
        let hybrid = UncertaintyTerm::Hybrid {
            weight: 1000.0,
            hard_weight: 10_000.0,
            threshold: 0.15,
        };
        let cost = TaskCost::new(TaskCostConfig::deployment(12.5, hybrid), Ramp, 35);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for case in 0..2000 {
            let t = rng.random_range(0..35);
            let s: [f32; 6] = [
                rng.random_range(-5.0..15.0),
                rng.random_range(-5.0..5.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(0.5..25.0),
                rng.random_range(-4.0..4.0),
                rng.random_range(-1.0..1.0),
            ];
            let u = rng.random_range(0.0..0.5f32);
            let q = cost.state_cost(t, &s, u);
            // Track: further into the forbidden ramp costs more.
            let mut deeper = s;
            deeper[state::X] += rng.random_range(0.0..5.0);
            assert!(cost.state_cost(t, &deeper, u) >= q - 1e-2, "case {case}: track");
            // Track is discounted: the same state later in the horizon costs no more.
            assert!(cost.state_cost(t + 1, &s, u) <= q + 1e-2, "case {case}: discount");
            // Speed: further from the target speed (same direction of travel, same β) costs
            // more.
            let (vx, vy) = (s[state::VX], s[state::VY]);
            let err = (vx * vx + vy * vy).sqrt() - 12.5;
            let mut further = s;
            let stretch = 1.0 + rng.random_range(0.0..0.5) * err.signum() / (err.abs() + 12.5) * 12.5;
            if stretch > 0.0 {
                further[state::VX] *= stretch;
                further[state::VY] *= stretch;
                assert!(cost.state_cost(t, &further, u) >= q - 1e-2, "case {case}: speed");
            }
            // Stable: more lateral velocity at the same v_x never costs less in that term, and
            // the 10000 appears exactly past |β| = 0.3.
            let beta = -(vy / vx).atan();
            let sliding = beta.abs() > 0.3;
            let no_speed = TaskCost::new(
                TaskCostConfig {
                    speed_weight: 0.0,
                    track_weight: 0.0,
                    ..TaskCostConfig::deployment(12.5, UncertaintyTerm::None)
                },
                NoMap,
                35,
            );
            assert_eq!(
                no_speed.state_cost(t, &s, u),
                if sliding { 10_000.0 } else { 0.0 },
                "case {case}: stable"
            );
            // Uncertainty: a larger 𝔘 costs more.
            let v = u + rng.random_range(0.0..0.5f32);
            assert!(cost.state_cost(t, &s, v) >= q - 1e-2, "case {case}: uncertainty");
        }
    }
}
