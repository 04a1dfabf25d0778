//! 𝔘 measured on the terrain-aware model per terrain class along the route — what the methods'
//! thresholds ξ meet on the course — and what the draw-to-draw noise of eq. (5) does to the
//! controller's weights.

use super::ElevationPatches;
use crate::config::ExperimentConfig;
use crate::drive::seed_for;
use anyhow::Result;
use mppi::{PatchSource, UncertaintyTerm};
use penn::uncertainty::uncertainty_sampling;
use penn::{InferenceEngine, Penn, Uncertainty};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::World;
use vehicle_sim::world::TerrainClass;

/// 𝔘 and its parts over one class of terrain, in the paper's space Δx̃ = ẋ·Δt/s
/// ([`penn::ResidualSpace`]), the space of the thresholds ξ.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TerrainUncertainty {
    /// The class ([`TerrainClass::name`]) or `noise` (patches of the training noise).
    pub terrain: String,
    /// σ [m] of the training noise of the model measured.
    pub map_noise_std: f32,
    /// Patches measured.
    pub patches: usize,
    /// Mean over the patches of 𝔘's expectation (aleatoric + epistemic).
    pub u: f64,
    /// 90th percentile of single draws of 𝔘 (one draw per member, eq. 5) over the patches.
    pub u_p90: f64,
    /// Aleatoric part: the members' mean predicted variance, summed over components.
    pub aleatoric: f64,
    /// Epistemic part: the unbiased variance of the members' means, summed over components.
    pub epistemic: f64,
    /// Per threshold ξ of the configuration's methods: the share of single draws above it.
    pub above: Vec<(f32, f64)>,
    /// Per patch, 𝔘's expectation (the claim's samples).
    pub per_patch: Vec<f64>,
}

/// What one draw per member does to the weights: on flat ground every sample of a rollout
/// batch is alike, so any spread of the samples' costs is the draws' noise.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DrawNoise {
    /// Standard deviation over mean of single draws of 𝔘 on flat ground.
    pub relative_spread: f64,
    /// Per method with an uncertainty term: (name, effective samples 1/Σw² as a share of K
    /// when K identical rollouts of T steps each draw their own 𝔘 per step).
    pub effective_share: Vec<(String, f64)>,
}

/// Uncertainty-sampling draws per patch in [`mechanism`].
pub const MECHANISM_DRAWS: usize = 64;

/// The mechanism of Q3, measured on the trained model(s).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mechanism {
    /// The speed of the history window [m/s].
    pub speed: f64,
    /// Rows per terrain class (and `noise`), the run's model first, then the alternative's.
    pub terrain: Vec<TerrainUncertainty>,
    /// The draws' noise on the run's model.
    pub draws: DrawNoise,
}

impl Mechanism {
    /// The run's model's row of a terrain class (the first rows).
    pub fn class(&self, terrain: &str) -> Option<&TerrainUncertainty> {
        self.terrain.iter().find(|t| t.terrain == terrain)
    }
}

/// (mean, variance) per member and component of one prediction, in the residual space.
struct Members {
    mean: Vec<f32>,
    logvar: Vec<f32>,
    aleatoric: f64,
    epistemic: f64,
}

/// The thresholds ξ of the configuration's Hybrid-type methods, ascending.
pub fn thresholds(cfg: &ExperimentConfig) -> Vec<f32> {
    let mut xs: Vec<f32> = cfg
        .safe
        .methods
        .iter()
        .filter_map(|m| match m.term {
            UncertaintyTerm::Hybrid { threshold, .. } => Some(threshold),
            _ => None,
        })
        .collect();
    xs.sort_by(f32::total_cmp);
    xs.dedup();
    xs
}

