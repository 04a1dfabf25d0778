//! The autodiff crate used the way `penn` uses it: an ensemble MLP with per-member biases,
//! trained through the fused Gaussian NLL.

use autodiff::{
    Adam, AdamConfig, Error, GaussianNllOptions, GradcheckOptions, Graph, Tensor, Var, gradcheck,
    init::uniform_fan_in,
};
use tests::{F32_REL_TOL, close, rng};

/// Weights `[B,I,O]` and biases `[B,1,O]` of a two-layer ensemble MLP, eq. (17) init.
fn two_layer_params(b: usize, sizes: [usize; 3], seed: u64) -> Vec<Tensor<f64>> {
    let mut r = rng(seed);
    let [i, h, o] = sizes;
    vec![
        uniform_fan_in(&[b, i, h], i, &mut r),
        uniform_fan_in(&[b, 1, h], i, &mut r),
        uniform_fan_in(&[b, h, o], h, &mut r),
        uniform_fan_in(&[b, 1, o], h, &mut r),
    ]
}

/// x `[N,I]` shared by all members → relu(x W₁ + b₁) W₂ + b₂ → `[B,N,O]`.
fn two_layer_forward<T: autodiff::Float>(g: &mut Graph<T>, x: Var, p: &[Var]) -> Var {
    let h = g.ensemble_matmul(x, p[0]);
    let h = g.add(h, p[1]);
    let h = g.relu(h);
    let o = g.ensemble_matmul(h, p[2]);
    g.add(o, p[3])
}

/// The NLL head: the output splits into mean and raw log-variance halves.
fn nll_loss(g: &mut Graph<f64>, out: Var, target: Var, max: Var, min: Var, d: usize) -> Var {
    let mean = g.slice_last(out, 0, d);
    let raw = g.slice_last(out, d, 2 * d);
    g.gaussian_nll(mean, raw, target, max, min, GaussianNllOptions::default())
}

#[test]
fn ensemble_mlp_with_gaussian_nll_matches_finite_differences() {
    let (b, n, d) = (3, 6, 2);
    let mut inputs = two_layer_params(b, [4, 5, 2 * d], 1);
    let mut r = rng(2);
    let x = uniform_fan_in::<f64, _>(&[n, 4], 1, &mut r);
    let y = uniform_fan_in::<f64, _>(&[b, n, d], 1, &mut r);
    inputs.push(Tensor::from_vec(&[d], vec![0.5, 0.3]));
    inputs.push(Tensor::from_vec(&[d], vec![-3.0, -2.5]));
    let report = gradcheck(
        |g, v| {
            let xv = g.constant(x.clone());
            let yv = g.constant(y.clone());
            let out = two_layer_forward(g, xv, &v[..4]);
            nll_loss(g, out, yv, v[4], v[5], d)
        },
        &inputs,
        GradcheckOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.entries, 3 * (4 * 5 + 5 + 5 * 4 + 4) + 4);
}

