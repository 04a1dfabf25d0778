//! Merging whatever cells a results folder holds into the figures, `summary.json`, the deploy
//! CSV and `REPORT.md`: our numbers beside the paper's claims, each claim marked supported or
//! not supported by this run.

use crate::config::ExperimentConfig;
use crate::deploy::{Trial, cells};
use crate::driver::Run;
use crate::explore::{Progress, sideslip};
use crate::figures;
use crate::hull::convex_hull;
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::{Context, Result};
use mppi::strategy::Exploration;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// One exploration cell found: its seed, method, progress and episodes (in iteration order).
pub struct Explored {
    /// The seed.
    pub seed: u64,
    /// The method.
    pub method: Exploration,
    /// Its progress.
    pub progress: Progress,
    /// Its episodes.
    pub runs: Vec<Run>,
}

/// Everything found in a results folder.
pub struct Collected {
    /// The exploration cells found, seed by seed, method by method.
    pub explored: Vec<Explored>,
    /// Deployment trials per method, every seed's, in cell order (seed, then iteration).
    pub trials: Vec<(Exploration, Vec<Trial>)>,
    /// The last Ours model's laps.
    pub showcase: Option<Run>,
    /// Cells not found (explore methods short of their iterations, deploy trials).
    pub missing: Vec<String>,
}

/// Reads every cell of `cfg` that exists in `store`.
///
/// # Errors
/// A file that exists but cannot be read or parsed.
pub fn collect(cfg: &ExperimentConfig, store: &Store) -> Result<Collected> {
    let mut c = Collected {
        explored: Vec::new(),
        trials: Vec::new(),
        showcase: None,
        missing: Vec::new(),
    };
    for (seed, m) in cfg.explore_cells() {
        match crate::explore::read_progress(cfg, store, seed, m)? {
            Some(p) => {
                if p.finished < cfg.explore.iterations {
                    c.missing.push(format!(
                        "explore {} seed {seed}: {} of {} iterations",
                        m.name(),
                        p.finished,
                        cfg.explore.iterations
                    ));
                }
                let mut runs = Vec::with_capacity(p.finished);
                for i in 1..=p.finished {
                    runs.push(read_json::<Run>(&store.run(seed, m, i))?.with_context(|| {
                        format!(
                            "explore {} seed {seed} lists iteration {i} but its episode is missing",
                            m.name()
                        )
                    })?);
                }
                c.explored.push(Explored {
                    seed,
                    method: m,
                    progress: p,
                    runs,
                });
            }
            None => c
                .missing
                .push(format!("explore {} seed {seed}: not started", m.name())),
        }
    }
    for &m in &cfg.methods {
        let mut ts = Vec::new();
        for cell in cells(cfg).into_iter().filter(|cell| cell.method == m) {
            match crate::deploy::read_trial(&store.trial(cell.seed, m, cell.iteration))? {
                Some(t) => ts.push(t),
                None => c.missing.push(format!(
                    "deploy {} seed {} model {}",
                    m.name(),
                    cell.seed,
                    cell.iteration
                )),
            }
        }
        if !ts.is_empty() {
            c.trials.push((m, ts));
        }
    }
    c.showcase = read_json::<Run>(&store.showcase())?;
    if c.showcase.is_none() && cfg.methods.contains(&Exploration::Ours) {
        c.missing.push("deploy showcase (last Ours model)".into());
    }
    Ok(c)
}

/// Per-method numbers behind the claims.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct MethodSummary {
    /// The method.
    pub method: String,
    /// Finished exploration iterations.
    pub iterations: usize,
    /// Transitions collected.
    pub transitions: usize,
    /// Final 5-D hull volume.
    pub hull_volume: f64,
    /// Area of the 2-D convex hull of all (β, r) collected [rad·rad/s].
    pub beta_r_area: f64,
    /// Largest |β| collected [rad].
    pub max_abs_sideslip: f64,
    /// Deployment trials found.
    pub trials: usize,
    /// Completed laps.
    pub laps: usize,
    /// Mean over trials of the mean speed cost [m²/s²].
    pub mean_speed_cost: f64,
    /// Trials that reached |β| > 0.3.
    pub sideslip_violations: usize,
    /// Mean lap time of completed laps [s].
    pub mean_lap_time: Option<f64>,
}

