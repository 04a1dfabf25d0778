//! The controllers on an analytic kinematic bicycle, on synthetic ensembles whose uncertainty
//! is known, and through the PENN adapter.

use mppi::costs::state;
use mppi::*;
use penn::{Penn, PennConfig};
use tests::rng;

const DT: f32 = 0.1;

fn bicycle(initial: [f32; 4]) -> KinematicBicycle {
    KinematicBicycle::new(2.794, 17.0, 0.8, DT, initial)
}

fn bounds() -> Bounds {
    Bounds {
        lower: vec![-8.84, 0.0],
        upper: vec![8.84, 20.0],
    }
}

/// MPPI with Table I's exploration variance diag(4.0, 3.0).
fn mppi_sampler(horizon: usize) -> GaussianSampler {
    mppi_sampler_from(horizon, 0.01, [0.0, 0.0])
}

/// [`mppi_sampler`] with the noise cross-term's fraction of λ and the initial nominal action.
fn mppi_sampler_from(horizon: usize, cross_fraction: f32, initial: [f32; 2]) -> GaussianSampler {
    GaussianSampler::new(GaussianConfig {
        horizon,
        std: vec![2.0, 3.0f32.sqrt()],
        bounds: bounds(),
        control_weight: vec![0.0, 0.0],
        control_cost_fraction: cross_fraction,
        initial: initial.to_vec(),
    })
}

/// SMPPI with Table I's deployment derivative variance diag(1.6, 0.4) and ω = diag(0.4, 0.1).
fn smppi_sampler(horizon: usize) -> SmoothSampler {
    SmoothSampler::new(smppi_config(horizon))
}

fn smppi_config(horizon: usize) -> SmoothConfig {
    SmoothConfig {
        horizon,
        std: vec![1.6f32.sqrt(), 0.4f32.sqrt()],
        bounds: bounds(),
        rate_bounds: Bounds {
            lower: vec![-10.0, -5.0],
            upper: vec![10.0, 5.0],
        },
        integration_step: DT,
        smoothing: vec![0.4, 0.1],
        control_weight: vec![0.0, 0.0],
        control_cost_fraction: 1.0,
        initial: vec![0.0, 0.0],
    }
}

/// Drive to a goal point at a target speed.
struct Goal {
    goal: [f32; 2],
    speed: f32,
}

/// Drive to `goal` at `speed`.
fn goal_at(goal: [f32; 2], speed: f32) -> Goal {
    Goal { goal, speed }
}

impl Cost for Goal {
    fn running(&self, _t: usize, states: &[f32], _a: &[f32], _u: &[f32], cost: &mut [f32]) {
        for (c, s) in cost.iter_mut().zip(states.chunks_exact(state::DIM)) {
            let d2 = (s[0] - self.goal[0]).powi(2) + (s[1] - self.goal[1]).powi(2);
            *c += d2 + 0.5 * (s[state::VX] - self.speed).powi(2);
        }
    }
}

fn config(samples: usize, seed: u64) -> MppiConfig {
    MppiConfig {
        num_samples: samples,
        temperature: 10.0,
        seed,
    }
}

/// Closed loop on the bicycle: returns the executed states (x, y, ψ, v) and commands.
fn closed_loop<C: Cost, S: Sampler>(
    mut ctl: Mppi<KinematicBicycle, C, S>,
    steps: usize,
) -> (Vec<[f32; 4]>, Vec<[f32; 2]>) {
    let mut x = ctl.dynamics.initial;
    let (mut xs, mut us) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        ctl.dynamics.initial = x;
        let (u, _) = ctl.command();
        let u = [u[0], u[1]];
        // Every sampled action respected the bounds.
        let b = bounds();
        assert!(
            ctl.sampled_actions()
                .chunks_exact(2)
                .all(|a| (0..2).all(|d| a[d] >= b.lower[d] && a[d] <= b.upper[d]))
        );
        assert!((0..2).all(|d| u[d] >= b.lower[d] && u[d] <= b.upper[d]));
        x = ctl.dynamics.advance(x, u[0], u[1]);
        ctl.advance();
        xs.push(x);
        us.push(u);
    }
    (xs, us)
}

#[test]
fn mppi_reaches_a_goal_pose_within_bounds() {
    let goal = [30.0, 20.0];
    let ctl = Mppi::new(
        config(1000, 1),
        bicycle([0.0, 0.0, 0.0, 0.0]),
        Goal { goal, speed: 4.0 },
        mppi_sampler(15),
    );
    let (xs, _) = closed_loop(ctl, 150);
    let closest = xs
        .iter()
        .map(|x| ((x[0] - goal[0]).powi(2) + (x[1] - goal[1]).powi(2)).sqrt())
        .fold(f32::INFINITY, f32::min);
    assert!(closest < 1.5, "closest approach {closest:.2} m");
}