/// The patches measured: along the route every metre (at scale), at lateral offsets of
/// 0, ±2, ±4 and ±6 m (inside the band M leaves the centre of gravity), heading along the
/// route, except where M forbids driving; each with its terrain class.
fn route_patches(
    cfg: &ExperimentConfig,
    world: &World,
    patches: &ElevationPatches,
    len: usize,
) -> Vec<(TerrainClass, Vec<f32>)> {
    let course = &cfg.safe.course;
    let s = course.scale;
    let relief = course.relief();
    let route = world.centreline.as_ref().expect("the course has a route");
    let mut out = Vec::new();
    let mut at = 0.0;
    while at <= route.length {
        let (cx, cy, h) = route.pose_at(at);
        for offset in [-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0] {
            let (x, y) = (cx - offset * s * h.sin(), cy + offset * s * h.cos());
            if world.map.value(x, y) != 0.0 {
                continue;
            }
            let mut patch = vec![0.0f32; len];
            patches.fill(x as f32, y as f32, h as f32, &mut patch);
            out.push((course.class_at(&relief, x, y), patch));
        }
        at += s;
    }
    out
}

/// Measures [`Mechanism`] for `model` (and `alternative`, the model of the other noise σ) on
/// `world` (the course).
///
/// # Errors
/// The model has no encoder or the world no elevation map.
pub fn mechanism(
    cfg: &ExperimentConfig,
    model: &Penn,
    alternative: Option<&Penn>,
    world: Arc<World>,
) -> Result<Mechanism> {
    let engine = InferenceEngine::new(model);
    anyhow::ensure!(engine.patch_len() > 0, "the model has no map encoder");
    let patches = ElevationPatches::new(world.clone(), &cfg.safe.encoder)?;
    let len = engine.patch_len();
    let measured = route_patches(cfg, &world, &patches, len);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed_for(cfg.seed(), "safe-noise", 0, 0));
    let xis = thresholds(cfg);
    let mut rows = Vec::new();
    let mut draws = DrawNoise::default();
    for (k, (m, sd)) in std::iter::once((model, cfg.safe.map_noise_std))
        .chain(alternative.map(|a| (a, cfg.safe.map_noise_alternative.unwrap_or(0.0))))
        .enumerate()
    {
        let mut probe = Probe::new(cfg, m);
        let mut members = |patch: &[f32]| probe.members(patch);
        let normal = rand_distr::Normal::new(0.0f32, sd).expect("validated");
        let noise: Vec<Vec<f32>> = (0..16)
            .map(|_| (0..len).map(|_| normal.sample(&mut rng)).collect())
            .collect();
        let mut classes: Vec<(String, Vec<Members>)> =
            vec![("noise".into(), noise.iter().map(|p| members(p)).collect())];
        for c in TerrainClass::ALL {
            let ms: Vec<Members> = measured
                .iter()
                .filter(|(class, _)| *class == c)
                .map(|(_, p)| members(p))
                .collect();
            if !ms.is_empty() {
                classes.push((c.name().into(), ms));
            }
        }
        for (name, ms) in &classes {
            rows.push(row(name, sd, ms, &xis, m.config().members, &mut rng));
        }
        if k == 0
            && let Some((_, flat)) = classes.iter().find(|(n, _)| n == TerrainClass::Flat.name())
        {
            draws = draw_noise(cfg, &flat[0], m.config().members, &mut rng);
        }
    }
    Ok(Mechanism {
        speed: cfg.safe.target_speed as f64,
        terrain: rows,
        draws,
    })
}

/// The model's predictions for a vehicle driving straight at the target speed.
struct Probe {
    engine: InferenceEngine,
    ws: penn::Workspace,
    window: Vec<f32>,
    space: penn::ResidualSpace,
}

impl Probe {
    fn new(cfg: &ExperimentConfig, model: &Penn) -> Self {
        let engine = InferenceEngine::new(model);
        let ws = engine.workspace(1);
        let v = cfg.safe.target_speed;
        let mut window = vec![0.0f32; engine.input_dim()];
        for pair in window.chunks_exact_mut(cfg.penn.pair_dim()) {
            pair.copy_from_slice(&[v, 0.0, 0.0, 0.0, v]);
        }
        Probe {
            engine,
            ws,
            window,
            space: penn::ResidualSpace::of(model.config()),
        }
    }

