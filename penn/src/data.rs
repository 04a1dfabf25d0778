//! Transition datasets built from recorded episodes (the set 𝒟 of eq. 2).
//!
//! A transition is a window of H consecutive (x, u) pairs ending at step t, oldest first, with
//! target ẋ_{t+1} = (x_{t+1} − x_t)/Δt. Windows never cross an episode boundary, so an episode of
//! T steps yields T − H transitions.

use crate::{PennConfig, PennError};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One recorded episode: observed states and applied actions at every control step, row-major.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Observed states x_t, `[T, n]` row-major.
    pub states: Vec<f32>,
    /// Actions u_t applied from t to t+1, `[T, m]` row-major.
    pub actions: Vec<f32>,
    /// Optional elevation patches observed at each step, `[T, P²]` row-major.
    pub maps: Option<Vec<f32>>,
}

impl Episode {
    /// Number of steps T (given the state dimension).
    pub fn len(&self, state_dim: usize) -> usize {
        self.states.len() / state_dim
    }
}

/// Transitions as flat row-major arrays: inputs `[N, H·(n+m)]`, optional map patches `[N, P²]`,
/// targets `[N, n]`, all in physical units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TransitionDataset {
    history_dim: usize,
    state_dim: usize,
    patch_len: usize,
    inputs: Vec<f32>,
    maps: Vec<f32>,
    targets: Vec<f32>,
}

impl TransitionDataset {
    /// An empty dataset for a model configuration.
    pub fn new(config: &PennConfig) -> Self {
        TransitionDataset {
            history_dim: config.history_dim(),
            state_dim: config.state_dim,
            patch_len: config.map_encoder.as_ref().map_or(0, |m| m.patch_len()),
            ..Default::default()
        }
    }

    /// All transitions of `episodes`.
    ///
    /// # Errors
    /// As [`TransitionDataset::push_episode`].
    pub fn from_episodes(config: &PennConfig, episodes: &[Episode]) -> Result<Self, PennError> {
        let mut d = Self::new(config);
        for e in episodes {
            d.push_episode(config, e)?;
        }
        Ok(d)
    }

    /// Appends the transitions of one episode.
    ///
    /// # Errors
    /// [`PennError::DimensionMismatch`] if the arrays do not fit the config (or maps are
    /// missing for a map model), [`PennError::NonFiniteData`] naming the first NaN/inf value.
    pub fn push_episode(&mut self, config: &PennConfig, episode: &Episode) -> Result<(), PennError> {
        let (n, m, h) = (config.state_dim, config.action_dim, config.history);
        let steps = episode.states.len() / n;
        let mismatch = |what: &str, expected: usize, found: usize| PennError::DimensionMismatch {
            what: what.to_string(),
            expected: expected.to_string(),
            found: found.to_string(),
        };
        if episode.states.len() != steps * n {
            return Err(mismatch(
                "episode states (multiple of n)",
                steps * n,
                episode.states.len(),
            ));
        }
        if episode.actions.len() != steps * m {
            return Err(mismatch(
                "episode actions (T·m)",
                steps * m,
                episode.actions.len(),
            ));
        }
        check_finite("episode states", &episode.states, n)?;
        check_finite("episode actions", &episode.actions, m)?;
        match (&episode.maps, self.patch_len) {
            (_, 0) => {}
            (Some(maps), p) if maps.len() == steps * p => check_finite("episode maps", maps, p)?,
            (Some(maps), p) => return Err(mismatch("episode maps (T·P²)", steps * p, maps.len())),
            (None, p) => {
                return Err(mismatch(
                    "episode maps for a map-encoder model (T·P²)",
                    steps * p,
                    0,
                ));
            }
        }
        let dt = config.dt as f32;
        let layout = config.layout();
        for t in (h - 1)..steps.saturating_sub(1) {
            let at = self.inputs.len();
            self.inputs.resize(at + layout.window(), 0.0);
            layout.window_at(&mut self.inputs[at..], &episode.states, &episode.actions, t);
            for d in 0..n {
                self.targets
                    .push((episode.states[(t + 1) * n + d] - episode.states[t * n + d]) / dt);
            }
            if self.patch_len > 0 {
                let maps = episode.maps.as_ref().expect("checked above");
                self.maps
                    .extend_from_slice(&maps[t * self.patch_len..][..self.patch_len]);
            }
        }
        Ok(())
    }

    /// Number of transitions N.
    pub fn len(&self) -> usize {
        self.targets.len() / self.state_dim.max(1)
    }