#[test]
fn mppi_holds_a_target_speed() {
    // Without the noise cross-term, whose implicit ½γuᵀΣ⁻¹u cost would bias v_des low.
    let cost = TaskCost::new(TaskCostConfig::deployment(8.0, UncertaintyTerm::None), NoMap, 10);
    let sampler = mppi_sampler_from(10, 0.0, [0.0, 0.0]);
    let ctl = Mppi::new(config(1000, 2), bicycle([0.0, 0.0, 0.0, 0.0]), cost, sampler);
    let (xs, _) = closed_loop(ctl, 150);
    let tail: Vec<f32> = xs[100..].iter().map(|x| x[3]).collect();
    let mean = tail.iter().sum::<f32>() / tail.len() as f32;
    let worst = tail.iter().map(|v| (v - 8.0).abs()).fold(0.0f32, f32::max);
    assert!(
        (mean - 8.0).abs() < 0.3 && worst < 0.8,
        "speed mean {mean:.2}, worst error {worst:.2} m/s"
    );
}

fn mean_abs_change(us: &[[f32; 2]], d: usize) -> f32 {
    us.windows(2).map(|w| (w[1][d] - w[0][d]).abs()).sum::<f32>() / (us.len() - 1) as f32
}

#[test]
fn smooth_mppi_commands_change_far_less_than_mppi_commands() {
    // Both start rolling at the target speed with v_des = 5; the goal needs a turn.
    let goal = [40.0, -15.0];
    let start = [0.0, 0.0, 0.0, 5.0];
    let m = mppi_sampler_from(20, 0.01, [0.0, 5.0]);
    let s = SmoothSampler::new(SmoothConfig {
        initial: vec![0.0, 5.0],
        ..smppi_config(20)
    });
    let (_, u_mppi) = closed_loop(
        Mppi::new(config(1000, 3), bicycle(start), Goal { goal, speed: 5.0 }, m),
        200,
    );
    let (xs, u_smppi) = closed_loop(
        Mppi::new(config(1000, 3), bicycle(start), Goal { goal, speed: 5.0 }, s),
        200,
    );
    for d in 0..2 {
        let (a, b) = (mean_abs_change(&u_mppi, d), mean_abs_change(&u_smppi, d));
        assert!(
            b < 0.5 * a,
            "component {d}: SMPPI mean |Δu| {b:.3} vs MPPI {a:.3}"
        );
    }
    // …while still doing the task.
    let closest = xs
        .iter()
        .map(|x| ((x[0] - goal[0]).powi(2) + (x[1] - goal[1]).powi(2)).sqrt())
        .fold(f32::INFINITY, f32::min);
    // (Its slow steering orbits the goal rather than hitting it; within 30 % of the start's
    // 42.7 m is enough to show it does the task.)
    assert!(closest < 0.3 * 42.7, "SMPPI closest approach {closest:.2} m");
}

#[test]
fn mppi_update_is_the_weighted_mean_of_the_perturbations() {
    let mut ctl = Mppi::new(
        config(7, 4),
        bicycle([0.0; 4]),
        goal_at([5.0, 5.0], 2.0),
        mppi_sampler(3),
    );
    // A non-trivial nominal first.
    ctl.command();
    ctl.advance();
    let before = ctl.sampler.nominal().to_vec();
    ctl.command();
    let (w, v) = (ctl.weights().to_vec(), ctl.sampled_actions().to_vec());
    let after = ctl.sampler.nominal();
    for t in 0..3 {
        for d in 0..2 {
            let brute: f64 = (0..7)
                .map(|k| w[k] as f64 * (v[(t * 7 + k) * 2 + d] - before[t * 2 + d]) as f64)
                .sum();
            assert!((after[t * 2 + d] as f64 - before[t * 2 + d] as f64 - brute).abs() < 1e-4);
        }
    }
    // The weights are the softmin of the costs, computed here independently in f64 (no shift
    // by the minimum, which the implementation uses against underflow).
    let e: Vec<f64> = ctl.costs().iter().map(|&c| (-(c as f64) / 10.0).exp()).collect();
    let z: f64 = e.iter().sum();
    for (k, (&wk, ek)) in w.iter().zip(&e).enumerate() {
        assert!(
            (wk as f64 - ek / z).abs() < 1e-6,
            "weight {k}: {wk} vs {}",
            ek / z
        );
    }
}

