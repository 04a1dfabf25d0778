//! Driving the simulated vehicle with an MPPI controller over the PENN: the loop shared by the
//! exploration episodes and the deployment trials.
//!
//! Every Δt = 0.1 s the controller sees the noisy observation x = (v_x, v_y, r), the last
//! H − 1 (x, u) pairs and the vehicle's pose (exact: the paper's GPS/IMU localization is not
//! modelled), and returns u = (steering-wheel angle, desired speed); the simulator holds u for
//! 0.1 s, with its PI speed loop at 100 Hz inside.

pub mod dataset;
pub mod identify;
pub mod scripted;

use crate::config::ExperimentConfig;
use mppi::{
    Bounds, CostMap, GaussianConfig, GaussianSampler, MemberChoice, Mppi, MppiConfig, PennDynamics, Sampler,
    Situated, SmoothConfig, SmoothSampler, TaskCost, TaskCostConfig, UncertaintyKind,
};
use penn::{Episode, Penn};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::sync::Arc;
use vehicle_sim::{
    Action, Event, Observation, Sim, SimConfig, VehicleModel, VehicleParams, VehicleState, World,
};

/// The world's map M for the controller's Track cost.
pub struct WorldMap(pub Arc<World>);

impl CostMap for WorldMap {
    fn value(&self, x: f32, y: f32) -> f32 {
        self.0.map.value_f32(x, y)
    }
}

/// SplitMix64 of a seed and a label: every random stream of an experiment cell.
pub fn seed_for(seed: u64, label: &str, a: u64, b: u64) -> u64 {
    let mut z = seed;
    for v in label.bytes().map(u64::from).chain([a, b]) {
        z ^= v
            .wrapping_add(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(z << 6)
            .wrapping_add(z >> 2);
        z = penn::seed::finalize(z);
    }
    z
}

/// One recorded step.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sample {
    /// Time [s].
    pub t: f64,
    /// Noisy observed (v_x, v_y, r).
    pub x: [f32; 3],
    /// True (v_x, v_y, r).
    pub truth: [f32; 3],
    /// Executed action (steering-wheel angle, desired speed).
    pub u: [f32; 2],
    /// Position (x, y) [m].
    pub p: [f32; 2],
    /// The controller's lowest sampled cost at this step.
    #[serde(default)]
    pub min_cost: f32,
    /// Its effective sample size 1/Σw² (1: one sample decides; K: uniform weights).
    #[serde(default)]
    pub ess: f32,
}

impl Sample {
    /// The sample of a sensor observation (no action yet).
    pub fn observed(o: &Observation) -> Sample {
        let f = |v: [f64; 3]| v.map(|c| c as f32);
        Sample {
            t: o.time,
            x: f(o.noisy),
            truth: f(o.true_state),
            p: [o.position[0] as f32, o.position[1] as f32],
            ..Sample::default()
        }
    }

    /// The noise-free sample of a state (a run's start, before the first observation).
    pub fn exact(s: &VehicleState) -> Sample {
        let v = s.x.velocity;
        let x = [v.x as f32, v.y as f32, s.x.angular_velocity.z as f32];
        Sample {
            t: s.time,
            x,
            truth: x,
            p: [s.x.position.x as f32, s.x.position.y as f32],
            ..Sample::default()
        }
    }

    /// True ground speed √(v_x² + v_y²) [m/s].
    pub fn speed(&self) -> f64 {
        (self.truth[0] as f64).hypot(self.truth[1] as f64)
    }

    /// True sideslip β ([`sideslip`] of the true velocity) [rad].
    pub fn sideslip(&self) -> f64 {
        sideslip(self.truth[0], self.truth[1])
    }
}

