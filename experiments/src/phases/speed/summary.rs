//! The study's laps as CSV and as per-(model, variant) summaries.

use super::SpeedTrial;
use crate::config::ModelKind;
use serde::{Deserialize, Serialize};

/// Trials as CSV, one row per lap (corner speeds `;`-separated).
pub fn trials_csv(trials: &[SpeedTrial]) -> String {
    let mut s = String::from(
        "model,variant,lap,completed,lap_time_s,progress,mean_speed,corner_min_speeds,max_abs_beta,beta_fraction,mean_abs_dsteer,mean_abs_dvdes,mean_ess,ending\n",
    );
    for t in trials {
        let corners: Vec<String> = t.corner_min_speed.iter().map(|v| format!("{v:.3}")).collect();
        s.push_str(&format!(
            "{:?},{},{},{},{},{:.4},{:.4},{},{:.4},{:.4},{:.4},{:.4},{:.1},{}\n",
            t.model,
            t.variant,
            t.index,
            t.completed,
            t.lap_time.map_or(String::new(), |v| format!("{v:.2}")),
            t.progress,
            t.mean_speed,
            corners.join(";"),
            t.max_abs_sideslip,
            t.sideslip_fraction,
            t.mean_steer_change,
            t.mean_speed_change,
            t.mean_ess,
            t.ending.replace(',', ";")
        ));
    }
    s
}

/// One row of a summary table: the laps of one (model, variant) cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellSummary {
    /// The model.
    pub model: ModelKind,
    /// The variant.
    pub variant: String,
    /// Laps completed.
    pub completed: usize,
    /// Laps attempted.
    pub trials: usize,
    /// Mean lap time of the completed laps [s].
    pub lap_time: Option<f64>,
    /// Mean of the trials' mean speeds [m/s].
    pub mean_speed: f64,
    /// Mean over trials of the lowest speed in each sharp curve (curves reached by every
    /// trial) [m/s].
    pub corner_min_speed: Vec<f64>,
    /// Largest |β| of any trial [rad].
    pub max_abs_sideslip: f64,
    /// Mean |Δδ| per step [rad].
    pub mean_steer_change: f64,
    /// Mean |Δv_des| per step [m/s].
    pub mean_speed_change: f64,
    /// Mean ESS.
    pub mean_ess: f64,
    /// Mean progress along the lap.
    pub progress: f64,
}

/// Summaries per (model, variant), in first-appearance order.
pub fn summarize(trials: &[SpeedTrial]) -> Vec<CellSummary> {
    let mut keys: Vec<(ModelKind, String)> = Vec::new();
    for t in trials {
        if !keys.iter().any(|(m, v)| *m == t.model && *v == t.variant) {
            keys.push((t.model, t.variant.clone()));
        }
    }
    keys.into_iter()
        .map(|(model, variant)| {
            let ts: Vec<&SpeedTrial> = trials
                .iter()
                .filter(|t| t.model == model && t.variant == variant)
                .collect();
            let n = ts.len() as f64;
            let mean = |f: &dyn Fn(&SpeedTrial) -> f64| ts.iter().map(|t| f(t)).sum::<f64>() / n;
            let laps: Vec<f64> = ts.iter().filter_map(|t| t.lap_time).collect();
            let corners = ts.iter().map(|t| t.corner_min_speed.len()).min().unwrap_or(0);
            CellSummary {
                completed: laps.len(),
                trials: ts.len(),
                lap_time: (!laps.is_empty()).then(|| laps.iter().sum::<f64>() / laps.len() as f64),
                mean_speed: mean(&|t| t.mean_speed),
                corner_min_speed: (0..corners).map(|c| mean(&|t| t.corner_min_speed[c])).collect(),
                max_abs_sideslip: ts.iter().map(|t| t.max_abs_sideslip).fold(0.0, f64::max),
                mean_steer_change: mean(&|t| t.mean_steer_change),
                mean_speed_change: mean(&|t| t.mean_speed_change),
                mean_ess: mean(&|t| t.mean_ess),
                progress: mean(&|t| t.progress),
                model,
                variant,
            }
        })
        .collect()
}

/// A markdown table of summaries.
pub fn summary_table(rows: &[CellSummary]) -> String {
    let mut s = String::from(
        "| Model | Settings | Laps | Lap time [s] | Mean speed [m/s] | Min speed per sharp curve [m/s] | max abs(β) [rad] | abs(Δδ) per step [rad] | abs(Δv_des) per step [m/s] | ESS | Progress |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let corners: Vec<String> = r.corner_min_speed.iter().map(|v| format!("{v:.1}")).collect();
        s.push_str(&format!(
            "| {} | {} | {}/{} | {} | {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.0} | {:.2} |\n",
            r.model.label(),
            r.variant,
            r.completed,
            r.trials,
            r.lap_time.map_or("–".into(), |t| format!("{t:.1}")),
            r.mean_speed,
            if corners.is_empty() {
                "–".into()
            } else {
                corners.join(", ")
            },
            r.max_abs_sideslip,
            r.mean_steer_change,
            r.mean_speed_change,
            r.mean_ess,
            r.progress
        ));
    }
    s
}
