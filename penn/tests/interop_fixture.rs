//! A model written by Python's `safetensors` package (`python/make_fixture.py`) loads exactly, and
//! our inference reproduces the NumPy reference's predictions stored in its metadata.

use penn::{InferenceEngine, Penn, Uncertainty};
use std::path::Path;

fn fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/python_made.safetensors")
}

/// The script's weights: float32(((j · 7919) mod 1000 − 500) / 1000), j counting over the
/// tensors in the model's order; the bounds then shifted by +1 and −5 in f32.
fn expected(name: &str, start: usize, len: usize) -> Vec<f32> {
    let v = (start..start + len).map(|k| (((k * 7919) % 1000) as f64 - 500.0) / 1000.0);
    match name {
        "max_logvar" => v.map(|x| x as f32 + 1.0).collect(),
        "min_logvar" => v.map(|x| x as f32 - 5.0).collect(),
        _ => v.map(|x| x as f32).collect(),
    }
}

#[test]
fn a_python_made_file_loads_with_every_weight_exact() {
    let m = Penn::load_safetensors(&fixture()).unwrap();
    assert_eq!(m.config().members, 2);
    assert_eq!(m.config().hidden, vec![4]);
    let mut j = 0;
    let params = m.parameters();
    assert_eq!(params.len(), 6);
    for (name, t) in params {
        let want = expected(&name, j, t.numel());
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(t.data()), bits(&want), "{name}");
        j += t.numel();
    }
    assert_eq!(m.normalizer().target_std, vec![8.7, 4.3, 1.15]);
    assert!(m.normalizer().fitted);
}

#[test]
fn our_inference_reproduces_the_numpy_reference() {
    let path = fixture();
    let m = Penn::load_safetensors(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().clone().unwrap();
    let json = |k: &str| -> serde_json::Value { serde_json::from_str(&meta[k]).unwrap() };
    let windows: Vec<Vec<f64>> = serde_json::from_value(json("reference_windows")).unwrap();
    let mean: Vec<Vec<Vec<f64>>> = serde_json::from_value(json("reference_mean")).unwrap();
    let logvar: Vec<Vec<Vec<f64>>> = serde_json::from_value(json("reference_log_variance")).unwrap();
    let engine = InferenceEngine::new(&m);
    let mut ws = engine.workspace(windows.len());
    let flat: Vec<f32> = windows.iter().flatten().map(|&v| v as f32).collect();
    let p = engine.predict(&flat, None, Uncertainty::None, &mut ws);
    let sd = &m.normalizer().target_std;
    for k in 0..windows.len() {
        for b in 0..2 {
            for d in 0..3 {
                let (mu, var) = (p.member_mean(k, b)[d] as f64, p.member_variance(k, b)[d] as f64);
                // The mean relative to the component's spread, the variance relative to itself.
                assert!(
                    (mu - mean[k][b][d]).abs() / sd[d] < 1e-5,
                    "mean {k} {b} {d}: {mu} vs {}",
                    mean[k][b][d]
                );
                assert!(
                    (var.ln() - logvar[k][b][d]).abs() < 1e-5,
                    "variance {k} {b} {d}: {var} vs {}",
                    logvar[k][b][d].exp()
                );
            }
        }
    }
    // The reference's numbers are not trivial: the members differ and the bounds matter.
    assert!((mean[0][0][0] - mean[0][1][0]).abs() > 0.1);
}