#[test]
fn fused_ensemble_mlp_matches_finite_differences() {
    // The layer stack penn trains: ensemble_linear (shared input, ReLU) twice, then the NLL.
    let (b, n, d) = (2, 5, 3);
    let mut r = rng(9);
    let mut inputs = vec![
        uniform_fan_in::<f64, _>(&[b, 4, 6], 4, &mut r),
        uniform_fan_in(&[b, 6], 4, &mut r),
        uniform_fan_in(&[b, 6, 2 * d], 6, &mut r),
        uniform_fan_in(&[b, 2 * d], 6, &mut r),
    ];
    inputs.push(Tensor::full(&[d], 0.5));
    inputs.push(Tensor::full(&[d], -4.0));
    let x = uniform_fan_in::<f64, _>(&[n, 4], 1, &mut r);
    let y = uniform_fan_in::<f64, _>(&[b, n, d], 1, &mut r);
    gradcheck(
        |g, v| {
            let xv = g.constant(x.clone());
            let yv = g.constant(y.clone());
            let h = g.ensemble_linear(xv, v[0], v[1], autodiff::Activation::Relu);
            let out = g.ensemble_linear(h, v[2], v[3], autodiff::Activation::Identity);
            nll_loss(g, out, yv, v[4], v[5], d)
        },
        &inputs,
        GradcheckOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn adam_trains_the_ensemble_mlp() {
    // Fit y = sin(x₀) + x₁ with noise-free targets; the NLL must fall by a wide margin.
    let (b, n, d) = (2, 64, 1);
    let mut params = two_layer_params(b, [2, 16, 2 * d], 3);
    params.push(Tensor::from_vec(&[d], vec![0.5]));
    params.push(Tensor::from_vec(&[d], vec![-6.0]));
    let mut r = rng(4);
    let x: Tensor<f64> = uniform_fan_in(&[n, 2], 1, &mut r);
    let y = Tensor::from_fn(&[n, d], |i| x.data()[2 * i].sin() + x.data()[2 * i + 1]);
    let mut adam = Adam::new(AdamConfig {
        learning_rate: 1e-2,
        ..AdamConfig::default()
    });
    let mut losses = Vec::new();
    for _ in 0..400 {
        let mut g = Graph::new();
        let vars: Vec<Var> = params.iter().map(|p| g.param(p.clone())).collect();
        let (xv, yv) = (g.constant(x.clone()), g.constant(y.clone()));
        let out = two_layer_forward(&mut g, xv, &vars[..4]);
        let loss = nll_loss(&mut g, out, yv, vars[4], vars[5], d);
        losses.push(g.value(loss).item());
        let mut grads = g.backward(loss).unwrap();
        let grads: Vec<Tensor<f64>> = vars.iter().map(|&v| grads.take(v).unwrap()).collect();
        let mut refs: Vec<&mut Tensor<f64>> = params.iter_mut().collect();
        adam.step(&mut refs, &grads.iter().collect::<Vec<_>>());
    }
    let (first, last) = (losses[0], *losses.last().unwrap());
    assert!(last < first - 4.0, "NLL went from {first} to {last}");
}

#[test]
fn untracked_mode_records_nothing() {
    let params = two_layer_params(5, [20, 40, 6], 5);
    let x = uniform_fan_in::<f64, _>(&[8, 20], 1, &mut rng(6));
    let mut g = Graph::untracked();
    let p: Vec<Var> = params.iter().map(|t| g.param(t.clone())).collect();
    let xv = g.constant(x.clone());
    let out = two_layer_forward(&mut g, xv, &p);
    let loss = g.sum(out);
    assert_eq!(g.recorded_ops(), 0);
    assert!(p.iter().all(|&v| !g.requires_grad(v)));
    let grads = g.backward(loss).unwrap();
    assert!(p.iter().all(|&v| grads.get(v).is_none()));

    // A tracking graph records the same computation: 5 ops plus the sum.
    let mut g = Graph::new();
    let p: Vec<Var> = params.iter().map(|t| g.param(t.clone())).collect();
    let xv = g.constant(x.clone());
    let out = two_layer_forward(&mut g, xv, &p);
    g.sum(out);
    assert_eq!(g.recorded_ops(), 6);

    // …and records nothing when every leaf is a constant.
    let mut g = Graph::new();
    let p: Vec<Var> = params.iter().map(|t| g.constant(t.clone())).collect();
    let xv = g.constant(x);
    two_layer_forward(&mut g, xv, &p);
    assert_eq!(g.recorded_ops(), 0);
}

#[test]
fn f32_and_f64_forwards_agree() {
    let params = two_layer_params(5, [20, 120, 6], 7);
    let x = uniform_fan_in::<f64, _>(&[300, 20], 1, &mut rng(8));
    let mut g64 = Graph::untracked();
    let p64: Vec<Var> = params.iter().map(|t| g64.constant(t.clone())).collect();
    let x64 = g64.constant(x.clone());
    let o64 = two_layer_forward(&mut g64, x64, &p64);
    let mut g32 = Graph::<f32>::untracked();
    let p32: Vec<Var> = params.iter().map(|t| g32.constant(t.cast())).collect();
    let x32 = g32.constant(x.cast());
    let o32 = two_layer_forward(&mut g32, x32, &p32);
    let scale = g64.value(o64).data().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (a, b) in g32.value(o32).data().iter().zip(g64.value(o64).data()) {
        assert!(
            close(*a as f64, *b, F32_REL_TOL, F32_REL_TOL * scale),
            "{a} vs {b}"
        );
    }
}

#[test]
fn non_finite_values_are_typed_errors_naming_the_op() {
    // log(0) = −inf: the loss itself is not finite.
    let mut g = Graph::<f64>::new();
    let x = g.param(Tensor::from_vec(&[2], vec![0.0, 1.0]));
    let l = g.log(x);
    let s = g.sum(l);
    assert!(matches!(g.backward(s), Err(Error::NonFiniteLoss { .. })));

    // √x at 0 has a finite value but an infinite derivative: the error names `sqrt`.
    let mut g = Graph::<f64>::new();
    let x = g.param(Tensor::from_vec(&[2], vec![0.0, 4.0]));
    let r = g.sqrt(x);
    let s = g.sum(r);
    match g.backward(s) {
        Err(Error::NonFiniteGradient { op, .. }) => assert_eq!(op, "sqrt"),
        other => panic!("expected a NonFiniteGradient error, got {:?}", other.err()),
    }

    // A non-scalar loss is refused.
    let mut g = Graph::<f64>::new();
    let x = g.param(Tensor::zeros(&[3]));
    assert!(matches!(g.backward(x), Err(Error::NotScalar { .. })));
}
