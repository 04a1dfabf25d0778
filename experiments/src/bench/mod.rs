//! `experiments bench`: the performance figures the issues ask for, each measured in the same run
//! as the machine's FMA peak (the roofline, measured before and after): every timed figure the
//! median of its repetitions with the fastest beside it (`*_min`), and the CPU other processes
//! used meanwhile (`load`). A share of the peak (`*_pct_peak`, `*_pct_roofline`) is the median
//! of each run's share of the peak measured by a short probe just before it
//! ([`spread::Paired`]; their median `fma_peak_gflops_paired`): on a shared host the speed
//! changes within a bench, and a run and its probe see the same machine.

pub mod roofline;
pub mod spread;

use crate::bench::roofline::{PROBE_FMAS_PER_ITER, fma_peak_probe};
use crate::bench::spread::{CpuCounters, Paired, Spread};
use anyhow::Result;
use penn::ISA;
use penn::{Episode, InferenceEngine, Penn, PennConfig, TrainConfig, TransitionDataset, Uncertainty};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde_json::{Map, Value, json};
use std::hint::black_box;
use std::time::Instant;

/// Arguments of `experiments bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Print one JSON object with stable keys instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Repetitions per figure: its median and its fastest run are reported (fewer than 5 make
    /// the median a rough one).
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
}

/// Whether the CPU running the bench has AVX512-BF16.
#[cfg(target_arch = "x86_64")]
fn has_avx512_bf16() -> bool {
    std::arch::is_x86_feature_detected!("avx512bf16")
}

/// Whether the CPU running the bench has AVX512-BF16 (never off x86-64).
#[cfg(not(target_arch = "x86_64"))]
fn has_avx512_bf16() -> bool {
    false
}

/// The f32 FMA peak on a fixed number of threads: every thread runs the register-resident probe.
/// On as many threads as the global pool has, the probe runs on that pool's own threads: a pool
/// of its own would share the cores with the global pool's workers, which keep spinning for a
/// while after each parallel section of the bench (and halved a probe run just after one).
struct PeakProbe {
    /// A pool of its own (`None`: the global pool).
    pool: Option<rayon::ThreadPool>,
}

impl PeakProbe {
    fn new(threads: usize) -> Self {
        let pool = (threads != rayon::current_num_threads()).then(|| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool")
        });
        PeakProbe { pool }
    }

    /// The rates [GFLOP/s] of the fastest and of the median of `repeats` runs of `iters` probe
    /// iterations per thread.
    fn measure(&self, repeats: usize, iters: u64) -> (f64, f64) {
        let run = |ctx: rayon::BroadcastContext<'_>| {
            black_box(fma_peak_probe(black_box(iters), ctx.index() as f32));
        };
        let (times, threads) = match &self.pool {
            Some(pool) => (
                Spread::of(repeats, || drop(pool.broadcast(run))),
                pool.current_num_threads(),
            ),
            None => (
                Spread::of(repeats, || drop(rayon::broadcast(run))),
                rayon::current_num_threads(),
            ),
        };
        let gflop = threads as f64 * iters as f64 * PROBE_FMAS_PER_ITER as f64 * 2.0 / 1e9;
        (gflop / times.min(), gflop / times.median())
    }

    /// The peak before and after the bench: the fastest of `repeats` runs of ≈ 40 ms.
    fn full(&self, repeats: usize) -> f64 {
        self.measure(repeats, 20_000_000).0
    }

    /// The peak beside one timed run: the median of 3 runs of ≈ 4 ms, so that a core shared
    /// with another guest at that moment lowers it as it lowers the run.
    fn short(&self) -> f64 {
        self.measure(3, 2_000_000).1
    }
}

