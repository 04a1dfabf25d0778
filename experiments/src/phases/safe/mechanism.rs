//! 𝔘 measured on the terrain-aware model per terrain class: what the methods' thresholds ξ
//! meet on the course.

use super::ElevationPatches;
use crate::config::ExperimentConfig;
use crate::drive::seed_for;
use anyhow::Result;
use mppi::PatchSource;
use penn::{InferenceEngine, Penn, Uncertainty};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::World;

/// 𝔘 and its parts over one class of terrain, in the paper's space Δx̃ = ẋ·Δt/s
/// ([`penn::ResidualSpace`]), the space of the thresholds ξ.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TerrainUncertainty {
    /// `flat`, `noise` (a patch of the training noise), `moderate bumps`, `large bumps`.
    pub terrain: String,
    /// Patches measured.
    pub patches: usize,
    /// Mean 𝔘 over the patches (each the mean of [`MECHANISM_DRAWS`] uncertainty-sampling draws).
    pub u: f64,
    /// Largest per-patch 𝔘.
    pub u_max: f64,
    /// Aleatoric part: the members' mean predicted variance, summed over components.
    pub aleatoric: f64,
    /// Epistemic part: the unbiased variance of the members' means, summed over components.
    /// The expectation of 𝔘 is aleatoric + epistemic.
    pub epistemic: f64,
}

/// Uncertainty-sampling draws averaged per patch in [`mechanism`].
pub const MECHANISM_DRAWS: u64 = 64;

/// The mechanism of Q3, measured on the trained model: 𝔘 and its aleatoric and epistemic parts
/// for a vehicle driving straight at the target speed over flat ground, over a patch of training
/// noise, and over the course's moderate and large bumps (at the top and half a radius before
/// it, heading +x).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mechanism {
    /// The speed of the history window [m/s].
    pub speed: f64,
    /// One row per terrain class, in the order of [`TerrainUncertainty::terrain`]'s list;
    /// a bump class the course lacks is left out.
    pub terrain: Vec<TerrainUncertainty>,
}

impl Mechanism {
    /// The row of a terrain class.
    pub fn class(&self, terrain: &str) -> Option<&TerrainUncertainty> {
        self.terrain.iter().find(|t| t.terrain == terrain)
    }

    /// Mean 𝔘 over every bump patch, and the largest (None without bumps).
    pub fn bumps(&self) -> Option<(f64, f64)> {
        let rows: Vec<&TerrainUncertainty> = self
            .terrain
            .iter()
            .filter(|t| t.terrain.ends_with("bumps"))
            .collect();
        let n: usize = rows.iter().map(|t| t.patches).sum();
        (n > 0).then(|| {
            (
                rows.iter().map(|t| t.u * t.patches as f64).sum::<f64>() / n as f64,
                rows.iter().map(|t| t.u_max).fold(0.0, f64::max),
            )
        })
    }
}

