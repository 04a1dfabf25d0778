//! Q3's gate runs: before any claim is read, checks that the set-up can show the effects the
//! claims are about (REPORT "Q3 set-up checks", `safe/gates.json`).
//!
//! * **(a) The bumps matter.** A scripted driver (pure pursuit on the centreline, the trials'
//!   target speed held by the vehicle's own speed loop) passes each scenario alone — the other
//!   scenarios' relief removed — from 15 m before its stretch at that speed, and passes the same
//!   stretch once more with no relief at all. Per scenario: the peak roll and pitch rates over
//!   the stretch, whether it rolled over, and the peak without the relief. The gate holds when
//!   every scenario with a bump or ridge reaches `gates.peak_rate` and `gates.over_flat` times
//!   its flat peak (see [`GateConfig`]).
//! * **(b) The trial's model can drive the course.** UN with the trial's terrain-aware PENN on
//!   the route with every bump, ridge and rough patch removed: at least `gates.completion` of
//!   `gates.trials` trials reach the goal, and those that do at a mean speed of at least
//!   `gates.mean_speed` from the first scenario's stretch on (the lead-in before it is spent
//!   accelerating from rest; the mean of every trial with the standing start is reported
//!   beside it).
//! * **(c) The controller can drive the course.** The same with the dynamic bicycle fitted to
//!   the vehicle ([`crate::drive::identify`]) as the rollout model, as in the speed study.
//!
//! A failed gate marks every Q3 claim "not testable" with the gate's numbers.

use super::SafeTrial;
use crate::config::{ExperimentConfig, GateConfig};
use crate::drive::scripted::pursue;
use crate::drive::{drive_watched, seed_for, trial_sim, vehicle};
use anyhow::Result;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use vehicle_sim::world::Feature;
use vehicle_sim::{Event, SimConfig, VehicleState};

/// The scripted pass over one scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioPass {
    /// The scenario's name.
    pub name: String,
    /// Whether it has a bump or ridge (the scenarios the gate judges).
    pub has_bump: bool,
    /// Peak |roll rate| over the stretch [rad/s].
    pub peak_roll_rate: f64,
    /// Peak |pitch rate| over the stretch [rad/s].
    pub peak_pitch_rate: f64,
    /// Peak |vertical acceleration| over the stretch [m/s²].
    pub peak_vertical_acceleration: f64,
    /// Mean true speed over the stretch [m/s].
    pub mean_speed: f64,
    /// It rolled over.
    pub rolled_over: bool,
    /// How the pass ended (`goal`: past the stretch).
    pub ending: String,
    /// The larger peak rate of the same pass with the scenario's relief removed [rad/s].
    pub flat_peak_rate: f64,
}

impl ScenarioPass {
    /// The larger of the two peak rates [rad/s].
    pub fn peak_rate(&self) -> f64 {
        self.peak_roll_rate.max(self.peak_pitch_rate)
    }

    /// Whether it shook the vehicle as gate (a) demands.
    pub fn shaken(&self, g: &GateConfig) -> bool {
        self.peak_rate() >= g.peak_rate && self.peak_rate() >= g.over_flat * self.flat_peak_rate
    }
}

/// Gate (a): one pass per scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScriptedGate {
    /// The speed held [m/s].
    pub speed: f64,
    /// Per scenario, in course order.
    pub scenarios: Vec<ScenarioPass>,
}

/// What one scripted pass over a stretch measured.
struct Pass {
    roll: f64,
    pitch: f64,
    vertical: f64,
    speed: f64,
    rolled_over: bool,
    ending: String,
}

