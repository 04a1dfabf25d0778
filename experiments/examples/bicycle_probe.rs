//! SMPPI over an analytic kinematic bicycle driving the simulated Defender around the deployment
//! track: separates controller and cost problems from learned-model problems.
//! `cargo run --release -p experiments --example bicycle_probe -- [OVERRIDES.json]`.

use experiments::config::ExperimentConfig;
use experiments::driver::WorldMap;
use mppi::{
    Bounds, KinematicBicycle, Mppi, MppiConfig, SmoothConfig, SmoothSampler, TaskCost, TaskCostConfig,
    UncertaintyTerm,
};
use std::sync::Arc;
use vehicle_sim::{Action, Event, Sim, SimConfig, VehicleModel, VehicleParams};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let overrides = match args.get(1) {
        Some(p) => Some(serde_json::from_str(&std::fs::read_to_string(p)?)?),
        None => None,
    };
    let cfg = ExperimentConfig::resolve("quick", overrides.as_ref())?;
    let world = Arc::new(cfg.deploy.track.build());
    let t = &cfg.controller.table;
    let c = &cfg.controller;
    let r = c.smppi_rate_bounds();
    let sampler = SmoothSampler::new(SmoothConfig {
        horizon: t.smppi_horizon,
        std: t.smppi_variance.iter().map(|v| v.sqrt()).collect(),
        bounds: Bounds {
            lower: vec![-c.steer_limit, c.speed_range[0]],
            upper: vec![c.steer_limit, c.speed_range[1]],
        },
        rate_bounds: Bounds {
            lower: vec![-r[0], -r[1]],
            upper: vec![r[0], r[1]],
        },
        integration_step: c.smppi_integration_step,
        smoothing: t.smoothing.to_vec(),
        control_weight: vec![0.0, 0.0],
        control_cost_fraction: c.smppi_cross_term,
        initial: vec![0.0, 0.0],
    });
    let cost = TaskCost::new(
        TaskCostConfig::deployment(cfg.deploy.target_speed, UncertaintyTerm::None),
        WorldMap(world.clone()),
        t.smppi_horizon,
    );
    let bike = KinematicBicycle::new(2.79, 17.0, 1.5, t.dt, [0.0; 4]);
    let mut mppi = Mppi::new(
        MppiConfig {
            num_samples: cfg.deploy.samples,
            temperature: c.smppi_temperature,
            seed: 3,
        },
        bike,
        cost,
        sampler,
    );
    let vehicle = Arc::new(VehicleModel::new(VehicleParams::preset(&cfg.vehicle)?)?);
    let mut sim = Sim::new(
        vehicle,
        world.clone(),
        SimConfig::default(),
        cfg.explore.noise,
        5,
        0.0,
    );
    let line = world.centreline.as_ref().unwrap();
    let mut laps = 0;
    for step in 0..1200 {
        let s = sim.state();
        let (_, _, yaw) = s.x.orientation.to_euler();
        let v = s.x.velocity.x.hypot(s.x.velocity.y);
        mppi.dynamics.initial = [s.x.position.x as f32, s.x.position.y as f32, yaw as f32, v as f32];
        let (u, info) = mppi.command();
        let u = [u[0], u[1]];
        mppi.advance();
        if step % std::env::var("PROBE_EVERY").map_or(10, |v| v.parse().unwrap()) == 0 {
            let (a, d) = line.project(s.x.position.x, s.x.position.y);
            println!(
                "t {:5.1} v {v:5.2} u ({:6.2} {:5.2}) s {a:6.1} d {d:5.2} cost {:7.0} ess {:6.1}",
                s.time, u[0], u[1], info.min_cost, info.effective_samples
            );
        }
        let mut end = false;
        for _ in 0..10 {
            let res = sim.step(Action::SteerSpeed {
                steer: u[0] as f64,
                speed: u[1] as f64,
            });
            for e in &res.events {
                if let Event::LapCompleted { time, .. } = e {
                    laps += 1;
                    println!("lap at {time:.1} s");
                }
                if e.is_terminal() {
                    println!("{e:?}");
                    end = true;
                }
            }
        }
        if end || laps >= 1 {
            break;
        }
    }
    Ok(())
}
