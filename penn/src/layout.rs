//! Where each block of a PENN input row sits: the one owner of the history window's layout.
//!
//! A row is H consecutive (x, u) pairs, oldest first — `[x_{t−H+1}, u_{t−H+1}, …, x_t, u_t]`,
//! n + m values per pair — as [`crate::TransitionDataset`] builds them and every rollout and
//! driver loop must too; a map-encoder model's patch features follow inside the network, not in
//! the row.

use std::ops::Range;

/// The layout of a history window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InputLayout {
    /// State dimension n.
    pub state_dim: usize,
    /// Action dimension m.
    pub action_dim: usize,
    /// History length H (pairs per window).
    pub history: usize,
}

impl InputLayout {
    /// Values per (x, u) pair, n + m.
    pub fn pair(&self) -> usize {
        self.state_dim + self.action_dim
    }

    /// Values of a window, H·(n + m).
    pub fn window(&self) -> usize {
        self.history * self.pair()
    }

    /// Values of the H − 1 past pairs that precede the newest one.
    pub fn past(&self) -> usize {
        (self.history - 1) * self.pair()
    }

    /// Where the newest state x_t sits in a window.
    pub fn newest_state(&self) -> Range<usize> {
        let p = self.past();
        p..p + self.state_dim
    }

    /// Where the newest action u_t sits in a window.
    pub fn newest_action(&self) -> Range<usize> {
        let p = self.past() + self.state_dim;
        p..p + self.action_dim
    }

    /// A window from the past pairs (oldest first), the newest state and action.
    ///
    /// # Panics
    /// If a slice has the wrong length.
    pub fn fill(&self, window: &mut [f32], past: &[f32], state: &[f32], action: &[f32]) {
        window[..self.past()].copy_from_slice(past);
        window[self.newest_state()].copy_from_slice(state);
        window[self.newest_action()].copy_from_slice(action);
    }

    /// The window of a recorded episode at step t: the pairs t − H + 1 … t of its flat
    /// `states` (n per step) and `actions` (m per step), oldest first.
    ///
    /// # Panics
    /// If t < H − 1, a step is beyond the episode, or `window` is not [`window`](Self::window) long.
    pub fn window_at(&self, window: &mut [f32], states: &[f32], actions: &[f32], t: usize) {
        let (n, m, p) = (self.state_dim, self.action_dim, self.pair());
        for (slot, k) in (t + 1 - self.history..=t).enumerate() {
            let pair = &mut window[slot * p..][..p];
            pair[..n].copy_from_slice(&states[k * n..][..n]);
            pair[n..].copy_from_slice(&actions[k * m..][..m]);
        }
    }

    /// Slides a window by one step: the oldest pair drops out, every other pair moves one slot
    /// older, and the newest slot is left to be overwritten (its old values stay).
    pub fn shift(&self, window: &mut [f32]) {
        window.copy_within(self.pair()..self.window(), 0);
    }

    /// Slides the past pairs (`past()` values) by one step and appends the pair (x, u) just
    /// executed as the newest past pair; nothing to do for H = 1.
    pub fn push_past(&self, past: &mut [f32], state: &[f32], action: &[f32]) {
        let (p, n) = (self.pair(), self.state_dim);
        if past.is_empty() {
            return;
        }
        past.copy_within(p.., 0);
        let last = past.len() - p;
        past[last..last + n].copy_from_slice(state);
        past[last + n..].copy_from_slice(action);
    }
}

#[cfg(test)]
mod tests {
    use crate::{Episode, PennConfig, TransitionDataset};

    /// Windows built step by step through the layout — past pairs pushed as a driver does,
    /// the newest pair filled — equal the dataset's windows of the same episode.
    #[test]
    fn windows_built_through_the_layout_equal_the_datasets() {
        for history in [1, 2, 4, 6] {
            let config = PennConfig {
                history,
                ..PennConfig::paper()
            };
            let layout = config.layout();
            let steps = 12;
            let mut e = Episode::default();
            for t in 0..steps {
                let t = t as f32;
                e.states.extend_from_slice(&[t, 10.0 + t, 20.0 + t]);
                e.actions.extend_from_slice(&[-t, 100.0 + t]);
            }
            let data = TransitionDataset::from_episodes(&config, &[e.clone()]).unwrap();
            let mut past = vec![0.0f32; layout.past()];
            let mut window = vec![0.0f32; layout.window()];
            let mut k = 0;
            for t in 0..steps - 1 {
                let (x, u) = (&e.states[t * 3..][..3], &e.actions[t * 2..][..2]);
                layout.fill(&mut window, &past, x, u);
                if t + 1 >= history {
                    assert_eq!(window.as_slice(), data.input(k), "H = {history}, t = {t}");
                    k += 1;
                }
                layout.push_past(&mut past, x, u);
            }
            assert_eq!(k, data.len());
            // Shifting a window then filling its newest pair is the next window too.
            let mut w = data.input(0).to_vec();
            if data.len() > 1 {
                layout.shift(&mut w);
                let t = history;
                w[layout.newest_state()].copy_from_slice(&e.states[t * 3..][..3]);
                w[layout.newest_action()].copy_from_slice(&e.actions[t * 2..][..2]);
                assert_eq!(w.as_slice(), data.input(1));
            }
        }
    }
}
