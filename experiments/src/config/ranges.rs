//! The plausible range of every numeric configuration value, in one table: physical values
//! (friction, speeds, lengths, times) get physical ranges, counts get ranges this project's
//! 2-core, 24 GiB machine can finish (the work and memory estimates then bound their
//! products). [`check`] walks the resolved configuration and refuses the first value outside
//! its range, naming the key as the user writes it (`explore.noise.fraction`,
//! `controller.table.mppi_variance[1]`, `safe.course.scenarios[2].features[0].bump.height`).
//!
//! `experiments ranges` prints the table; a test holds every numeric field of every preset
//! and of every enum variant to having a row.

use super::ConfigError;
use serde_json::Value;

/// One documented range: `path` with `*` for an element of a list of objects and `[]` for
/// every element of a list of numbers.
#[derive(Clone, Copy, Debug)]
pub struct Range {
    /// The key.
    pub path: &'static str,
    /// Lower bound.
    pub lo: f64,
    /// Whether the lower bound itself is excluded (`(0, …]`: positive).
    pub lo_open: bool,
    /// Upper bound (inclusive).
    pub hi: f64,
    /// Unit and why these bounds.
    pub why: &'static str,
}

impl Range {
    /// Whether `x` lies in the range (false for NaN).
    pub fn holds(&self, x: f64) -> bool {
        let above = if self.lo_open { x > self.lo } else { x >= self.lo };
        above && x <= self.hi
    }

    /// The range as an interval, `[0, 1]` or `(0, 50]`.
    pub fn interval(&self) -> String {
        let open = if self.lo_open { '(' } else { '[' };
        format!("{open}{}, {}]", self.lo, self.hi)
    }
}

const fn r(path: &'static str, lo: f64, hi: f64, why: &'static str) -> Range {
    Range {
        path,
        lo,
        lo_open: false,
        hi,
        why,
    }
}

/// `(0, hi]`.
const fn pos(path: &'static str, hi: f64, why: &'static str) -> Range {
    Range {
        path,
        lo: 0.0,
        lo_open: true,
        hi,
        why,
    }
}

/// Largest integer a JSON reader keeps exactly (2⁵³).
const SEED_MAX: f64 = 9_007_199_254_740_992.0;

// Shared reasons.
const MU: &str = "tyre–ground friction coefficient: ice 0.05 to racing slicks 2";
const SPEED: &str = "m/s: the Defender's top speed is about 45 m/s";
const SEED: &str = "any integer a JSON reader keeps exactly (up to 2⁵³)";
const SHARE: &str = "a share";
const CELL: &str = "m per cell of the cost map M: 1 cm to 10 m";
const MARGIN: &str = "m inside the boundary where M = 1: up to 100 m";
const RAMP: &str = "m over which M rises from 0 to 1: up to 1 km";
const SCALE: &str = "scale of every length: 1:100 to 10:1";
const EPOCHS: &str = "training epochs: up to 10 000";
const TRIALS: &str = "trials or laps per cell: up to 1000";
const SAMPLES: &str = "sampled sequences K: up to 100 000 (the paper uses 5000)";
const ITERATIONS: &str =
    "exploration iterations: up to 10 000 (the paper's 300; the work estimate bounds the run)";
const MINUTES: &str = "minutes of driving: up to 100 hours";
const EPISODE: &str = "s of one driven episode: up to an hour";
const LENGTH: &str = "m along or across the course: up to 1 km";
const HEIGHT: &str = "m of relief: up to 10 m";
const WEIGHT: &str = "a cost weight: up to 10⁹ (the paper's largest is 10 000)";
const TIME_FACTOR: &str = "multiple of the nominal time a trial may take: 1 to 100";

