//! A scripted driver on a track: pure pursuit on the centreline with a weaving lateral offset,
//! and a speed profile from the curvature ahead with a per-episode grip factor — above 1 it
//! enters the curves faster than the tyres can hold, so the vehicle slides. It produces the
//! kind of data a human racing driver would: high-speed laps, weaving, sliding, both directions.
//!
//! Every episode draws its own style from the seeded stream: top speed, grip factor, weave
//! amplitude and period, start point, and its noise; a fixed share of the episodes, spread
//! evenly, is driven clockwise.

use crate::config::{ExperimentConfig, ScriptedConfig};
use crate::drive::{Run, drive_policy, seed_for, trial_sim};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::sync::Arc;
use vehicle_sim::world::Centreline;
use vehicle_sim::{SimConfig, VehicleModel, VehicleParams, VehicleState, World};

/// Arc-length index into a centreline's samples.
fn index_at(line: &Centreline, s: f64) -> usize {
    let s = s.rem_euclid(line.length);
    line.s.partition_point(|&v| v <= s).saturating_sub(1)
}

/// Pure pursuit: the road-wheel angle [rad] that puts a bicycle of wheelbase `wheelbase` at
/// pose (x, y, ψ) on the circle through `target`, `look` metres ahead: atan(2L·sin α / look),
/// α the bearing of the target off the heading.
pub fn pursue(wheelbase: f64, pose: (f64, f64, f64), target: (f64, f64), look: f64) -> f64 {
    let alpha = (target.1 - pose.1).atan2(target.0 - pose.0) - pose.2;
    let alpha = alpha.sin().atan2(alpha.cos());
    (2.0 * wheelbase * alpha.sin() / look).atan()
}