/// Measures [`Mechanism`] for `model` on `world` (the course).
///
/// # Errors
/// The model has no encoder or the world no elevation map.
pub fn mechanism(cfg: &ExperimentConfig, model: &Penn, world: Arc<World>) -> Result<Mechanism> {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let engine = InferenceEngine::new(model);
    anyhow::ensure!(engine.patch_len() > 0, "the model has no map encoder");
    let patches = ElevationPatches::new(world, &cfg.safe.encoder)?;
    let mut ws = engine.workspace(1);
    let (f, n, b) = (engine.input_dim(), engine.state_dim(), engine.members());
    let v = cfg.safe.target_speed;
    let mut window = vec![0.0f32; f];
    for pair in window.chunks_exact_mut(cfg.penn.pair_dim()) {
        pair.copy_from_slice(&[v, 0.0, 0.0, 0.0, v]);
    }
    let space = penn::ResidualSpace::of(model.config());
    // (𝔘, aleatoric, epistemic) of one patch.
    let mut eval = |patch: &[f32]| -> [f64; 3] {
        let mut u = 0.0;
        for seed in 0..MECHANISM_DRAWS {
            u += engine
                .predict(&window, Some(patch), Uncertainty::Sampling { seed }, &mut ws)
                .uncertainty[0] as f64;
        }
        let p = engine.predict(&window, Some(patch), Uncertainty::None, &mut ws);
        let (mut alea, mut epi) = (0.0, 0.0);
        for d in 0..n {
            let x: Vec<f64> = (0..b)
                .map(|m| space.residual(d, p.member_mean(0, m)[d] as f64))
                .collect();
            let mean = x.iter().sum::<f64>() / b as f64;
            epi += x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (b as f64 - 1.0).max(1.0);
            alea += (0..b)
                .map(|m| space.variance(d, p.member_variance(0, m)[d] as f64))
                .sum::<f64>()
                / b as f64;
        }
        [u / MECHANISM_DRAWS as f64, alea, epi]
    };
    let row = |terrain: &str, values: &[[f64; 3]]| -> TerrainUncertainty {
        let k = values.len().max(1) as f64;
        let mean = |i: usize| values.iter().map(|v| v[i]).sum::<f64>() / k;
        TerrainUncertainty {
            terrain: terrain.into(),
            patches: values.len(),
            u: mean(0),
            u_max: values.iter().map(|v| v[0]).fold(0.0, f64::max),
            aleatoric: mean(1),
            epistemic: mean(2),
        }
    };
    let flat = vec![0.0f32; engine.patch_len()];
    let mut rows = vec![row("flat", &[eval(&flat)])];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed_for(cfg.seed(), "safe-noise", 0, 0));
    let normal = rand_distr::Normal::new(0.0f32, cfg.safe.map_noise_std).expect("validated");
    let noise: Vec<f32> = (0..engine.patch_len()).map(|_| normal.sample(&mut rng)).collect();
    rows.push(row("noise", &[eval(&noise)]));
    let large = cfg.safe.large_bump * cfg.safe.course.scale;
    let mut patch = vec![0.0f32; engine.patch_len()];
    let (mut moderate, mut big) = (Vec::new(), Vec::new());
    for bump in cfg.safe.course.bumps() {
        for offset in [-0.5, 0.0] {
            let x = bump.x + offset * bump.radius * bump.stretch;
            patches.fill(x as f32, bump.y as f32, 0.0, &mut patch);
            let e = eval(&patch);
            if bump.height >= large {
                big.push(e)
            } else {
                moderate.push(e)
            }
        }
    }
    for (terrain, values) in [("moderate bumps", &moderate), ("large bumps", &big)] {
        if !values.is_empty() {
            rows.push(row(terrain, values));
        }
    }
    Ok(Mechanism {
        speed: v as f64,
        terrain: rows,
    })
}

/// The mechanism as a markdown table, each class's 𝔘 against the thresholds `xis`.
pub fn mechanism_table(k: &Mechanism, xis: &[f64]) -> String {
    let mut head = vec![
        "terrain".to_string(),
        "patches".into(),
        "𝔘".into(),
        "max 𝔘".into(),
    ];
    head.extend(["aleatoric".into(), "epistemic".into()]);
    // The thresholds are f32 in the config: shown as written there.
    head.extend(xis.iter().map(|&x| format!("𝔘 vs ξ = {}", x as f32)));
    let rows: Vec<Vec<String>> = k
        .terrain
        .iter()
        .map(|t| {
            let mut r = vec![
                t.terrain.clone(),
                t.patches.to_string(),
                format!("{:.4}", t.u),
                format!("{:.4}", t.u_max),
                format!("{:.4}", t.aleatoric),
                format!("{:.4}", t.epistemic),
            ];
            r.extend(xis.iter().map(|&x| {
                if t.u > x {
                    "above".into()
                } else {
                    "below".to_string()
                }
            }));
            r
        })
        .collect();
    let mut m = String::new();
    crate::render::markdown::table(&mut m, &head, rows);
    m
}