fn summaries(c: &Collected) -> Vec<MethodSummary> {
    let mut out: Vec<MethodSummary> = Vec::new();
    let entry = |m: Exploration, out: &mut Vec<MethodSummary>| -> usize {
        if let Some(i) = out.iter().position(|s| s.method == m.name()) {
            return i;
        }
        out.push(MethodSummary {
            method: m.name().into(),
            ..Default::default()
        });
        out.len() - 1
    };
    for e in c.explored.iter().filter(|e| e.seed == c.explored[0].seed) {
        let (m, p, runs) = (&e.method, &e.progress, &e.runs);
        let i = entry(*m, &mut out);
        let s = &mut out[i];
        s.iterations = p.finished;
        if let Some(last) = p.rows.last() {
            s.transitions = last.transitions;
            s.hull_volume = last.hull_volume;
        }
        let br: Vec<f64> = runs
            .iter()
            .flat_map(|r| r.samples.iter())
            .flat_map(|x| [sideslip(x.truth[0], x.truth[1]), x.truth[2] as f64])
            .collect();
        s.beta_r_area = convex_hull(&br, 2).volume;
        s.max_abs_sideslip = br.chunks_exact(2).map(|p| p[0].abs()).fold(0.0, f64::max);
    }
    for (m, ts) in &c.trials {
        let i = entry(*m, &mut out);
        let s = &mut out[i];
        s.trials = ts.len();
        s.laps = ts.iter().filter(|t| t.completed).count();
        s.mean_speed_cost = ts.iter().map(|t| t.speed_cost).sum::<f64>() / ts.len() as f64;
        s.sideslip_violations = ts.iter().filter(|t| t.sideslip_violation).count();
        let times: Vec<f64> = ts.iter().filter_map(|t| t.lap_time).collect();
        s.mean_lap_time = (!times.is_empty()).then(|| times.iter().sum::<f64>() / times.len() as f64);
    }
    out
}

/// A claim of the paper and what this run says about it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Claim {
    /// Experiment (Q1, Q2).
    pub experiment: String,
    /// The paper's claim.
    pub claim: String,
    /// Our numbers.
    pub ours: String,
    /// Supported (Some(true)), not supported (Some(false)), or not evaluable (None).
    pub supported: Option<bool>,
}

