//! Probe: 𝔘 of the terrain-aware PENN on flat ground vs on the course's bumps.
use experiments::safe::ElevationPatches;
use mppi::PatchSource;
use penn::{InferenceEngine, Penn, Uncertainty};
use std::sync::Arc;

fn main() -> anyhow::Result<()> {
    let dir = std::env::args().nth(1).expect("results folder");
    let cfg: experiments::config::ExperimentConfig =
        serde_json::from_slice(&std::fs::read(format!("{dir}/config.json"))?)?;
    let model = Penn::load(std::path::Path::new(&format!("{dir}/safe/model.json")))?;
    let world = experiments::safe::course(&cfg)?;
    let patches = ElevationPatches::new(world.clone(), &cfg.safe.encoder)?;
    let engine = InferenceEngine::new(&model);
    let mut ws = engine.workspace(1);
    let f = engine.input_dim();
    let mut window = vec![0.0f32; f];
    for k in 0..cfg.penn.history {
        window[k * 5..k * 5 + 5].copy_from_slice(&[8.0, 0.0, 0.0, 0.0, 8.3]);
    }
    let mut patch = vec![0.0f32; engine.patch_len()];
    let eval = |patch: &[f32], ws: &mut penn::Workspace| -> (f32, f32) {
        let mut s = 0.0;
        for seed in 0..200 {
            s += engine
                .predict(&window, Some(patch), Uncertainty::Sampling { seed }, ws)
                .uncertainty[0];
        }
        let mv = engine
            .predict(&window, Some(patch), Uncertainty::MixtureVariance, ws)
            .uncertainty[0];
        (s / 200.0, mv)
    };
    let flat = vec![0.0f32; engine.patch_len()];
    println!("flat: sampling {:?}", eval(&flat, &mut ws));
    for b in cfg.safe.course.bumps().iter().take(12) {
        for d in [-0.5, 0.0] {
            patches.fill((b.x + d * b.radius) as f32, b.y as f32, 0.0, &mut patch);
            let r = patch.iter().fold(0.0f32, |a, v| a.max(v.abs()));
            println!(
                "bump h {:.2} r {:.2} at offset {d}: max|patch| {r:.2} -> {:?}",
                b.height,
                b.radius,
                eval(&patch, &mut ws)
            );
        }
    }
    // Rough noise like training.
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let n = Normal::new(0.0f32, 0.2).unwrap();
    let noise: Vec<f32> = (0..engine.patch_len()).map(|_| n.sample(&mut rng)).collect();
    println!("noise patch: {:?}", eval(&noise, &mut ws));
    let _ = Arc::clone(&world);
    Ok(())
}
