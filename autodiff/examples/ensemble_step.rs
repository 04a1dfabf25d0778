//! Times one Adam step of the paper's ensemble (B = 5, 20-40-80-120-40-6, 256 samples per
//! member, Gaussian NLL): `cargo run --release -p autodiff --example ensemble_step`.

use autodiff::{Activation, Adam, AdamConfig, GaussianNllOptions, Graph, Tensor, Var, init::uniform_fan_in};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn main() {
    rayon::ThreadPoolBuilder::new().build().unwrap().install(run);
}

fn run() {
    let (b, n, sizes) = (5, 256, [20usize, 40, 80, 120, 40, 6]);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut params: Vec<Tensor<f32>> = Vec::new();
    for w in sizes.windows(2) {
        params.push(uniform_fan_in(&[b, w[0], w[1]], w[0], &mut rng));
        params.push(uniform_fan_in(&[b, w[1]], w[0], &mut rng));
    }
    params.push(Tensor::full(&[3], 0.5));
    params.push(Tensor::full(&[3], -10.0));
    let data_n = 10_000;
    let x: Tensor<f32> = Tensor::from_fn(&[data_n, 20], |_| rng.random_range(-1.0..1.0));
    let y: Tensor<f32> = Tensor::from_fn(&[data_n, 3], |_| rng.random_range(-1.0..1.0));
    let mut adam = Adam::new(AdamConfig::default());
    let mut times = Vec::new();
    let mut g = Graph::new();
    let mut last_loss = 0.0;
    for _ in 0..200 {
        let idx: Vec<usize> = (0..b * n).map(|_| rng.random_range(0..data_n)).collect();
        let t0 = Instant::now();
        g.reset();
        let vars: Vec<Var> = params.iter().map(|p| g.param_copy(p)).collect();
        // Minibatches are copied out of the dataset, not gathered inside the graph.
        let mut xb = Vec::with_capacity(b * n * 20);
        let mut yb = Vec::with_capacity(b * n * 3);
        for &i in &idx {
            xb.extend_from_slice(&x.data()[i * 20..][..20]);
            yb.extend_from_slice(&y.data()[i * 3..][..3]);
        }
        let mut h = g.constant(Tensor::from_vec(&[b, n, 20], xb));
        let yb = g.constant(Tensor::from_vec(&[b, n, 3], yb));
        for l in 0..5 {
            let act = if l < 4 {
                Activation::Relu
            } else {
                Activation::Identity
            };
            h = g.ensemble_linear(h, vars[2 * l], vars[2 * l + 1], act);
        }
        let mean = g.slice_last(h, 0, 3);
        let raw = g.slice_last(h, 3, 6);
        let loss = g.gaussian_nll(mean, raw, yb, vars[10], vars[11], GaussianNllOptions::default());
        last_loss = g.value(loss).item();
        let mut grads = g.backward(loss).unwrap();
        let grads: Vec<Tensor<f32>> = vars.iter().map(|&v| grads.take(v).unwrap()).collect();
        let mut refs: Vec<&mut Tensor<f32>> = params.iter_mut().collect();
        adam.step(&mut refs, &grads.iter().collect::<Vec<_>>());
        for t in grads {
            g.recycle_tensor(t);
        }
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    println!("final loss {last_loss}");
    println!(
        "Adam step (B=5, 20-40-80-120-40-6, 256/member): median {:.3} ms, best {:.3} ms",
        times[times.len() / 2] * 1e3,
        times[0] * 1e3
    );
}