/// β = −atan(v_y/|v_x|), the paper's sideslip.
pub fn sideslip(vx: f32, vy: f32) -> f64 {
    -(vy as f64 / (vx.abs() as f64).max(1e-3)).atan()
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Ending {
    /// It ran its full time.
    TimeUp,
    /// The requested laps were completed.
    Laps,
    /// A terminal event (rollover, out of bounds, collision, stuck), written as its name
    /// (`Collision(Tree)` for a collision), as the files have always held it.
    Event(#[serde(with = "event_name")] Event),
    /// The watcher of [`drive_watched`] saw the goal reached (the off-road route's goal).
    Goal,
}

impl Ending {
    /// The terminal event, if one ended the run.
    pub fn event(&self) -> Option<&Event> {
        match self {
            Ending::Event(e) => Some(e),
            _ => None,
        }
    }

    /// The text the episode tables have always carried: `TimeUp`, `Laps`, `Goal`, or the
    /// event's name quoted (`Event("OutOfBounds")`, `Event("Collision(Bush)")`).
    pub fn label(&self) -> String {
        match self {
            Ending::Event(e) => format!("Event({:?})", format!("{e:?}")),
            other => other.name().to_string(),
        }
    }

    /// A short name: `TimeUp`, `Laps`, `Goal` or the event's variant (`Collision`).
    pub fn name(&self) -> &'static str {
        match self {
            Ending::TimeUp => "TimeUp",
            Ending::Laps => "Laps",
            Ending::Goal => "Goal",
            Ending::Event(e) => match e {
                Event::RolloverWarning => "RolloverWarning",
                Event::Rollover => "Rollover",
                Event::Collision(_) => "Collision",
                Event::OutOfBounds => "OutOfBounds",
                Event::WheelLift => "WheelLift",
                Event::Airborne => "Airborne",
                Event::BellyContact => "BellyContact",
                Event::Stuck => "Stuck",
                Event::LapCompleted { .. } => "LapCompleted",
            },
        }
    }
}

/// A terminal event as the files write it: its variant's name, with the obstacle for a
/// collision (`Rollover`, `Collision(Bush)`).
mod event_name {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};
    use vehicle_sim::Event;
    use vehicle_sim::obstacles::ObstacleKind;

    pub fn serialize<S: Serializer>(e: &Event, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format!("{e:?}"))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Event, D::Error> {
        let name = String::deserialize(d)?;
        Ok(match name.as_str() {
            "RolloverWarning" => Event::RolloverWarning,
            "Rollover" => Event::Rollover,
            "OutOfBounds" => Event::OutOfBounds,
            "WheelLift" => Event::WheelLift,
            "Airborne" => Event::Airborne,
            "BellyContact" => Event::BellyContact,
            "Stuck" => Event::Stuck,
            "Collision(Tree)" => Event::Collision(ObstacleKind::Tree),
            "Collision(Bush)" => Event::Collision(ObstacleKind::Bush),
            "Collision(Pillar)" => Event::Collision(ObstacleKind::Pillar),
            other => return Err(D::Error::custom(format!("unknown terminal event `{other}`"))),
        })
    }
}

/// A recorded run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Run {
    /// Every control step.
    pub samples: Vec<Sample>,
    /// The final observation (the state after the last action).
    pub last: Sample,
    /// Lap times [s] of completed laps.
    pub laps: Vec<f64>,
    /// Control steps driven when each lap was completed (the lap ended within the last of
    /// them); absent from files written before it was recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lap_steps: Vec<usize>,
    /// How it ended.
    pub ending: Ending,
}

impl Run {
    /// The run as a training episode: observed states and the actions applied after them.
    pub fn episode(&self) -> Episode {
        let mut e = Episode::default();
        for s in self.samples.iter().chain(std::iter::once(&self.last)) {
            e.states.extend_from_slice(&s.x);
        }
        for s in &self.samples {
            e.actions.extend_from_slice(&s.u);
        }
        e.actions.extend_from_slice(&[0.0, 0.0]);
        e
    }

    /// The run a one-lap drive of at most `steps` control steps would have recorded, from this
    /// longer drive from the same start, controller and seeds (the loop does not depend on its
    /// limits, so the shorter drive is this one's prefix): it ends after the first lap, after
    /// `steps` steps, or at this run's terminal event, whichever comes first. Samples, laps and
    /// ending are the shorter drive's; `last` has its observed state (its action and
    /// diagnostics are this run's for that step).
    pub fn first_lap(&self, steps: usize) -> Run {
        // Steps this run executed: the event's step was cut from the samples.
        let executed = self.samples.len() + usize::from(self.ending.event().is_some());
        let lap = self.lap_steps.first().copied().unwrap_or(usize::MAX);
        let stop = lap.min(steps).min(executed);
        let (n, ending) = if stop == executed && self.ending.event().is_some() {
            (self.samples.len(), self.ending.clone())
        } else if stop == lap {
            (stop, Ending::Laps)
        } else {
            (stop, Ending::TimeUp)
        };
        let kept = self.lap_steps.iter().take_while(|&&k| k <= stop).count();
        Run {
            samples: self.samples[..n].to_vec(),
            last: self.samples.get(n).copied().unwrap_or(self.last),
            laps: self.laps[..kept].to_vec(),
            lap_steps: self.lap_steps[..kept].to_vec(),
            ending,
        }
    }
}