/// Drives the scripted episodes on `world` (a track) and returns their runs.
///
/// # Errors
/// An invalid vehicle preset.
pub fn scripted_runs(
    cfg: &ExperimentConfig,
    sc: &ScriptedConfig,
    world: Arc<World>,
    seed: u64,
) -> anyhow::Result<Vec<Run>> {
    let params = VehicleParams::preset(&cfg.vehicle)?;
    let vehicle = Arc::new(VehicleModel::new(params.clone())?);
    let line = world.centreline.clone().expect("a track");
    let kappa = line.curvature();
    let (wheelbase, ratio) = (params.geometry.wheelbase, params.steering.ratio);
    let mu_g = world.terrain.mu(0.0, 0.0) * 9.81;
    let steer_limit = cfg.action_limits().steer as f64;
    let (v_lo, v_hi) = (
        cfg.controller.speed_range[0] as f64,
        cfg.controller.speed_range[1] as f64,
    );
    let dt = cfg.controller.table.dt as f64;
    let mut runs = Vec::new();
    let wanted = (sc.minutes * 60.0 / dt).round() as usize;
    let mut steps = 0;
    for e in 0.. {
        if steps >= wanted {
            break;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed_for(seed, "scripted", e as u64, 0));
        let top = rng.random_range(sc.top_speed[0]..=sc.top_speed[1]);
        let grip = rng.random_range(sc.grip_factor[0]..=sc.grip_factor[1]);
        let weave = rng.random_range(sc.weave[0]..=sc.weave[1]);
        let period = rng.random_range(3.0..8.0);
        // Clockwise for a `clockwise` share of the episodes, spread evenly over them.
        let cw = ((e + 1) as f64 * sc.clockwise).floor() > (e as f64 * sc.clockwise).floor();
        let dir = if cw { -1.0 } else { 1.0 };
        let s0 = rng.random_range(0.0..line.length);
        let (x0, y0, h0) = line.pose_at(s0);
        let yaw0 = if dir > 0.0 { h0 } else { h0 + std::f64::consts::PI };
        let sim_seed = seed_for(seed, "scripted-sim", e as u64, 0);
        let mut sim = trial_sim(cfg, &vehicle, world.clone(), SimConfig::default(), sim_seed);
        let ground = world.terrain.height(x0, y0);
        *sim.state_mut() = VehicleState::at_rest(&vehicle, x0, y0, ground, yaw0, 0.0);
        let noise = Normal::new(0.0, 1.0).expect("unit normal");
        let a = (-dt / 0.3f64).exp();
        let (mut ou_steer, mut ou_speed) = (0.0f64, 0.0f64);
        let run = drive_policy(cfg, &mut sim, sc.episode_seconds, None, |_, current, yaw| {
            let (px, py) = (current.p[0] as f64, current.p[1] as f64);
            let v = current.speed();
            let (s, _) = line.project(px, py);
            // Speed: the slowest of the curve limits ahead, each reachable by braking.
            let mut v_ref = top;
            let mut ahead = 0.0;
            while ahead < 60.0 {
                let k = kappa[index_at(&line, s + dir * ahead)].abs().max(1e-6);
                let v_curve = (grip * mu_g / k).sqrt();
                v_ref = v_ref.min((v_curve * v_curve + 2.0 * sc.braking * ahead).sqrt());
                ahead += 1.0;
            }
            // Steering: pure pursuit toward the offset centreline.
            let look = (0.8 * v).max(6.0);
            let offset = weave * (std::f64::consts::TAU * current.t / period).sin();
            let (tx, ty, th) = line.pose_at((s + dir * look).rem_euclid(line.length));
            let (tx, ty) = (tx - offset * th.sin(), ty + offset * th.cos());
            let road = pursue(wheelbase, (px, py, yaw as f64), (tx, ty), look);
            let w = (1.0 - a * a).sqrt();
            ou_steer = a * ou_steer + w * sc.steer_noise * noise.sample(&mut rng);
            ou_speed = a * ou_speed + w * sc.speed_noise * noise.sample(&mut rng);
            let steer = (road * ratio + ou_steer).clamp(-steer_limit, steer_limit);
            let speed = (v_ref + ou_speed).clamp(v_lo, v_hi);
            ([steer as f32, speed as f32], mppi::StepInfo::default())
        });
        steps += run.samples.len();
        runs.push(run);
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripted_driving_is_fast_varied_and_in_both_directions() {
        let cfg = ExperimentConfig::quick();
        let world = Arc::new(cfg.deploy.track.build().unwrap());
        let sc = ScriptedConfig {
            minutes: 3.0,
            ..cfg.speed.scripted.clone()
        };
        let runs = scripted_runs(&cfg, &sc, world.clone(), 4).unwrap();
        let steps: usize = runs.iter().map(|r| r.samples.len()).sum();
        assert!(steps >= 1800, "{steps} control steps for 3 minutes");
        let speeds: Vec<f64> = runs
            .iter()
            .flat_map(|r| r.samples.iter().map(|s| s.speed()))
            .collect();
        let above = |v: f64| speeds.iter().filter(|s| **s > v).count();
        assert!(
            above(10.0) > steps / 3,
            "{} of {steps} steps above 10 m/s",
            above(10.0)
        );
        assert!(
            above(12.5) > steps / 10,
            "{} of {steps} steps above 45 km/h",
            above(12.5)
        );
        let max_beta = runs
            .iter()
            .flat_map(|r| r.samples.iter().map(|s| s.sideslip().abs()))
            .fold(0.0, f64::max);
        assert!(max_beta > 0.1, "no sliding: max |β| {max_beta}");
        // Both directions: the distance driven along the centreline has both signs.
        let line = world.centreline.as_ref().unwrap();
        let dirs: Vec<f64> = runs
            .iter()
            .filter(|r| r.samples.len() > 50)
            .map(|r| {
                let a = line
                    .project(r.samples[10].p[0] as f64, r.samples[10].p[1] as f64)
                    .0;
                let b = line
                    .project(r.samples[40].p[0] as f64, r.samples[40].p[1] as f64)
                    .0;
                let mut d = b - a;
                if d.abs() > 0.5 * line.length {
                    d -= d.signum() * line.length;
                }
                d
            })
            .collect();
        assert!(
            dirs.iter().any(|d| *d > 0.0) && dirs.iter().any(|d| *d < 0.0),
            "{dirs:?}"
        );
    }
}
