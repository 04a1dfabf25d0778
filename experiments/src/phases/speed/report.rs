//! The deployment-at-speed study's part of the report: its tables, the speed-along-the-lap
//! figure and `summary.json`'s `speed`.

use super::figures;
use super::{CHOSEN, HORIZON_STEPS, LAG_STEP, Study, VARIANTS, summarize, summary_table};
use crate::config::ExperimentConfig;
use crate::phases::phase::Report;
use crate::store::read_json;
use anyhow::Result;
use std::fmt::Write as _;

/// Draws the speed along the lap, adds the study's section and its summary.
///
/// # Errors
/// An unreadable `speed/study.json` or an unwritable figure.
pub fn report(r: &mut Report) -> Result<()> {
    let (cfg, store) = (r.cfg, r.store);
    let study: Option<Study> = read_json(&store.root.join("speed").join("study.json"))?;
    let Some(st) = &study else {
        return r.summarize("speed", serde_json::Value::Null);
    };
    figures::deploy_speed(
        &store.figure("deploy_speed.svg"),
        st,
        cfg.deploy.target_speed as f64,
    )?;
    r.figure(
        "deploy_speed.svg",
        "Deployment at speed: speed along the lap with each rollout model, chosen settings vs before",
    );
    r.sections.push(markdown(cfg, st));
    r.summarize(
        "speed",
        serde_json::json!({
            "models": summarize(&st.models),
            "ablation": summarize(&st.ablation),
        }),
    )
}

/// The deployment-at-speed section of REPORT.md.
pub fn markdown(cfg: &ExperimentConfig, st: &Study) -> String {
    let mut m = String::new();
    let c = &cfg.controller;
    let _ = writeln!(
        m,
        "\n## Deployment at speed: controller or model?\n\n\
         The deployment controller (SMPPI, T = {}, K = {}, target {:.1} m/s) drives the race track ({:.0} m, {} sharp \
         curves) with three rollout models: (a) a dynamic bicycle fitted to the vehicle in the simulator \
         (`speed/bicycle.json`), (b) a PENN trained on every exploration episode of this run pooled, (c) a PENN trained \
         on {:.0} minutes of scripted high-speed driving on the track. `chosen` is this run's configuration \
         (λ = {}, cross-term {} λ, rate bounds {} rad/s and {} m/s²); `before` the settings before the fix \
         (λ = 30, cross-term 0.01 λ, v_des rate bound 5 m/s²). Every lap has its own seed, shared across settings.\n",
        c.table.smppi_horizon,
        cfg.deploy.samples,
        cfg.deploy.target_speed,
        st.lap_length,
        st.sharp_curves.len(),
        cfg.speed.scripted.minutes,
        c.smppi_temperature,
        c.smppi_cross_term,
        cfg.action_limits().steer_rate,
        c.speed_rate_limit,
    );
    m.push_str(&summary_table(&summarize(&st.models)));
    for (kind, why) in &st.skipped {
        let _ = writeln!(m, "\n{} was left out: {why}.", kind.label());
    }
    let (v0, v1, steps) = LAG_STEP;
    let _ = writeln!(
        m,
        "\nOpen-loop speed response to a v_des step from {v0} to {v1} m/s (straight ahead; models: the mean of 64 rollouts):\n\n\
         | | after 0.5 s | 1 s | 2 s | {:.0} s |\n|---|---|---|---|---|",
        steps as f64 * cfg.controller.table.dt as f64
    );
    for l in &st.lag {
        let at = |k: usize| l.speed.get(k).map_or("–".to_string(), |v| format!("{v:.2}"));
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} |",
            l.who,
            at(5),
            at(10),
            at(20),
            at(steps)
        );
    }
    let _ = writeln!(
        m,
        "\nOpen-loop prediction of a held-out scripted drive over the deployment horizon ({} steps, 3.5 s), from every 25th step:\n\n\
         | Model | Position error [m] | Speed bias [m/s] | Starts |\n|---|---|---|---|",
        HORIZON_STEPS
    );
    for h in &st.horizon {
        let _ = writeln!(
            m,
            "| {} | {:.2} | {:+.2} | {} |",
            h.who, h.position_error, h.speed_bias, h.starts
        );
    }
    if !st.ablation.is_empty() {
        let _ = writeln!(m, "\n### Ablation: each suspect changed alone from `chosen`\n");
        let _ = writeln!(m, "| Variant | What changes |\n|---|---|");
        for v in VARIANTS {
            let _ = writeln!(m, "| {} | {} |", v.name, v.suspect);
        }
        let _ = writeln!(m);
        let mut rows = summarize(&st.models);
        rows.retain(|r| r.variant == CHOSEN && cfg.speed.ablation_models.contains(&r.model));
        rows.extend(summarize(&st.ablation));
        m.push_str(&summary_table(&rows));
    }
    let _ = writeln!(
        m,
        "\nPer lap: `speed/models.csv`, `speed/ablation.csv`; traces in `speed/study.json`."
    );
    m
}
