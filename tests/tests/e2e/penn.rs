//! The PENN trained end to end on a known analytic system, and its model files.

use penn::{
    Episode, InferenceEngine, Penn, PennConfig, PennError, TrainConfig, TransitionDataset, Uncertainty,
    persist,
};
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use tests::rng;

/// ẋ = f(x, u) of a smooth synthetic system (no physical meaning needed).
fn f(x: &[f32], u: &[f32]) -> [f32; 3] {
    [
        0.5 * (u[1] - x[0]),
        0.3 * u[0] * x[0].tanh() - x[1],
        0.4 * (u[0] - x[2]).sin(),
    ]
}

/// Standard deviation of the injected noise on each component of ẋ.
const NOISE: [f32; 3] = [0.3, 0.2, 0.1];

/// Independent windows: random history, then x_{t+1} = x_t + Δt (f(x_t, u_t) + ε).
fn noisy_episodes(count: usize, seed: u64) -> Vec<Episode> {
    let mut r = rng(seed);
    let noise: Vec<Normal<f32>> = NOISE.iter().map(|&s| Normal::new(0.0, s).unwrap()).collect();
    (0..count)
        .map(|_| {
            let mut e = Episode::default();
            for _ in 0..4 {
                e.states.extend([
                    r.random_range(-2.0..2.0f32),
                    r.random_range(-1.0..1.0),
                    r.random_range(-1.0..1.0),
                ]);
                e.actions
                    .extend([r.random_range(-1.5..1.5f32), r.random_range(-2.0..2.0)]);
            }
            let x = e.states[9..12].to_vec();
            let dx = f(&x, &e.actions[6..8]);
            for d in 0..3 {
                e.states.push(x[d] + 0.1 * (dx[d] + noise[d].sample(&mut r)));
            }
            e.actions.extend([0.0, 0.0]);
            e
        })
        .collect()
}

#[test]
fn training_recovers_the_mean_and_the_injected_noise_variance() {
    let config = PennConfig::paper();
    let data = TransitionDataset::from_episodes(&config, &noisy_episodes(24_000, 1)).unwrap();
    let mut model = Penn::new(config.clone(), 2).unwrap();
    let train = TrainConfig {
        epochs: 40,
        seed: 3,
        ..TrainConfig::default()
    };
    let report = penn::train(&mut model, &data, &train, |_| {}).unwrap();
    let best = report.best();
    // The test targets carry the injected noise, so the ensemble mean cannot do better than
    // its standard deviation; we ask for within 15 % of that floor.
    for d in 0..3 {
        assert!(
            best.test_rmse[d] < 1.15 * NOISE[d] as f64,
            "dimension {d}: RMSE {} vs noise {}",
            best.test_rmse[d],
            NOISE[d]
        );
    }
    // The predicted variance on fresh inputs recovers the injected variance within 20 %.
    let fresh = TransitionDataset::from_episodes(&config, &noisy_episodes(2000, 4)).unwrap();
    let engine = InferenceEngine::new(&model);
    let mut ws = engine.workspace(fresh.len());
    let p = engine.predict(fresh.inputs(), None, Uncertainty::None, &mut ws);
    for d in 0..3 {
        let mean_var: f64 = (0..fresh.len())
            .flat_map(|k| (0..5).map(move |b| (k, b)))
            .map(|(k, b)| p.member_variance(k, b)[d] as f64)
            .sum::<f64>()
            / (5 * fresh.len()) as f64;
        let injected = (NOISE[d] as f64).powi(2);
        assert!(
            (mean_var / injected - 1.0).abs() < 0.2,
            "dimension {d}: predicted variance {mean_var}, injected {injected}"
        );
    }
    // The weights kept are the best epoch's: the test NLL recomputed from the returned model
    // through the tape-free inference (standardized as in training: Σ (μ − y)²/σ² + ln σ² per
    // member and element) equals the reported best, which is the lowest of all epochs.
    assert_eq!(model.meta().best_epoch, Some(report.best_epoch));
    assert!(report.epochs.iter().all(|e| e.test_nll >= best.test_nll));
    let (_, test_idx) = data.split(train.train_fraction, train.seed).unwrap();
    let engine = penn::InferenceEngine::new(&model);
    let norm = model.normalizer();
    let mut ws = engine.workspace(test_idx.len());
    let inputs: Vec<f32> = test_idx.iter().flat_map(|&i| data.input(i).to_vec()).collect();
    let p = engine.predict(&inputs, None, penn::Uncertainty::None, &mut ws);
    let mut nll = 0.0f64;
    for (k, &i) in test_idx.iter().enumerate() {
        let y = data.target(i);
        for b in 0..5 {
            for d in 0..3 {
                let s = norm.target_std[d];
                let mu = (p.member_mean(k, b)[d] as f64 - norm.target_mean[d]) / s;
                let var = p.member_variance(k, b)[d] as f64 / (s * s);
                let z = (y[d] as f64 - norm.target_mean[d]) / s;
                nll += (mu - z).powi(2) / var + var.ln();
            }
        }
    }
    let nll = nll / (test_idx.len() * 15) as f64;
    assert!(
        (nll - best.test_nll).abs() < 1e-3 * best.test_nll.abs().max(1.0),
        "kept model's test NLL {nll} vs best epoch's {}",
        best.test_nll
    );
}

