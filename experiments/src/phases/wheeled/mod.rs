//! Q4, the same framework on the 1:5 wheeled robot (Experiments D, Fig. wheeled): in each of
//! two simulator domains, exploration with Ours (Q1) and direct deployment of its saved models
//! on the race track (Q2), then the last model's multi-lap run — changing nothing but the target
//! speed (15 km/h) and the worlds' scale (0.2).
//!
//! The paper's two simulators are stood in for by two tyre models of the `autorally` preset:
//! **Coulomb** (regularized rigid-contact friction, what Gazebo/ODE contact does; preset
//! `autorally-coulomb`) and **MF** (the Magic Formula, a PhysX-like slip model; preset
//! `autorally`). The robot's virtual steering wheel (a named value of its preset) has the
//! Defender's range, so Table I's sampling variances keep their meaning; its steering limits are
//! its servo's ([`crate::config::ActionLimits`]).
//!
//! Before any model is judged, the oracle gate ([`oracle`]) drives the track over a dynamic
//! bicycle fitted to the robot: if the controller cannot lap it over a good model, the lap claim
//! is "not testable". The verdict reads the last model's `showcase_laps` laps (the paper's 10):
//! supported at ≥ [`SUPPORTED_SHARE`] of them, contradicted at ≤ [`CONTRADICTED_SHARE`].
//!
//! Each domain's results live in `wheeled/<domain>/`, laid out as a results folder of its own
//! (its `config.json` is the derived configuration): the same code explores and deploys there.

pub mod oracle;

use crate::analysis::claims::Claim;
use crate::analysis::stats::{Verdict, wilson};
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

/// Share of the last model's laps at or above which the lap claim is supported (9 of 10).
pub const SUPPORTED_SHARE: f64 = 0.9;
/// Share at or below which it is contradicted, when the oracle laps (5 of 10).
pub const CONTRADICTED_SHARE: f64 = 0.5;

/// The configuration a domain runs: `cfg` with the robot of the domain, Ours only, the target
/// speed and the worlds' scale of Q4 — nothing else changed in the framework. The simulated
/// sensors' noise follows the robot: an additive σ is a share of each component's range, and the
/// robot's velocities are the Defender's × V = `wheeled.target_speed / deploy.target_speed` (1/3)
/// and its yaw rates × V / `wheeled.scale` (5/3): σ = (0.2 m/s, 0.1 m/s, 0.1 rad/s) for the
/// paper's noise. With the Defender's σ (0.6 m/s on v_x is 15 % of the robot's speed) the oracle
/// left the track after 2 and 5 of 10 laps; with the scaled σ it drove 10 of 10 in both domains.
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
    let speed = w.target_speed as f64 / cfg.deploy.target_speed as f64;
    c.explore.noise = cfg.explore.noise.scaled(speed, speed / w.scale);
    c.explore.field = cfg.explore.field.scaled(w.scale);
    c.deploy.target_speed = w.target_speed;
    c.deploy.track = cfg.deploy.track.scaled(w.scale);
    c.deploy.last_model_laps = w.showcase_laps;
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

/// Runs one domain: the oracle gate, exploration (resumable), deployment of every
/// `deploy.every`-th model, the last model's laps.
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
    bar.set_message(format!("{}: oracle laps", d.name()));
    oracle::run(&dc, &st, resume)?;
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
    bar.set_message(format!(
        "{}: deploying (the last model {} laps)",
        d.name(),
        dc.deploy.last_model_laps
    ));
    let cells = Cells {
        shard: Shard::ALL,
        resume,
    };
    deploy::run_cells(&dc, &st, cells, &ProgressBar::hidden())?;
    Ok(())
}

/// One domain's numbers.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DomainSummary {
    /// The domain.
    pub domain: Domain,
    /// Exploration iterations finished.
    pub iterations: usize,
    /// Hull volume after the first iteration.
    pub hull_first: f64,
    /// After the iteration two thirds of the way (the start of the last third).
    pub hull_two_thirds: f64,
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
    /// The oracle gate, if it ran.
    pub oracle: Option<oracle::OracleGate>,
}