fn claims(cfg: &ExperimentConfig, c: &Collected, s: &[MethodSummary]) -> Vec<Claim> {
    let get = |m: Exploration| s.iter().find(|x| x.method == m.name());
    let explored = |m: Exploration| get(m).filter(|x| x.iterations == cfg.explore.iterations);
    let deployed = |m: Exploration| get(m).filter(|x| x.trials > 0);
    let mut out = Vec::new();
    let mut push = |exp: &str, claim: &str, ours: String, supported: Option<bool>| {
        out.push(Claim {
            experiment: exp.into(),
            claim: claim.into(),
            ours,
            supported,
        });
    };
    use Exploration::*;
    let na = || "not evaluated: cells missing".to_string();
    // Q1.
    match (explored(Ours), explored(Rn)) {
        (Some(o), Some(r)) => {
            let ratio =
                o.hull_volume.max(r.hull_volume) / o.hull_volume.min(r.hull_volume).max(f64::MIN_POSITIVE);
            push(
                "Q1",
                "Hull volume: Ours ≈ RN (within a factor 2)",
                format!(
                    "Ours {:.3e}, RN {:.3e} (ratio {ratio:.2})",
                    o.hull_volume, r.hull_volume
                ),
                Some(ratio <= 2.0),
            );
        }
        _ => push("Q1", "Hull volume: Ours ≈ RN (within a factor 2)", na(), None),
    }
    match (explored(Ours), explored(Rn), explored(Us)) {
        (Some(o), Some(r), Some(u)) => push(
            "Q1",
            "Hull volume: Ours and RN > US",
            format!(
                "min(Ours, RN) {:.3e}, US {:.3e}",
                o.hull_volume.min(r.hull_volume),
                u.hull_volume
            ),
            Some(o.hull_volume.min(r.hull_volume) > u.hull_volume),
        ),
        _ => push("Q1", "Hull volume: Ours and RN > US", na(), None),
    }
    match (explored(Us), explored(Jdrx)) {
        (Some(u), Some(j)) => push(
            "Q1",
            "Hull volume: US > JDRX",
            format!("US {:.3e}, JDRX {:.3e}", u.hull_volume, j.hull_volume),
            Some(u.hull_volume > j.hull_volume),
        ),
        _ => push("Q1", "Hull volume: US > JDRX", na(), None),
    }
    let all_explored: Vec<&MethodSummary> = cfg.methods.iter().filter_map(|&m| explored(m)).collect();
    match explored(Ours) {
        Some(o) if all_explored.len() == cfg.methods.len() && all_explored.len() > 1 => {
            let best = all_explored
                .iter()
                .filter(|x| x.method != "Ours")
                .map(|x| x.beta_r_area)
                .fold(0.0, f64::max);
            let list = all_explored
                .iter()
                .map(|x| format!("{} {:.3}", x.method, x.beta_r_area))
                .collect::<Vec<_>>()
                .join(", ");
            push(
                "Q1",
                "Ours covers the widest β–r region (area of the 2-D hull of (β, r))",
                format!("{list} rad²/s"),
                Some(o.beta_r_area >= best),
            );
        }
        _ => push(
            "Q1",
            "Ours covers the widest β–r region (area of the 2-D hull of (β, r))",
            na(),
            None,
        ),
    }
    // Q2.
    let all_deployed: Vec<&MethodSummary> = cfg.methods.iter().filter_map(|&m| deployed(m)).collect();
    match deployed(Ours) {
        Some(o) if all_deployed.len() == cfg.methods.len() && all_deployed.len() > 1 => {
            let best = all_deployed
                .iter()
                .filter(|x| x.method != "Ours")
                .map(|x| x.laps)
                .max()
                .unwrap_or(0);
            let list = all_deployed
                .iter()
                .map(|x| format!("{} {}/{}", x.method, x.laps, x.trials))
                .collect::<Vec<_>>()
                .join(", ");
            push(
                "Q2",
                "Ours completes the most laps",
                list,
                Some(o.laps >= best && o.laps > 0),
            );
        }
        _ => push("Q2", "Ours completes the most laps", na(), None),
    }
    match deployed(Jdrx) {
        Some(j) => push(
            "Q2",
            "JDRX completes no lap",
            format!("JDRX {}/{}", j.laps, j.trials),
            Some(j.laps == 0),
        ),
        None => push("Q2", "JDRX completes no lap", na(), None),
    }
    // US degrades after ~100 of 300 iterations: its completion rate after N/3 is below its
    // rate over (N/6, N/3], the models just before.
    let n = cfg.explore.iterations as f64;
    match c.trials.iter().find(|(m, _)| *m == Us) {
        Some((_, ts)) => {
            let rate = |lo: f64, hi: f64| {
                let sel: Vec<&Trial> = ts
                    .iter()
                    .filter(|t| (t.iteration as f64) > lo && (t.iteration as f64) <= hi)
                    .collect();
                (sel.iter().filter(|t| t.completed).count(), sel.len())
            };
            let (b, nb) = rate(n / 6.0, n / 3.0);
            let (a, na_) = rate(n / 3.0, n);
            let ours = format!(
                "US laps {b}/{nb} for models in ({:.0}, {:.0}], {a}/{na_} after",
                n / 6.0,
                n / 3.0
            );
            let supported = (nb > 0 && na_ > 0).then(|| (a as f64 / na_ as f64) < (b as f64 / nb as f64));
            push(
                "Q2",
                "US degrades after ~1/3 of the iterations (paper: ~100 of 300)",
                ours,
                supported,
            );
        }
        None => push(
            "Q2",
            "US degrades after ~1/3 of the iterations (paper: ~100 of 300)",
            na(),
            None,
        ),
    }
    match (deployed(Rn), deployed(Ours)) {
        (Some(r), Some(o)) => push(
            "Q2",
            "RN exceeds |β| > 0.3 more often than Ours",
            format!(
                "RN {}/{}, Ours {}/{} trials",
                r.sideslip_violations, r.trials, o.sideslip_violations, o.trials
            ),
            Some(r.sideslip_violations > o.sideslip_violations),
        ),
        _ => push("Q2", "RN exceeds |β| > 0.3 more often than Ours", na(), None),
    }
    out
}

