//! Q4, the same framework on the 1:5 wheeled robot (Experiments D, Fig. wheeled): in each of
//! two simulator domains, exploration with Ours (Q1) and direct deployment of its saved models
//! on the race track (Q2), then the last model's multi-lap run — changing nothing but the target
//! speed (15 km/h) and the worlds' scale (0.2).
//!
//! The paper's two simulators are stood in for by two tyre models of the `autorally` preset:
//! **Coulomb** (regularized rigid-contact friction, what Gazebo/ODE contact does; preset
//! `autorally-coulomb`) and **MF** (the Magic Formula, a PhysX-like slip model; preset
//! `autorally`). The robot's virtual steering wheel (a named value of its preset) has the
//! Defender's range, so the controllers' bounds and sampling variances keep their meaning.
//!
//! Each domain's results live in `wheeled/<domain>/`, laid out as a results folder of its own
//! (its `config.json` is the derived configuration): the same code explores and deploys there.

use crate::analysis::claims::Claim;
use crate::analysis::stats::Verdict;
use crate::config::{Domain, ExperimentConfig};
use crate::drive::Run;
use crate::phases::deploy::{self, Trial};
use crate::phases::explore::{self, Progress};
use crate::phases::phase::{Invocation, Phase, PhaseInfo, Ran, Report};
use crate::store::cells::Cells;
use crate::store::{Shard, Store, read_json, write_json};
use anyhow::{Context, Result, bail};
use indicatif::ProgressBar;
use mppi::strategy::Exploration;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The configuration a domain runs: `cfg` with the robot of the domain, Ours only, the target
/// speed and the worlds' scale of Q4 — nothing else changed.
///
/// # Errors
/// The scaled worlds are invalid (a vehicle preset the worlds cannot be scaled for).
pub fn domain_config(cfg: &ExperimentConfig, d: Domain) -> Result<ExperimentConfig> {
    let w = &cfg.wheeled;
    let mut c = cfg.clone();
    c.vehicle = d.vehicle().into();
    c.methods = vec![Exploration::Ours];
    c.seeds = vec![cfg.seed()];
    c.explore.iterations = w.iterations;
    c.explore.coverage_iterations.retain(|&i| i <= w.iterations);
    c.explore.target_speed = w.target_speed;
    c.explore.field = cfg.explore.field.scaled(w.scale);
    c.deploy.target_speed = w.target_speed;
    c.deploy.track = cfg.deploy.track.scaled(w.scale);
    c.deploy.showcase_laps = w.showcase_laps;
    c.validate().with_context(|| {
        format!(
            "the {} domain's configuration (worlds scaled by {})",
            d.name(),
            w.scale
        )
    })?;
    Ok(c)
}

/// The results folder of a domain.
pub fn store(root: &Store, d: Domain) -> Store {
    Store::new(&root.root.join("wheeled").join(d.name()))
}

/// Runs one domain: exploration (resumable), deployment of every `deploy.every`-th model, the
/// showcase laps.
///
/// # Errors
/// A folder of another configuration (the other domain's, say), failed runs and writes.
pub fn run_domain(
    cfg: &ExperimentConfig,
    root: &Store,
    d: Domain,
    resume: bool,
    bar: &ProgressBar,
) -> Result<()> {
    let dc = domain_config(cfg, d)?;
    let st = store(root, d);
    match read_json::<ExperimentConfig>(&st.config())? {
        Some(old) if old.hash() != dc.hash() => bail!(
            "{} holds the results of another configuration (another domain's or run's): remove it or use another --out",
            st.root.display()
        ),
        Some(_) => {}
        None => write_json(&st.config(), &dc)?,
    }
    // Models of another configuration (copied from the other domain) are refused here.
    let seed = dc.seed();
    explore::read_progress(&dc, &st, seed, Exploration::Ours)?;
    bar.set_message(format!("{}: exploring", d.name()));
    let p = explore::run_method(
        &dc,
        &st,
        seed,
        Exploration::Ours,
        resume,
        None,
        &ProgressBar::hidden(),
    )?;
    anyhow::ensure!(p.finished == dc.explore.iterations, "exploration stopped early");
    bar.set_message(format!("{}: deploying", d.name()));
    let cells = Cells {
        shard: Shard::ALL,
        resume,
    };
    deploy::run_cells(&dc, &st, cells, &ProgressBar::hidden())?;
    bar.set_message(format!("{}: {} laps", d.name(), dc.deploy.showcase_laps));
    deploy::run_showcase(&dc, &st, resume)?;
    Ok(())
}

