//! The paper's methods as named presets, with the values of Table I and Experiments A–C.
//!
//! Table I's numbers and the methods' weights are declared here with their source (the
//! experiments copy them into their configuration, which also holds the controller settings
//! beyond Table I: the deployment temperature, the cross-term fractions, the rate bounds);
//! λ = 10 is the SMPPI reference implementation's example temperature, and the
//! information-theoretic noise cross-term λ uᵀΣ⁻¹ε is the only control cost unless R is set
//! (the reference leaves the explicit quadratic action cost at 0).

use crate::costs::UncertaintyTerm;
use crate::penn_dynamics::UncertaintyKind;
use serde::{Deserialize, Serialize};

/// Exploration methods of Q1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Exploration {
    /// Ours: MPPI, T = 10, information gain −w_D·JRD, w_D = 100.
    Ours,
    /// Uncertainty sampling instead of JRD, w_D = 100.
    #[serde(rename = "US")]
    Us,
    /// Reactive: JRD with T = 1.
    #[serde(rename = "JDRX")]
    Jdrx,
    /// Random noise: no information gain; N(0, Σ) added to the executed action.
    #[serde(rename = "RN")]
    Rn,
}

/// Deployment methods of Q3 (Q2 uses [`Deployment::Un`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Deployment {
    /// Uncertainty-neutral.
    Un,
    /// Naive penalty, eq. (14), w₁ = 1000.
    Np,
    /// Hybrid, eq. (15), w₁ = 1000, w₂ = 10000, ξ = 0.15.
    Hybrid,
    /// Conservative, eq. (15), w₁ = 0, w₂ = 10000, ξ = 0.02.
    Conservative,
}

/// Controller numbers shared by the presets (Table I). Its K = 5000 is not here: each
/// controller's K is its own configuration's ([`crate::MppiConfig::num_samples`]), set where a
/// caller builds that controller, so a configuration shows the K its controllers use.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableI {
    /// MPPI horizon T = 10.
    pub mppi_horizon: usize,
    /// SMPPI horizon T = 35.
    pub smppi_horizon: usize,
    /// MPPI sampling variance diag(4.0, 3.0).
    pub mppi_variance: [f32; 2],
    /// SMPPI sampling variance of the derivatives diag(1.6, 0.4).
    pub smppi_variance: [f32; 2],
    /// SMPPI smoothing weight ω = diag(0.4, 0.1).
    pub smoothing: [f32; 2],
    /// Δt = Δi = 0.1 s.
    pub dt: f32,
    /// λ = 10 (SMPPI reference examples).
    pub temperature: f32,
}

impl Default for TableI {
    fn default() -> Self {
        TableI {
            mppi_horizon: 10,
            smppi_horizon: 35,
            mppi_variance: [4.0, 3.0],
            smppi_variance: [1.6, 0.4],
            smoothing: [0.4, 0.1],
            dt: 0.1,
            temperature: 10.0,
        }
    }
}

/// Everything an exploration method changes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExplorationPreset {
    /// Horizon T.
    pub horizon: usize,
    /// The cost's uncertainty term.
    pub term: UncertaintyTerm,
    /// What the dynamics computes.
    pub uncertainty: UncertaintyKind,
    /// Standard deviations of noise added to the executed action (RN only).
    pub execution_noise: Option<[f32; 2]>,
}

impl Exploration {
    /// All four, in the paper's order.
    pub const ALL: [Exploration; 4] = [
        Exploration::Ours,
        Exploration::Us,
        Exploration::Jdrx,
        Exploration::Rn,
    ];

    /// The method of a short name (case-insensitive).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(name))
    }

    /// Short name (as in the paper's figures).
    pub fn name(self) -> &'static str {
        match self {
            Exploration::Ours => "Ours",
            Exploration::Us => "US",
            Exploration::Jdrx => "JDRX",
            Exploration::Rn => "RN",
        }
    }

    /// The preset, w_D = 100 for Ours and US.
    pub fn preset(self, table: &TableI) -> ExplorationPreset {
        let info = UncertaintyTerm::InfoGain { weight: 100.0 };
        match self {
            Exploration::Ours => ExplorationPreset {
                horizon: table.mppi_horizon,
                term: info,
                uncertainty: UncertaintyKind::Jrd,
                execution_noise: None,
            },
            Exploration::Us => ExplorationPreset {
                horizon: table.mppi_horizon,
                term: info,
                uncertainty: UncertaintyKind::Sampling,
                execution_noise: None,
            },
            Exploration::Jdrx => ExplorationPreset {
                horizon: 1,
                term: info,
                uncertainty: UncertaintyKind::Jrd,
                execution_noise: None,
            },
            Exploration::Rn => ExplorationPreset {
                horizon: table.mppi_horizon,
                term: UncertaintyTerm::None,
                uncertainty: UncertaintyKind::None,
                execution_noise: Some([table.mppi_variance[0].sqrt(), table.mppi_variance[1].sqrt()]),
            },
        }
    }
}

impl Deployment {
    /// All four, in the paper's order.
    pub const ALL: [Deployment; 4] = [
        Deployment::Un,
        Deployment::Np,
        Deployment::Hybrid,
        Deployment::Conservative,
    ];

    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            Deployment::Un => "UN",
            Deployment::Np => "NP",
            Deployment::Hybrid => "Hybrid",
            Deployment::Conservative => "Conservative",
        }
    }

    /// The cost term and the dynamics' uncertainty (uncertainty sampling for every penalty).
    pub fn preset(self) -> (UncertaintyTerm, UncertaintyKind) {
        match self {
            Deployment::Un => (UncertaintyTerm::None, UncertaintyKind::None),
            Deployment::Np => (
                UncertaintyTerm::Naive { weight: 1000.0 },
                UncertaintyKind::Sampling,
            ),
            Deployment::Hybrid => (
                UncertaintyTerm::Hybrid {
                    weight: 1000.0,
                    hard_weight: 10_000.0,
                    threshold: 0.15,
                },
                UncertaintyKind::Sampling,
            ),
            Deployment::Conservative => (
                UncertaintyTerm::Hybrid {
                    weight: 0.0,
                    hard_weight: 10_000.0,
                    threshold: 0.02,
                },
                UncertaintyKind::Sampling,
            ),
        }
    }
}
