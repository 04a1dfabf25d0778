//! The suspects of the controller, each changed alone from the chosen settings, and the
//! settings before the fix.

use crate::config::ExperimentConfig;
use serde_json::{Value, json};

/// One changed suspect of the controller, as overrides of the configuration.
pub struct Variant {
    /// Short name.
    pub name: &'static str,
    /// The suspect of the issue it tests.
    pub suspect: &'static str,
    /// Overrides merged into the configuration they change.
    pub patch: fn(&ExperimentConfig) -> Value,
}

/// The deployment settings before issue 10 (λ = 30, cross-term 0.01 λ, v_des rate bound
/// 5 m/s²): the model table drives every model with them too.
pub const BEFORE: Variant = Variant {
    name: "before",
    suspect: "the settings before the fix: λ = 30, cross-term 0.01, v_des rate bound 5 m/s²",
    patch: |c| {
        let r = c.controller.rate_limits;
        json!({"controller": {"smppi_temperature": 30.0, "smppi_cross_term": 0.01, "rate_limits": [r[0], 5.0]}})
    },
};

/// The ablation: each suspect changed alone, from the configuration as given.
pub const VARIANTS: &[Variant] = &[
    Variant {
        name: "lambda_10",
        suspect: "temperature λ = 10 (the reference's)",
        patch: |_| json!({"controller": {"smppi_temperature": 10.0}}),
    },
    Variant {
        name: "lambda_30",
        suspect: "temperature λ = 30 (before)",
        patch: |_| json!({"controller": {"smppi_temperature": 30.0}}),
    },
    Variant {
        name: "lambda_100",
        suspect: "temperature λ = 100",
        patch: |_| json!({"controller": {"smppi_temperature": 100.0}}),
    },
    Variant {
        name: "cross_0.01",
        suspect: "noise cross-term weight 0.01 λ (before)",
        patch: |_| json!({"controller": {"smppi_cross_term": 0.01}}),
    },
    Variant {
        name: "cross_1",
        suspect: "noise cross-term weight λ (the information-theoretic value)",
        patch: |_| json!({"controller": {"smppi_cross_term": 1.0}}),
    },
    Variant {
        name: "di_0.1",
        suspect: "SMPPI integration step Δi = 0.1 s (the paper's text)",
        patch: |_| json!({"controller": {"smppi_integration_step": 0.1}}),
    },
    Variant {
        name: "speed_rate_5",
        suspect: "v_des rate bound 5 m/s² (before)",
        patch: |c| {
            let r = c.controller.rate_limits;
            json!({"controller": {"rate_limits": [r[0], 5.0]}})
        },
    },
    Variant {
        name: "steer_rate_x4",
        suspect: "steering rate bound ×4",
        patch: |c| {
            let r = c.controller.rate_limits;
            json!({"controller": {"rate_limits": [4.0 * r[0], r[1]]}})
        },
    },
    Variant {
        name: "per_rollout",
        suspect: "one member per rollout (TS∞) instead of a fresh one per step (eq. 4)",
        patch: |_| json!({"controller": {"smppi_members": "PerRollout"}}),
    },
    Variant {
        name: "variance_x4",
        suspect: "sampling variance of U̇ ×4",
        patch: |c| {
            let v = c.controller.table.smppi_variance;
            json!({"controller": {"table": {"smppi_variance": [4.0 * v[0], 4.0 * v[1]]}}})
        },
    },
    Variant {
        name: "variance_div4",
        suspect: "sampling variance of U̇ ÷4",
        patch: |c| {
            let v = c.controller.table.smppi_variance;
            json!({"controller": {"table": {"smppi_variance": [0.25 * v[0], 0.25 * v[1]]}}})
        },
    },
    Variant {
        name: "k_x4",
        suspect: "K ×4",
        patch: |c| json!({"deploy": {"samples": 4 * c.deploy.samples}}),
    },
    Variant {
        name: "v_des_max_15",
        suspect: "v_des bound 15 m/s instead of 25",
        patch: |c| json!({"controller": {"speed_range": [c.controller.speed_range[0], 15.0]}}),
    },
    Variant {
        name: "speed_x3",
        suspect: "speed term α₂ ×3 against the track penalty 10000·0.9ᵗ·M",
        patch: |c| json!({"deploy": {"speed_weight": 3.0 * c.deploy.speed_weight}}),
    },
    Variant {
        name: "track_ramp",
        suspect: "M rises over a 1.5 m ramp inside the margin (not binary)",
        patch: |_| json!({"deploy": {"track": {"ramp": 1.5}}}),
    },
];