/// One domain's numbers.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DomainSummary {
    /// The domain.
    pub domain: Domain,
    /// Exploration iterations finished.
    pub iterations: usize,
    /// Hull volume after the first and the last iteration.
    pub hull_first: f64,
    /// After the last.
    pub hull_last: f64,
    /// Deployed models that completed a lap, of those deployed.
    pub deployed_laps: usize,
    /// Deployed models.
    pub deployed: usize,
    /// Laps of the last model's run, of those requested.
    pub showcase_laps: usize,
    /// Requested.
    pub showcase_requested: usize,
    /// Mean speed of the last model's run [m/s].
    pub mean_speed: f64,
    /// Times |β| rose above 0.3 rad in the last model's run.
    pub sideslip_events: usize,
    /// Off-track endings (last model's run and deployed trials).
    pub off_track: usize,
    /// How the last model's run ended.
    pub ending: String,
}

/// One domain's summary, exploration progress and last model's laps (if run).
pub type DomainResults = (DomainSummary, Progress, Option<Run>);

/// What exists of each domain, summarized, and the cells missing.
///
/// # Errors
/// Unreadable or inconsistent files.
pub fn collect(cfg: &ExperimentConfig, root: &Store) -> Result<(Vec<DomainResults>, Vec<String>)> {
    let mut out = Vec::new();
    let mut missing = Vec::new();
    for &d in &cfg.wheeled.domains {
        let st = store(root, d);
        if !st.progress(cfg.seed(), Exploration::Ours).exists() {
            // Not run: its derived configuration is not even checked (a run that never asks
            // for Q4 may use worlds too small to scale).
            missing.push(format!("wheeled {}: not started", d.name()));
            continue;
        }
        let dc = domain_config(cfg, d)?;
        let Some(p) = explore::read_progress(&dc, &st, dc.seed(), Exploration::Ours)? else {
            missing.push(format!("wheeled {}: not started", d.name()));
            continue;
        };
        let mut trials: Vec<Trial> = Vec::new();
        for c in deploy::cells(&dc) {
            match deploy::read_trial(&st.trial(c.seed, c.method, c.iteration))? {
                Some(t) => trials.push(t),
                None => missing.push(format!("wheeled {} deploy model {}", d.name(), c.iteration)),
            }
        }
        let run = read_json::<Run>(&st.showcase())?;
        if run.is_none() {
            missing.push(format!("wheeled {}: the last model's laps", d.name()));
        }
        let speeds: Vec<f64> = run.iter().flat_map(|r| &r.samples).map(|s| s.speed()).collect();
        let mut events = 0;
        let mut above = false;
        for s in run.iter().flat_map(|r| &r.samples) {
            let now = s.sideslip().abs() > 0.3;
            events += (now && !above) as usize;
            above = now;
        }
        let off = |e: &crate::drive::Ending| matches!(e.event(), Some(vehicle_sim::Event::OutOfBounds));
        out.push((
            DomainSummary {
                domain: d,
                iterations: p.finished,
                hull_first: p.rows.first().map_or(0.0, |r| r.hull_volume),
                hull_last: p.rows.last().map_or(0.0, |r| r.hull_volume),
                deployed_laps: trials.iter().filter(|t| t.completed).count(),
                deployed: trials.len(),
                showcase_laps: run.as_ref().map_or(0, |r| r.laps.len()),
                showcase_requested: dc.deploy.showcase_laps,
                mean_speed: speeds.iter().sum::<f64>() / speeds.len().max(1) as f64,
                sideslip_events: events,
                off_track: run.as_ref().is_some_and(|r| off(&r.ending)) as usize
                    + trials.iter().filter(|t| off(&t.ending)).count(),
                ending: run.as_ref().map_or("–".into(), |r| r.ending.label()),
            },
            p,
            run,
        ));
    }
    Ok((out, missing))
}

/// The claims of Q4, one per domain.
pub fn claims(s: &[DomainSummary]) -> Vec<Claim> {
    s.iter()
        .map(|x| {
            let explores = x.hull_last > 2.0 * x.hull_first && x.hull_first > 0.0;
            // The hull either grew or did not (one run, no sampling question); the last model
            // laps the track (every requested lap), or fails to (no lap), or does in part.
            let verdict = if !explores || x.showcase_laps == 0 {
                Verdict::Contradicted
            } else if x.showcase_laps == x.showcase_requested {
                Verdict::Supported
            } else {
                Verdict::Inconclusive
            };
            Claim {
                experiment: "Q4".into(),
                claim: format!(
                    "{} domain: the framework, unchanged, explores (hull volume grows more than 2×) and then laps the track (all laps of the last model)",
                    x.domain.name()
                ),
                ours: format!(
                    "hull {:.2e} → {:.2e}; {}/{} laps at {:.2} m/s (target {:.2}); deployed models {}/{} laps",
                    x.hull_first,
                    x.hull_last,
                    x.showcase_laps,
                    x.showcase_requested,
                    x.mean_speed,
                    15.0 / 3.6,
                    x.deployed_laps,
                    x.deployed
                ),
                statistics: format!(
                    "one run: contradicted if the hull grows ≤ 2× or the last model completes no lap, inconclusive if some of its {} laps; deployed models' lap rate {}",
                    x.showcase_requested,
                    crate::analysis::claims::rate(x.deployed_laps, x.deployed)
                ),
                verdict,
            }
        })
        .collect()
}