/// One domain's summary, exploration progress, last model's laps and oracle's laps (if run).
pub type DomainResults = (DomainSummary, Progress, Option<Run>, Option<Run>);

/// Times |β| rises above 0.3 rad in a run.
fn sideslip_events(run: Option<&Run>) -> usize {
    let mut events = 0;
    let mut above = false;
    for s in run.iter().flat_map(|r| &r.samples) {
        let now = s.sideslip().abs() > 0.3;
        events += (now && !above) as usize;
        above = now;
    }
    events
}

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
        let run = read_json::<Run>(&st.laps(dc.seed(), Exploration::Ours))?;
        if run.is_none() {
            missing.push(format!("wheeled {}: the last model's laps", d.name()));
        }
        let gate = oracle::read_gate(&st)?;
        let oracle_run = oracle::read_run(&st)?;
        if gate.is_none() {
            missing.push(format!("wheeled {}: the oracle gate", d.name()));
        }
        let speeds: Vec<f64> = run.iter().flat_map(|r| &r.samples).map(|s| s.speed()).collect();
        let off = |e: &crate::drive::Ending| matches!(e.event(), Some(vehicle_sim::Event::OutOfBounds));
        let hull_at = |i: usize| p.rows.get(i.saturating_sub(1)).map_or(0.0, |r| r.hull_volume);
        out.push((
            DomainSummary {
                domain: d,
                iterations: p.finished,
                hull_first: hull_at(1),
                hull_two_thirds: hull_at((2 * p.finished).div_ceil(3)),
                hull_last: p.rows.last().map_or(0.0, |r| r.hull_volume),
                deployed_laps: trials.iter().filter(|t| t.completed).count(),
                deployed: trials.len(),
                showcase_laps: run.as_ref().map_or(0, |r| r.laps.len()),
                showcase_requested: dc.deploy.last_model_laps,
                mean_speed: speeds.iter().sum::<f64>() / speeds.len().max(1) as f64,
                sideslip_events: sideslip_events(run.as_ref()),
                off_track: run.as_ref().is_some_and(|r| off(&r.ending)) as usize
                    + trials.iter().filter(|t| off(&t.ending)).count(),
                ending: run.as_ref().map_or("–".into(), |r| r.ending.label()),
                oracle: gate,
            },
            p,
            run,
            oracle_run,
        ));
    }
    Ok((out, missing))
}

/// The verdict of `laps` of `requested` laps of the last model: supported at ≥
/// [`SUPPORTED_SHARE`], contradicted at ≤ [`CONTRADICTED_SHARE`], inconclusive between.
pub fn lap_verdict(laps: usize, requested: usize) -> Verdict {
    let share = laps as f64 / requested.max(1) as f64;
    if share >= SUPPORTED_SHARE - 1e-9 {
        Verdict::Supported
    } else if share <= CONTRADICTED_SHARE + 1e-9 {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    }
}