/// The wall time [s] of one call of `f`.
fn timed(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

// Long because the bench is a script: one measured section per figure of the report, in the
// order they are printed, each beside the same peak.
pub fn run(args: &BenchArgs) -> Result<()> {
    let threads = rayon::current_num_threads();
    let cores = std::thread::available_parallelism().map_or(threads, |n| n.get());
    let before = CpuCounters::now();
    let mut out = Map::new();
    let peak_1t = PeakProbe::new(1).full(args.repeats);
    let probe = PeakProbe::new(threads);
    let peak = probe.full(args.repeats);
    // Every run whose share of the peak is reported is paired with a short probe just before it.
    let mut paired_peaks = Vec::new();
    let mut beside = || {
        let p = probe.short();
        paired_peaks.push(p);
        p
    };
    out.insert("threads".into(), json!(threads));
    out.insert("isa".into(), json!(ISA));
    out.insert("fma_peak_gflops_1t".into(), json!(peak_1t));
    out.insert("fma_peak_gflops".into(), json!(peak));

    // Ensemble forward, B = 5, K = 5000, the paper's MLP, JRD in the epilogue.
    let model = Penn::new(PennConfig::paper(), 1)?;
    let engine = InferenceEngine::new(&model);
    let k = 5000;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let inputs: Vec<f32> = (0..k * engine.input_dim())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let mut ws = engine.workspace(k);
    engine.predict(&inputs, None, Uncertainty::Jrd, &mut ws);
    let forward = Paired::of(args.repeats * 3, &mut beside, || {
        timed(|| {
            black_box(
                engine
                    .predict(&inputs, None, Uncertainty::Jrd, &mut ws)
                    .uncertainty[0],
            );
        })
    });
    let secs = forward.times.median();
    let flops = 2.0 * engine.members() as f64 * k as f64 * engine.mlp_macs() as f64;
    let gflops = flops / secs / 1e9;
    let forward_pct = forward.pct_of_peak(flops / 1e9);
    forward.times.put(&mut out, "ensemble_forward_ms", 1e3);
    out.insert("ensemble_forward_gflops".into(), json!(gflops));
    out.insert("ensemble_forward_pct_peak".into(), json!(forward_pct));

    // One training epoch over 100 000 synthetic transitions, 256 per member.
    let data = synthetic_transitions(100_000, &PennConfig::paper(), 3)?;
    let mut model = Penn::new(PennConfig::paper(), 4)?;
    let config = TrainConfig {
        epochs: 1,
        // Train on all 100 000 (one held-out transition keeps the split valid).
        train_fraction: 1.0 - 1.0 / data.len() as f64,
        ..TrainConfig::default()
    };
    let mut failed = None;
    let epochs = Paired::of(args.repeats, &mut beside, || {
        match penn::train(&mut model, &data, &config, |_| {}) {
            Ok(report) => report.epochs[0].train_seconds,
            Err(e) => {
                failed = Some(e);
                f64::NAN
            }
        }
    });
    if let Some(e) = failed {
        return Err(e.into());
    }
    let epoch_secs = epochs.times.median();
    epochs.times.put(&mut out, "train_epoch_s", 1.0);
    // An epoch's multiply-adds: each member's forward over every training transition, and the
    // backward's two products per layer (weights and inputs; none for the first layer's input).
    let first_layer = (engine.input_dim() * PennConfig::paper().hidden[0]) as f64;
    let train_macs =
        engine.members() as f64 * (data.len() - 1) as f64 * (3.0 * engine.mlp_macs() as f64 - first_layer);
    out.insert(
        "train_epoch_pct_peak".into(),
        json!(epochs.pct_of_peak(2.0 * train_macs / 1e9)),
    );

    // The appendix's deterministic models (B = 1, L2, H = 4) on its dataset's size: 70 minutes
    // at 10 Hz, 7:3, so 29 400 training transitions per epoch. Their epochs take turns, so a
    // change in the machine's speed meanwhile moves all three alike and leaves their ratios.
    let layers = [
        ("mlp_l2_train_epoch_s", penn::FirstLayer::Dense),
        ("gru_train_epoch_s", penn::FirstLayer::Gru),
        ("lstm_train_epoch_s", penn::FirstLayer::Lstm),
    ];
    let mut runs = Vec::new();
    for (_, first_layer) in layers {
        let pc = PennConfig {
            members: 1,
            first_layer,
            ..PennConfig::paper()
        };
        let data = synthetic_transitions(29_400, &pc, 6)?;
        let model = Penn::new(pc, 7)?;
        let config = TrainConfig {
            epochs: 1,
            train_fraction: 1.0 - 1.0 / data.len() as f64,
            loss: penn::Loss::L2,
            ..TrainConfig::default()
        };
        runs.push((data, model, config, Vec::new()));
    }
    for _ in 0..args.repeats.max(1) {
        for (data, model, config, times) in &mut runs {
            let report = penn::train(model, data, config, |_| {})?;
            times.push(report.epochs[0].train_seconds);
        }
    }
    // Each round's ratio to the MLP's epoch, their median.
    for (key, i) in [("gru_mlp_ratio", 1), ("lstm_mlp_ratio", 2)] {
        let ratios = runs[i].3.iter().zip(&runs[0].3).map(|(r, m)| r / m).collect();
        out.insert(key.into(), json!(Spread::from(ratios).median()));
    }
    let mut ablation = Vec::new();
    for ((key, _), (.., times)) in layers.iter().zip(runs) {
        let spread = Spread::from(times);
        spread.put(&mut out, key, 1.0);
        ablation.push(spread.median());
    }
    let [mlp_l2_s, gru_s, lstm_s] = [ablation[0], ablation[1], ablation[2]];

    // MPPI exploration and SMPPI deployment steps with the paper's PENN.
    let [(explore, explore_t), (deploy, deploy_t), (q2, q2_t)] = controllers(args.repeats, &mut beside);
    for (name, paired, t) in [
        ("mppi_explore", &explore, explore_t),
        ("smppi_deploy", &deploy, deploy_t),
        ("smppi_q2", &q2, q2_t),
    ] {
        out.insert(
            format!("{name}_breakdown_ms"),
            breakdown(paired.times.min() * 1e3, t),
        );
        paired.times.put(&mut out, &format!("{name}_step_ms"), 1e3);
    }
    let (explore_ms, deploy_ms) = (explore.times.median() * 1e3, deploy.times.median() * 1e3);
    let macs = engine.members() as f64 * k as f64 * engine.mlp_macs() as f64;
    // A step's roofline: the network's work over T steps at the peak.
    let gflop = |horizon: f64| 2.0 * macs * horizon / 1e9;
    let (explore_pct, deploy_pct) = (explore.pct_of_peak(gflop(10.0)), deploy.pct_of_peak(gflop(35.0)));
    out.insert("mppi_explore_pct_roofline".into(), json!(explore_pct));
    out.insert("smppi_deploy_pct_roofline".into(), json!(deploy_pct));
    // Q2's controller needs one member per sample and step: its roofline is 1/B of the above.
    out.insert(
        "smppi_q2_pct_roofline".into(),
        json!(q2.pct_of_peak(gflop(35.0)) / engine.members() as f64),
    );
    // The network-only floors at the measured peak, for comparison.
    out.insert(
        "mppi_explore_floor_ms".into(),
        json!(2.0 * macs * 10.0 / (peak * 1e9) * 1e3),
    );
    out.insert(
        "smppi_deploy_floor_ms".into(),
        json!(2.0 * macs * 35.0 / (peak * 1e9) * 1e3),
    );

    // Q3: one SMPPI step of the terrain-aware PENN, built as `safe` builds it.
    let (safe, patches, safe_macs) = safe_step(args.repeats, &mut beside)?;
    safe.times.put(&mut out, "safe_step_ms", 1e3);
    patches.put(&mut out, "safe_patches_ms", 1e3);
    let (safe_ms, patch_ms) = (safe.times.median() * 1e3, patches.median() * 1e3);
    let safe_pct = safe.pct_of_peak(2.0 * safe_macs / 1e9);
    out.insert("safe_step_pct_roofline".into(), json!(safe_pct));
    out.insert(
        "safe_step_floor_ms".into(),
        json!(2.0 * safe_macs / (peak * 1e9) * 1e3),
    );

    // Simulator real-time factors, one vehicle on one thread.
    let (rtf_flat, rtf_offroad, patch_us) = simulator(args.repeats);
    out.insert("sim_rtf_flat".into(), json!(rtf_flat));
    out.insert("sim_rtf_offroad".into(), json!(rtf_offroad));
    out.insert("elevation_patch_us".into(), json!(patch_us));

    // The 5-D hull of Fig. volume over 100 000 (x, u) points.
    let hull = hull_100k(args.repeats);
    hull.put(&mut out, "hull_100k_s", 1.0);
    let hull_s = hull.median();
    // The peak again, and what else ran: a bench beside other work says so.
    let peak_after = probe.full(args.repeats);
    out.insert("fma_peak_gflops_after".into(), json!(peak_after));
    let paired_peak = Spread::from(paired_peaks.clone()).median();
    out.insert("fma_peak_gflops_paired".into(), json!(paired_peak));
    let load = before
        .zip(CpuCounters::now())
        .map(|(a, b)| a.others_since(&b, cores));
    out.insert("load".into(), json!(load));

    // No bf16 inference path exists: it is kept only where it can be measured, and this build's
    // CPU is checked for the instructions it would need.
    let bf16 = if has_avx512_bf16() {
        "no bf16 inference path is built (the bf16 keys are absent)"
    } else {
        "this CPU has no AVX512-BF16, so no bf16 path can be measured here (the bf16 keys are absent)"
    };
    eprintln!("bf16: {bf16}");
    if args.json {
        println!("{}", serde_json::to_string_pretty(&Value::Object(out))?);
    } else {
        println!("machine: {threads} threads, kernels: {ISA}");
        println!(
            "f32 FMA peak        {peak:>9.1} GFLOP/s (1 thread {peak_1t:.1}; {peak_after:.1} after the bench; {paired_peak:.1} the median beside the runs); other processes used {} core(s) meanwhile; times are medians of {} runs, shares the medians of each run's share of the peak just before it",
            load.map_or("an unknown number of".to_string(), |l| format!("{l:.2}")),
            args.repeats.max(1)
        );
        println!(
            "ensemble forward    {:>9.3} ms      B=5 K=5000 20-40-80-120-40-6, {gflops:.1} GFLOP/s, {forward_pct:.1} % of peak (targets ≤ 12.5 ms, ≥ 80 %)",
            secs * 1e3
        );
        println!(
            "training epoch      {epoch_secs:>9.3} s       100 000 transitions, 256/member, {:.1} % of peak (target ≥ 60 %)",
            out["train_epoch_pct_peak"].as_f64().unwrap_or(f64::NAN)
        );
        println!(
            "ablation epochs     {mlp_l2_s:>9.3} s       MLP, GRU {gru_s:.3} s ({:.1}×), LSTM {lstm_s:.3} s ({:.1}×; medians of each round's ratio): B=1, L2, 29 400 transitions, in turns (target ≤ 3× the MLP)",
            out["gru_mlp_ratio"].as_f64().unwrap_or(f64::NAN),
            out["lstm_mlp_ratio"].as_f64().unwrap_or(f64::NAN)
        );
        println!(
            "MPPI explore step   {explore_ms:>9.1} ms      K=5000 T=10 B=5, JRD; {explore_pct:.1} % of the FLOP roofline (target ≥ 75 %)"
        );
        println!(
            "SMPPI deploy step   {deploy_ms:>9.1} ms      K=5000 T=35 B=5, uncertainty sampling; {deploy_pct:.1} % of the FLOP roofline (target ≥ 75 %)"
        );
        for name in ["mppi_explore", "smppi_deploy", "smppi_q2"] {
            let b = &out[&format!("{name}_breakdown_ms")];
            let part = |k: &str| b[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "  {name:<17} network {:.1} ms, noise {:.1}, cost {:.1}, weights {:.2}, shift {:.2}, context {:.2}",
                part("network"),
                part("noise"),
                part("cost"),
                part("weights"),
                part("shift"),
                part("context")
            );
        }
        println!(
            "Q3 SMPPI step       {safe_ms:>9.1} ms      K=5000 T=35 B=5, encoder + patches + MLP + costs; {safe_pct:.1} % of the FLOP roofline, patches {patch_ms:.1} ms (target ≥ 50 %)"
        );
        println!(
            "simulator, flat     {rtf_flat:>9.0} × real time, Defender slalom at 15 m/s, 1 thread (target ≥ 300×)"
        );
        println!(
            "simulator, off-road {rtf_offroad:>9.0} × real time, envelope contact over the course at 6 m/s (target ≥ 100×)"
        );
        println!("elevation patch     {patch_us:>9.2} µs      32 × 32 cells at 0.1 m, heading-aligned");
        println!(
            "5-D convex hull     {hull_s:>9.3} s       100 000 Gaussian (x, u) points, Quickhull volume"
        );
    }
    Ok(())
}

/// Times [s] of the 5-D Quickhull volume of 100 000 Gaussian points (a dense cloud, like the
/// exploration data; its hull has a few thousand vertices).
fn hull_100k(repeats: usize) -> Spread {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let normal = rand_distr::StandardNormal;
    let pts: Vec<f64> = (0..100_000 * 5)
        .map(|_| rand_distr::Distribution::<f64>::sample(&normal, &mut rng))
        .collect();
    Spread::of(repeats, || {
        black_box(crate::analysis::hull::convex_hull(black_box(&pts), 5));
    })
}

/// Where a control step of `ms` went, in ms: the stages of [`mppi::StepTimes`] (the network is
/// the rollouts' model steps) and `context`, the rest (setting the situation, the call itself).
fn breakdown(ms: f64, t: mppi::StepTimes) -> Value {
    let parts = [
        ("network", t.dynamics),
        ("noise", t.noise),
        ("cost", t.cost),
        ("weights", t.weights),
        ("shift", t.shift),
    ];
    let mut m: Map<String, Value> = parts
        .iter()
        .map(|(k, d)| (k.to_string(), json!(d.as_secs_f64() * 1e3)))
        .collect();
    let staged: f64 = parts.iter().map(|(_, d)| d.as_secs_f64() * 1e3).sum();
    m.insert("context".into(), json!((ms - staged).max(0.0)));
    Value::Object(m)
}

/// The times [s] of `repeats` bench steps of `c`, each beside the peak `beside` measures just
/// before it, with where the fastest step's time went.
fn steps<D: mppi::Situated>(
    repeats: usize,
    beside: &mut impl FnMut() -> f64,
    c: &mut crate::drive::Controller<D>,
    past: &[f32],
) -> (Paired, mppi::StepTimes) {
    let mut best = (f64::INFINITY, mppi::StepTimes::default());
    let paired = Paired::of(repeats, beside, || {
        let secs = timed(|| {
            black_box(c.step_for_bench(past, [10.0, 0.2, 0.05], [0.0; 3]));
        });
        if secs < best.0 {
            best = (secs, c.times());
        }
        secs
    });
    (paired, best.1)
}

/// The times, with the fastest step's breakdown, of one MPPI exploration step
/// (K = 5000, T = 10, JRD, Table I's Σ), one SMPPI deployment step (K = 5000, T = 35,
/// uncertainty sampling, Hybrid cost) and one Q2 SMPPI step (no uncertainty term) with the
/// paper's PENN.
fn controllers(repeats: usize, beside: &mut impl FnMut() -> f64) -> [(Paired, mppi::StepTimes); 3] {
    use crate::config::ExperimentConfig;
    use crate::drive::{DeployTask, exploration_controller, smooth_controller_for};
    use mppi::*;
    use std::sync::Arc;
    // The paper's configuration, the controllers built as `explore` and `deploy` build them, on
    // a field large enough that M is 0 wherever the samples go.
    let cfg = ExperimentConfig::paper();
    let model = Penn::new(cfg.penn.clone(), 5).expect("paper config is valid");
    let world = Arc::new(
        vehicle_sim::world::FieldConfig {
            size: 2000.0,
            map_cell: 10.0,
            ..vehicle_sim::world::FieldConfig::default()
        }
        .build(),
    );
    let past: Vec<f32> = (0..cfg.penn.history - 1)
        .flat_map(|_| [10.0f32, 0.2, 0.05, 0.5, 12.0])
        .collect();
    let ours = mppi::strategy::Exploration::Ours.preset(&cfg.controller.table);
    let mut explore = exploration_controller(
        &cfg,
        &model,
        world.clone(),
        ours.horizon,
        ours.term,
        ours.uncertainty,
        1,
    );
    // Deployment with the uncertainty-sampling Hybrid term (Q3's costliest controller without
    // patches).
    let task = DeployTask {
        samples: cfg.deploy.samples,
        cost: TaskCostConfig::deployment(
            cfg.deploy.target_speed,
            UncertaintyTerm::Hybrid {
                weight: 1000.0,
                hard_weight: 10_000.0,
                threshold: 0.15,
            },
        ),
    };
    let d = PennDynamics::new(
        &model,
        cfg.deploy.samples,
        UncertaintyKind::Sampling,
        cfg.controller.smppi_members,
    )
    .expect("paper PENN");
    let mut deploy = smooth_controller_for(&cfg, &task, d, world.clone(), 2);
    let e = steps(repeats, beside, &mut explore, &past);
    let d = steps(repeats, beside, &mut deploy, &past);
    // Q2's deployment controller (no uncertainty term: each sample's drawn member only).
    let mut q2 = crate::drive::deployment_controller(&cfg, &model, world, 3);
    [e, d, steps(repeats, beside, &mut q2, &past)]
}

/// One SMPPI step of Q3 at the paper's K = 5000, T = 35 (Hybrid, uncertainty sampling) on the
/// off-road course, the controller and dynamics built by `safe`'s own builders; the time of
/// the step's K × T patches alone (filled as the adapter fills them); and the step's
/// multiply-adds (encoder + MLP, all members).
fn safe_step(repeats: usize, beside: &mut impl FnMut() -> f64) -> Result<(Paired, Spread, f64)> {
    use crate::config::ExperimentConfig;
    use crate::drive::smooth_controller_for;
    use crate::phases::safe::{self, ElevationPatches, terrain_config};
    use mppi::PatchSource;
    use std::sync::Arc;
    let cfg = ExperimentConfig::paper();
    let model = Penn::new(terrain_config(&cfg), 6)?;
    let world = Arc::new(cfg.safe.course.build());
    let hybrid = cfg
        .safe
        .methods
        .iter()
        .find(|m| m.method == mppi::strategy::Deployment::Hybrid)
        .cloned()
        .unwrap_or_else(|| cfg.safe.methods[0].clone());
    let d = safe::dynamics(&cfg, &model, world.clone(), &hybrid)?;
    let past: Vec<f32> = (0..cfg.penn.history - 1)
        .flat_map(|_| [8.0f32, 0.1, 0.02, 0.3, 8.3])
        .collect();
    let mut ctl = smooth_controller_for(&cfg, &safe::task(&cfg, &hybrid), d, world.clone(), 3);
    let step = Paired::of(repeats, beside, || {
        timed(|| {
            black_box(ctl.step_for_bench(&past, [8.0, 0.1, 0.02], [world.spawn.x as f32 + 20.0, 0.0, 0.0]));
        })
    });
    let (k, t) = (cfg.safe.samples, cfg.controller.table.smppi_horizon);
    let source = ElevationPatches::new(world, &cfg.safe.encoder)?;
    let p = cfg.safe.encoder.patch_len();
    let mut buf = vec![0.0f32; k * p];
    let patches = Spread::of(repeats, || {
        for step in 0..t {
            buf.par_chunks_mut(64 * p).enumerate().for_each(|(c, out)| {
                for (i, o) in out.chunks_exact_mut(p).enumerate() {
                    let s = (c * 64 + i) as f32 * 0.002 + step as f32 * 0.8;
                    source.fill(25.0 + s, (s * 0.7).sin() * 5.0, s * 0.1, o);
                }
            });
        }
        black_box(buf[0]);
    });
    let e = &cfg.safe.encoder;
    let (s1, s2) = (e.conv1_side(), e.conv2_side());
    let encoder = s1 * s1 * e.conv1_channels * 9 + s2 * s2 * e.conv2_channels * 9 * e.conv1_channels;
    let engine = InferenceEngine::new(&model);
    let macs = (engine.members() * k * t * (encoder + engine.mlp_macs())) as f64;
    Ok((step, patches, macs))
}

/// Real-time factors of the Defender on flat ground and off-road, and the cost of one 32×32
/// elevation patch, each from the median of `repeats` runs.
fn simulator(repeats: usize) -> (f64, f64, f64) {
    use std::sync::Arc;
    use vehicle_sim::world::{FieldConfig, OffroadConfig};
    use vehicle_sim::{Action, NoiseModel, Sim, SimConfig, VehicleModel, VehicleParams};
    let model = Arc::new(VehicleModel::new(VehicleParams::defender110()).expect("preset is valid"));
    let seconds = 20.0;
    let run = |world: Arc<vehicle_sim::World>, config: SimConfig, speed: f64, steer_amp: f64| {
        Spread::of(repeats, || {
            let mut sim = Sim::new(
                model.clone(),
                world.clone(),
                config.clone(),
                NoiseModel::paper(),
                1,
                speed,
            );
            for i in 0..(seconds / 0.01) as usize {
                let steer = steer_amp * (i as f64 * 0.01).sin();
                black_box(sim.step(Action::SteerSpeed { steer, speed }));
            }
        })
    };
    let field = Arc::new(
        FieldConfig {
            size: 2000.0,
            map_cell: 10.0,
            ..FieldConfig::default()
        }
        .build(),
    );
    let flat = seconds / run(field, SimConfig::default(), 15.0, 2.0).median();
    let course = Arc::new(OffroadConfig::default().build());
    let offroad = seconds / run(course.clone(), SimConfig::offroad(), 6.0, 0.5).median();
    let e = course
        .elevation
        .as_ref()
        .expect("the course has an elevation map");
    let mut patch = vec![0.0f32; 32 * 32];
    let n = 5000;
    let secs = Spread::of(repeats, || {
        for i in 0..n {
            let t = i as f32 * 0.01;
            e.patch(10.0 + t, (t * 0.7).sin() * 5.0, t, 32, 0.1, &mut patch);
            black_box(patch[0]);
        }
    });
    (flat, offroad, secs.median() / n as f64 * 1e6)
}

/// Transitions of a smooth synthetic system with random states and actions.
fn synthetic_transitions(count: usize, config: &PennConfig, seed: u64) -> Result<TransitionDataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let steps = 1000;
    let mut episodes = Vec::new();
    let per_episode = steps - config.history;
    let mut total = 0;
    while total < count {
        let len = (count - total).min(per_episode) + config.history;
        let mut e = Episode::default();
        let mut x = [5.0f32, 0.0, 0.0];
        for _ in 0..len {
            let u = [rng.random_range(-4.0..4.0f32), rng.random_range(0.0..15.0f32)];
            e.states.extend_from_slice(&x);
            e.actions.extend_from_slice(&u);
            let dx = [
                0.5 * (u[1] - x[0]),
                0.1 * u[0] * x[0] - x[1],
                0.05 * u[0] * x[0] - 0.5 * x[2],
            ];
            for d in 0..3 {
                x[d] += 0.1 * dx[d];
            }
        }
        total += len - config.history;
        episodes.push(e);
    }
    Ok(TransitionDataset::from_episodes(config, &episodes)?)
}