#[test]
fn training_is_bit_identical_with_one_and_two_threads() {
    // Large enough minibatches (5 × 256) for every parallel path of a step: the products'
    // row blocks, the ReLU masks, the NLL's members, the weight-gradient sums and Adam.
    let config = PennConfig::paper();
    let data = TransitionDataset::from_episodes(&config, &noisy_episodes(3000, 5)).unwrap();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut model = Penn::new(config.clone(), 6).unwrap();
                let train = TrainConfig {
                    epochs: 2,
                    seed: 7,
                    ..TrainConfig::default()
                };
                let report = penn::train(&mut model, &data, &train, |_| {}).unwrap();
                let losses: Vec<(f64, f64)> =
                    report.epochs.iter().map(|e| (e.train_loss, e.test_nll)).collect();
                let weights: Vec<f32> = model.tensors().iter().flat_map(|t| t.data().to_vec()).collect();
                (losses, weights)
            })
    };
    let (one, two) = (run(1), run(2));
    assert!(one.0 == two.0, "losses differ: {:?} vs {:?}", one.0, two.0);
    let first = one
        .1
        .iter()
        .zip(&two.1)
        .position(|(a, b)| a.to_bits() != b.to_bits());
    assert_eq!(first, None, "weights differ between 1 and 2 threads");
}

#[test]
fn training_data_with_nan_is_a_typed_error() {
    let config = PennConfig::paper();
    let mut episodes = noisy_episodes(10, 5);
    episodes[3].states[2] = f32::INFINITY;
    match TransitionDataset::from_episodes(&config, &episodes) {
        Err(PennError::NonFiniteData { what, row, .. }) => assert_eq!((what, row), ("episode states", 0)),
        other => panic!("expected NonFiniteData, got {other:?}"),
    }
}

#[test]
fn diverging_training_names_the_epoch_and_keeps_the_last_good_weights() {
    let config = PennConfig::paper();
    let data = TransitionDataset::from_episodes(&config, &noisy_episodes(2000, 6)).unwrap();
    let mut model = Penn::new(config, 7).unwrap();
    let before: Vec<_> = model.parameters().into_iter().map(|(_, t)| t.clone()).collect();
    // A learning rate of 1e30 overflows the weights in the first steps.
    let train = TrainConfig {
        learning_rate: 1e30,
        ..TrainConfig::default()
    };
    match penn::train(&mut model, &data, &train, |_| {}) {
        Err(PennError::Diverged {
            epoch, kept_epoch, ..
        }) => assert_eq!((epoch, kept_epoch), (1, 0)),
        other => panic!("expected Diverged, got {other:?}"),
    }
    let after: Vec<_> = model.parameters().into_iter().map(|(_, t)| t.clone()).collect();
    assert_eq!(before, after);
}

