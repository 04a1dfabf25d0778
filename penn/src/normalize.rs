//! Standardization of network inputs and targets: z = (v − mean)/std per physical quantity.
//!
//! Statistics come from the training split only. Each of the n + m physical quantities gets one
//! (mean, std) shared by its H copies in the history window, so a feature means the same thing
//! at every history position. Map features (elevations in metres) are not rescaled.

use crate::PennConfig;
use serde::{Deserialize, Serialize};

/// Standard deviations below this fraction of the fallback scale are floored to it, so a
/// quantity that never varied in the data (e.g. a constant action) does not blow up.
const STD_FLOOR_FRACTION: f64 = 1e-3;

/// Means and standard deviations of the inputs (per (x, u) component) and of the targets ẋ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalizer {
    /// Mean of each (x, u) component, length n + m.
    pub pair_mean: Vec<f64>,
    /// Standard deviation of each (x, u) component, length n + m.
    pub pair_std: Vec<f64>,
    /// Mean of each ẋ component, length n.
    pub target_mean: Vec<f64>,
    /// Standard deviation of each ẋ component, length n.
    pub target_std: Vec<f64>,
    /// Whether these came from data (false: the fallback physical scales).
    pub fitted: bool,
}

impl Normalizer {
    /// Zero means and the config's fallback physical scales.
    pub fn fallback(config: &PennConfig) -> Self {
        let s = &config.fallback_scales;
        Normalizer {
            pair_mean: vec![0.0; config.pair_dim()],
            pair_std: s.state.iter().chain(&s.action).copied().collect(),
            target_mean: vec![0.0; config.state_dim],
            target_std: s.state_rate.clone(),
            fitted: false,
        }
    }

    /// Statistics of the given rows: `inputs` are history windows (`history_dim` columns, map
    /// features excluded), `targets` ẋ rows (`state_dim` columns).
    ///
    /// # Panics
    /// If the row lengths do not match the config or there are no rows.
    pub fn fit<'a>(
        config: &PennConfig,
        inputs: impl Iterator<Item = &'a [f32]>,
        targets: impl Iterator<Item = &'a [f32]>,
    ) -> Self {
        let (p, n) = (config.pair_dim(), config.state_dim);
        let fallback = Self::fallback(config);
        let pair = moments(p, inputs.flat_map(|row| row.chunks_exact(p)));
        let target = moments(n, targets);
        let floor = |m: Vec<(f64, f64)>, scales: &[f64]| -> (Vec<f64>, Vec<f64>) {
            m.iter()
                .zip(scales)
                .map(|(&(mean, std), &s)| (mean, std.max(STD_FLOOR_FRACTION * s)))
                .unzip()
        };
        let (pair_mean, pair_std) = floor(pair, &fallback.pair_std);
        let (target_mean, target_std) = floor(target, &fallback.target_std);
        Normalizer {
            pair_mean,
            pair_std,
            target_mean,
            target_std,
            fitted: true,
        }
    }

    /// Standardizes a history window in place (`history_dim` values; trailing map features,
    /// if any, are left as they are).
    pub fn standardize_input(&self, row: &mut [f32], history_dim: usize) {
        let p = self.pair_mean.len();
        for pair in row[..history_dim].chunks_exact_mut(p) {
            for ((v, &m), &s) in pair.iter_mut().zip(&self.pair_mean).zip(&self.pair_std) {
                *v = ((*v as f64 - m) / s) as f32;
            }
        }
    }

    /// Standardizes a target row ẋ in place.
    pub fn standardize_target(&self, row: &mut [f32]) {
        for ((v, &m), &s) in row.iter_mut().zip(&self.target_mean).zip(&self.target_std) {
            *v = ((*v as f64 - m) / s) as f32;
        }
    }
}

/// Mean and population standard deviation of each of `dim` columns (Welford, in f64).
fn moments<'a>(dim: usize, rows: impl Iterator<Item = &'a [f32]>) -> Vec<(f64, f64)> {
    let mut count = 0usize;
    let mut mean = vec![0.0f64; dim];
    let mut m2 = vec![0.0f64; dim];
    for row in rows {
        count += 1;
        for ((&v, mu), s) in row.iter().zip(&mut mean).zip(&mut m2) {
            let v = v as f64;
            let d = v - *mu;
            *mu += d / count as f64;
            *s += d * (v - *mu);
        }
    }
    assert!(count > 0, "no rows to fit normalization statistics");
    mean.into_iter()
        .zip(m2)
        .map(|(m, s)| (m, (s / count as f64).sqrt()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fitted_statistics_standardize_to_zero_mean_unit_std() {
        let config = PennConfig::paper();
        let rows: Vec<Vec<f32>> = (0..500)
            .map(|i| {
                (0..20)
                    .map(|j| ((i * 7 + j * 13) % 17) as f32 * (1.0 + j as f32 % 5.0))
                    .collect()
            })
            .collect();
        let targets: Vec<Vec<f32>> = (0..500).map(|i| vec![i as f32, -2.0 * i as f32, 3.0]).collect();
        let norm = Normalizer::fit(
            &config,
            rows.iter().map(|r| &r[..]),
            targets.iter().map(|r| &r[..]),
        );
        assert!(norm.fitted);
        let mut std_rows = rows.clone();
        for r in &mut std_rows {
            norm.standardize_input(r, 20);
        }
        // Column k of every pair, pooled over the 4 history positions.
        for k in 0..5 {
            let vals: Vec<f64> = std_rows
                .iter()
                .flat_map(|r| (0..4).map(move |h| r[h * 5 + k] as f64))
                .collect();
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64;
            assert!(
                mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-4,
                "column {k}: {mean} {var}"
            );
        }
        // The constant third target gets the floored std instead of 0.
        assert!((norm.target_std[2] - 1e-3).abs() < 1e-12);
    }
}
