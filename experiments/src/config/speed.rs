//! The deployment-at-speed study's section (`speed`).

use crate::config::scripted::ScriptedConfig;
use serde::{Deserialize, Serialize};

/// Settings of the study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedConfig {
    /// The scripted driving of model (c).
    pub scripted: ScriptedConfig,
    /// Training epochs of models (b) and (c) (the best test-NLL epoch is kept).
    pub train_epochs: usize,
    /// Laps (each with its own seed) per model and configuration in the model table.
    pub trials: usize,
    /// Models the ablation runs on (`bicycle`, `pooled`, `scripted`).
    pub ablation_models: Vec<ModelKind>,
    /// Laps per model and variant in the ablation (0: no ablation).
    pub ablation_trials: usize,
}

impl SpeedConfig {
    /// The paper-scale study: 70 minutes of scripted driving (the appendix's dataset size),
    /// 100 epochs, 5 laps per cell, the ablation on every model with 3 laps per cell.
    pub fn paper() -> Self {
        SpeedConfig {
            scripted: ScriptedConfig::high_speed(70.0),
            train_epochs: 100,
            trials: 5,
            ablation_models: ModelKind::ALL.to_vec(),
            ablation_trials: 3,
        }
    }
}

/// The rollout models of the study.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// (a) the fitted dynamic bicycle.
    Bicycle,
    /// (b) a PENN on all exploration episodes pooled.
    Pooled,
    /// (c) a PENN on scripted high-speed driving.
    Scripted,
}

impl ModelKind {
    /// All three, in the order of the table.
    pub const ALL: [ModelKind; 3] = [ModelKind::Bicycle, ModelKind::Pooled, ModelKind::Scripted];

    /// Label in tables and figures.
    pub fn label(self) -> &'static str {
        match self {
            ModelKind::Bicycle => "(a) dynamic bicycle",
            ModelKind::Pooled => "(b) pooled PENN",
            ModelKind::Scripted => "(c) scripted-data PENN",
        }
    }
}
