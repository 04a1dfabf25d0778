//! The scripted driver's settings, shared by the speed study's model (c) and the appendix's
//! dataset.

use serde::{Deserialize, Serialize};

/// Ranges the per-episode driving style is drawn from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedConfig {
    /// Minutes of driving in all: episodes are driven until their control steps add up.
    pub minutes: f64,
    /// Length of an episode [s] (shorter if the vehicle leaves the track).
    pub episode_seconds: f64,
    /// Top speed on the straights [m/s], drawn uniformly.
    pub top_speed: [f64; 2],
    /// Lateral acceleration of the speed profile as a fraction of μg, drawn uniformly (> 1
    /// slides).
    pub grip_factor: [f64; 2],
    /// Weave amplitude [m] of the lateral offset from the centreline, drawn uniformly.
    pub weave: [f64; 2],
    /// Standard deviation of the steering-wheel noise, an Ornstein–Uhlenbeck process with a
    /// 0.3 s correlation time [rad]: it covers the steering a sampling controller tries.
    pub steer_noise: f64,
    /// Standard deviation of the v_des noise, the same kind of process [m/s].
    pub speed_noise: f64,
    /// Fraction of episodes driven clockwise.
    pub clockwise: f64,
    /// Braking deceleration assumed by the speed profile [m/s²].
    pub braking: f64,
}

impl ScriptedConfig {
    /// High-speed laps with occasional slides: 36–65 km/h on the straights.
    pub fn high_speed(minutes: f64) -> Self {
        ScriptedConfig {
            minutes,
            episode_seconds: 40.0,
            top_speed: [10.0, 18.0],
            grip_factor: [0.6, 1.4],
            weave: [0.0, 2.0],
            steer_noise: 1.5,
            speed_noise: 2.0,
            clockwise: 0.3,
            braking: 5.0,
        }
    }
}

impl ScriptedConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// What is wrong, in words.
    pub fn validate(&self) -> Result<(), String> {
        use crate::config::{non_negative, positive};
        if !(positive(self.minutes) && self.episode_seconds.is_finite() && self.episode_seconds >= 1.0) {
            return Err("needs positive minutes and episodes of at least 1 s".into());
        }
        let ranges = [self.top_speed, self.grip_factor, self.weave];
        if ranges
            .iter()
            .any(|r| !(non_negative(r[0]) && r[1].is_finite() && r[1] >= r[0]))
            || !(0.0..=1.0).contains(&self.clockwise)
        {
            return Err("ranges need 0 ≤ low ≤ high and clockwise a fraction in [0, 1]".into());
        }
        if !(positive(self.braking) && non_negative(self.steer_noise) && non_negative(self.speed_noise)) {
            return Err("needs a positive braking deceleration and noise levels ≥ 0".into());
        }
        Ok(())
    }
}