/// Either controller over rollout dynamics `D` (the PENN unless a reference model is probed),
/// behind one interface for the loop.
pub enum Controller<D = PennDynamics> {
    /// MPPI (exploration).
    Mppi(Box<Mppi<D, TaskCost<WorldMap>, GaussianSampler>>),
    /// Smooth MPPI (deployment).
    Smooth(Box<Mppi<D, TaskCost<WorldMap>, SmoothSampler>>),
}

impl<D: Situated> Controller<D> {
    pub(crate) fn dynamics(&mut self) -> &mut D {
        match self {
            Controller::Mppi(c) => &mut c.dynamics,
            Controller::Smooth(c) => &mut c.dynamics,
        }
    }

    pub(crate) fn command(&mut self) -> ([f32; 2], mppi::StepInfo) {
        let (u, info) = match self {
            Controller::Mppi(c) => {
                let (u, info) = c.command();
                ([u[0], u[1]], info)
            }
            Controller::Smooth(c) => {
                let (u, info) = c.command();
                ([u[0], u[1]], info)
            }
        };
        match self {
            Controller::Mppi(c) => c.advance(),
            Controller::Smooth(c) => c.advance(),
        }
        (u, info)
    }

    /// Where the last control step's time went.
    pub fn times(&self) -> mppi::StepTimes {
        match self {
            Controller::Mppi(c) => c.times(),
            Controller::Smooth(c) => c.times(),
        }
    }

    /// One control step from the given situation (the bench's unit of work): sets the context,
    /// optimizes, returns the first action's steering.
    pub fn step_for_bench(&mut self, past: &[f32], current: [f32; 3], pose: [f32; 3]) -> f32 {
        self.dynamics().set_context(past, current, pose);
        self.command().0[0]
    }

    /// The current nominal action sequence (for inspection).
    pub fn nominal(&self) -> &[f32] {
        match self {
            Controller::Mppi(c) => c.sampler.nominal(),
            Controller::Smooth(c) => c.sampler.nominal(),
        }
    }
}

/// The configuration's vehicle.
///
/// # Errors
/// An unknown or invalid preset.
pub fn vehicle(cfg: &ExperimentConfig) -> Result<Arc<VehicleModel>, vehicle_sim::SimError> {
    Ok(Arc::new(VehicleModel::new(VehicleParams::preset(&cfg.vehicle)?)?))
}

/// The simulator of a trial: `vehicle` at rest in `world`, with the configuration's sensor
/// noise seeded by `seed`.
pub fn trial_sim(
    cfg: &ExperimentConfig,
    vehicle: &Arc<VehicleModel>,
    world: Arc<World>,
    config: SimConfig,
    seed: u64,
) -> Sim {
    Sim::new(vehicle.clone(), world, config, cfg.explore.noise, seed, 0.0)
}

/// The action bounds of the configuration's vehicle ([`crate::config::ActionLimits`]).
fn bounds(cfg: &ExperimentConfig) -> Bounds {
    let a = cfg.action_limits();
    Bounds {
        lower: vec![-a.steer, a.speed[0]],
        upper: vec![a.steer, a.speed[1]],
    }
}

/// The exploration controller: MPPI with Table I's Σ, horizon `horizon`, the task cost over
/// the field's M.
pub fn exploration_controller(
    cfg: &ExperimentConfig,
    model: &Penn,
    world: Arc<World>,
    horizon: usize,
    term: mppi::UncertaintyTerm,
    uncertainty: UncertaintyKind,
    seed: u64,
) -> Controller {
    let t = &cfg.controller.table;
    let k = cfg.explore.samples;
    let dynamics =
        PennDynamics::new(model, k, uncertainty, MemberChoice::PerStep).expect("validated PENN shape");
    let cost = TaskCost::new(
        TaskCostConfig {
            target_speed: cfg.explore.target_speed,
            ..TaskCostConfig::exploration(term)
        },
        WorldMap(world),
        horizon,
    );
    let sampler = GaussianSampler::new(GaussianConfig {
        horizon,
        std: t.mppi_variance.iter().map(|v| v.sqrt()).collect(),
        bounds: bounds(cfg),
        control_weight: vec![0.0, 0.0],
        control_cost_fraction: cfg.controller.mppi_cross_term,
        initial: vec![0.0, cfg.explore.target_speed],
    });
    Controller::Mppi(Box::new(Mppi::new(
        MppiConfig {
            num_samples: k,
            temperature: t.temperature,
            seed,
        },
        dynamics,
        cost,
        sampler,
    )))
}