/// A scripted pass over stretch `i` of `course` (built from `alone`): pure pursuit on the
/// centreline, the target speed from 15 m before the stretch.
fn pass(cfg: &ExperimentConfig, alone: &vehicle_sim::world::OffroadConfig, i: usize) -> Result<Pass> {
    let course = &cfg.safe.course;
    let model = vehicle(cfg)?;
    let p = &model.params;
    let (wheelbase, ratio) = (p.geometry.wheelbase, p.steering.ratio);
    let steer_limit = cfg.action_limits().steer as f64;
    let v = cfg.safe.target_speed as f64;
    let s = course.scale;
    let world = Arc::new(alone.build());
    let route = world.centreline.clone().expect("the course has a route");
    let (x0, _) = course.stretch_start(i);
    let (start_s, _) = route.project(x0, course.centre_y(x0));
    let (sx, sy, sh) = route.pose_at(start_s - 15.0 * s);
    let x1 = x0 + course.stretch * s;
    let mut sim = trial_sim(
        cfg,
        &model,
        world.clone(),
        SimConfig::offroad(),
        seed_for(cfg.seed(), "safe-gate-a", i as u64, 0),
    );
    *sim.state_mut() = VehicleState::at_rest(&model, sx, sy, world.terrain.height(sx, sy), sh, v);
    let (mut roll, mut pitch, mut vert, mut speed, mut n) = (0.0f64, 0.0f64, 0.0f64, 0.0, 0usize);
    let mut last_vz: Option<f64> = None;
    let seconds = 2.0 * (15.0 * s + course.stretch * s + 5.0 * s) / v;
    let run = drive_watched(
        cfg,
        &mut sim,
        seconds,
        None,
        |_, current, yaw| {
            let (px, py) = (current.p[0] as f64, current.p[1] as f64);
            let look = (0.8 * current.speed()).max(6.0 * s);
            let (at, _) = route.project(px, py);
            let target = route.pose_at(at + look);
            let road = pursue(wheelbase, (px, py, yaw as f64), (target.0, target.1), look);
            let steer = (road * ratio).clamp(-steer_limit, steer_limit);
            ([steer as f32, v as f32], mppi::StepInfo::default())
        },
        |sim| {
            let st = &sim.state().x;
            let vz = st.orientation.to_matrix().mul_vec(st.velocity).z;
            if (x0..=x1).contains(&st.position.x) {
                roll = roll.max(st.angular_velocity.x.abs());
                pitch = pitch.max(st.angular_velocity.y.abs());
                if let Some(v0) = last_vz {
                    vert = vert.max(((vz - v0) / 0.01).abs());
                }
                speed += st.velocity.x.hypot(st.velocity.y);
                n += 1;
            }
            last_vz = Some(vz);
            st.position.x > x1 + 2.0 * s
        },
    );
    Ok(Pass {
        roll,
        pitch,
        vertical: vert,
        speed: speed / n.max(1) as f64,
        rolled_over: matches!(run.ending.event(), Some(Event::Rollover)),
        ending: run.ending.label(),
    })
}

/// Drives gate (a): per scenario a pass with only its relief, and the same pass with none.
///
/// # Errors
/// An invalid vehicle preset.
pub fn scripted_gate(cfg: &ExperimentConfig) -> Result<ScriptedGate> {
    let course = &cfg.safe.course;
    let flat = course.flattened();
    let mut out = Vec::new();
    for (i, scenario) in course.scenarios.iter().enumerate() {
        let mut alone = flat.clone();
        alone.scenarios[i] = scenario.clone();
        let with = pass(cfg, &alone, i)?;
        let without = pass(cfg, &flat, i)?;
        out.push(ScenarioPass {
            name: scenario.name.clone(),
            has_bump: scenario
                .features
                .iter()
                .any(|f| matches!(f, Feature::Bump { .. } | Feature::Ridge { .. })),
            peak_roll_rate: with.roll,
            peak_pitch_rate: with.pitch,
            peak_vertical_acceleration: with.vertical,
            mean_speed: with.speed,
            rolled_over: with.rolled_over,
            ending: with.ending,
            flat_peak_rate: without.roll.max(without.pitch),
        });
    }
    Ok(ScriptedGate {
        speed: cfg.safe.target_speed as f64,
        scenarios: out,
    })
}

/// Gates (b) and (c): the flat-course runs of one rollout model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlatRuns {
    /// `PENN` or `bicycle`.
    pub model: String,
    /// Trials that reached the goal.
    pub completed: usize,
    /// Trials run.
    pub trials: usize,
    /// Mean true speed over every trial, standing start included [m/s].
    pub mean_speed: f64,
    /// The gate's measure: the mean true speed of the trials that reached the goal, from the
    /// first scenario's stretch on (the lead-in before it is spent accelerating from rest)
    /// [m/s]; 0 when none did.
    pub mean_speed_stretches: f64,
    /// How each trial ended.
    pub endings: Vec<String>,
}

