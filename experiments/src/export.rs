//! `experiments export`: a model file as safetensors for PyTorch and NumPy users, and optionally
//! a check file of random windows with our predictions for `python/penn_reference.py`.

use crate::store::write_bytes;
use anyhow::{Result, bail};
use penn::interop::write_safetensors;
use penn::{InferenceEngine, Penn, Uncertainty};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::path::{Path, PathBuf};

/// Arguments of `experiments export`.
#[derive(clap::Args, Debug, Clone)]
pub struct ExportArgs {
    /// The model file (`penn-model` JSON, e.g. `results/explore/seed_0/Ours/models/iter_0020.json`).
    pub model: PathBuf,
    /// Where to write the safetensors file (default: beside the model, `.safetensors`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write this many random windows with our predictions to `NAME.check.safetensors`
    /// (for `python/penn_reference.py --check`).
    #[arg(long, default_value_t = 0)]
    pub check: usize,
}

/// Runs `experiments export`.
///
/// # Errors
/// An unreadable model, or a file that cannot be written.
pub fn run(args: &ExportArgs) -> Result<()> {
    let model = Penn::load(&args.model)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.model.with_extension("safetensors"));
    if out == args.model {
        bail!("--out {} would overwrite the model file", out.display());
    }
    model.save_safetensors(&out)?;
    println!(
        "wrote {} ({} tensors, source checksum {})",
        out.display(),
        model.parameters().len(),
        model.checksum()
    );
    if args.check > 0 {
        let path = check_path(&out);
        write_bytes(&path, &check_file(&model, args.check))?;
        println!("wrote {} ({} windows)", path.display(), args.check);
    }
    Ok(())
}

/// `NAME.check.safetensors` beside `NAME.safetensors`.
fn check_path(out: &Path) -> PathBuf {
    out.with_extension("check.safetensors")
}

/// K random windows (each pair component drawn from N(mean, std²) of the model's normalizer;
/// a map-encoder model's patches from N(0, 0.3²) per cell), seeded, and the fast inference
/// path's per-member mean of ẋ and ln of its variance: tensors `windows` `[K, F]`, `patches`
/// `[K, P²]` (map models), `mean` and `log_variance` `[K, B, n]`.
pub fn check_file(model: &Penn, k: usize) -> Vec<u8> {
    let engine = InferenceEngine::new(model);
    let (f, b, n, patch) = (
        engine.input_dim(),
        engine.members(),
        engine.state_dim(),
        engine.patch_len(),
    );
    let norm = model.normalizer();
    let p = norm.pair_mean.len();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    let windows: Vec<f32> = (0..k * f)
        .map(|i| (norm.pair_mean[i % p] + norm.pair_std[i % p] * normal()) as f32)
        .collect();
    let patches: Vec<f32> = (0..k * patch).map(|_| (0.3 * normal()) as f32).collect();
    let mut ws = engine.workspace(k);
    let pred = engine.predict(
        &windows,
        (patch > 0).then_some(patches.as_slice()),
        Uncertainty::None,
        &mut ws,
    );
    let log_variance: Vec<f32> = pred.variance.iter().map(|&v| (v as f64).ln() as f32).collect();
    let mut tensors: Vec<(&str, Vec<usize>, &[f32])> = vec![("windows", vec![k, f], &windows)];
    if patch > 0 {
        tensors.push(("patches", vec![k, patch], &patches));
    }
    tensors.push(("mean", vec![k, b, n], pred.mean));
    tensors.push(("log_variance", vec![k, b, n], &log_variance));
    let views: Vec<(&str, &[usize], &[f32])> =
        tensors.iter().map(|(a, d, v)| (*a, d.as_slice(), *v)).collect();
    write_safetensors(
        &views,
        &[
            ("format", "penn-safetensors-check"),
            ("model_checksum", &model.checksum()),
            (
                "windows",
                "K random history windows, physical units, as the model reads them",
            ),
            (
                "mean",
                "per member: the mean of xdot, physical units (the fast inference path, f32)",
            ),
            (
                "log_variance",
                "per member: ln of the variance of xdot, physical units",
            ),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use penn::PennConfig;

    #[test]
    fn the_check_file_holds_the_windows_and_the_fast_paths_predictions() {
        let config = PennConfig {
            members: 3,
            hidden: vec![8, 6],
            ..PennConfig::paper()
        };
        let m = Penn::new(config, 3).unwrap();
        let bytes = check_file(&m, 16);
        assert_eq!(bytes, check_file(&m, 16), "seeded: the same bytes");
        let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let f32s = |name: &str| -> (Vec<usize>, Vec<f32>) {
            let t = file.tensor(name).unwrap();
            let v = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                .collect();
            (t.shape().to_vec(), v)
        };
        let (ws_shape, windows) = f32s("windows");
        let (mean_shape, mean) = f32s("mean");
        let (_, log_variance) = f32s("log_variance");
        let engine = InferenceEngine::new(&m);
        assert_eq!(ws_shape, vec![16, engine.input_dim()]);
        assert_eq!(mean_shape, vec![16, 3, 3]);
        assert!(file.tensor("patches").is_err(), "a dense model has no patches");
        let mut ws = engine.workspace(16);
        let p = engine.predict(&windows, None, Uncertainty::None, &mut ws);
        assert_eq!(p.mean, mean.as_slice());
        for (v, l) in p.variance.iter().zip(&log_variance) {
            assert_eq!((*v as f64).ln() as f32, *l);
        }
    }
}