/// Wall times of the invocations that wrote `timing*.json`.
/// "2nd", "3rd", "11th", "21st": the English ordinal of `k`.
pub fn ordinal(k: usize) -> String {
    let suffix = match (k % 10, k % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{k}{suffix}")
}

fn timings(store: &Store) -> Vec<(String, serde_json::Value)> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(&store.root) {
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("timing") && n.ends_with(".json"))
            .collect();
        names.sort();
        for n in names {
            if let Ok(Some(v)) = read_json::<serde_json::Value>(&store.root.join(&n)) {
                out.push((n, v));
            }
        }
    }
    out
}

/// The deploy trials as CSV.
pub fn trials_csv(c: &Collected) -> String {
    let mut s = String::from(
        "seed,method,iteration,completed,lap_time,progress,speed_cost,speed_cost_ci95,sideslip_violation,max_abs_sideslip,ending\n",
    );
    for (m, ts) in &c.trials {
        for t in ts {
            let ending = match &t.ending {
                crate::driver::Ending::Event(e) => {
                    e.split(['{', ' ', '(']).next().unwrap_or("Event").to_string()
                }
                other => format!("{other:?}"),
            };
            let _ = writeln!(
                s,
                "{},{},{},{},{},{:.4},{:.6},{:.6},{},{:.6},{}",
                t.seed,
                m.name(),
                t.iteration,
                t.completed,
                t.lap_time.map_or(String::new(), |x| format!("{x:.2}")),
                t.progress,
                t.speed_cost,
                t.speed_cost_ci95,
                t.sideslip_violation,
                t.max_abs_sideslip,
                ending
            );
        }
    }
    s
}