fn temp_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("penn-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn save_load_round_trip_is_bit_exact() {
    let config = PennConfig::paper_with_map();
    let mut model = Penn::new(config.clone(), 8).unwrap();
    // Train briefly so the normalization and metadata are not defaults.
    let mut episodes = noisy_episodes(300, 9);
    for e in &mut episodes {
        e.maps = Some(vec![0.05; 5 * 1024]);
    }
    let data = TransitionDataset::from_episodes(&config, &episodes).unwrap();
    penn::train(
        &mut model,
        &data,
        &TrainConfig {
            epochs: 1,
            ..TrainConfig::default()
        },
        |_| {},
    )
    .unwrap();
    let path = temp_path("model.json");
    model.save(&path).unwrap();
    let loaded = Penn::load(&path).unwrap();
    assert!(loaded == model, "loaded model differs");
    for ((na, a), (nb, b)) in loaded.parameters().into_iter().zip(model.parameters()) {
        assert_eq!(na, nb);
        assert!(
            a.data()
                .iter()
                .zip(b.data())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
    }
}

#[test]
fn model_files_of_another_version_or_shape_are_rejected() {
    let model = Penn::new(PennConfig::paper(), 10).unwrap();
    let path = temp_path("base.json");
    model.save(&path).unwrap();
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();

    let mut v2 = json.clone();
    v2["version"] = serde_json::json!(persist::VERSION + 1);
    let p = temp_path("v2.json");
    std::fs::write(&p, serde_json::to_vec(&v2).unwrap()).unwrap();
    assert!(
        matches!(Penn::load(&p), Err(PennError::VersionMismatch { found, .. }) if found == persist::VERSION + 1)
    );

    // The config says 5 members, a tensor says 4.
    let mut bad = json.clone();
    bad["model"]["config"]["hidden"][0] = serde_json::json!(41);
    let p = temp_path("dims.json");
    std::fs::write(&p, serde_json::to_vec(&bad).unwrap()).unwrap();
    match Penn::load(&p) {
        Err(PennError::DimensionMismatch { what, .. }) => assert!(what.contains("layers.0.weight"), "{what}"),
        other => panic!("expected DimensionMismatch, got {:?}", other.err()),
    }

    let p = temp_path("truncated.json");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(Penn::load(&p), Err(PennError::Corrupt { .. })));

    let mut nan = json;
    nan["model"]["tensors"][0]["tensor"]["data"][0] = serde_json::json!(1e300);
    let p = temp_path("inf.json");
    std::fs::write(&p, serde_json::to_vec(&nan).unwrap()).unwrap();
    assert!(matches!(
        Penn::load(&p),
        Err(PennError::NonFiniteWeights { .. }) | Err(PennError::Corrupt { .. })
    ));
}

/// A weight edited by one digit, a tensor whose data does not fill its shape, and a
/// normalizer with a zero standard deviation: each a typed error on load, never a different
/// model or a panic later.
#[test]
fn edited_or_damaged_model_files_are_refused_on_load() {
    let model = Penn::new(PennConfig::paper(), 11).unwrap();
    let path = temp_path("checked.json");
    model.save(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let load = |v: &serde_json::Value, name: &str| {
        let p = temp_path(name);
        std::fs::write(&p, serde_json::to_vec(v).unwrap()).unwrap();
        Penn::load(&p).err().map(|e| e.to_string()).unwrap_or_default()
    };

    let mut edited = json.clone();
    let w = edited["model"]["tensors"][0]["tensor"]["data"][0]
        .as_f64()
        .unwrap();
    edited["model"]["tensors"][0]["tensor"]["data"][0] = serde_json::json!(w + 0.1);
    let e = load(&edited, "edited.json");
    assert!(e.contains("checksum"), "{e}");

    let mut short = json.clone();
    short["model"]["tensors"][0]["tensor"]["data"]
        .as_array_mut()
        .unwrap()
        .pop();
    let e = load(&short, "short.json");
    assert!(e.contains("elements"), "{e}");

    let mut flat = json;
    flat["model"]["normalizer"]["pair_std"][0] = serde_json::json!(0.0);
    let e = load(&flat, "flat.json");
    assert!(e.contains("standard deviation"), "{e}");
    // The untouched file still loads.
    assert!(Penn::load(&path).is_ok());
}

/// The appendix's deterministic models: an L2-trained GRU or LSTM first layer learns the
/// synthetic system (test MSE well below the variance of the targets, and below its first
/// epoch's), and its model file round-trips.
#[test]
fn recurrent_first_layers_train_by_l2_and_round_trip() {
    for first_layer in [penn::FirstLayer::Gru, penn::FirstLayer::Lstm] {
        let config = PennConfig {
            members: 1,
            first_layer,
            ..PennConfig::paper()
        };
        let data = TransitionDataset::from_episodes(&config, &noisy_episodes(4000, 11)).unwrap();
        let mut model = Penn::new(config, 12).unwrap();
        let train = TrainConfig {
            epochs: 15,
            seed: 13,
            loss: penn::Loss::L2,
            ..TrainConfig::default()
        };
        let report = penn::train(&mut model, &data, &train, |_| {}).unwrap();
        // Standardized targets have unit variance: a model that learned nothing scores ≈ 1.
        let (first, best) = (report.epochs[0].test_nll, report.best().test_nll);
        assert!(
            best < 0.35 && best < first,
            "{first_layer:?}: test MSE {first} → {best}"
        );
        let path = temp_path(&format!("{}.json", first_layer.name()));
        model.save(&path).unwrap();
        assert!(Penn::load(&path).unwrap() == model, "{first_layer:?}");
    }
}