/// The Q4 section of REPORT.md.
pub fn markdown(cfg: &ExperimentConfig, s: &[DomainSummary]) -> String {
    let w = &cfg.wheeled;
    let mut m = String::new();
    let _ = writeln!(
        m,
        "\n## Q4: the 1:5 wheeled robot\n\n\
         Ours explores {} iterations on the field scaled by {} and the deployment controller drives the scaled race track, \
         target {:.0} km/h in both; nothing else changed. Domains: `coulomb` (regularized Coulomb tyre contact, the \
         Gazebo stand-in) and `mf` (Magic-Formula tyres, the Isaac Sim stand-in).\n",
        w.iterations,
        w.scale,
        w.target_speed * 3.6
    );
    let _ = writeln!(
        m,
        "| Domain | Hull volume, first → last iteration | Deployed models with a lap | Last model: laps | Mean speed [m/s] (target {:.2}) | abs(β) > 0.3 events | Off-track | Ending |\n|---|---|---|---|---|---|---|---|",
        w.target_speed
    );
    for x in s {
        let _ = writeln!(
            m,
            "| {} | {:.3e} → {:.3e} | {}/{} | {}/{} | {:.2} | {} | {} | {} |",
            x.domain.name(),
            x.hull_first,
            x.hull_last,
            x.deployed_laps,
            x.deployed,
            x.showcase_laps,
            x.showcase_requested,
            x.mean_speed,
            x.sideslip_events,
            x.off_track,
            x.ending
        );
    }
    let _ = writeln!(
        m,
        "\nPer domain: `wheeled/<domain>/explore/Ours/iterations.csv`, `wheeled/<domain>/deploy/`, figures \
         `figures/wheeled_<domain>.svg` (the last model's laps) and `figures/wheeled_<domain>_hull.svg`."
    );
    m
}

/// Adds Q4's claims and section, and draws each domain's hull and last model's laps; shares
/// the [`DomainSummary`]s.
///
/// # Errors
/// Unreadable cells or unwritable figures.
pub fn report(r: &mut Report) -> Result<()> {
    let (cfg, store) = (r.cfg, r.store);
    let (wheeled, missing) = collect(cfg, store)?;
    let sums: Vec<DomainSummary> = wheeled.iter().map(|w| w.0.clone()).collect();
    if !wheeled.is_empty() {
        r.claims.extend(claims(&sums));
        r.sections.push(markdown(cfg, &sums));
        for (sum, progress, run) in &wheeled {
            let name = sum.domain.name();
            let dc = domain_config(cfg, sum.domain)?;
            explore::figures::hull_volume(
                &store.figure(&format!("wheeled_{name}_hull.svg")),
                &[(Exploration::Ours, vec![progress])],
            )?;
            if let Some(run) = run {
                let world = dc.deploy.track.build()?;
                let file = format!("wheeled_{name}.svg");
                deploy::figures::showcase(&store.figure(&file), &world, run, dc.deploy.showcase_laps)?;
                let (panel, label) = match sum.domain {
                    Domain::Coulomb => ("c", "Coulomb"),
                    Domain::Mf => ("f", "Magic-Formula"),
                };
                r.figure(
                    file,
                    format!(
                        "Fig. wheeled ({panel}): the 1:5 robot's last model on the scaled track, {label} domain"
                    ),
                );
            }
        }
    }
    r.missing.extend(missing);
    r.put(sums);
    Ok(())
}

/// Q4 as a phase: one cell per simulator domain, each a results folder of its own.
pub struct Wheeled;

impl Phase for Wheeled {
    fn info(&self) -> &'static PhaseInfo {
        &PhaseInfo {
            name: "wheeled",
            help: "Q4: Ours explores and its models deploy on the 1:5 robot in two simulator domains (`--domain coulomb|mf|both`), target 15 km/h, worlds scaled by 0.2.",
            config_section: "wheeled",
            counts: "domain(s)",
        }
    }
    fn check(&self, inv: &Invocation) -> Result<()> {
        // Each domain's derived configuration (the scaled worlds) is valid, before any work.
        for &d in &inv.cfg.wheeled.domains {
            domain_config(inv.cfg, d)?;
        }
        Ok(())
    }
    fn steps(&self, inv: &Invocation) -> usize {
        inv.cells.mine(&inv.cfg.wheeled.domains).len()
    }
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran> {
        // A domain resumes inside (its exploration and trials): it is never skipped whole.
        inv.cells
            .run(
                &inv.cfg.wheeled.domains,
                bar,
                |_| Ok(false),
                |_| Ok(Some(())),
                |d| d.name().to_string(),
                |_, &d| run_domain(inv.cfg, inv.store, d, inv.cells.resume, bar),
            )
            .map(Ran::done)
    }
    fn report(&self, r: &mut Report) -> Result<()> {
        report(r)
    }
}