/// The deployment controller: SMPPI with Table I's Σ and ω, T = 35, Track + Speed + Stable
/// over the track's M, no uncertainty term.
pub fn deployment_controller(
    cfg: &ExperimentConfig,
    model: &Penn,
    world: Arc<World>,
    seed: u64,
) -> Controller {
    let dynamics = PennDynamics::new(
        model,
        cfg.deploy.samples,
        UncertaintyKind::None,
        cfg.controller.smppi_members,
    )
    .expect("validated PENN shape");
    smooth_controller(cfg, dynamics, world, seed)
}

/// What a deployment controller is asked to do: the samples K and the task cost (Q2's race
/// track or Q3's off-road course).
#[derive(Clone, Debug, PartialEq)]
pub struct DeployTask {
    /// Sampled sequences K.
    pub samples: usize,
    /// The cost: Track + Speed + Stable and the uncertainty term.
    pub cost: TaskCostConfig,
}

impl DeployTask {
    /// Q2: the race track at `deploy.target_speed`, no uncertainty term.
    pub fn race(cfg: &ExperimentConfig) -> Self {
        DeployTask {
            samples: cfg.deploy.samples,
            cost: TaskCostConfig {
                speed_weight: cfg.deploy.speed_weight,
                ..TaskCostConfig::deployment(cfg.deploy.target_speed, mppi::UncertaintyTerm::None)
            },
        }
    }
}

/// The deployment controller of [`deployment_controller`] over any rollout dynamics (the PENN,
/// or a reference model when probing the controller itself).
pub fn smooth_controller<D: Situated>(
    cfg: &ExperimentConfig,
    dynamics: D,
    world: Arc<World>,
    seed: u64,
) -> Controller<D> {
    smooth_controller_for(cfg, &DeployTask::race(cfg), dynamics, world, seed)
}

/// SMPPI with Table I's Σ and ω, T = 35 and the controller settings of `cfg`, for `task` over
/// the world's M: the one builder of every deployment controller (Q2, Q3, the speed study and
/// the bench).
pub fn smooth_controller_for<D: Situated>(
    cfg: &ExperimentConfig,
    task: &DeployTask,
    dynamics: D,
    world: Arc<World>,
    seed: u64,
) -> Controller<D> {
    let t = &cfg.controller.table;
    let k = task.samples;
    let cost = TaskCost::new(task.cost.clone(), WorldMap(world), t.smppi_horizon);
    let r = cfg.action_limits().smppi_rate_bounds(&cfg.controller);
    let sampler = SmoothSampler::new(SmoothConfig {
        horizon: t.smppi_horizon,
        std: t.smppi_variance.iter().map(|v| v.sqrt()).collect(),
        bounds: bounds(cfg),
        rate_bounds: Bounds {
            lower: vec![-r[0], -r[1]],
            upper: vec![r[0], r[1]],
        },
        integration_step: cfg.controller.smppi_integration_step,
        smoothing: t.smoothing.to_vec(),
        control_weight: vec![0.0, 0.0],
        control_cost_fraction: cfg.controller.smppi_cross_term,
        initial: vec![0.0, 0.0],
    });
    Controller::Smooth(Box::new(Mppi::new(
        MppiConfig {
            num_samples: k,
            temperature: cfg.controller.smppi_temperature,
            seed,
        },
        dynamics,
        cost,
        sampler,
    )))
}

