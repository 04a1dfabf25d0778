//! The PENN as rollout dynamics (eq. 4): every step, each sample propagates with one member's
//! mean, `x_{t+1} = x_t + μ_b Δt`, b drawn uniformly per sample and step (or once per rollout),
//! predicted by `penn`'s tape-free inference — all B members for all K samples when the cost
//! needs the step's uncertainty, only each sample's drawn member when it does not — and its
//! planar pose is integrated from the new velocities, `ψ += r Δt`, `p += R(ψ)(v_x, v_y) Δt`
//! (semi-implicit Euler). The step's uncertainty (JRD, sampling or mixture variance, in the
//! paper's space of the scaled next-state residual Δx̃ = ẋ·Δt/s, `penn::ResidualSpace`) goes to
//! the cost.
//!
//! Each sample keeps its own history window of the last H (x, u) pairs, oldest first; the first
//! step's window is the real history with the sample's first action as the newest action. All
//! buffers are allocated at construction.
//!
//! A terrain-aware PENN (one with a map encoder, Q3) also needs, at every step of every sample,
//! the heading-aligned elevation patch under the sample's predicted pose (x, y, ψ) *before* the
//! step — the terrain the transition (x_t, u_t) → x_{t+1} is driven over. A [`PatchSource`]
//! fills it; this crate knows nothing of where the heights come from (the experiments implement
//! it over the simulator's elevation map).

/// Fills robot-centred, heading-aligned elevation patches: the one extractor the rollouts use.
pub trait PatchSource: Send + Sync {
    /// Writes the `cells × cells` patch at pose (x, y, ψ) into `out` (row r forward, column q
    /// to the left, heights relative to the height under (x, y), as the training data).
    fn fill(&self, x: f32, y: f32, yaw: f32, out: &mut [f32]);
}

use crate::costs::state;
use crate::noise::mix;
use crate::traits::{Dynamics, Situated};
use penn::{InferenceEngine, InputLayout, Penn, Uncertainty, Workspace};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Samples per parallel task of the patch extraction (fixed, so results do not depend on the
/// number of threads — each patch is a pure function of its pose anyway).
const PATCH_CHUNK: usize = 64;

/// Which member propagates a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum MemberChoice {
    /// A fresh uniform draw per sample and step (the paper's eq. 4; TS1 in PETS' terms).
    PerStep,
    /// One draw per rollout, kept for the whole horizon (TS∞ in PETS' terms).
    PerRollout,
}

/// What the adapter computes as the step uncertainty.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum UncertaintyKind {
    /// None (zeros).
    None,
    /// The closed-form Jensen-Rényi divergence (eq. 8–9).
    Jrd,
    /// Uncertainty sampling (eq. 5).
    Sampling,
    /// The mixture variance.
    MixtureVariance,
}

/// Errors of the adapter.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AdapterError {
    /// The model needs elevation patches and no patch source was given.
    #[error(
        "the PENN has a map encoder: its rollouts need elevation patches (build the adapter with a patch source)"
    )]
    NeedsMaps,
    /// A patch source was given for a model without a map encoder.
    #[error("a patch source was given, but the PENN has no map encoder to read the patches")]
    NoEncoder,
    /// The model is not the paper's (x = (v_x, v_y, r), u = (δ, v_des)) shape.
    #[error("the PENN predicts {state} states from {action} actions; the rollout adapter needs 3 and 2")]
    WrongShape {
        /// State dimension n of the model.
        state: usize,
        /// Action dimension m.
        action: usize,
    },
}

/// The PENN rollout model.
pub struct PennDynamics {
    engine: InferenceEngine,
    workspace: Workspace,
    uncertainty: UncertaintyKind,
    choice: MemberChoice,
    dt: f32,
    layout: InputLayout,
    /// The real history: H − 1 past pairs, then the current state x₀ (its action slot unused).
    context: Vec<f32>,
    pose: [f32; 3],
    inputs: Vec<f32>,
    velocity: Vec<[f32; 3]>,
    poses: Vec<[f32; 3]>,
    members: Vec<u8>,
    /// The member of every sample at the current step.
    step_members: Vec<u8>,
    rng: ChaCha8Rng,
    seed: u64,
    samples: usize,
    /// The patch source and the patches of the current step `[K][P²]` (empty without a map).
    patches: Option<Arc<dyn PatchSource>>,
    maps: Vec<f32>,
}

