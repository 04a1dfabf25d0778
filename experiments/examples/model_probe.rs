//! Compares a saved model's open-loop prediction with the simulator: straight at v_des = v for
//! 12 s, then a steering step δ for 3 s.
//! `cargo run --release -p experiments --example model_probe -- MODEL.json`.

use penn::{InferenceEngine, Uncertainty};
use std::sync::Arc;
use vehicle_sim::{Action, NoiseModel, Sim, SimConfig, VehicleModel, VehicleParams};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let model = penn::Penn::load(std::path::Path::new(&args[1]))?;
    let engine = InferenceEngine::new(&model);
    let mut ws = engine.workspace(1);
    let vehicle = Arc::new(VehicleModel::new(VehicleParams::preset("defender110")?)?);
    let world = Arc::new(
        vehicle_sim::world::FieldConfig {
            size: 2000.0,
            ..Default::default()
        }
        .build(),
    );
    for (v, delta) in [(8.0, 2.0), (10.0, 4.0), (12.0, -3.0), (5.0, 8.0)] {
        let mut sim = Sim::new(
            vehicle.clone(),
            world.clone(),
            SimConfig::default(),
            NoiseModel::none(),
            1,
            0.0,
        );
        let mut hist: Vec<[f32; 5]> = Vec::new();
        let mut truth = Vec::new();
        for k in 0..150 {
            let u = if k < 120 { [0.0f32, v] } else { [delta, v] };
            let s = sim.state();
            let x = [
                s.x.velocity.x as f32,
                s.x.velocity.y as f32,
                s.x.angular_velocity.z as f32,
            ];
            hist.push([x[0], x[1], x[2], u[0], u[1]]);
            truth.push(x);
            for _ in 0..10 {
                sim.step(Action::SteerSpeed {
                    steer: u[0] as f64,
                    speed: u[1] as f64,
                });
            }
        }
        // Model rollout from step 120 with the true history before it.
        let mut h: Vec<[f32; 5]> = hist[117..121].to_vec();
        let mut x = truth[120];
        println!("v_des {v}, δ {delta}: step  true (vx vy r)  model (vx vy r)");
        for k in 120..150 {
            h[3] = [x[0], x[1], x[2], delta, v];
            let input: Vec<f32> = h.iter().flatten().copied().collect();
            let p = engine.predict(&input, None, Uncertainty::None, &mut ws);
            let b = engine.members();
            let mut d = [0.0f32; 3];
            for m in 0..b {
                for j in 0..3 {
                    d[j] += p.member_mean(0, m)[j] / b as f32;
                }
            }
            if (k - 120) % 5 == 0 {
                println!(
                    "  {k}  ({:6.2} {:5.2} {:5.2})  ({:6.2} {:5.2} {:5.2})",
                    truth[k][0], truth[k][1], truth[k][2], x[0], x[1], x[2]
                );
            }
            for j in 0..3 {
                x[j] += d[j] * 0.1;
            }
            h.rotate_left(1);
        }
    }
    Ok(())
}
