//! The REPORT's Units section and `explore/bonus.csv`: the magnitudes the paper's weights and
//! thresholds rely on, measured in the paper's space.
//!
//! The paper uses w_D = 100 for both Ours' JRD and US's uncertainty sampling "since the
//! quantified information gain in both methods is of similar magnitude", and thresholds
//! ξ = 0.02 (Conservative) and 0.15 (Hybrid) on 𝔘. Both numbers live in the space of the first
//! author's code, the scaled next-state residual Δx̃ = ẋ·Δt/s with s = (10 m/s, 5 m/s,
//! 1 rad/s) ([`penn::ResidualSpace`]); this section shows where ours fall in it: per method, the
//! medians of both measures along the exploration episodes (each iteration's median over its
//! executed steps, under the model that drove it: [`crate::phases::explore::bonus_medians`]), and Q3's
//! 𝔘 per terrain class against the thresholds ([`crate::phases::safe::Mechanism`]).

use crate::analysis::stats::median;
use crate::config::ExperimentConfig;
use crate::phases::explore::report::Explored;
use crate::phases::safe::Mechanism;
use crate::render::markdown::table;
use crate::store::{Store, write_bytes};
use anyhow::Result;
use std::fmt::Write as _;

/// `explore/bonus.csv`: one row per (seed, method, iteration) with both medians.
pub fn bonus_csv(explored: &[Explored]) -> String {
    let mut s = String::from("seed,method,iteration,jrd_median,sampling_median\n");
    for e in explored {
        for r in &e.progress.rows {
            let _ = writeln!(
                s,
                "{},{},{},{},{}",
                e.seed,
                e.method.name(),
                r.iteration,
                crate::phases::explore::sci_cell(r.jrd_median),
                crate::phases::explore::sci_cell(r.sampling_median)
            );
        }
    }
    s
}

/// The median over every seed's iterations after the first (the first episode is driven by an
/// untrained model) of one per-iteration median, for one method.
fn pooled(explored: &[Explored], method: mppi::strategy::Exploration, jrd: bool) -> Option<f64> {
    let v: Vec<f64> = explored
        .iter()
        .filter(|e| e.method == method)
        .flat_map(|e| e.progress.rows.iter().skip(1))
        .filter_map(|r| if jrd { r.jrd_median } else { r.sampling_median })
        .collect();
    median(&v)
}

/// Writes `explore/bonus.csv` (when there is exploration) and returns the Units section.
///
/// # Errors
/// The write.
pub fn write(
    cfg: &ExperimentConfig,
    store: &Store,
    explored: &[Explored],
    mech: Option<&Mechanism>,
) -> Result<String> {
    let mut m = String::new();
    let s = &cfg.penn.state_scale;
    let _ = writeln!(
        m,
        "\n## Units\n\nObservation noise: {} (the first author's `inject_sensor_noise`; the paper's \"10 %\" is 10 % of each \
         component's range, 3σ, doubled). The uncertainty measures and the appendix's RMSEs are taken in the paper's space, \
         the scaled next-state residual Δx̃ = ẋ·Δt/s with s = ({} m/s, {} m/s, {} rad/s), Δt = {} s, as the authors' \
         network predicts it (`penn::ResidualSpace`); the JRD is the same number in every per-component scale. The network itself trains on ẋ \
         standardized by its training split (an affine map of Δx̃ per component, so the Gaussian NLL has the same optimum).",
        cfg.explore.noise, s[0], s[1], s[2], cfg.penn.dt,
    );
    if let vehicle_sim::NoiseModel::Additive { std } = cfg.explore.noise {
        // A target Δx̃ = (x̃_{t+1} − x̃_t)/s carries both readings' noise: variance 2(σ/s)².
        let floor: f64 = (0..3).map(|d| 2.0 * (std[d] / s[d]).powi(2)).sum();
        let _ = writeln!(
            m,
            "The noise alone puts Σ_d 2(σ_d/s_d)² = {floor:.4} of variance into every target Δx̃ (both readings of a \
             step are noisy): the aleatoric part a well-fitted model predicts everywhere, the floor of 𝔘."
        );
    }
    if !explored.is_empty() {
        write_bytes(
            &store.root.join("explore").join("bonus.csv"),
            bonus_csv(explored).as_bytes(),
        )?;
        let _ = writeln!(
            m,
            "\n**Exploration bonuses.** Per method, the median over its iterations after the first (all seeds) of each \
             episode's median JRD and 𝔘 along its executed steps, under the model that drove it (per iteration: \
             `explore/bonus.csv`). The paper weights Ours' JRD and US's 𝔘 both by w_D = 100 \"since the quantified \
             information gain in both methods is of similar magnitude\".\n"
        );
        let head = ["Method", "median JRD", "median 𝔘"].map(String::from);
        let fmt = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{x:.4}"));
        let rows = cfg
            .methods
            .iter()
            .filter(|&&me| explored.iter().any(|e| e.method == me))
            .map(|&me| {
                vec![
                    me.name().to_string(),
                    fmt(pooled(explored, me, true)),
                    fmt(pooled(explored, me, false)),
                ]
            });
        table(&mut m, &head, rows);
        use mppi::strategy::Exploration::{Ours, Us};
        if let (Some(j), Some(u)) = (pooled(explored, Ours, true), pooled(explored, Us, false)) {
            let _ = writeln!(
                m,
                "\nOurs' JRD / US's 𝔘 = {:.2}: {}.",
                j / u,
                if (0.1..=10.0).contains(&(j / u)) {
                    "the same order of magnitude, as the paper's shared w_D assumes"
                } else {
                    "not the same order of magnitude: one shared w_D weights the two bonuses differently"
                }
            );
        }
    }
    if let Some(k) = mech {
        let _ = writeln!(
            m,
            "\n**Q3's 𝔘 per terrain.** The terrain-aware model of Q3 driving along the route at {:.1} m/s (patches every \
             metre, at 0, ±2, ±4 and ±6 m from the centreline, classed by the scenario feature under them; `noise`: 16 \
             patches of the training noise): 𝔘's expectation (its aleatoric part, the members' mean predicted variance, \
             plus its epistemic part, the members' disagreement, summed over the three components), the 90th percentile \
             of single draws of eq. (5) ({} per patch), and the share of single draws above each threshold.\n",
            k.speed,
            crate::phases::safe::MECHANISM_DRAWS
        );
        m.push_str(&crate::phases::safe::mechanism_table(k));
    }
    Ok(m)
}