/// Every numeric configuration value's range.
pub const RANGES: &[Range] = &[
    r("seeds[]", 0.0, SEED_MAX, SEED),
    // The PENN.
    r(
        "penn.members",
        1.0,
        64.0,
        "ensemble members B: 1 to 64 (the paper's 5)",
    ),
    r(
        "penn.hidden[]",
        1.0,
        4096.0,
        "units of a hidden layer: 1 to 4096 (the paper's 40–120)",
    ),
    r(
        "penn.state_dim",
        3.0,
        3.0,
        "the vehicle's state (v_x, v_y, r) has 3 components",
    ),
    r(
        "penn.action_dim",
        2.0,
        2.0,
        "the vehicle's action (δ, v_des) has 2 components",
    ),
    r(
        "penn.history",
        1.0,
        50.0,
        "state-action pairs H the model reads: 1 to 50 (the paper's 4)",
    ),
    pos("penn.dt", 1.0, "s per model step: up to 1 s (the paper's 0.1)"),
    r(
        "penn.init_max_logvar",
        -20.0,
        20.0,
        "standardized log-variance: e^±20 spans every plausible variance",
    ),
    r(
        "penn.init_min_logvar",
        -20.0,
        20.0,
        "standardized log-variance: e^±20 spans every plausible variance",
    ),
    pos(
        "penn.fallback_scales.state[]",
        1000.0,
        "SI units of (v_x, v_y, r): up to 1000",
    ),
    pos(
        "penn.fallback_scales.action[]",
        1000.0,
        "SI units of (δ, v_des): up to 1000",
    ),
    pos(
        "penn.fallback_scales.state_rate[]",
        1000.0,
        "SI units of Δ(v_x, v_y, r): up to 1000",
    ),
    pos(
        "penn.state_scale[]",
        1000.0,
        "SI units of the residual space: up to 1000 (the paper's 10, 5, 1)",
    ),
    // Training.
    r("train.epochs", 1.0, 10_000.0, EPOCHS),
    r(
        "train.batch_size",
        1.0,
        65_536.0,
        "transitions per gradient step: 1 to 65 536 (the paper's 256)",
    ),
    pos(
        "train.learning_rate",
        1.0,
        "Adam's step size: up to 1 (the paper's 0.001)",
    ),
    r("train.weight_decay", 0.0, 1.0, "L2 weight decay per step: 0 to 1"),
    r(
        "train.train_fraction",
        0.01,
        0.99,
        "share of transitions trained on; the rest is the test split",
    ),
    r(
        "train.bound_penalty",
        0.0,
        100.0,
        "weight of the log-variance bound penalty: 0 to 100 (PETS: 0.01)",
    ),
    r("train.seed", 0.0, SEED_MAX, SEED),
    // The controllers.
    r(
        "controller.table.mppi_horizon",
        1.0,
        200.0,
        "MPPI steps T: 1 to 200 (20 s at 0.1 s; the paper's 10)",
    ),
    r(
        "controller.table.smppi_horizon",
        1.0,
        200.0,
        "SMPPI steps T: 1 to 200 (the paper's 35)",
    ),
    pos(
        "controller.table.mppi_variance[]",
        100.0,
        "variance of (δ, v_des) samples: up to 100 (the paper's 4, 3)",
    ),
    pos(
        "controller.table.smppi_variance[]",
        100.0,
        "variance of the derivative samples: up to 100 (the paper's 1.6, 0.4)",
    ),
    r(
        "controller.table.smoothing[]",
        0.0,
        100.0,
        "ω, the action smoothing weights: 0 to 100 (the paper's 0.4, 0.1)",
    ),
    pos(
        "controller.table.dt",
        1.0,
        "s per control step: up to 1 s (the paper's 0.1)",
    ),
    pos(
        "controller.table.temperature",
        1e6,
        "λ of MPPI: up to 10⁶ (the paper's 10)",
    ),
    r(
        "controller.speed_range[]",
        -10.0,
        50.0,
        "m/s of v_des: 10 m/s backwards to 50 m/s",
    ),
    pos(
        "controller.speed_rate_limit",
        100.0,
        "m/s² of v_des change: up to 100 (10 g)",
    ),
    pos(
        "controller.steer_rate_limit",
        1000.0,
        "rad/s of the steering wheel: up to 1000",
    ),
    r(
        "controller.mppi_cross_term",
        0.0,
        1.0,
        "share of λ weighting the cross term: 0 to 1",
    ),
    r(
        "controller.smppi_cross_term",
        0.0,
        1.0,
        "share of λ weighting the cross term: 0 to 1",
    ),
    pos(
        "controller.smppi_integration_step",
        10.0,
        "s per derivative integration step: up to 10",
    ),
    pos(
        "controller.smppi_temperature",
        1e6,
        "λ of SMPPI: up to 10⁶ (the first author's 45)",
    ),
    // Q1.
    r("explore.iterations", 1.0, 10_000.0, ITERATIONS),
    pos("explore.episode_seconds", 3600.0, EPISODE),
    r("explore.samples", 1.0, 100_000.0, SAMPLES),
    pos("explore.target_speed", 50.0, SPEED),
    r(
        "explore.field.size",
        10.0,
        10_000.0,
        "m of the square field's side: 10 m to 10 km",
    ),
    r("explore.field.mu", 0.05, 2.0, MU),
    r("explore.field.map_cell", 0.01, 10.0, CELL),
    r("explore.field.margin", 0.0, 100.0, MARGIN),
    r("explore.field.ramp", 0.0, 1000.0, RAMP),
    r(
        "explore.noise.std[]",
        0.0,
        10.0,
        "σ of (v_x [m/s], v_y [m/s], r [rad/s]): up to 10",
    ),
    r(
        "explore.noise.fraction",
        0.0,
        1.0,
        "σ as a share of each value: 0 to 100 %",
    ),
    r(
        "explore.noise.floor",
        0.0,
        10.0,
        "σ's additive floor [units of each component]: up to 10",
    ),
    r("explore.coverage_iterations[]", 1.0, 10_000.0, ITERATIONS),
    // Q2.
    r(
        "deploy.every",
        1.0,
        10_000.0,
        "deploy every N-th model: 1 to 10 000",
    ),
    r("deploy.samples", 1.0, 100_000.0, SAMPLES),
    pos("deploy.target_speed", 50.0, SPEED),
    r("deploy.track.width", 0.5, 100.0, "m of track width: 0.5 to 100"),
    r("deploy.track.mu", 0.05, 2.0, MU),
    r("deploy.track.scale", 0.01, 10.0, SCALE),
    r(
        "deploy.track.target_length",
        10.0,
        100_000.0,
        "m of lap: 10 m to 100 km",
    ),
    r(
        "deploy.track.jitter",
        0.0,
        0.5,
        "relative jitter of radii and straights: up to 50 %",
    ),
    r("deploy.track.map_cell", 0.01, 10.0, CELL),
    r("deploy.track.margin", 0.0, 100.0, MARGIN),
    r("deploy.track.ramp", 0.0, 1000.0, RAMP),
    r("deploy.track.seed", 0.0, SEED_MAX, SEED),
    r("deploy.time_limit_factor", 1.0, 100.0, TIME_FACTOR),
    r(
        "deploy.bin_iterations",
        1.0,
        10_000.0,
        "iterations per bin of the per-bin figures",
    ),
    r(
        "deploy.last_model_laps",
        1.0,
        100.0,
        "consecutive laps of each last model: 1 to 100 (the paper's 10)",
    ),
    r("deploy.speed_weight", 0.0, 1e9, WEIGHT),
    // The speed study's scripted driving (and the appendix's driving styles).
    pos("speed.scripted.minutes", 6000.0, MINUTES),
    pos("speed.scripted.episode_seconds", 3600.0, EPISODE),
    pos("speed.scripted.top_speed[]", 50.0, SPEED),
    pos(
        "speed.scripted.grip_factor[]",
        5.0,
        "multiple of the friction limit the driver corners at: up to 5",
    ),
    r(
        "speed.scripted.weave[]",
        0.0,
        50.0,
        "m of weaving amplitude: up to 50",
    ),
    r(
        "speed.scripted.steer_noise",
        0.0,
        100.0,
        "rad of steering-wheel noise: up to 100",
    ),
    r(
        "speed.scripted.speed_noise",
        0.0,
        50.0,
        "m/s of speed noise: up to 50",
    ),
    r("speed.scripted.clockwise", 0.0, 1.0, SHARE),
    pos(
        "speed.scripted.braking",
        20.0,
        "m/s² the driver brakes at: up to 2 g",
    ),
    r("speed.train_epochs", 1.0, 10_000.0, EPOCHS),
    r("speed.trials", 1.0, 1000.0, TRIALS),
    r("speed.ablation_trials", 0.0, 1000.0, TRIALS),
    // Q3.
    r("safe.course.width", 1.0, 1000.0, LENGTH),
    r("safe.course.trail_width", 0.5, 1000.0, LENGTH),
    r("safe.course.taper", 0.0, 1000.0, LENGTH),
    r("safe.course.lead_in", 0.0, 1000.0, LENGTH),
    pos("safe.course.stretch", 1000.0, LENGTH),
    r("safe.course.bend_length", 0.0, 1000.0, LENGTH),
    r("safe.course.approach", 0.0, 1000.0, LENGTH),
    r("safe.course.bend_shift", -1000.0, 1000.0, LENGTH),
    r("safe.course.lead_out", 0.0, 1000.0, LENGTH),
    r(
        "safe.course.scenarios*.features*.bump.along",
        -1000.0,
        1000.0,
        LENGTH,
    ),
    r(
        "safe.course.scenarios*.features*.bump.offset",
        -1000.0,
        1000.0,
        LENGTH,
    ),
    r(
        "safe.course.scenarios*.features*.bump.height",
        -10.0,
        10.0,
        HEIGHT,
    ),
    pos(
        "safe.course.scenarios*.features*.bump.radius",
        100.0,
        "m of bump radius: up to 100",
    ),
    pos(
        "safe.course.scenarios*.features*.bump.stretch",
        100.0,
        "along-track elongation of a bump: up to 100",
    ),
    r(
        "safe.course.scenarios*.features*.ridge.along",
        -1000.0,
        1000.0,
        LENGTH,
    ),
    r(
        "safe.course.scenarios*.features*.ridge.height",
        -10.0,
        10.0,
        HEIGHT,
    ),
    pos(
        "safe.course.scenarios*.features*.ridge.length",
        100.0,
        "m of ridge length along the route: up to 100",
    ),
    r(
        "safe.course.scenarios*.features*.rough.along",
        -1000.0,
        1000.0,
        LENGTH,
    ),
    r(
        "safe.course.scenarios*.features*.rough.offset",
        -1000.0,
        1000.0,
        LENGTH,
    ),
    pos("safe.course.scenarios*.features*.rough.length", 1000.0, LENGTH),
    pos("safe.course.scenarios*.features*.rough.width", 1000.0, LENGTH),
    r(
        "safe.course.scenarios*.features*.rough.amplitude",
        0.0,
        10.0,
        HEIGHT,
    ),
    r(
        "safe.course.scenarios*.features*.obstacle.along",
        -1000.0,
        1000.0,
        LENGTH,
    ),
    r(
        "safe.course.scenarios*.features*.obstacle.offset",
        -1000.0,
        1000.0,
        LENGTH,
    ),
    pos(
        "safe.course.scenarios*.features*.obstacle.radius",
        100.0,
        "m of obstacle radius: up to 100",
    ),
    pos(
        "safe.course.scenarios*.features*.obstacle.height",
        100.0,
        "m of obstacle height: up to 100",
    ),
    r(
        "safe.course.grid_cell",
        0.005,
        1.0,
        "m per heightmap cell: 5 mm to 1 m",
    ),
    r("safe.course.undulation[]", 0.0, 10.0, HEIGHT),
    pos(
        "safe.course.undulation_wavelength[]",
        10_000.0,
        "m of undulation wavelength: up to 10 km",
    ),
    r(
        "safe.course.roadside[]",
        0.0,
        10_000.0,
        "trees, bushes and pillars beside the route: up to 10 000",
    ),
    r("safe.course.large_bump", 0.0, 10.0, HEIGHT),
    r("safe.course.mu", 0.05, 2.0, MU),
    r("safe.course.scale", 0.01, 10.0, SCALE),
    r("safe.course.map_cell", 0.01, 10.0, CELL),
    r("safe.course.margin", 0.0, 100.0, MARGIN),
    r(
        "safe.course.obstacle_margin",
        0.0,
        100.0,
        "m of obstacle inflation in M: up to 100",
    ),
    r("safe.course.seed", 0.0, SEED_MAX, SEED),
    pos("safe.target_speed", 50.0, SPEED),
    r("safe.samples", 1.0, 100_000.0, SAMPLES),
    r("safe.trials", 1.0, 1000.0, TRIALS),
    r(
        "safe.encoder.patch_cells",
        2.0,
        256.0,
        "cells per side of a terrain patch: 2 to 256 (the paper's 32)",
    ),
    pos(
        "safe.encoder.cell_size",
        10.0,
        "m per patch cell: up to 10 (the paper's 0.1)",
    ),
    r(
        "safe.encoder.conv1_channels",
        1.0,
        256.0,
        "channels of a convolution: 1 to 256",
    ),
    r(
        "safe.encoder.conv2_channels",
        1.0,
        256.0,
        "channels of a convolution: 1 to 256",
    ),
    r(
        "safe.map_noise_std",
        0.0,
        10.0,
        "m of noise on the patches the model trains on: up to 10",
    ),
    r(
        "safe.map_noise_alternative",
        0.0,
        10.0,
        "m of noise on the patches the model trains on: up to 10",
    ),
    r("safe.train_epochs", 1.0, 10_000.0, EPOCHS),
    r("safe.time_limit_factor", 1.0, 100.0, TIME_FACTOR),
    r("safe.goal_margin", 0.0, 1000.0, LENGTH),
    pos(
        "safe.gates.peak_rate",
        100.0,
        "rad/s of roll or pitch rate: up to 100",
    ),
    r(
        "safe.gates.over_flat",
        1.0,
        1000.0,
        "multiple of the flattened course's peak: 1 to 1000",
    ),
    r("safe.gates.trials", 1.0, 1000.0, TRIALS),
    r("safe.gates.completion", 0.0, 1.0, SHARE),
    pos("safe.gates.mean_speed", 50.0, SPEED),
    r("safe.wrong_way_penalty", 0.0, 1e9, WEIGHT),
    r("safe.methods*.term.InfoGain.weight", 0.0, 1e9, WEIGHT),
    r("safe.methods*.term.Naive.weight", 0.0, 1e9, WEIGHT),
    r("safe.methods*.term.Hybrid.weight", 0.0, 1e9, WEIGHT),
    r("safe.methods*.term.Hybrid.hard_weight", 0.0, 1e9, WEIGHT),
    r(
        "safe.methods*.term.Hybrid.threshold",
        0.0,
        1e6,
        "ξ, a level of 𝔘 in Δx̃ units: up to 10⁶",
    ),
    // Q4.
    pos("wheeled.target_speed", 50.0, SPEED),
    r("wheeled.scale", 0.01, 10.0, SCALE),
    r("wheeled.iterations", 1.0, 10_000.0, ITERATIONS),
    r(
        "wheeled.showcase_laps",
        1.0,
        100.0,
        "laps of the oracle and of the last model: 1 to 100 (the paper's 10)",
    ),
    r("wheeled.oracle_completion", 0.0, 1.0, SHARE),
    r("wheeled.oracle_speed_share", 0.0, 1.0, SHARE),
    // The appendix.
    r("ablate.track.width", 0.5, 100.0, "m of track width: 0.5 to 100"),
    r("ablate.track.mu", 0.05, 2.0, MU),
    r("ablate.track.scale", 0.01, 10.0, SCALE),
    r(
        "ablate.track.target_length",
        10.0,
        100_000.0,
        "m of lap: 10 m to 100 km",
    ),
    r(
        "ablate.track.jitter",
        0.0,
        0.5,
        "relative jitter of radii and straights: up to 50 %",
    ),
    r("ablate.track.map_cell", 0.01, 10.0, CELL),
    r("ablate.track.margin", 0.0, 100.0, MARGIN),
    r("ablate.track.ramp", 0.0, 1000.0, RAMP),
    r("ablate.track.seed", 0.0, SEED_MAX, SEED),
    pos("ablate.minutes", 6000.0, MINUTES),
    pos("ablate.styles*.driving.minutes", 6000.0, MINUTES),
    pos("ablate.styles*.driving.episode_seconds", 3600.0, EPISODE),
    pos("ablate.styles*.driving.top_speed[]", 50.0, SPEED),
    pos(
        "ablate.styles*.driving.grip_factor[]",
        5.0,
        "multiple of the friction limit the driver corners at: up to 5",
    ),
    r(
        "ablate.styles*.driving.weave[]",
        0.0,
        50.0,
        "m of weaving amplitude: up to 50",
    ),
    r(
        "ablate.styles*.driving.steer_noise",
        0.0,
        100.0,
        "rad of steering-wheel noise: up to 100",
    ),
    r(
        "ablate.styles*.driving.speed_noise",
        0.0,
        50.0,
        "m/s of speed noise: up to 50",
    ),
    r("ablate.styles*.driving.clockwise", 0.0, 1.0, SHARE),
    pos(
        "ablate.styles*.driving.braking",
        20.0,
        "m/s² the driver brakes at: up to 2 g",
    ),
    r(
        "ablate.model_history",
        1.0,
        50.0,
        "state-action pairs H: 1 to 50 (the paper's 4)",
    ),
    r(
        "ablate.history[]",
        1.0,
        50.0,
        "state-action pairs H: 1 to 50 (the paper's 1–4)",
    ),
    r("ablate.epochs", 1.0, 10_000.0, EPOCHS),
    r(
        "ablate.train_fraction",
        0.01,
        0.99,
        "share of transitions trained on; the rest is the test split",
    ),
];

