//! Times the ensemble forward on 1 and 2 threads: `cargo run --release -p penn --example forward`.
use penn::{InferenceEngine, Penn, PennConfig, Uncertainty};
use std::time::Instant;
fn main() {
    let model = Penn::new(PennConfig::paper(), 1).unwrap();
    let engine = InferenceEngine::new(&model);
    let k = 5000;
    let inputs: Vec<f32> = (0..k * 20)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    let flops = 2.0 * 5.0 * k as f64 * engine.mlp_macs() as f64;
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        for mode in [Uncertainty::None, Uncertainty::Jrd] {
            let best = pool.install(|| {
                let mut ws = engine.workspace(k);
                (0..200)
                    .map(|_| {
                        let t = Instant::now();
                        std::hint::black_box(engine.predict(&inputs, None, mode, &mut ws).uncertainty[0]);
                        t.elapsed().as_secs_f64()
                    })
                    .fold(f64::INFINITY, f64::min)
            });
            println!(
                "{threads} thread(s) {mode:?}: {:.3} ms, {:.1} GFLOP/s",
                best * 1e3,
                flops / best / 1e9
            );
        }
    }
}
