//! The control loop allocates nothing once warm: a counting global allocator (this test binary's
//! own) around 100 MPPI and 100 SMPPI steps over the PENN, with uncertainty in the rollouts.
//!
//! The loop runs inside a rayon pool, as a worker: parallel work submitted from outside a pool
//! goes through rayon's global injector queue, which allocates a new block of slots every 63 or
//! so submissions (about 18 small allocations per 100 MPPI steps) — rayon's, not ours.

use mppi::*;
use penn::{Penn, PennConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn bounds() -> Bounds {
    Bounds {
        lower: vec![-8.84, 0.0],
        upper: vec![8.84, 25.0],
    }
}

/// Allocations over `steps` control steps after `warm` warm-up steps.
fn count<D: Situated, C: Cost, S: Sampler>(ctl: &mut Mppi<D, C, S>, warm: usize, steps: usize) -> usize {
    let past: Vec<f32> = (0..3).flat_map(|_| [8.0f32, 0.1, 0.02, 0.3, 9.0]).collect();
    let mut run = |n: usize| {
        for _ in 0..n {
            ctl.dynamics.set_context(&past, [8.0, 0.1, 0.02], [0.0; 3]);
            let (u, _) = ctl.command();
            std::hint::black_box(u[0]);
            ctl.advance();
        }
    };
    run(warm);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    run(steps);
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

#[test]
fn the_penn_control_loops_allocate_nothing_once_warm() {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    pool.install(loops);
}

fn loops() {
    let model = Penn::new(PennConfig::paper(), 2).unwrap();
    let k = 256;
    let config = |temperature, seed| MppiConfig {
        num_samples: k,
        temperature,
        seed,
    };
    let dynamics = |kind| PennDynamics::new(&model, k, kind, MemberChoice::PerStep).unwrap();
    let mut explore = Mppi::new(
        config(10.0, 1),
        dynamics(UncertaintyKind::Jrd),
        TaskCost::new(
            TaskCostConfig::exploration(UncertaintyTerm::InfoGain { weight: 100.0 }),
            NoMap,
            10,
        ),
        GaussianSampler::new(GaussianConfig {
            horizon: 10,
            std: vec![2.0, 3.0f32.sqrt()],
            bounds: bounds(),
            control_weight: vec![0.0, 0.0],
            control_cost_fraction: 0.01,
            initial: vec![0.0, 9.0],
        }),
    );
    assert_eq!(count(&mut explore, 5, 100), 0, "MPPI allocated in its loop");
    let hybrid = UncertaintyTerm::Hybrid {
        weight: 1000.0,
        hard_weight: 10_000.0,
        threshold: 0.15,
    };
    let mut deploy = Mppi::new(
        config(45.0, 2),
        dynamics(UncertaintyKind::Sampling),
        TaskCost::new(TaskCostConfig::deployment(12.5, hybrid), NoMap, 35),
        SmoothSampler::new(SmoothConfig {
            horizon: 35,
            std: vec![1.6f32.sqrt(), 0.4f32.sqrt()],
            bounds: bounds(),
            rate_bounds: Bounds {
                lower: vec![-10.2, -20.0],
                upper: vec![10.2, 20.0],
            },
            integration_step: 1.0,
            smoothing: vec![0.4, 0.1],
            control_weight: vec![0.0, 0.0],
            control_cost_fraction: 0.2,
            initial: vec![0.0, 0.0],
        }),
    );
    assert_eq!(count(&mut deploy, 5, 100), 0, "SMPPI allocated in its loop");
}