/// Writes the figures, `summary.json`, `deploy/trials.csv` and `REPORT.md` from what exists.
///
/// # Errors
/// Unreadable cells or unwritable files.
pub fn write(cfg: &ExperimentConfig, store: &Store) -> Result<Vec<Claim>> {
    let c = collect(cfg, store)?;
    for e in &c.explored {
        crate::explore::write_iterations_csv(store, e.seed, e.method, &e.progress, true)?;
    }
    let s = summaries(&c);
    let mut claims = claims(cfg, &c, &s);
    let (safe_trials, safe_missing) = crate::safe::collect(cfg, store)?;
    let safe_summary = crate::safe::summarize(cfg, &safe_trials);
    let mut figs: Vec<(&str, &str)> = Vec::new();
    if !c.explored.is_empty() {
        let first: Vec<&Explored> = c.explored.iter().filter(|e| e.seed == cfg.seed()).collect();
        let progress: Vec<(Exploration, Progress)> =
            first.iter().map(|e| (e.method, e.progress.clone())).collect();
        let runs: Vec<(Exploration, Vec<Run>)> = first.iter().map(|e| (e.method, e.runs.clone())).collect();
        figures::hull_volume(&store.figure("hull_volume.svg"), &progress)?;
        let shown: Vec<usize> = cfg
            .explore
            .coverage_iterations
            .iter()
            .copied()
            .filter(|&i| i <= cfg.explore.iterations)
            .collect();
        figures::coverage(&store.figure("coverage.svg"), &runs, &shown)?;
        figs.push((
            "hull_volume.svg",
            "Fig. volume: 5-D hull volume of the collected (x, u) per iteration",
        ));
        figs.push((
            "coverage.svg",
            "Fig. coverage: β–r of the data collected up to the shown iterations",
        ));
    }
    if !c.trials.is_empty() {
        let (bin, n) = (cfg.deploy.bin_iterations, cfg.explore.iterations);
        figures::lap_completions(&store.figure("lap_completions.svg"), &c.trials, bin, n)?;
        figures::speed_cost(&store.figure("speed_cost.svg"), &c.trials, n)?;
        figures::sideslip_violations(&store.figure("sideslip_violations.svg"), &c.trials, bin, n)?;
        write_bytes(
            &store.root.join("deploy").join("trials.csv"),
            trials_csv(&c).as_bytes(),
        )?;
        figs.push((
            "lap_completions.svg",
            "Fig. direct_inference (b): completed laps per bin",
        ));
        figs.push((
            "speed_cost.svg",
            "Fig. direct_inference (c): speed cost per model, 95 % CI",
        ));
        figs.push((
            "sideslip_violations.svg",
            "Fig. direct_inference (d): trials with |β| > 0.3",
        ));
    }
    if let Some(run) = &c.showcase {
        let world = cfg.deploy.track.build()?;
        figures::showcase(
            &store.figure("showcase.svg"),
            &world,
            run,
            cfg.deploy.showcase_laps,
        )?;
        figs.push((
            "showcase.svg",
            "Fig. direct_inference (a): the last Ours model's laps, coloured by speed",
        ));
    }
    let study: Option<crate::speed::Study> = read_json(&store.root.join("speed").join("study.json"))?;
    if let Some(st) = &study {
        figures::deploy_speed(
            &store.figure("deploy_speed.svg"),
            st,
            cfg.deploy.target_speed as f64,
        )?;
        figs.push((
            "deploy_speed.svg",
            "Deployment at speed: speed along the lap with each rollout model, chosen settings vs before",
        ));
    }
    let mut missing = c.missing.clone();
    let mut safe_text = String::new();
    if !safe_trials.is_empty() {
        crate::safe::write_outputs(store, &safe_summary)?;
        claims.extend(crate::safe::claims(&safe_summary));
        let mech: Option<crate::safe::Mechanism> =
            read_json(&store.root.join("safe").join("mechanism.json"))?;
        safe_text = crate::safe::markdown(cfg, &safe_summary, mech.as_ref());
        let world = crate::safe::course(cfg)?;
        figures::safe_paths(&store.figure("safe.svg"), cfg, &world, &safe_trials)?;
        figs.push((
            "safe.svg",
            "Fig. safe: each method's trials on the off-road course, coloured by roll² + pitch² rate (max over 3 s, normalized by the maximum of all trials)",
        ));
        figures::safe_uncertainty(&store.figure("safe_uncertainty.svg"), &safe_trials)?;
        figs.push((
            "safe_uncertainty.svg",
            "𝔘 of the executed action along the course, per method (mean over trials in 2 m bins)",
        ));
        missing.extend(safe_missing);
    } else if let Some(why) = read_json::<String>(&store.root.join("safe").join("skipped.json"))? {
        missing.push(format!("safe: not run — {why}"));
    } else {
        missing.push("safe: no trials yet".into());
    }
    let (wheeled, wheeled_missing) = crate::wheeled::collect(cfg, store)?;
    let mut wheeled_text = String::new();
    if !wheeled.is_empty() {
        let sums: Vec<crate::wheeled::DomainSummary> = wheeled.iter().map(|w| w.0.clone()).collect();
        claims.extend(crate::wheeled::claims(&sums));
        wheeled_text = crate::wheeled::markdown(cfg, &sums);
        for (sum, progress, run) in &wheeled {
            let name = sum.domain.name();
            let dc = crate::wheeled::domain_config(cfg, sum.domain)?;
            figures::hull_volume(
                &store.figure(&format!("wheeled_{name}_hull.svg")),
                &[(Exploration::Ours, progress.clone())],
            )?;
            if let Some(run) = run {
                let world = dc.deploy.track.build()?;
                figures::showcase(
                    &store.figure(&format!("wheeled_{name}.svg")),
                    &world,
                    run,
                    dc.deploy.showcase_laps,
                )?;
                figs.push((
                    match sum.domain {
                        crate::wheeled::Domain::Coulomb => "wheeled_coulomb.svg",
                        crate::wheeled::Domain::Mf => "wheeled_mf.svg",
                    },
                    match sum.domain {
                        crate::wheeled::Domain::Coulomb => {
                            "Fig. wheeled (c): the 1:5 robot's last model on the scaled track, Coulomb domain"
                        }
                        crate::wheeled::Domain::Mf => {
                            "Fig. wheeled (f): the 1:5 robot's last model on the scaled track, Magic-Formula domain"
                        }
                    },
                ));
            }
        }
    }
    missing.extend(wheeled_missing);
    let (ablated, ablate_missing) = crate::ablate::collect(cfg, store)?;
    let mut ablate_text = String::new();
    if !ablated.is_empty() {
        crate::ablate::write_outputs(store, &ablated)?;
        claims.extend(crate::ablate::claims(&ablated));
        ablate_text = crate::ablate::markdown(cfg, store, &ablated);
    }
    missing.extend(ablate_missing);
    let speed_summary = study.as_ref().map(|st| {
        serde_json::json!({
            "models": crate::speed::summarize(&st.models),
            "ablation": crate::speed::summarize(&st.ablation),
        })
    });
    write_json(
        &store.root.join("summary.json"),
        &serde_json::json!({ "config_hash": cfg.hash(), "methods": s, "claims": claims, "missing": missing, "speed": speed_summary, "safe": safe_summary, "ablate": ablated }),
    )?;
    let speed = study.as_ref().map_or(String::new(), |st| speed_markdown(cfg, st))
        + &safe_text
        + &wheeled_text
        + &ablate_text;
    let text = markdown(cfg, store, &s, &claims, &missing, &figs, &speed);
    write_bytes(&store.root.join("REPORT.md"), text.as_bytes())?;
    Ok(claims)
}