    /// The members' Gaussians over `patch`, in the residual space.
    fn members(&mut self, patch: &[f32]) -> Members {
        let (n, b) = (self.engine.state_dim(), self.engine.members());
        let p = self
            .engine
            .predict(&self.window, Some(patch), Uncertainty::None, &mut self.ws);
        let (mut mean, mut logvar) = (vec![0.0f32; b * n], vec![0.0f32; b * n]);
        for m in 0..b {
            for d in 0..n {
                mean[m * n + d] = self.space.residual(d, p.member_mean(0, m)[d] as f64) as f32;
                logvar[m * n + d] = (self.space.variance(d, p.member_variance(0, m)[d] as f64)).ln() as f32;
            }
        }
        let (mut alea, mut epi) = (0.0, 0.0);
        for d in 0..n {
            let x: Vec<f64> = (0..b).map(|m| mean[m * n + d] as f64).collect();
            let mu = x.iter().sum::<f64>() / b as f64;
            epi += x.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / (b as f64 - 1.0).max(1.0);
            alea += (0..b).map(|m| (logvar[m * n + d] as f64).exp()).sum::<f64>() / b as f64;
        }
        Members {
            mean,
            logvar,
            aleatoric: alea,
            epistemic: epi,
        }
    }
}

/// One draw of eq. (5) from the members' Gaussians.
fn draw(m: &Members, members: usize, rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    let normals: Vec<f32> = (0..m.mean.len()).map(|_| StandardNormal.sample(rng)).collect();
    uncertainty_sampling(&m.mean, &m.logvar, &normals, members, m.mean.len() / members)
}