impl PennDynamics {
    /// An adapter for up to `capacity` samples of a model without a map encoder.
    ///
    /// # Errors
    /// [`AdapterError`] if the model has a map encoder or not the paper's dimensions.
    pub fn new(
        model: &Penn,
        capacity: usize,
        uncertainty: UncertaintyKind,
        choice: MemberChoice,
    ) -> Result<Self, AdapterError> {
        Self::build(model, capacity, uncertainty, choice, None)
    }

    /// An adapter for a terrain-aware model: every step fills each sample's patch from
    /// `patches` at its pose before the step.
    ///
    /// # Errors
    /// [`AdapterError`] if the model has no map encoder or not the paper's dimensions.
    pub fn with_patches(
        model: &Penn,
        capacity: usize,
        uncertainty: UncertaintyKind,
        choice: MemberChoice,
        patches: Arc<dyn PatchSource>,
    ) -> Result<Self, AdapterError> {
        Self::build(model, capacity, uncertainty, choice, Some(patches))
    }

    fn build(
        model: &Penn,
        capacity: usize,
        uncertainty: UncertaintyKind,
        choice: MemberChoice,
        patches: Option<Arc<dyn PatchSource>>,
    ) -> Result<Self, AdapterError> {
        let c = model.config();
        match (&c.map_encoder, &patches) {
            (Some(_), None) => return Err(AdapterError::NeedsMaps),
            (None, Some(_)) => return Err(AdapterError::NoEncoder),
            _ => {}
        }
        if c.state_dim != 3 || c.action_dim != 2 {
            return Err(AdapterError::WrongShape {
                state: c.state_dim,
                action: c.action_dim,
            });
        }
        let engine = InferenceEngine::new(model);
        let workspace = engine.workspace(capacity);
        let f = engine.input_dim();
        Ok(PennDynamics {
            workspace,
            uncertainty,
            choice,
            dt: c.dt as f32,
            layout: c.layout(),
            context: vec![0.0; f],
            pose: [0.0; 3],
            inputs: vec![0.0; capacity * f],
            velocity: vec![[0.0; 3]; capacity],
            poses: vec![[0.0; 3]; capacity],
            members: vec![0; capacity],
            step_members: vec![0; capacity],
            rng: ChaCha8Rng::seed_from_u64(0),
            seed: 0,
            samples: 0,
            maps: vec![
                0.0;
                if patches.is_some() {
                    capacity * engine.patch_len()
                } else {
                    0
                }
            ],
            patches,
            engine,
        })
    }

    /// The patches of the last step, `[K][P²]` (empty for a model without a map encoder).
    pub fn last_patches(&self) -> &[f32] {
        &self.maps[..self.samples * self.engine.patch_len()]
    }

    /// Replaces the model (after retraining), keeping the buffers.
    ///
    /// # Panics
    /// If the new model has other dimensions.
    pub fn set_model(&mut self, model: &Penn) {
        let engine = InferenceEngine::new(model);
        assert_eq!(
            engine.input_dim(),
            self.engine.input_dim(),
            "set_model: another input width"
        );
        assert_eq!(
            engine.members(),
            self.engine.members(),
            "set_model: another ensemble size"
        );
        self.engine = engine;
    }
}

impl Situated for PennDynamics {
    /// The situation rollouts start from: the past H − 1 (x, u) pairs, oldest first
    /// (`InputLayout::past` values), the current observed state x₀ = (v_x, v_y, r), and the
    /// pose (x, y, ψ).
    ///
    /// # Panics
    /// If `past` has the wrong length.
    fn set_context(&mut self, past: &[f32], current: [f32; 3], pose: [f32; 3]) {
        let l = self.layout;
        assert_eq!(
            past.len(),
            l.past(),
            "set_context: {} past values for H = {}",
            past.len(),
            l.history
        );
        self.context[..l.past()].copy_from_slice(past);
        self.context[l.newest_state()].copy_from_slice(&current);
        self.pose = pose;
    }
}