impl FlatRuns {
    /// Summary of the flat-course trials of `model`; `from_s` is the arc length where the first
    /// stretch starts.
    pub fn of(model: &str, trials: &[SafeTrial], from_s: f64) -> FlatRuns {
        let n = trials.len().max(1) as f64;
        let stretches = |t: &SafeTrial| {
            let v: Vec<f64> = t
                .path
                .iter()
                .filter(|p| p.s as f64 >= from_s)
                .map(|p| p.speed as f64)
                .collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64
        };
        FlatRuns {
            model: model.into(),
            completed: trials.iter().filter(|t| t.completed).count(),
            trials: trials.len(),
            mean_speed: trials.iter().map(|t| t.mean_speed).sum::<f64>() / n,
            mean_speed_stretches: {
                let done: Vec<f64> = trials.iter().filter(|t| t.completed).map(stretches).collect();
                done.iter().sum::<f64>() / done.len().max(1) as f64
            },
            endings: trials.iter().map(|t| t.ending.label()).collect(),
        }
    }
}

pub use crate::analysis::claims::GateCheck;

/// `safe/gates.json`: the three gates' runs and verdicts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gates {
    /// (a).
    pub scripted: Option<ScriptedGate>,
    /// (b).
    pub penn: Option<FlatRuns>,
    /// (c).
    pub bicycle: Option<FlatRuns>,
    /// The verdicts, (a) to (c).
    pub checks: Vec<GateCheck>,
}

impl Gates {
    /// The verdicts of the runs found against `g`'s bounds (`trials`: the planned count of (b)
    /// and (c)).
    pub fn judge(
        g: &GateConfig,
        scripted: Option<ScriptedGate>,
        penn: Option<FlatRuns>,
        bicycle: Option<FlatRuns>,
    ) -> Gates {
        let mut checks = Vec::new();
        checks.push(match &scripted {
            Some(a) => {
                let judged: Vec<&ScenarioPass> = a.scenarios.iter().filter(|p| p.has_bump).collect();
                GateCheck {
                    gate: "a".into(),
                    what: format!(
                        "a scripted pass at {:.1} km/h shakes the vehicle at every bump",
                        a.speed * 3.6
                    ),
                    measured: a
                        .scenarios
                        .iter()
                        .map(|p| {
                            format!(
                                "{}: {:.2} rad/s (flat {:.2}){}",
                                p.name,
                                p.peak_rate(),
                                p.flat_peak_rate,
                                if p.rolled_over { ", rolled over" } else { "" }
                            )
                        })
                        .collect::<Vec<_>>()
                        .join("; "),
                    bound: format!(
                        "peak roll or pitch rate ≥ {} rad/s and ≥ {}× the same stretch without its relief, at each scenario with a bump or ridge",
                        g.peak_rate, g.over_flat
                    ),
                    passed: Some(!judged.is_empty() && judged.iter().all(|p| p.shaken(g))),
                }
            }
            None => GateCheck {
                gate: "a".into(),
                what: "a scripted pass shakes the vehicle at every bump".into(),
                measured: "not run".into(),
                bound: format!("≥ {} rad/s", g.peak_rate),
                passed: None,
            },
        });
        for (gate, what, runs) in [
            ("b", "UN with the trial's PENN drives the flattened course", &penn),
            (
                "c",
                "UN with the fitted dynamic bicycle drives the flattened course",
                &bicycle,
            ),
        ] {
            let bound = format!(
                "≥ {:.0} % of {} trials reach the goal, at a mean speed over the scenarios' stretches ≥ {} m/s",
                100.0 * g.completion,
                g.trials,
                g.mean_speed
            );
            checks.push(match runs {
                Some(r) if r.trials == g.trials => GateCheck {
                    gate: gate.into(),
                    what: what.into(),
                    measured: format!(
                        "{}/{} reached the goal ({}), at a mean speed of {:.2} m/s over the stretches (every trial, standing start included: {:.2} m/s)",
                        r.completed,
                        r.trials,
                        r.endings.join(", "),
                        r.mean_speed_stretches,
                        r.mean_speed
                    ),
                    bound,
                    passed: Some(
                        r.completed as f64 >= g.completion * r.trials as f64 - 1e-9
                            && r.mean_speed_stretches >= g.mean_speed,
                    ),
                },
                other => GateCheck {
                    gate: gate.into(),
                    what: what.into(),
                    measured: match other {
                        Some(r) => format!("{} of {} trials run", r.trials, g.trials),
                        None => "not run".into(),
                    },
                    bound,
                    passed: None,
                },
            });
        }
        Gates {
            scripted,
            penn,
            bicycle,
            checks,
        }
    }

