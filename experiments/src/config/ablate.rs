//! The appendix ablations' section (`ablate`): the driving dataset's styles and the models' sweep.

use crate::config::scripted::ScriptedConfig;
use serde::{Deserialize, Serialize};
use vehicle_sim::world::TrackConfig;

/// One driving style of the dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrivingStyle {
    /// Its name in the dataset file (`zigzag`, `high_speed`, `sliding`).
    pub name: String,
    /// How the scripted driver drives it; its `minutes` are replaced by an equal share of
    /// [`AblateConfig::minutes`].
    pub driving: ScriptedConfig,
}

/// The appendix's ablations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblateConfig {
    /// The appendix track (1016 m).
    pub track: TrackConfig,
    /// Minutes of driving in all, shared equally by the styles (paper: 70).
    pub minutes: f64,
    /// The driving styles of the dataset.
    pub styles: Vec<DrivingStyle>,
    /// History length of the model comparison (paper: 4).
    pub model_history: usize,
    /// History lengths of the sweep (paper: 1 … 10).
    pub history: Vec<usize>,
    /// Epochs per model; the best test epoch is reported (paper: 1000).
    pub epochs: usize,
    /// Fraction of transitions in the training split (paper: 0.7).
    pub train_fraction: f64,
}

impl AblateConfig {
    /// The paper's study: 70 minutes (three styles of 23⅓ minutes), 1000 epochs, H = 1 … 10.
    pub fn paper() -> Self {
        AblateConfig {
            track: TrackConfig::appendix(0),
            minutes: 70.0,
            styles: Self::styles(),
            model_history: 4,
            history: (1..=10).collect(),
            epochs: 1000,
            train_fraction: 0.7,
        }
    }

    /// Every code path at a reduced scale: 6 minutes (2 per style), 120 epochs.
    pub fn quick() -> Self {
        AblateConfig {
            minutes: 6.0,
            epochs: 120,
            ..Self::paper()
        }
    }

    /// Zig-zag at low speed (weaving ±2–4 m at 15–30 km/h), high-speed laps (43–72 km/h within
    /// the grip), sliding (the same speeds, curves entered 30–80 % above the grip), each for
    /// an equal share of the minutes, half the episodes clockwise.
    fn styles() -> Vec<DrivingStyle> {
        // The speed study's high-speed driver, faster and within the grip, half clockwise.
        let fast = ScriptedConfig {
            // Half the episodes clockwise, with less steering and speed noise…
            clockwise: 0.5,
            steer_noise: 1.0,
            speed_noise: 1.5,
            // …faster on the straights, within the grip, weaving less.
            top_speed: [12.0, 20.0],
            grip_factor: [0.7, 1.0],
            weave: [0.0, 1.0],
            ..ScriptedConfig::high_speed(1.0)
        };
        vec![
            DrivingStyle {
                name: "zigzag".into(),
                driving: ScriptedConfig {
                    top_speed: [4.0, 8.0],
                    grip_factor: [0.4, 0.7],
                    weave: [2.0, 4.0],
                    speed_noise: 1.0,
                    ..fast.clone()
                },
            },
            DrivingStyle {
                name: "high_speed".into(),
                driving: fast.clone(),
            },
            DrivingStyle {
                name: "sliding".into(),
                driving: ScriptedConfig {
                    grip_factor: [1.3, 1.8],
                    steer_noise: 2.0,
                    ..fast
                },
            },
        ]
    }

    /// The longest history of the study.
    pub fn max_history(&self) -> usize {
        self.history
            .iter()
            .copied()
            .chain([self.model_history])
            .max()
            .unwrap_or(1)
    }

    /// Checks every value; the error names the field.
    ///
    /// # Errors
    /// (field, problem).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, p: &str| Err((format!("ablate.{f}"), p.to_string()));
        if self.model_history == 0 {
            return bad("model_history", "must be at least 1 (H = 0 has no input)");
        }
        if self.history.is_empty() || self.history.contains(&0) {
            return bad("history", "needs at least one length and no H of 0");
        }
        if self.history.iter().any(|&h| h > 50) || self.model_history > 50 {
            return bad("history", "lengths above 50 steps (5 s) are not supported");
        }
        if self.epochs == 0 {
            return bad("epochs", "must be at least 1");
        }
        if !(self.train_fraction > 0.0 && self.train_fraction < 1.0) {
            return bad("train_fraction", "must be strictly between 0 and 1");
        }
        if self.styles.is_empty() {
            return bad("styles", "needs at least one driving style");
        }
        if !(self.minutes.is_finite() && self.minutes > 0.0) {
            return bad("minutes", "must be positive");
        }
        for (i, s) in self.styles.iter().enumerate() {
            if s.name.is_empty() || s.name.contains([',', '\n', '"']) {
                return bad(
                    &format!("styles[{i}].name"),
                    "must be a non-empty name without commas or quotes",
                );
            }
            s.driving
                .validate()
                .map_err(|p| (format!("ablate.styles[{i}].driving"), p))?;
        }
        self.track
            .validate()
            .map_err(|e| ("ablate.track".to_string(), e.to_string()))
    }
}