#[test]
fn smppi_integrates_derivatives_with_the_update_period() {
    // One update with a single sample: U moves by U̇·Δi, so Δi = 1 (the reference code's
    // convention) moves it ten times as far as Δi = 0.1.
    let run = |di: f32| {
        let mut cfg = SmoothConfig {
            integration_step: di,
            ..smppi_config(4)
        };
        cfg.rate_bounds = Bounds {
            lower: vec![-1e3, -1e3],
            upper: vec![1e3, 1e3],
        };
        cfg.bounds = Bounds {
            lower: vec![-1e3, -1e3],
            upper: vec![1e3, 1e3],
        };
        let mut s = SmoothSampler::new(cfg);
        let mut a = vec![0.0; 4 * 2];
        s.sample(1, 9, &mut a);
        s.update(&[1.0]);
        (s.nominal().to_vec(), s.rates().to_vec())
    };
    let (u_small, r_small) = run(0.1);
    let (u_unit, r_unit) = run(1.0);
    for (a, b) in r_small.iter().zip(&r_unit) {
        assert!((a - b).abs() < 1e-4, "the same derivatives: {a} vs {b}");
    }
    for i in 0..8 {
        assert!((u_small[i] - 0.1 * r_small[i]).abs() < 1e-5);
        assert!((u_unit[i] - r_unit[i]).abs() < 1e-5);
    }
}

#[test]
fn same_seed_gives_the_same_commands_with_one_or_two_threads() {
    // `f` on a pool of `threads` threads.
    fn on<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }
    let run = |threads: usize| {
        on(threads, || {
            let ctl = Mppi::new(
                config(3000, 5),
                bicycle([0.0; 4]),
                goal_at([20.0, 10.0], 4.0),
                smppi_sampler(15),
            );
            closed_loop(ctl, 20).1
        })
    };
    assert_eq!(run(1), run(2));
    // And through the PENN adapter (parallel inference and uncertainty sampling).
    let model = Penn::new(PennConfig::paper(), 6).unwrap();
    let run_penn = |threads: usize| {
        on(threads, || {
            let mut dynamics =
                PennDynamics::new(&model, 2000, UncertaintyKind::Sampling, MemberChoice::PerStep).unwrap();
            dynamics.set_context(
                &[
                    5.0, 0.0, 0.0, 0.0, 5.0, 5.0, 0.1, 0.0, 0.0, 5.0, 5.0, 0.0, 0.0, 0.0, 5.0,
                ],
                [5.0, 0.0, 0.0],
                [0.0; 3],
            );
            let cost = TaskCost::new(
                TaskCostConfig::deployment(6.0, UncertaintyTerm::Naive { weight: 10.0 }),
                NoMap,
                10,
            );
            let mut ctl = Mppi::new(config(2000, 7), dynamics, cost, mppi_sampler(10));
            (0..3)
                .map(|_| {
                    let u = ctl.command().0.to_vec();
                    ctl.advance();
                    u
                })
                .collect::<Vec<_>>()
        })
    };
    assert_eq!(run_penn(1), run_penn(2));
}

/// A point vehicle (the bicycle's kinematics) with a synthetic 5-member ensemble: in the south
/// region members disagree (means spread), in the north region they agree but are very noisy
/// (aleatoric), elsewhere they agree and are precise. The step uncertainty is JRD or
/// uncertainty sampling of those Gaussians.
struct SyntheticEnsemble {
    car: KinematicBicycle,
    kind: UncertaintyKind,
    rng: rand_chacha::ChaCha8Rng,
}

impl SyntheticEnsemble {
    /// Per-member means and log-variances (standardized) at a position.
    fn members(x: f32, y: f32) -> ([f32; 15], [f32; 15]) {
        let south = (-((y + 14.0).powi(2) + (x - 8.0).powi(2)) / (2.0 * 8.0 * 8.0)).exp();
        let north = (-((y - 10.0).powi(2) + (x - 8.0).powi(2)) / (2.0 * 8.0 * 8.0)).exp();
        let (mut mean, mut lv) = ([0.0f32; 15], [0.0f32; 15]);
        for b in 0..5 {
            for d in 0..3 {
                mean[b * 3 + d] = south * 1.5 * (b as f32 - 2.0);
                lv[b * 3 + d] = -3.0 + 7.0 * north;
            }
        }
        (mean, lv)
    }
}

