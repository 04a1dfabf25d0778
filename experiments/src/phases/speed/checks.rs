//! The open-loop checks of the study: each model's speed response to a v_des step against
//! the simulator's, and its prediction of a held-out drive over the deployment horizon.

use super::Model;
use crate::config::ExperimentConfig;
use crate::config::{ModelKind, ScriptedConfig};
use crate::drive::scripted::scripted_runs;
use crate::drive::seed_for;
use anyhow::Result;
use mppi::{Dynamics, PennDynamics, Situated, UncertaintyKind};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::{Action, Sim, SimConfig, World};

/// The open-loop speed response of the simulator and of a model to a step of v_des.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LagCheck {
    /// Who: `simulator` or a model's label.
    pub who: String,
    /// Speed [m/s] every 0.1 s after the step, from the steady start speed.
    pub speed: Vec<f64>,
}

/// The step of [`lag_check`]: steady at 6 m/s, then v_des = 11 m/s for 3 s, straight ahead.
pub const LAG_STEP: (f32, f32, usize) = (6.0, 11.0, 30);

/// Open-loop: the simulator and each model follow the same v_des step from the same steady
/// history (models: the mean over 64 rollouts, members drawn as in deployment).
pub fn lag_check(cfg: &ExperimentConfig, models: &[(ModelKind, &Model)]) -> Result<Vec<LagCheck>> {
    let (v0, v1, steps) = LAG_STEP;
    let vehicle = crate::drive::vehicle(cfg)?;
    let world = Arc::new(cfg.deploy.track.build()?);
    let mut sim = Sim::new(
        vehicle,
        world,
        SimConfig::default(),
        vehicle_sim::NoiseModel::none(),
        0,
        v0 as f64,
    );
    let hold = |sim: &mut Sim, v: f32| {
        sim.run(
            Action::SteerSpeed {
                steer: 0.0,
                speed: v as f64,
            },
            cfg.controller.table.dt as f64,
        )
        .observation
        .true_state
    };
    for _ in 0..30 {
        hold(&mut sim, v0);
    }
    let x0 = sim.state().x.velocity.x as f32;
    let mut out = vec![LagCheck {
        who: "simulator".into(),
        speed: std::iter::once(x0 as f64)
            .chain((0..steps).map(|_| hold(&mut sim, v1)[0]))
            .collect(),
    }];
    let k = 64;
    let past: Vec<f32> = (0..cfg.penn.history - 1)
        .flat_map(|_| [x0, 0.0, 0.0, 0.0, v0])
        .collect();
    for (kind, model) in models {
        let actions: Vec<f32> = (0..k).flat_map(|_| [0.0, v1]).collect();
        let mut states = vec![0.0; k * mppi::costs::state::DIM];
        let mut unc = vec![0.0; k];
        let mut speed = vec![x0 as f64];
        let mut roll = |d: &mut dyn Dynamics| {
            d.begin(k, 1);
            for t in 0..steps {
                d.step(t, &actions, &mut states, &mut unc);
                let mean = states
                    .chunks_exact(mppi::costs::state::DIM)
                    .map(|s| s[mppi::costs::state::VX] as f64)
                    .sum::<f64>()
                    / k as f64;
                speed.push(mean);
            }
        };
        match model {
            Model::Bicycle(b) => {
                let mut b = b.clone();
                b.set_context(&past, [x0, 0.0, 0.0], [0.0; 3]);
                roll(&mut b);
            }
            Model::Penn(p) => {
                let mut d = PennDynamics::new(p, k, UncertaintyKind::None, cfg.controller.smppi_members)?;
                d.set_context(&past, [x0, 0.0, 0.0], [0.0; 3]);
                roll(&mut d);
            }
        }
        out.push(LagCheck {
            who: kind.label().into(),
            speed,
        });
    }
    Ok(out)
}

/// How far each model's open-loop prediction lands from where the vehicle went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HorizonCheck {
    /// The model's label.
    pub who: String,
    /// Mean position error after [`HORIZON_STEPS`] steps over the start points [m].
    pub position_error: f64,
    /// Mean speed error (predicted − true) at the end [m/s].
    pub speed_bias: f64,
    /// Start points used.
    pub starts: usize,
}

/// Steps of the open-loop check: the deployment horizon T = 35 (3.5 s).
pub const HORIZON_STEPS: usize = 35;

/// Open-loop: from every 25th step of held-out scripted driving (up to 2 minutes, not in
/// model c's data),
/// each model rolls the executed actions forward [`HORIZON_STEPS`] steps from the observed
/// history (64 rollouts, members drawn as in deployment; their mean is the prediction).
pub fn horizon_check(
    cfg: &ExperimentConfig,
    world: Arc<World>,
    models: &[(ModelKind, &Model)],
) -> Result<Vec<HorizonCheck>> {
    let sc = ScriptedConfig {
        minutes: cfg.speed.scripted.minutes.min(2.0),
        ..cfg.speed.scripted.clone()
    };
    let runs = scripted_runs(cfg, &sc, world, seed_for(cfg.seed(), "held-out", 0, 0))?;
    let (h, layout) = (cfg.penn.history, cfg.penn.layout());
    let k = 64;
    let dim = mppi::costs::state::DIM;
    let mut out = Vec::new();
    for (kind, model) in models {
        let (mut pos, mut bias, mut n) = (0.0, 0.0, 0usize);
        for run in &runs {
            let s = &run.samples;
            let mut start = h;
            while start + HORIZON_STEPS < s.len() {
                let mut past = vec![0.0f32; layout.past()];
                for i in start + 1 - h..start {
                    layout.push_past(&mut past, &s[i].x, &s[i].u);
                }
                let (a, b) = (&s[start], &s[start + 1]);
                // Heading from the motion over the first step (the run records no yaw).
                let yaw = (b.p[1] - a.p[1]).atan2(b.p[0] - a.p[0]) - (a.x[1]).atan2(a.x[0].max(0.1));
                let mut states = vec![0.0; k * dim];
                let mut unc = vec![0.0; k];
                let mut roll = |d: &mut dyn Situated| {
                    d.set_context(&past, a.x, [a.p[0], a.p[1], yaw]);
                    d.begin(k, start as u64);
                    for t in 0..HORIZON_STEPS {
                        let acts: Vec<f32> = (0..k).flat_map(|_| s[start + t].u).collect();
                        d.step(t, &acts, &mut states, &mut unc);
                    }
                };
                match model {
                    Model::Bicycle(bk) => roll(&mut bk.clone()),
                    Model::Penn(p) => roll(&mut PennDynamics::new(
                        p,
                        k,
                        UncertaintyKind::None,
                        cfg.controller.smppi_members,
                    )?),
                }
                let mean = |i: usize| states.chunks_exact(dim).map(|x| x[i] as f64).sum::<f64>() / k as f64;
                let truth = &s[start + HORIZON_STEPS];
                pos += (mean(0) - truth.p[0] as f64).hypot(mean(1) - truth.p[1] as f64);
                let v_pred = states
                    .chunks_exact(dim)
                    .map(|x| (x[3] as f64).hypot(x[4] as f64))
                    .sum::<f64>()
                    / k as f64;
                bias += v_pred - truth.speed();
                n += 1;
                start += 25;
            }
        }
        out.push(HorizonCheck {
            who: kind.label().into(),
            position_error: pos / n.max(1) as f64,
            speed_bias: bias / n.max(1) as f64,
            starts: n,
        });
    }
    Ok(out)
}