/// The claims of Q4, two per domain: the exploration grows the hull, and the last model laps
/// the track (read from its laps, under the oracle gate).
pub fn claims(s: &[DomainSummary]) -> Vec<Claim> {
    let mut out = Vec::new();
    for x in s {
        let name = x.domain.name();
        // One run: the hull either grew or did not.
        let grew = x.hull_first > 0.0 && x.hull_last > 2.0 * x.hull_first;
        out.push(Claim::new(
            "Q4",
            &format!(
                "{name} domain: the framework, unchanged, explores the robot's state-action space (hull volume grows more than 2×)"
            ),
            format!(
                "hull {:.2e} after iteration 1 → {:.2e} after {} ({:.0}×); {:.2}× over the last third",
                x.hull_first,
                x.hull_last,
                x.iterations,
                x.hull_last / x.hull_first.max(f64::MIN_POSITIVE),
                x.hull_last / x.hull_two_thirds.max(f64::MIN_POSITIVE)
            ),
            "one run: supported if the hull grows more than 2×, contradicted otherwise".into(),
            if grew { Verdict::Supported } else { Verdict::Contradicted },
        ));
        let (lo, hi) = wilson(x.showcase_laps, x.showcase_requested);
        let mut verdict = lap_verdict(x.showcase_laps, x.showcase_requested);
        let mut statistics = format!(
            "{}/{} laps, Wilson 95 % {:.2}–{:.2}: supported at ≥ {:.0} % of the laps, contradicted at ≤ {:.0} % when the oracle laps, inconclusive between",
            x.showcase_laps,
            x.showcase_requested,
            lo,
            hi,
            100.0 * SUPPORTED_SHARE,
            100.0 * CONTRADICTED_SHARE
        );
        match x.oracle.as_ref().map(|g| &g.check) {
            Some(g) if g.passed == Some(false) => {
                verdict = Verdict::NotTestable;
                statistics = format!(
                    "{statistics} — not testable: gate ({}) failed ({}; see Q4 set-up checks)",
                    g.gate, g.measured
                );
            }
            Some(_) => {}
            None => {
                verdict = Verdict::NotEvaluated;
                statistics = format!("the oracle gate has not run: {statistics}");
            }
        }
        out.push(Claim::new(
            "Q4",
            &format!(
                "{name} domain: the last model laps the scaled track (Fig. wheeled: its {} laps)",
                x.showcase_requested
            ),
            format!(
                "{}/{} laps at {:.2} m/s (target {:.2}); oracle {}; deployed models {}/{} laps",
                x.showcase_laps,
                x.showcase_requested,
                x.mean_speed,
                15.0 / 3.6,
                x.oracle.as_ref().map_or("not run".into(), |g| format!(
                    "{}/{} at {:.2} m/s",
                    g.laps, g.requested, g.mean_speed
                )),
                x.deployed_laps,
                x.deployed
            ),
            statistics,
            verdict,
        ));
    }
    out
}