/// The range of `path` (in [`Range::path`]'s form), if the table has one.
pub fn range(path: &str) -> Option<&'static Range> {
    RANGES.iter().find(|r| r.path == path)
}

/// Every numeric leaf of `v`: (the key as the user writes it, the key in the table's form,
/// the value).
pub fn numeric_leaves(v: &Value) -> Vec<(String, String, f64)> {
    fn walk(v: &Value, user: &str, table: &str, out: &mut Vec<(String, String, f64)>) {
        let join = |a: &str, b: &str| {
            if a.is_empty() {
                b.to_string()
            } else {
                format!("{a}.{b}")
            }
        };
        match v {
            Value::Object(map) => {
                for (k, x) in map {
                    walk(x, &join(user, k), &join(table, k), out);
                }
            }
            Value::Array(items) => {
                let numeric = items.iter().all(Value::is_number);
                for (i, x) in items.iter().enumerate() {
                    let t = if numeric {
                        format!("{table}[]")
                    } else {
                        format!("{table}*")
                    };
                    walk(x, &format!("{user}[{i}]"), &t, out);
                }
            }
            Value::Number(n) => out.push((
                user.to_string(),
                table.to_string(),
                n.as_f64().unwrap_or(f64::NAN),
            )),
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(v, "", "", &mut out);
    out
}

/// `x` as a user would write it: `1e30`, `-1`, `0.25`.
fn show(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// Checks every numeric value of `config` (a configuration as JSON) against [`RANGES`].
///
/// # Errors
/// [`ConfigError::OutOfRange`] naming the first value outside its range, or
/// [`ConfigError::Invalid`] for one without a range (a field added without its row).
pub fn check(config: &Value) -> Result<(), ConfigError> {
    for (user, table, x) in numeric_leaves(config) {
        let Some(range) = range(&table) else {
            return ConfigError::invalid(
                &user,
                "has no documented range (a field without its row in `config::ranges`)",
            );
        };
        if !range.holds(x) {
            return Err(ConfigError::OutOfRange {
                field: user,
                value: show(x),
                range: range.interval(),
                why: range.why,
            });
        }
    }
    Ok(())
}

/// The table as markdown, for `experiments ranges`.
pub fn markdown() -> String {
    let mut s = String::from("| Key | Range | Unit and reason |\n|---|---|---|\n");
    for r in RANGES {
        s.push_str(&format!("| `{}` | {} | {} |\n", r.path, r.interval(), r.why));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentConfig;

    /// Every preset with every enum variant the configuration can hold in place.
    fn variants() -> Vec<Value> {
        let mut out = Vec::new();
        for preset in ["quick", "study", "paper"] {
            let c = ExperimentConfig::preset(preset).unwrap();
            out.push(serde_json::to_value(&c).unwrap());
        }
        let mut v = serde_json::to_value(ExperimentConfig::quick()).unwrap();
        v["explore"]["noise"] =
            serde_json::to_value(vehicle_sim::NoiseModel::ten_percent_of_value()).unwrap();
        v["deploy"]["track"]["target_length"] = 900.0.into();
        v["safe"]["methods"][0]["term"] = serde_json::json!({"InfoGain": {"weight": 100.0}});
        out.push(v);
        out
    }

    #[test]
    fn every_numeric_field_of_every_preset_and_variant_has_a_range_that_holds_it() {
        let mut used = std::collections::BTreeSet::new();
        for v in variants() {
            for (user, table, x) in numeric_leaves(&v) {
                let r = range(&table).unwrap_or_else(|| panic!("{user} ({table}) has no range"));
                assert!(
                    r.holds(x),
                    "{user} = {x} is outside its own preset's range {}",
                    r.interval()
                );
                used.insert(table);
            }
            check(&v).unwrap();
        }
        let unused: Vec<&str> = RANGES
            .iter()
            .map(|r| r.path)
            .filter(|p| !used.contains(*p))
            .collect();
        assert!(unused.is_empty(), "rows no configuration holds: {unused:?}");
        let mut paths: Vec<&str> = RANGES.iter().map(|r| r.path).collect();
        paths.sort_unstable();
        paths.dedup();
        assert_eq!(paths.len(), RANGES.len(), "a key listed twice");
    }

    #[test]
    fn a_value_outside_its_range_is_refused_with_the_users_key() {
        let mut v = serde_json::to_value(ExperimentConfig::quick()).unwrap();
        v["explore"]["noise"] = serde_json::json!({"kind": "proportional", "fraction": 1e30, "floor": 0.01});
        let e = check(&v).unwrap_err().to_string();
        assert!(
            e.contains("`explore.noise.fraction`") && e.contains("= 1e30:") && e.contains("[0, 1]"),
            "{e}"
        );
        let mut v = serde_json::to_value(ExperimentConfig::quick()).unwrap();
        v["controller"]["table"]["mppi_variance"][1] = (-1.0).into();
        let e = check(&v).unwrap_err().to_string();
        assert!(
            e.contains("`controller.table.mppi_variance[1]`") && e.contains("(0, 100]"),
            "{e}"
        );
        let mut v = serde_json::to_value(ExperimentConfig::quick()).unwrap();
        v["safe"]["course"]["scenarios"][1]["features"][0]["bump"]["height"] = 50.0.into();
        let e = check(&v).unwrap_err().to_string();
        assert!(
            e.contains("`safe.course.scenarios[1].features[0].bump.height`"),
            "{e}"
        );
        // The bounds themselves hold; a step past them does not.
        let r = range("explore.target_speed").unwrap();
        assert!(r.holds(50.0) && !r.holds(0.0) && !r.holds(50.000001) && !r.holds(f64::NAN));
        let r = range("train.weight_decay").unwrap();
        assert!(r.holds(0.0) && !r.holds(-1e-12));
    }
}
