//! The suspects of the controller, each changed alone from the chosen settings, and the
//! settings before the fix.

use crate::config::ExperimentConfig;
use mppi::MemberChoice;

/// One changed suspect of the controller: the settings it changes, typed.
pub struct Variant {
    /// Short name.
    pub name: &'static str,
    /// The suspect of the issue it tests.
    pub suspect: &'static str,
    /// Changes the configuration (from the one the run was given).
    pub change: fn(&mut ExperimentConfig),
}

impl Variant {
    const fn new(name: &'static str, suspect: &'static str, change: fn(&mut ExperimentConfig)) -> Self {
        Variant {
            name,
            suspect,
            change,
        }
    }

    /// The configuration with this variant's change, validated.
    ///
    /// # Errors
    /// The changed configuration is invalid (named).
    pub fn applied(&self, cfg: &ExperimentConfig) -> Result<ExperimentConfig, crate::config::ConfigError> {
        let mut c = cfg.clone();
        (self.change)(&mut c);
        c.validate()?;
        Ok(c)
    }
}

/// The deployment settings before issue 10 (λ = 30, cross-term 0.01 λ, v_des rate bound
/// 5 m/s²): the model table drives every model with them too.
pub const BEFORE: Variant = Variant {
    name: "before",
    suspect: "the settings before the fix: λ = 30, cross-term 0.01, v_des rate bound 5 m/s²",
    change: |c| {
        let k = &mut c.controller;
        (k.smppi_temperature, k.smppi_cross_term, k.speed_rate_limit) = (30.0, 0.01, 5.0);
    },
};

/// The ablation: each suspect changed alone, from the configuration as given.
pub const VARIANTS: &[Variant] = &[
    Variant::new("lambda_10", "temperature λ = 10 (the reference's)", |c| {
        c.controller.smppi_temperature = 10.0
    }),
    Variant::new("lambda_30", "temperature λ = 30 (before)", |c| {
        c.controller.smppi_temperature = 30.0
    }),
    Variant::new("lambda_100", "temperature λ = 100", |c| {
        c.controller.smppi_temperature = 100.0
    }),
    Variant::new("cross_0.01", "noise cross-term weight 0.01 λ (before)", |c| {
        c.controller.smppi_cross_term = 0.01
    }),
    Variant::new(
        "cross_1",
        "noise cross-term weight λ (the information-theoretic value)",
        |c| c.controller.smppi_cross_term = 1.0,
    ),
    Variant::new(
        "di_0.1",
        "SMPPI integration step Δi = 0.1 s (the paper's text)",
        |c| c.controller.smppi_integration_step = 0.1,
    ),
    Variant::new("speed_rate_5", "v_des rate bound 5 m/s² (before)", |c| {
        c.controller.speed_rate_limit = 5.0
    }),
    Variant::new(
        "steer_rate_half",
        "steering rate bound ÷2 (the vehicle's actuator caps it from above)",
        |c| c.controller.steer_rate_limit = 0.5 * c.action_limits().steer_rate,
    ),
    Variant::new(
        "per_rollout",
        "one member per rollout (TS∞) instead of a fresh one per step (eq. 4)",
        |c| c.controller.smppi_members = MemberChoice::PerRollout,
    ),
    Variant::new("variance_x4", "sampling variance of U̇ ×4", |c| {
        c.controller.table.smppi_variance = c.controller.table.smppi_variance.map(|v| 4.0 * v)
    }),
    Variant::new("variance_div4", "sampling variance of U̇ ÷4", |c| {
        c.controller.table.smppi_variance = c.controller.table.smppi_variance.map(|v| 0.25 * v)
    }),
    Variant::new("k_x4", "K ×4", |c| c.deploy.samples *= 4),
    Variant::new("v_des_max_15", "v_des bound 15 m/s instead of 25", |c| {
        c.controller.speed_range[1] = 15.0
    }),
    Variant::new(
        "speed_x3",
        "speed term α₂ ×3 against the track penalty 10000·0.9ᵗ·M",
        |c| c.deploy.speed_weight *= 3.0,
    ),
    Variant::new(
        "track_ramp",
        "M rises over a 1.5 m ramp inside the margin (not binary)",
        |c| c.deploy.track.ramp = 1.5,
    ),
];