fn verdict(s: Option<bool>) -> &'static str {
    match s {
        Some(true) => "**supported**",
        Some(false) => "**not supported**",
        None => "not evaluated",
    }
}

fn markdown(
    cfg: &ExperimentConfig,
    store: &Store,
    s: &[MethodSummary],
    claims: &[Claim],
    missing: &[String],
    figs: &[(&str, &str)],
    speed: &str,
) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# Reproduction report\n");
    let _ = writeln!(
        m,
        "Preset `{}`, seed {}, config hash `{}` (the full configuration is in `config.json`). Vehicle `{}`; \
         {} exploration iterations of {} s, K = {} (explore) / {} (deploy); every {} model deployed.\n",
        cfg.preset,
        cfg.seed(),
        cfg.hash(),
        cfg.vehicle,
        cfg.explore.iterations,
        cfg.explore.episode_seconds,
        cfg.explore.samples,
        cfg.deploy.samples,
        match cfg.deploy.every {
            1 => "".to_string(),
            k => ordinal(k),
        }
    );
    let t = timings(store);
    if !t.is_empty() {
        let _ = writeln!(m, "Wall time of the invocations that wrote this folder:\n");
        for (name, v) in &t {
            let parts: Vec<String> = v
                .as_object()
                .map(|o| {
                    o.iter()
                        .filter_map(|(k, x)| x.as_f64().map(|f| format!("{k} {f:.0} s")))
                        .collect()
                })
                .unwrap_or_default();
            let _ = writeln!(m, "- `{name}`: {}", parts.join(", "));
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(m, "## The paper's claims\n");
    let _ = writeln!(
        m,
        "| Exp. | Paper's claim | This run | Verdict |\n|---|---|---|---|"
    );
    for c in claims {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} |",
            c.experiment,
            c.claim,
            c.ours,
            verdict(c.supported)
        );
    }
    let supported = claims.iter().filter(|c| c.supported == Some(true)).count();
    let evaluated = claims.iter().filter(|c| c.supported.is_some()).count();
    let _ = writeln!(
        m,
        "\n{supported} of {evaluated} evaluated claims are supported by this run."
    );
    if cfg.preset != "paper" {
        let _ = writeln!(
            m,
            "This is the `{}` preset: far fewer iterations and samples than the paper, so the verdicts say what this \
             small run shows, not what the paper's scale would show.",
            cfg.preset
        );
    }
    let _ = writeln!(m, "\n## Per method\n");
    let _ = writeln!(
        m,
        "| Method | Iterations | Transitions | Hull volume | β–r area [rad²/s] | max abs(β) [rad] | Laps / trials | Mean speed cost [m²/s²] | abs(β) > 0.3 trials | Mean lap time [s] |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for x in s {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {:.3e} | {:.3} | {:.3} | {}/{} | {:.2} | {} | {} |",
            x.method,
            x.iterations,
            x.transitions,
            x.hull_volume,
            x.beta_r_area,
            x.max_abs_sideslip,
            x.laps,
            x.trials,
            x.mean_speed_cost,
            x.sideslip_violations,
            x.mean_lap_time.map_or("–".to_string(), |t| format!("{t:.1}"))
        );
    }
    let _ = writeln!(
        m,
        "\nHull volume is in (m/s)²·(rad/s)·rad·(m/s) (v_x, v_y, r, steering-wheel angle, v_des), over the true states the vehicle visited (the 10 % observation noise would inflate a hull by its tails); β–r likewise."
    );
    m.push_str(speed);
    if !figs.is_empty() {
        let _ = writeln!(m, "\n## Figures\n");
        for (f, caption) in figs {
            let _ = writeln!(m, "- [{caption}](figures/{f})");
        }
    }
    if !missing.is_empty() {
        let _ = writeln!(
            m,
            "\n## Missing cells\n\nThese cells were not found; claims that need them are not evaluated.\n"
        );
        for x in missing {
            let _ = writeln!(m, "- {x}");
        }
    }
    let _ = writeln!(
        m,
        "\n## Data\n\n`explore/<method>/iterations.csv` (per iteration: transitions, episode statistics, hull volume, \
         training losses), `explore/<method>/models/` (every iteration's PENN), `deploy/trials.csv` (per trial: lap, \
         speed cost with 95 % CI, sideslip), `speed/models.csv` and `speed/ablation.csv` (per lap of the \
         deployment-at-speed study), `summary.json` (the numbers above)."
    );
    m
}