impl Dynamics for SyntheticEnsemble {
    fn state_dim(&self) -> usize {
        state::DIM
    }
    fn begin(&mut self, samples: usize, seed: u64) {
        use rand::SeedableRng;
        self.car.begin(samples, seed);
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    }
    fn step(&mut self, t: usize, actions: &[f32], states: &mut [f32], uncertainty: &mut [f32]) {
        use rand_distr::{Distribution, StandardNormal};
        self.car.step(t, actions, states, uncertainty);
        for (u, s) in uncertainty.iter_mut().zip(states.chunks_exact(state::DIM)) {
            let (m, lv) = Self::members(s[0], s[1]);
            *u = match self.kind {
                UncertaintyKind::Jrd => {
                    let f64s = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<f64>>();
                    penn::uncertainty::jrd(&f64s(&m), &f64s(&lv), 5, 3) as f32
                }
                _ => {
                    let eps: Vec<f32> = (0..15).map(|_| StandardNormal.sample(&mut self.rng)).collect();
                    penn::uncertainty::uncertainty_sampling(&m, &lv, &eps, 5, 3) as f32
                }
            };
        }
    }
}

fn explore_synthetic(kind: UncertaintyKind) -> f32 {
    use rand::SeedableRng;
    let mut car = bicycle([0.0, 0.0, 0.0, 5.0]);
    let cost = TaskCost::new(
        TaskCostConfig::deployment(5.0, UncertaintyTerm::InfoGain { weight: 100.0 }),
        NoMap,
        10,
    );
    let dynamics = SyntheticEnsemble {
        car: car.clone(),
        kind,
        rng: rand_chacha::ChaCha8Rng::seed_from_u64(0),
    };
    let mut ctl = Mppi::new(config(1500, 8), dynamics, cost, mppi_sampler(10));
    drive(&mut ctl, &mut car, 60, |d| &mut d.car.initial)[59][1]
}

/// `steps` control steps of `ctl` driving `car`, the rollouts starting from the car's state
/// (`start` names it in the dynamics); the states visited.
fn drive<D: Dynamics, C: Cost, S: Sampler>(
    ctl: &mut Mppi<D, C, S>,
    car: &mut KinematicBicycle,
    steps: usize,
    start: impl Fn(&mut D) -> &mut [f32; 4],
) -> Vec<[f32; 4]> {
    let mut x = car.initial;
    let mut path = Vec::with_capacity(steps);
    for _ in 0..steps {
        *start(&mut ctl.dynamics) = x;
        let (u, _) = ctl.command();
        x = car.advance(x, u[0], u[1]);
        car.initial = x;
        ctl.advance();
        path.push(x);
    }
    path
}

#[test]
fn jrd_seeks_disagreement_and_uncertainty_sampling_is_fooled_by_noise() {
    let _ = rng(0);
    let y_jrd = explore_synthetic(UncertaintyKind::Jrd);
    let y_us = explore_synthetic(UncertaintyKind::Sampling);
    assert!(
        y_jrd < -6.0,
        "JRD should head for the disagreeing (south) region, ended at y = {y_jrd:.1}"
    );
    assert!(
        y_us > 6.0,
        "uncertainty sampling should head for the noisy (north) region, ended at y = {y_us:.1}"
    );
}

/// Uncertainty 1 inside a barrier x ∈ [20, 24], |y| < 2, 0 elsewhere.
struct Barrier {
    car: KinematicBicycle,
}

fn barrier_uncertainty(x: f32, y: f32) -> f32 {
    if (20.0..=24.0).contains(&x) && y.abs() < 2.0 {
        1.0
    } else {
        0.0
    }
}

impl Dynamics for Barrier {
    fn state_dim(&self) -> usize {
        state::DIM
    }
    fn begin(&mut self, samples: usize, seed: u64) {
        self.car.begin(samples, seed);
    }
    fn step(&mut self, t: usize, actions: &[f32], states: &mut [f32], uncertainty: &mut [f32]) {
        self.car.step(t, actions, states, uncertainty);
        for (u, s) in uncertainty.iter_mut().zip(states.chunks_exact(state::DIM)) {
            *u = barrier_uncertainty(s[0], s[1]);
        }
    }
}

