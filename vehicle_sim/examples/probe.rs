use std::sync::Arc;
use vehicle_sim::world::FieldConfig;
use vehicle_sim::*;
fn main() {
    let model = Arc::new(VehicleModel::new(VehicleParams::defender110()).unwrap());
    let world = Arc::new(
        FieldConfig {
            size: 5000.0,
            ..FieldConfig::default()
        }
        .build(),
    );
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let mut sim = Sim::new(
            model.clone(),
            world.clone(),
            SimConfig::default(),
            NoiseModel::none(),
            1,
            10.0,
        );
        let t0 = std::time::Instant::now();
        for i in 0..2000 {
            let steer = 2.0 * (i as f64 * 0.01).sin();
            sim.step(Action::SteerSpeed { steer, speed: 15.0 });
        }
        best = best.min(t0.elapsed().as_secs_f64());
    }
    println!(
        "real-time factor {:.0}x (best of 5, 20 s slalom at 15 m/s)",
        20.0 / best
    );
}