impl Dynamics for PennDynamics {
    fn state_dim(&self) -> usize {
        state::DIM
    }

    fn begin(&mut self, samples: usize, seed: u64) {
        assert!(
            samples <= self.velocity.len(),
            "PennDynamics: {samples} samples exceed the capacity {}",
            self.velocity.len()
        );
        let f = self.engine.input_dim();
        self.samples = samples;
        self.seed = seed;
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        let s = self.layout.newest_state();
        let current = [
            self.context[s.start],
            self.context[s.start + 1],
            self.context[s.start + 2],
        ];
        let b = self.engine.members();
        for k in 0..samples {
            self.inputs[k * f..][..f].copy_from_slice(&self.context);
            self.velocity[k] = current;
            self.poses[k] = self.pose;
            self.members[k] = self.rng.random_range(0..b) as u8;
        }
    }

    fn step(&mut self, t: usize, actions: &[f32], states: &mut [f32], uncertainty: &mut [f32]) {
        let (k_len, f, dt, l) = (self.samples, self.engine.input_dim(), self.dt, self.layout);
        // The newest pair of every window: (x_t, u_t).
        for k in 0..k_len {
            let w = &mut self.inputs[k * f..][..f];
            w[l.newest_state()].copy_from_slice(&self.velocity[k]);
            w[l.newest_action()].copy_from_slice(&actions[k * 2..][..2]);
        }
        let mode = match self.uncertainty {
            UncertaintyKind::None => Uncertainty::None,
            UncertaintyKind::Jrd => Uncertainty::Jrd,
            UncertaintyKind::MixtureVariance => Uncertainty::MixtureVariance,
            UncertaintyKind::Sampling => Uncertainty::Sampling {
                seed: mix(self.seed, t as u64 + 1),
            },
        };
        let maps = match &self.patches {
            Some(source) => {
                let p = self.engine.patch_len();
                let poses = &self.poses[..k_len];
                self.maps[..k_len * p]
                    .par_chunks_mut(PATCH_CHUNK * p)
                    .zip(poses.par_chunks(PATCH_CHUNK))
                    .for_each(|(out, poses)| {
                        for (out, pose) in out.chunks_exact_mut(p).zip(poses) {
                            source.fill(pose[0], pose[1], pose[2], out);
                        }
                    });
                Some(&self.maps[..k_len * p])
            }
            None => None,
        };
        let b = self.engine.members();
        // This step's member of every sample, drawn in sample order.
        for k in 0..k_len {
            if self.choice == MemberChoice::PerStep {
                self.step_members[k] = self.rng.random_range(0..b) as u8;
            } else {
                self.step_members[k] = self.members[k];
            }
        }
        let inputs = &self.inputs[..k_len * f];
        // Without an uncertainty only the drawn member of each sample is needed: 1/B of the
        // network, the same means bit for bit.
        let (means, unc): (&[f32], Option<&[f32]>) = if mode == Uncertainty::None {
            let m =
                self.engine
                    .predict_selected(inputs, maps, &self.step_members[..k_len], &mut self.workspace);
            (m, None)
        } else {
            let p = self.engine.predict(inputs, maps, mode, &mut self.workspace);
            (p.mean, Some(p.uncertainty))
        };
        let n = self.engine.state_dim();
        let stride = if unc.is_some() { b * n } else { n };
        for k in 0..k_len {
            let offset = if unc.is_some() {
                k * stride + self.step_members[k] as usize * n
            } else {
                k * stride
            };
            let mu = &means[offset..][..n];
            let v = &mut self.velocity[k];
            for d in 0..3 {
                v[d] += mu[d] * dt;
            }
            let p = &mut self.poses[k];
            p[2] += v[2] * dt;
            let (s, c) = p[2].sin_cos();
            p[0] += (c * v[0] - s * v[1]) * dt;
            p[1] += (s * v[0] + c * v[1]) * dt;
            states[k * state::DIM..][..state::DIM].copy_from_slice(&[p[0], p[1], p[2], v[0], v[1], v[2]]);
            uncertainty[k] = unc.map_or(0.0, |u| u[k]);
            // Slide the window: drop the oldest pair.
            l.shift(&mut self.inputs[k * f..][..f]);
        }
    }
}