/// The deployment-at-speed section of REPORT.md.
fn speed_markdown(cfg: &ExperimentConfig, st: &crate::speed::Study) -> String {
    use crate::speed::{LAG_STEP, summarize, summary_table};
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
        c.rate_limits[0],
        c.rate_limits[1],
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
        crate::speed::HORIZON_STEPS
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
        for v in crate::speed::VARIANTS {
            let _ = writeln!(m, "| {} | {} |", v.name, v.suspect);
        }
        let _ = writeln!(m);
        let mut rows = summarize(&st.models);
        rows.retain(|r| r.variant == crate::speed::CHOSEN && cfg.speed.ablation_models.contains(&r.model));
        rows.extend(summarize(&st.ablation));
        m.push_str(&summary_table(&rows));
    }
    let _ = writeln!(
        m,
        "\nPer lap: `speed/models.csv`, `speed/ablation.csv`; traces in `speed/study.json`."
    );
    m
}

#[cfg(test)]
mod tests {
    use super::ordinal;

    #[test]
    fn ordinals_read_as_english() {
        let got: Vec<String> = [1, 2, 3, 4, 5, 11, 12, 13, 21, 22, 23, 101, 111]
            .map(ordinal)
            .to_vec();
        assert_eq!(
            got,
            [
                "1st", "2nd", "3rd", "4th", "5th", "11th", "12th", "13th", "21st", "22nd", "23rd", "101st",
                "111th"
            ]
        );
    }
}
