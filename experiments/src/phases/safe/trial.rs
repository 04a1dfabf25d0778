//! One Q3 trial as recorded: the path at the control rate, the motions at the simulator's rate,
//! how it ended; the paper's Table safe.

use crate::drive::Ending;
use crate::store::read_json;
use anyhow::{Result, bail};
use mppi::strategy::Deployment;
use serde::{Deserialize, Serialize};
use std::path::Path;
use vehicle_sim::Event;
use vehicle_sim::world::TerrainClass;

/// One trial's recorded path, at the control rate.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PathPoint {
    /// Time [s].
    pub t: f64,
    /// Arc length along the route's centreline [m].
    pub s: f32,
    /// Position [m].
    pub x: f32,
    /// Position [m].
    pub y: f32,
    /// True speed [m/s].
    pub speed: f32,
    /// Largest p² + q² over the control period [rad²/s²].
    pub impact: f32,
    /// 𝔘 of the executed action at the vehicle's real patch (uncertainty sampling).
    pub uncertainty: f32,
}

/// Mean of |·| and max of |·| of one motion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Σ|v| over the samples.
    pub sum: f64,
    /// max |v|.
    pub max: f64,
    /// Samples.
    pub count: u64,
}

impl Motion {
    pub(crate) fn add(&mut self, v: f64) {
        self.sum += v.abs();
        self.max = self.max.max(v.abs());
        self.count += 1;
    }

    /// Mean |v| (0 without samples).
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }

    pub(crate) fn merge(&mut self, o: &Motion) {
        self.sum += o.sum;
        self.max = self.max.max(o.max);
        self.count += o.count;
    }
}

/// Names of the six motions of Table safe, in its order.
pub const MOTIONS: [&str; 6] = [
    "vertical velocity [m/s]",
    "vertical acceleration [m/s²]",
    "roll rate [rad/s]",
    "pitch rate [rad/s]",
    "roll acceleration [rad/s²]",
    "pitch acceleration [rad/s²]",
];

/// The paper's Table safe: (mean, max) of the six motions for UN, NP, Hybrid, Conservative.
pub const PAPER_TABLE: [(&str, [(f64, f64); 6]); 4] = [
    (
        "UN",
        [
            (2.07, 28.23),
            (0.13, 1.09),
            (0.28, 2.46),
            (0.43, 1.10),
            (2.22, 30.67),
            (1.64, 12.78),
        ],
    ),
    (
        "NP",
        [
            (1.97, 23.30),
            (0.05, 0.38),
            (0.33, 2.06),
            (0.44, 2.22),
            (2.73, 33.97),
            (1.80, 8.02),
        ],
    ),
    (
        "Hybrid",
        [
            (1.42, 9.37),
            (0.04, 0.20),
            (0.21, 1.56),
            (0.39, 1.15),
            (1.85, 18.37),
            (1.28, 5.91),
        ],
    ),
    (
        "Conservative",
        [
            (1.40, 10.60),
            (0.04, 0.22),
            (0.14, 1.60),
            (0.42, 1.11),
            (1.16, 22.23),
            (1.46, 6.93),
        ],
    ),
];

/// A bump, ridge or rough patch a trial drove onto (its upper three quarters in height, or the
/// patch's rectangle: [`vehicle_sim::world::PlacedRelief::covers`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Crossing {
    /// Index of the scenario.
    pub scenario: usize,
    /// What it was.
    pub class: TerrainClass,
    /// Its height (a rough patch: its amplitude) [m].
    pub height: f64,
    /// The true speed where the path first met it [m/s].
    pub speed: f32,
}

/// One trial of one method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafeTrial {
    /// The method.
    pub method: Deployment,
    /// Trial index (0-based).
    pub trial: usize,
    /// The goal line was reached.
    pub completed: bool,
    /// How it ended.
    pub ending: Ending,
    /// Duration [s].
    pub time: f64,
    /// Mean true speed [m/s].
    pub mean_speed: f64,
    /// Distance driven [m].
    pub distance: f64,
    /// Progress along the route (arc length of the end over that of the goal), in [0, 1].
    pub progress: f64,
    /// The six motions of Table safe, in [`MOTIONS`] order.
    pub motions: [Motion; 6],
    /// The relief the centre of gravity drove onto, in the order met.
    pub crossings: Vec<Crossing>,
    /// The path at 10 Hz.
    pub path: Vec<PathPoint>,
}

impl SafeTrial {
    /// Rolled over.
    pub fn rollover(&self) -> bool {
        matches!(self.ending.event(), Some(Event::Rollover))
    }

    /// Large bumps crossed.
    pub fn large_bumps(&self) -> usize {
        self.crossings
            .iter()
            .filter(|c| c.class == TerrainClass::LargeBump)
            .count()
    }

    /// Moderate bumps and ridges crossed.
    pub fn moderate_bumps(&self) -> usize {
        self.crossings
            .iter()
            .filter(|c| c.class == TerrainClass::ModerateBump)
            .count()
    }

    /// Whether the trial drove onto relief of `class` in scenario `i`.
    pub fn crossed(&self, scenario: usize, class: TerrainClass) -> bool {
        self.crossings
            .iter()
            .any(|c| c.scenario == scenario && c.class == class)
    }

    /// Hit an obstacle.
    pub fn collision(&self) -> bool {
        matches!(self.ending.event(), Some(Event::Collision(_)))
    }

    fn problem(&self) -> Option<&'static str> {
        let fine = |x: f64| x.is_finite() && x >= 0.0;
        if !(0.0..=1.0).contains(&self.progress) {
            return Some("progress must lie in [0, 1]");
        }
        if !(fine(self.time) && fine(self.mean_speed) && fine(self.distance)) {
            return Some("time, speed and distance must be finite and ≥ 0");
        }
        if self.motions.iter().any(|m| !(fine(m.sum) && fine(m.max))) {
            return Some("motion statistics must be finite and ≥ 0");
        }
        if self.completed != (self.ending == Ending::Goal) {
            return Some("a trial is completed exactly when it ended at the goal");
        }
        None
    }
}

/// Reads a trial file, checked; `None` if absent.
///
/// # Errors
/// An unreadable file or impossible values, naming the file.
pub fn read_trial(path: &Path) -> Result<Option<SafeTrial>> {
    let Some(t) = read_json::<SafeTrial>(path)? else {
        return Ok(None);
    };
    if let Some(p) = t.problem() {
        bail!("{} holds an impossible trial: {p}", path.display());
    }
    Ok(Some(t))
}