/// 80 closed-loop steps of MPPI (K = 2000, T = 20, seed 9) toward +x at 6 m/s past the
/// uncertain patch, with `term` in the cost: the executed states.
fn drive_past_the_patch(term: UncertaintyTerm) -> Vec<[f32; 4]> {
    let mut car = bicycle([0.0, 0.0, 0.0, 6.0]);
    let cost = TaskCost::new(TaskCostConfig::deployment(6.0, term), NoMap, 20);
    let mut ctl = Mppi::new(
        config(2000, 9),
        Barrier { car: car.clone() },
        cost,
        mppi_sampler(20),
    );
    drive(&mut ctl, &mut car, 80, |d| &mut d.car.initial)
}

/// The same controller and seed as the Hybrid test, uncertainty-neutral: it drives straight
/// through the uncertain patch, so what keeps the Hybrid run out is the uncertainty term.
#[test]
fn without_the_uncertainty_term_the_same_controller_drives_through_the_uncertain_patch() {
    let path = drive_past_the_patch(UncertaintyTerm::None);
    assert!(
        path.iter().any(|x| barrier_uncertainty(x[0], x[1]) > 0.0),
        "never entered the patch: nothing for the Hybrid term to change"
    );
}

#[test]
fn hybrid_cost_never_crosses_the_threshold_when_a_safe_way_exists() {
    let path = drive_past_the_patch(UncertaintyTerm::Hybrid {
        weight: 1000.0,
        hard_weight: 10_000.0,
        threshold: 0.15,
    });
    for (step, x) in path.iter().enumerate() {
        assert_eq!(
            barrier_uncertainty(x[0], x[1]),
            0.0,
            "entered the uncertain region at step {step}: ({:.1}, {:.1})",
            x[0],
            x[1]
        );
    }
    let x = path.last().unwrap();
    assert!(x[0] > 30.0, "passed the barrier (x = {:.1})", x[0]);
}

#[test]
fn penn_adapter_rolls_out_with_its_history_windows() {
    // One member per rollout, so the first step can be recomputed by hand.
    let model = Penn::new(PennConfig::paper(), 10).unwrap();
    let engine = penn::InferenceEngine::new(&model);
    let past: Vec<f32> = (0..15).map(|i| 0.1 * i as f32).collect();
    let current = [6.0, 0.2, 0.05];
    let pose = [1.0, 2.0, 0.3];
    let mut dynamics = PennDynamics::new(&model, 8, UncertaintyKind::Jrd, MemberChoice::PerRollout).unwrap();
    dynamics.set_context(&past, current, pose);
    dynamics.begin(8, 11);
    let actions: Vec<f32> = (0..8).flat_map(|k| [0.5 * k as f32 - 2.0, 6.0]).collect();
    let mut states = vec![0.0; 8 * state::DIM];
    let mut unc = vec![0.0; 8];
    dynamics.step(0, &actions, &mut states, &mut unc);
    let mut window = past.clone();
    window.extend_from_slice(&current);
    let mut ws = engine.workspace(8);
    for k in 0..8 {
        let mut input = window.clone();
        input.extend_from_slice(&actions[2 * k..2 * k + 2]);
        let p = engine.predict(&input, None, penn::Uncertainty::Jrd, &mut ws);
        // Some member explains the step: x₁ = x₀ + μ_b Δt.
        let s = &states[k * state::DIM..][..state::DIM];
        let matched = (0..5).any(|b| {
            let mu = p.member_mean(0, b);
            (0..3).all(|d| (s[state::VX + d] - (current[d] + mu[d] * 0.1)).abs() < 1e-5)
        });
        assert!(matched, "sample {k} matches no member");
        assert!((unc[k] - p.uncertainty[0]).abs() < 1e-6);
        // Pose: ψ₁ = ψ₀ + r₁Δt, p₁ = p₀ + R(ψ₁)(v_x, v_y)Δt.
        let yaw = pose[2] + s[state::R] * 0.1;
        assert!((s[state::YAW] - yaw).abs() < 1e-6);
        let (sn, cs) = yaw.sin_cos();
        assert!((s[state::X] - (pose[0] + (cs * s[state::VX] - sn * s[state::VY]) * 0.1)).abs() < 1e-5);
        assert!((s[state::Y] - (pose[1] + (sn * s[state::VX] + cs * s[state::VY]) * 0.1)).abs() < 1e-5);
    }
    // A map-encoder model is refused with a typed error.
    let map_model = Penn::new(PennConfig::paper_with_map(), 1).unwrap();
    assert!(matches!(
        PennDynamics::new(&map_model, 8, UncertaintyKind::Jrd, MemberChoice::PerStep),
        Err(AdapterError::NeedsMaps)
    ));
}