/// The Q4 section of REPORT.md.
pub fn markdown(cfg: &ExperimentConfig, s: &[DomainSummary]) -> String {
    let w = &cfg.wheeled;
    let mut m = String::new();
    let _ = writeln!(
        m,
        "\n## Q4: the 1:5 wheeled robot\n\n\
         Ours explores {} iterations on the field scaled by {} and the deployment controller drives the scaled race track \
         counter-clockwise, target {:.0} km/h in both; nothing else in the framework changed. The robot's steering limits are its \
         servo's (±0.3665 rad, 8.055 rad/s, as ±8.84 rad and 194 rad/s of a virtual steering wheel with the Defender's range), \
         SMPPI's steering-rate bound min(actuator, 20 rad/s), and the sensor noise is the paper's share of the robot's ranges. \
         Domains: `coulomb` (regularized Coulomb tyre contact, the Gazebo stand-in) and `mf` (Magic-Formula tyres, the Isaac Sim stand-in).\n",
        w.iterations,
        w.scale,
        w.target_speed * 3.6
    );
    let _ = writeln!(
        m,
        "### Q4 set-up checks\n\nThe oracle: the deployment controller over a dynamic bicycle fitted to the domain's robot (`wheeled/<domain>/bicycle.json`), \
         the same laps and seed as the last model's run (`wheeled/<domain>/oracle.json`, `gates.json`). A failed gate makes the domain's lap claim not testable.\n\n\
         | Domain | Measured | Bound | Passed |\n|---|---|---|---|"
    );
    for x in s {
        let (measured, bound, passed) = match &x.oracle {
            Some(g) => (
                g.check.measured.clone(),
                g.check.bound.clone(),
                match g.check.passed {
                    Some(true) => "yes",
                    Some(false) => "**no**",
                    None => "–",
                },
            ),
            None => ("not run".into(), "–".into(), "–"),
        };
        let _ = writeln!(m, "| {} | {measured} | {bound} | {passed} |", x.domain.name());
    }
    let _ = writeln!(
        m,
        "\n| Domain | Hull volume, first → two thirds → last iteration | Deployed models with a lap | Last model: laps (Wilson 95 %) | Mean speed [m/s] (target {:.2}) | abs(β) > 0.3 events | Off-track | Ending |\n|---|---|---|---|---|---|---|---|",
        w.target_speed
    );
    for x in s {
        let _ = writeln!(
            m,
            "| {} | {:.3e} → {:.3e} → {:.3e} | {}/{} | {} | {:.2} | {} | {} | {} |",
            x.domain.name(),
            x.hull_first,
            x.hull_two_thirds,
            x.hull_last,
            x.deployed_laps,
            x.deployed,
            crate::analysis::claims::rate(x.showcase_laps, x.showcase_requested),
            x.mean_speed,
            x.sideslip_events,
            x.off_track,
            x.ending
        );
    }
    let _ = writeln!(
        m,
        "\nPer domain: `wheeled/<domain>/explore/Ours/iterations.csv`, `wheeled/<domain>/deploy/`, figures \
         `figures/wheeled_<domain>.svg` (the last model's laps, the oracle's first lap dashed) and `figures/wheeled_<domain>_hull.svg`."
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
        for (sum, progress, run, oracle_run) in &wheeled {
            let name = sum.domain.name();
            let dc = domain_config(cfg, sum.domain)?;
            explore::figures::hull_volume(
                &store.figure(&format!("wheeled_{name}_hull.svg")),
                &[(Exploration::Ours, vec![progress])],
            )?;
            if let Some(run) = run {
                let world = dc.deploy.track.build()?;
                let file = format!("wheeled_{name}.svg");
                deploy::figures::showcase(
                    &store.figure(&file),
                    &world,
                    run,
                    dc.deploy.last_model_laps,
                    oracle_run.as_ref(),
                )?;
                let (panel, label) = match sum.domain {
                    Domain::Coulomb => ("c", "Coulomb"),
                    Domain::Mf => ("f", "Magic-Formula"),
                };
                r.figure(
                    file,
                    format!(
                        "Fig. wheeled ({panel}): the 1:5 robot's last model on the scaled track, {label} domain (dashed: the oracle's first lap)"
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::{Ending, Sample};

    fn summary(laps: usize, requested: usize, oracle_passed: Option<bool>) -> DomainSummary {
        DomainSummary {
            domain: Domain::Mf,
            iterations: 21,
            hull_first: 2.0,
            hull_two_thirds: 900.0,
            hull_last: 1000.0,
            deployed_laps: 3,
            deployed: 7,
            showcase_laps: laps,
            showcase_requested: requested,
            mean_speed: 3.4,
            sideslip_events: 0,
            off_track: 0,
            ending: "Laps".into(),
            oracle: oracle_passed.map(|p| oracle::OracleGate {
                laps: if p { requested } else { 0 },
                requested,
                mean_speed: 3.4,
                max_abs_sideslip: 0.1,
                ending: "Laps".into(),
                check: crate::analysis::claims::GateCheck {
                    gate: "oracle".into(),
                    what: "w".into(),
                    measured: "m".into(),
                    bound: "b".into(),
                    passed: Some(p),
                },
            }),
        }
    }

    #[test]
    fn the_lap_verdict_reads_the_share_of_laps() {
        assert_eq!(lap_verdict(10, 10), Verdict::Supported);
        assert_eq!(lap_verdict(9, 10), Verdict::Supported);
        assert_eq!(lap_verdict(8, 10), Verdict::Inconclusive);
        assert_eq!(lap_verdict(6, 10), Verdict::Inconclusive);
        assert_eq!(lap_verdict(5, 10), Verdict::Contradicted);
        assert_eq!(lap_verdict(0, 10), Verdict::Contradicted);
        assert_eq!(lap_verdict(3, 3), Verdict::Supported);
        assert_eq!(lap_verdict(2, 3), Verdict::Inconclusive);
        assert_eq!(lap_verdict(1, 3), Verdict::Contradicted);
    }

    #[test]
    fn a_failed_oracle_makes_the_lap_claim_not_testable_and_leaves_the_hull_claim() {
        let cs = claims(&[summary(10, 10, Some(false))]);
        assert_eq!(cs.len(), 2);
        assert_eq!(cs[0].verdict, Verdict::Supported, "hull 2 → 1000");
        assert_eq!(cs[1].verdict, Verdict::NotTestable);
        assert!(
            cs[1].statistics.contains("gate (oracle) failed"),
            "{}",
            cs[1].statistics
        );
        let cs = claims(&[summary(10, 10, Some(true))]);
        assert_eq!(cs[1].verdict, Verdict::Supported);
        assert!(
            cs[1].statistics.contains("Wilson 95 % 0.72–1.00"),
            "{}",
            cs[1].statistics
        );
        assert_eq!(
            claims(&[summary(4, 10, Some(true))])[1].verdict,
            Verdict::Contradicted
        );
        assert_eq!(claims(&[summary(10, 10, None)])[1].verdict, Verdict::NotEvaluated);
        let mut flat = summary(10, 10, Some(true));
        flat.hull_last = 3.9;
        assert_eq!(claims(&[flat])[0].verdict, Verdict::Contradicted);
    }

    #[test]
    fn the_oracle_gate_needs_the_share_of_laps_and_the_speed() {
        let cfg = domain_config(&ExperimentConfig::paper(), Domain::Coulomb).unwrap();
        let run = |laps: usize, v: f32| Run {
            samples: vec![
                Sample {
                    truth: [v, 0.0, 0.0],
                    ..Sample::default()
                };
                100
            ],
            last: Sample::default(),
            laps: vec![45.0; laps],
            lap_steps: (1..=laps).map(|k| 100 * k / laps.max(1)).collect(),
            ending: Ending::Laps,
        };
        // 10 laps requested: ≥ 9 at ≥ 0.8 × 4.17 = 3.33 m/s.
        assert_eq!(
            oracle::OracleGate::judge(&cfg, &run(9, 3.4)).check.passed,
            Some(true)
        );
        assert_eq!(
            oracle::OracleGate::judge(&cfg, &run(8, 3.4)).check.passed,
            Some(false)
        );
        assert_eq!(
            oracle::OracleGate::judge(&cfg, &run(10, 3.3)).check.passed,
            Some(false)
        );
    }

    #[test]
    fn a_domain_keeps_the_framework_and_scales_the_worlds_and_the_sensor_noise() {
        let cfg = ExperimentConfig::paper();
        let dc = domain_config(&cfg, Domain::Mf).unwrap();
        assert_eq!(dc.vehicle, "autorally");
        assert_eq!(dc.controller, cfg.controller);
        assert_eq!(dc.penn, cfg.penn);
        assert_eq!(dc.explore.target_speed, 15.0 / 3.6);
        let vehicle_sim::NoiseModel::Additive { std } = dc.explore.noise else {
            panic!("the paper's noise is additive")
        };
        for (got, want) in std.iter().zip([0.2, 0.1, 0.1]) {
            assert!((got - want).abs() < 1e-6, "{std:?}");
        }
        // The robot's steering: lock 8.84 rad of its virtual wheel, the rate SMPPI's 20 rad/s
        // (its servo's 194 rad/s is faster); the Defender's stays its actuator's 10.2 rad/s.
        let robot = dc.action_limits();
        assert_eq!((robot.steer, robot.steer_rate), (0.52 * 17.0, 20.0));
        let servo = vehicle_sim::VehicleParams::preset("autorally").unwrap().steering;
        assert!((servo.max_rate * servo.ratio - 194.3).abs() < 0.1);
        let defender = cfg.action_limits();
        assert_eq!((defender.steer, defender.steer_rate), (0.52 * 17.0, 10.2));
    }
}
