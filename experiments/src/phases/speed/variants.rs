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
        (k.smppi_temperature, k.smppi_cross_term, k.rate_limits[1]) = (30.0, 0.01, 5.0);
    },
};

/// The ablation: each suspect changed alone, from the configuration as given.
pub const VARIANTS: &[Variant] = &[
    Variant {
        name: "lambda_10",
        suspect: "temperature λ = 10 (the reference's)",
        change: |c| c.controller.smppi_temperature = 10.0,
    },
    Variant {
        name: "lambda_30",
        suspect: "temperature λ = 30 (before)",
        change: |c| c.controller.smppi_temperature = 30.0,
    },
    Variant {
        name: "lambda_100",
        suspect: "temperature λ = 100",
        change: |c| c.controller.smppi_temperature = 100.0,
    },
    Variant {
        name: "cross_0.01",
        suspect: "noise cross-term weight 0.01 λ (before)",
        change: |c| c.controller.smppi_cross_term = 0.01,
    },
    Variant {
        name: "cross_1",
        suspect: "noise cross-term weight λ (the information-theoretic value)",
        change: |c| c.controller.smppi_cross_term = 1.0,
    },
    Variant {
        name: "di_0.1",
        suspect: "SMPPI integration step Δi = 0.1 s (the paper's text)",
        change: |c| c.controller.smppi_integration_step = 0.1,
    },
    Variant {
        name: "speed_rate_5",
        suspect: "v_des rate bound 5 m/s² (before)",
        change: |c| c.controller.rate_limits[1] = 5.0,
    },
    Variant {
        name: "steer_rate_x4",
        suspect: "steering rate bound ×4",
        change: |c| c.controller.rate_limits[0] *= 4.0,
    },
    Variant {
        name: "per_rollout",
        suspect: "one member per rollout (TS∞) instead of a fresh one per step (eq. 4)",
        change: |c| c.controller.smppi_members = MemberChoice::PerRollout,
    },
    Variant {
        name: "variance_x4",
        suspect: "sampling variance of U̇ ×4",
        change: |c| c.controller.table.smppi_variance = c.controller.table.smppi_variance.map(|v| 4.0 * v),
    },
    Variant {
        name: "variance_div4",
        suspect: "sampling variance of U̇ ÷4",
        change: |c| c.controller.table.smppi_variance = c.controller.table.smppi_variance.map(|v| 0.25 * v),
    },
    Variant {
        name: "k_x4",
        suspect: "K ×4",
        change: |c| c.deploy.samples *= 4,
    },
    Variant {
        name: "v_des_max_15",
        suspect: "v_des bound 15 m/s instead of 25",
        change: |c| c.controller.speed_range[1] = 15.0,
    },
    Variant {
        name: "speed_x3",
        suspect: "speed term α₂ ×3 against the track penalty 10000·0.9ᵗ·M",
        change: |c| c.deploy.speed_weight *= 3.0,
    },
    Variant {
        name: "track_ramp",
        suspect: "M rises over a 1.5 m ramp inside the margin (not binary)",
        change: |c| c.deploy.track.ramp = 1.5,
    },
];