    /// The first gate that failed, if any.
    pub fn failed(&self) -> Option<&GateCheck> {
        self.checks.iter().find(|c| c.passed == Some(false))
    }

    /// Whether every gate ran and held.
    pub fn all_passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed == Some(true))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pass(name: &str, rate: f64, has_bump: bool) -> ScenarioPass {
        ScenarioPass {
            name: name.into(),
            has_bump,
            peak_roll_rate: 0.1,
            peak_pitch_rate: rate,
            peak_vertical_acceleration: 1.0,
            mean_speed: 8.0,
            rolled_over: false,
            ending: "goal".into(),
            flat_peak_rate: 0.3,
        }
    }

    fn runs(completed: usize, trials: usize, speed: f64) -> FlatRuns {
        FlatRuns {
            model: "PENN".into(),
            completed,
            trials,
            mean_speed: speed - 0.5,
            mean_speed_stretches: speed,
            endings: vec![],
        }
    }

    fn trial(completed: bool, speed: f32) -> SafeTrial {
        use crate::drive::Ending;
        use crate::phases::safe::PathPoint;
        SafeTrial {
            method: mppi::strategy::Deployment::Un,
            trial: 0,
            completed,
            ending: if completed { Ending::Goal } else { Ending::TimeUp },
            time: 20.0,
            mean_speed: speed as f64 - 1.0,
            distance: 100.0,
            progress: 1.0,
            motions: Default::default(),
            crossings: vec![],
            // Slow on the lead-in (s < 12), at `speed` after it.
            path: (0..40)
                .map(|k| PathPoint {
                    s: k as f32,
                    speed: if k < 12 { 1.0 } else { speed },
                    ..PathPoint::default()
                })
                .collect(),
        }
    }

    #[test]
    fn the_flat_runs_speed_is_that_of_the_trials_that_reached_the_goal_after_the_lead_in() {
        let r = FlatRuns::of(
            "PENN",
            &[trial(true, 8.0), trial(true, 7.0), trial(false, 2.0)],
            12.0,
        );
        assert_eq!((r.completed, r.trials), (2, 3));
        assert!(
            (r.mean_speed_stretches - 7.5).abs() < 1e-12,
            "{}",
            r.mean_speed_stretches
        );
        assert!((r.mean_speed - 4.667).abs() < 1e-3);
        assert_eq!(
            FlatRuns::of("PENN", &[trial(false, 9.0)], 12.0).mean_speed_stretches,
            0.0
        );
    }

    #[test]
    fn gates_hold_only_at_their_bounds() {
        let g = GateConfig::paper();
        let a = |rate: f64| ScriptedGate {
            speed: 8.33,
            scenarios: vec![pass("#1", rate, true), pass("#4", 0.0, false)],
        };
        // Everything at its bound: every gate holds (the rough patch is not judged).
        let ok = Gates::judge(&g, Some(a(0.8)), Some(runs(4, 5, 7.0)), Some(runs(5, 5, 8.0)));
        assert!(ok.all_passed(), "{:?}", ok.checks);
        // Just below each bound, that gate fails: the absolute peak, twice the flat ground's.
        let mut shy = a(0.8);
        shy.scenarios[0].flat_peak_rate = 0.41;
        assert_eq!(
            Gates::judge(&g, Some(shy), Some(runs(4, 5, 7.0)), Some(runs(5, 5, 8.0)))
                .failed()
                .map(|c| c.gate.as_str()),
            Some("a")
        );
        assert_eq!(
            Gates::judge(&g, Some(a(0.79)), Some(runs(4, 5, 7.0)), Some(runs(5, 5, 8.0)))
                .failed()
                .map(|c| c.gate.as_str()),
            Some("a")
        );
        let b = Gates::judge(&g, Some(a(1.0)), Some(runs(3, 5, 9.0)), Some(runs(5, 5, 8.0)));
        assert_eq!(b.failed().map(|c| c.gate.as_str()), Some("b"));
        let c = Gates::judge(&g, Some(a(1.0)), Some(runs(5, 5, 9.0)), Some(runs(5, 5, 6.9)));
        assert_eq!(c.failed().map(|c| c.gate.as_str()), Some("c"));
        // Missing or partial runs decide nothing.
        let partial = Gates::judge(&g, None, Some(runs(2, 2, 9.0)), None);
        assert!(partial.failed().is_none() && !partial.all_passed());
    }
}