fn row(
    name: &str,
    sd: f32,
    ms: &[Members],
    xis: &[f32],
    members: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> TerrainUncertainty {
    let k = ms.len() as f64;
    let mut singles: Vec<f64> = ms
        .iter()
        .flat_map(|m| {
            (0..MECHANISM_DRAWS)
                .map(|_| draw(m, members, rng))
                .collect::<Vec<_>>()
        })
        .collect();
    singles.sort_by(f64::total_cmp);
    let p90 = singles[((0.9 * singles.len() as f64) as usize).min(singles.len() - 1)];
    let per_patch: Vec<f64> = ms.iter().map(|m| m.aleatoric + m.epistemic).collect();
    TerrainUncertainty {
        terrain: name.into(),
        map_noise_std: sd,
        patches: ms.len(),
        u: per_patch.iter().sum::<f64>() / k,
        u_p90: p90,
        aleatoric: ms.iter().map(|m| m.aleatoric).sum::<f64>() / k,
        epistemic: ms.iter().map(|m| m.epistemic).sum::<f64>() / k,
        above: xis
            .iter()
            .map(|&xi| {
                (
                    xi,
                    singles.iter().filter(|&&u| u > xi as f64).count() as f64 / singles.len() as f64,
                )
            })
            .collect(),
        per_patch,
    }
}

/// [`DrawNoise`] at one flat patch: K = `safe.samples` rollouts of T = the SMPPI horizon, each
/// step its own draw; the cost of each method's term summed over the steps; the weights
/// exp(−(c − min c)/λ) at the SMPPI temperature λ.
fn draw_noise(
    cfg: &ExperimentConfig,
    flat: &Members,
    members: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> DrawNoise {
    let (k, t) = (cfg.safe.samples, cfg.controller.table.smppi_horizon);
    let lambda = cfg.controller.smppi_temperature as f64;
    let us: Vec<f64> = (0..k * t).map(|_| draw(flat, members, rng)).collect();
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    let sd = (us.iter().map(|u| (u - mean).powi(2)).sum::<f64>() / (us.len() as f64 - 1.0)).sqrt();
    let mut effective_share = Vec::new();
    for m in &cfg.safe.methods {
        let term = |u: f64| match m.term {
            UncertaintyTerm::Naive { weight } => weight as f64 * u,
            UncertaintyTerm::Hybrid {
                weight,
                hard_weight,
                threshold,
            } => {
                weight as f64 * u
                    + if u > threshold as f64 {
                        hard_weight as f64
                    } else {
                        0.0
                    }
            }
            _ => 0.0,
        };
        if matches!(m.term, UncertaintyTerm::None | UncertaintyTerm::InfoGain { .. }) {
            continue;
        }
        let costs: Vec<f64> = us
            .chunks_exact(t)
            .map(|c| c.iter().map(|&u| term(u)).sum())
            .collect();
        let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
        let w: Vec<f64> = costs.iter().map(|c| (-(c - min) / lambda).exp()).collect();
        let total: f64 = w.iter().sum();
        let ess = 1.0 / w.iter().map(|x| (x / total).powi(2)).sum::<f64>();
        effective_share.push((m.method.name().to_string(), ess / k as f64));
    }
    DrawNoise {
        relative_spread: sd / mean.max(f64::MIN_POSITIVE),
        effective_share,
    }
}

/// The mechanism as a markdown table, each class's 𝔘 against the thresholds.
pub fn mechanism_table(k: &Mechanism) -> String {
    let xis: Vec<f32> = k
        .terrain
        .first()
        .map(|t| t.above.iter().map(|a| a.0).collect())
        .unwrap_or_default();
    let mut head = vec![
        "training noise σ [m]".to_string(),
        "terrain".into(),
        "patches".into(),
        "𝔘 (expectation)".into(),
        "90th pct. of single draws".into(),
        "aleatoric".into(),
        "epistemic".into(),
    ];
    // The thresholds are f32 in the config: shown as written there.
    head.extend(xis.iter().map(|&x| format!("draws > ξ = {x}")));
    let rows: Vec<Vec<String>> = k
        .terrain
        .iter()
        .map(|t| {
            let mut r = vec![
                format!("{:.3}", t.map_noise_std),
                t.terrain.clone(),
                t.patches.to_string(),
                format!("{:.4}", t.u),
                format!("{:.4}", t.u_p90),
                format!("{:.4}", t.aleatoric),
                format!("{:.5}", t.epistemic),
            ];
            r.extend(t.above.iter().map(|(_, f)| format!("{:.0} %", 100.0 * f)));
            r
        })
        .collect();
    let mut m = String::new();
    crate::render::markdown::table(&mut m, &head, rows);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_presets_thresholds_are_the_papers() {
        let cfg = ExperimentConfig::resolve("quick", None).unwrap();
        let xs = thresholds(&cfg);
        assert_eq!(xs, vec![0.02, 0.15]);
    }

    #[test]
    fn draws_have_the_expectation_aleatoric_plus_epistemic() {
        // Two components, five members: means spread by ±0.1 in the first, variances 0.01 and
        // 0.04. E[𝔘] = Σ_d (mean member variance + unbiased variance of the means).
        let b = 5;
        let (mut mean, mut logvar) = (vec![0.0f32; 2 * b], vec![0.0f32; 2 * b]);
        for m in 0..b {
            mean[m * 2] = [-0.1, -0.05, 0.0, 0.05, 0.1][m];
            logvar[m * 2] = 0.01f32.ln();
            logvar[m * 2 + 1] = 0.04f32.ln();
        }
        let epi = [-0.1f64, -0.05, 0.0, 0.05, 0.1]
            .iter()
            .map(|x| x * x)
            .sum::<f64>()
            / 4.0;
        let members = Members {
            mean,
            logvar,
            aleatoric: 0.05,
            epistemic: epi,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 40_000;
        let avg = (0..n).map(|_| draw(&members, b, &mut rng)).sum::<f64>() / n as f64;
        let want = 0.05 + epi;
        assert!((avg - want).abs() < 0.01 * want, "{avg} vs {want}");
    }
}