    /// True when there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// Width of an input row (history features).
    pub fn input_dim(&self) -> usize {
        self.history_dim
    }

    /// Cells of a map patch (0 without a map encoder).
    pub fn patch_len(&self) -> usize {
        self.patch_len
    }

    /// History window of transition `i`.
    pub fn input(&self, i: usize) -> &[f32] {
        &self.inputs[i * self.history_dim..][..self.history_dim]
    }

    /// Map patch of transition `i` (empty without a map encoder).
    pub fn map(&self, i: usize) -> &[f32] {
        &self.maps[i * self.patch_len..][..self.patch_len]
    }

    /// Target ẋ of transition `i`.
    pub fn target(&self, i: usize) -> &[f32] {
        &self.targets[i * self.state_dim..][..self.state_dim]
    }

    /// All inputs, `[N, H·(n+m)]` row-major.
    pub fn inputs(&self) -> &[f32] {
        &self.inputs
    }

    /// All targets, `[N, n]` row-major.
    pub fn targets(&self) -> &[f32] {
        &self.targets
    }

    /// A seeded random split into (train, test) indices with `train_fraction` of the rows (the
    /// paper's 7:3 is 0.7) in the first, shuffled to remove temporal correlation.
    ///
    /// # Errors
    /// [`PennError::NotEnoughData`] if either side would be empty.
    pub fn split(&self, train_fraction: f64, seed: u64) -> Result<(Vec<usize>, Vec<usize>), PennError> {
        let n = self.len();
        let n_train = ((n as f64) * train_fraction).round() as usize;
        if n_train == 0 || n_train >= n {
            return Err(PennError::NotEnoughData(format!(
                "{n} transitions cannot be split {train_fraction}:{} into non-empty train and test sets",
                1.0 - train_fraction
            )));
        }
        let mut idx: Vec<usize> = (0..n).collect();
        idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let test = idx.split_off(n_train);
        Ok((idx, test))
    }
}

fn check_finite(what: &'static str, values: &[f32], width: usize) -> Result<(), PennError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PennError::NonFiniteData {
            what,
            row: i / width,
            column: i % width,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(steps: usize, offset: f32) -> Episode {
        Episode {
            states: (0..steps * 3).map(|i| offset + i as f32).collect(),
            actions: (0..steps * 2).map(|i| -(offset + i as f32)).collect(),
            maps: None,
        }
    }

    #[test]
    fn windows_stay_inside_episodes() {
        let c = PennConfig::paper();
        let d = TransitionDataset::from_episodes(&c, &[episode(10, 0.0), episode(6, 1000.0)]).unwrap();
        // T − H transitions per episode: 6 + 2.
        assert_eq!(d.len(), 8);
        // First window of episode 2 starts at its own step 0: states 1000.., actions −1000..
        let first = d.input(6);
        assert_eq!(&first[..5], &[1000.0, 1001.0, 1002.0, -1000.0, -1001.0]);
        // Target of transition 0 (t = 3): (x₄ − x₃)/Δt = 3/0.1 per component.
        for &v in d.target(0) {
            assert!((v - 30.0).abs() < 1e-3);
        }
        // No window mixes episodes: every input of episode 2 is ≥ 1000 in magnitude.
        for i in 6..8 {
            assert!(d.input(i).iter().all(|v| v.abs() >= 1000.0));
        }
    }

    #[test]
    fn split_is_seeded_and_disjoint() {
        let c = PennConfig::paper();
        let d = TransitionDataset::from_episodes(&c, &[episode(104, 0.0)]).unwrap();
        let (tr, te) = d.split(0.7, 3).unwrap();
        assert_eq!((tr.len(), te.len()), (70, 30));
        let (tr2, _) = d.split(0.7, 3).unwrap();
        assert_eq!(tr, tr2);
        let mut all: Vec<usize> = tr.iter().chain(&te).copied().collect();
        all.sort();
        assert_eq!(all, (0..100).collect::<Vec<_>>());
    }

    #[test]
    fn nan_in_data_names_the_row() {
        let c = PennConfig::paper();
        let mut e = episode(10, 0.0);
        e.actions[7] = f32::NAN;
        match TransitionDataset::from_episodes(&c, &[e]) {
            Err(PennError::NonFiniteData { what, row, column }) => {
                assert_eq!((what, row, column), ("episode actions", 3, 1));
            }
            other => panic!("expected NonFiniteData, got {other:?}"),
        }
    }
}