/// Runs `sim` under `controller` for up to `seconds`, or until `laps` laps or a terminal event.
/// `action_noise` (standard deviations) is added to the executed action (RN), from `noise_seed`.
pub fn drive<D: Situated>(
    cfg: &ExperimentConfig,
    sim: &mut Sim,
    controller: &mut Controller<D>,
    seconds: f64,
    laps: Option<usize>,
    action_noise: Option<[f32; 2]>,
    noise_seed: u64,
) -> Run {
    let b = bounds(cfg);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(noise_seed);
    let noise = action_noise.map(|s| {
        [
            Normal::new(0.0f32, s[0]).expect("positive"),
            Normal::new(0.0f32, s[1]).expect("positive"),
        ]
    });
    drive_policy(cfg, sim, seconds, laps, |past, current, yaw| {
        controller
            .dynamics()
            .set_context(past, current.x, [current.p[0], current.p[1], yaw]);
        let (mut u, info) = controller.command();
        if let Some(n) = &noise {
            for d in 0..2 {
                u[d] = (u[d] + n[d].sample(&mut noise_rng)).clamp(b.lower[d], b.upper[d]);
            }
        }
        (u, info)
    })
}

/// The loop of [`drive`] under any policy: every Δt, `policy(past, current, yaw)` sees the last
/// H − 1 (x, u) pairs (oldest first), the current observation and the heading, and returns the
/// action to hold for Δt with the controller's step diagnostics.
pub fn drive_policy(
    cfg: &ExperimentConfig,
    sim: &mut Sim,
    seconds: f64,
    laps: Option<usize>,
    policy: impl FnMut(&[f32], &Sample, f32) -> ([f32; 2], mppi::StepInfo),
) -> Run {
    drive_watched(cfg, sim, seconds, laps, policy, |_| false)
}

/// [`drive_policy`] with a watcher called after every simulator step (10 ms) with the
/// simulator: it records what it needs, and returning true ends the run with
/// [`Ending::Goal`] at the end of that control period.
pub fn drive_watched(
    cfg: &ExperimentConfig,
    sim: &mut Sim,
    seconds: f64,
    laps: Option<usize>,
    mut policy: impl FnMut(&[f32], &Sample, f32) -> ([f32; 2], mppi::StepInfo),
    mut watch: impl FnMut(&Sim) -> bool,
) -> Run {
    let dt = cfg.controller.table.dt as f64;
    // Control periods of the vehicle's speed loop in one Δt (config validation keeps Δt a whole
    // multiple of it).
    let periods = (dt / sim.model().params.speed_control.period).round() as usize;
    let layout = cfg.penn.layout();
    // At rest: H − 1 past pairs of zeros (none for H = 1).
    let mut past: Vec<f32> = vec![0.0; layout.past()];
    let mut current = Sample::exact(sim.state());
    let mut samples = Vec::new();
    let mut lap_times = Vec::new();
    let mut lap_steps = Vec::new();
    let steps = (seconds / dt).round() as usize;
    let mut ending = Ending::TimeUp;
    for _ in 0..steps {
        let (_, _, yaw) = sim.state().x.orientation.to_euler();
        let (u, info) = policy(&past, &current, yaw as f32);
        (current.min_cost, current.ess) = (info.min_cost, info.effective_samples);
        current.u = u;
        samples.push(current);
        let mut terminal = None;
        let mut last_obs = None;
        let mut goal = false;
        for _ in 0..periods {
            let r = sim.step(Action::SteerSpeed {
                steer: u[0] as f64,
                speed: u[1] as f64,
            });
            goal |= watch(sim);
            for e in &r.events {
                if let Event::LapCompleted { time, .. } = e {
                    lap_times.push(*time);
                    lap_steps.push(samples.len());
                }
                if e.is_terminal() && terminal.is_none() {
                    terminal = Some(e.clone());
                }
            }
            last_obs = Some(r.observation);
            if terminal.is_some() {
                break;
            }
        }
        let o = last_obs.expect("at least one period");
        let next = Sample::observed(&o);
        // Slide the history: the pair just executed becomes the newest past pair.
        layout.push_past(&mut past, &current.x, &u);
        current = next;
        if let Some(e) = terminal {
            ending = Ending::Event(e);
            // The event cut the period short: the last action was not held for Δt, so its
            // transition would not be a (x_t, u_t) → x_{t+1} sample. End at the state before it.
            if let Some(cut) = samples.pop() {
                current = Sample { u: [0.0; 2], ..cut };
            }
            break;
        }
        if laps.is_some_and(|n| lap_times.len() >= n) {
            ending = Ending::Laps;
            break;
        }
        if goal {
            ending = Ending::Goal;
            break;
        }
    }
    Run {
        samples,
        last: current,
        laps: lap_times,
        lap_steps,
        ending,
    }
}
