//! Q4's set-up check, the oracle: before any PENN is judged on the scaled track, the deployment
//! controller drives it over a [`DynamicBicycle`] fitted to the domain's robot (the speed study's
//! identification, around the robot's target speed), for the same laps and from the same seed
//! as the last model's run. If the controller cannot lap the track over a good model of the
//! robot, a model that fails to lap says nothing about the framework: the lap claim is then
//! "not testable" with the oracle's numbers.
//!
//! Files (in the domain's folder): `bicycle.json` (the identification), `oracle.json` (the run)
//! and `gates.json` ([`OracleGate`]).

use crate::analysis::claims::GateCheck;
use crate::config::ExperimentConfig;
use crate::drive::Run;
use crate::drive::identify::{bicycle, fitted};
use crate::phases::deploy;
use crate::phases::speed::drive_track;
use crate::store::{Store, read_json, write_json};
use anyhow::Result;
use mppi::strategy::Exploration;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// `gates.json` of a domain: the oracle's laps and the gate's verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OracleGate {
    /// Laps completed.
    pub laps: usize,
    /// Laps requested (`wheeled.showcase_laps`).
    pub requested: usize,
    /// Mean speed over the run [m/s].
    pub mean_speed: f64,
    /// Largest |β| of the run [rad].
    pub max_abs_sideslip: f64,
    /// How the run ended.
    pub ending: String,
    /// The verdict.
    pub check: GateCheck,
}

impl OracleGate {
    /// The gate of an oracle run under `cfg` (a domain's configuration).
    pub fn judge(cfg: &ExperimentConfig, run: &Run) -> OracleGate {
        let w = &cfg.wheeled;
        let requested = cfg.deploy.last_model_laps;
        let n = run.samples.len().max(1) as f64;
        let mean_speed = run.samples.iter().map(|s| s.speed()).sum::<f64>() / n;
        let max_abs_sideslip = run.samples.iter().map(|s| s.sideslip().abs()).fold(0.0, f64::max);
        let laps = run.laps.len();
        let need_laps = (w.oracle_completion * requested as f64 - 1e-9).ceil() as usize;
        let need_speed = w.oracle_speed_share * w.target_speed as f64;
        OracleGate {
            laps,
            requested,
            mean_speed,
            max_abs_sideslip,
            ending: run.ending.label(),
            check: GateCheck {
                gate: "oracle".into(),
                what: "the deployment controller over the dynamic bicycle fitted to the robot laps the scaled track".into(),
                measured: format!(
                    "{laps}/{requested} laps at a mean {mean_speed:.2} m/s, max abs(β) {max_abs_sideslip:.2} rad, ending {}",
                    run.ending.label()
                ),
                bound: format!(
                    "≥ {need_laps} of {requested} laps at a mean speed ≥ {need_speed:.2} m/s ({:.0} % of the target {:.2} m/s)",
                    100.0 * w.oracle_speed_share,
                    w.target_speed
                ),
                passed: Some(laps >= need_laps && mean_speed >= need_speed),
            },
        }
    }
}

/// Where the domain's oracle files live.
fn path(store: &Store, name: &str) -> PathBuf {
    store.root.join(name)
}

/// The domain's gate, if it has run.
///
/// # Errors
/// An unreadable `gates.json`.
pub fn read_gate(store: &Store) -> Result<Option<OracleGate>> {
    read_json(&path(store, "gates.json"))
}

/// The oracle's run, if it has run.
///
/// # Errors
/// An unreadable `oracle.json`.
pub fn read_run(store: &Store) -> Result<Option<Run>> {
    read_json(&path(store, "oracle.json"))
}

/// Identifies the robot (cached in `bicycle.json`), drives the oracle's laps and writes
/// `oracle.json` and `gates.json`; with `resume`, a finished gate is read back.
///
/// # Errors
/// An invalid preset or track, failed writes.
pub fn run(cfg: &ExperimentConfig, store: &Store, resume: bool) -> Result<OracleGate> {
    if resume && let (Some(g), Some(_)) = (read_gate(store)?, read_run(store)?) {
        return Ok(g);
    }
    let id = fitted(cfg, cfg.deploy.track.mu, &path(store, "bicycle.json"))?;
    let world = Arc::new(cfg.deploy.track.build()?);
    let laps = cfg.deploy.last_model_laps;
    let length = world.centreline.as_ref().expect("a track").length;
    let seconds = cfg.deploy.time_limit_factor * laps as f64 * length / cfg.deploy.target_speed as f64;
    // The last model's seed: the same sensor noise and sampling streams.
    let seed = deploy::last_model_seed(cfg, cfg.seed(), Exploration::Ours);
    let run = drive_track(cfg, bicycle(&id), world, seed, seconds, Some(laps))?;
    let gate = OracleGate::judge(cfg, &run);
    write_json(&path(store, "oracle.json"), &run)?;
    write_json(&path(store, "gates.json"), &gate)?;
    Ok(gate)
}
