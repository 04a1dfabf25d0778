//! The command line: `experiments explore|deploy|yardstick|speed|safe|wheeled|ablate|all|report|bench`.

use crate::bench::{self, BenchArgs};
use crate::config::ExperimentConfig;
use crate::phases::{deploy, explore, safe, speed};
use crate::report;
use crate::store::lock;
use crate::store::{Shard, Store, read_json, write_json};
use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use mppi::strategy::Exploration;
use serde_json::Value;
use std::path::PathBuf;
use std::time::Instant;

/// Reproduce the experiments of the PENN exploration/deployment paper.
#[derive(Parser, Debug)]
#[command(name = "experiments", version)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Q1: active exploration on the field (Ours, US, JDRX, RN), retraining after every episode.
    Explore(RunArgs),
    /// Q2: every saved exploration model drives the race track with SMPPI.
    Deploy(RunArgs),
    /// A yardstick beyond the paper: every saved exploration model's one-step and 10-step
    /// prediction error on a held-out driving set (the appendix's scripted driving; needs
    /// `explore` first).
    Yardstick(RunArgs),
    /// Deployment at speed: SMPPI over (a) a dynamic bicycle fitted to the vehicle, (b) a PENN
    /// on the run's pooled exploration data, (c) a PENN on scripted high-speed driving, and
    /// the ablation of the controller's settings (needs `explore` first).
    Speed(RunArgs),
    /// Q3: the terrain-aware PENN (trained on Ours' exploration data with noise patches)
    /// deploys with UN, NP, Hybrid and Conservative on the off-road course (needs `explore` of
    /// Ours first, here or in `--from DIR`).
    Safe(RunArgs),
    /// Q4: Ours explores and its models deploy on the 1:5 robot in two simulator domains
    /// (`--domain coulomb|mf|both`), target 15 km/h, worlds scaled by 0.2.
    Wheeled(RunArgs),
    /// Appendix: a scripted driving dataset on the appendix track, then MLP vs GRU vs LSTM
    /// (deterministic, L2) and the PENN with history lengths H = 1 … 10.
    Ablate(RunArgs),
    /// explore, then deploy, then the yardstick, then the speed study, then safe, then wheeled,
    /// then ablate, then report.
    All(RunArgs),
    /// Merge whatever cells a results folder holds into figures and REPORT.md.
    Report(ReportArgs),
    /// Performance figures, each beside the FMA peak measured in the same run.
    Bench(BenchArgs),
}

/// Options of the experiment subcommands.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Starting values: `quick` (every experiment at a reduced scale), `study` (three seeds,
    /// enough deployment trials to decide the Q1/Q2 claims; hours) or `paper` (the paper's
    /// numbers; days).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Seed of every random stream (overrides the preset's and the config file's).
    #[arg(long, conflicts_with = "seeds")]
    pub seed: Option<u64>,
    /// Seeds of the exploration and deployment cells, comma-separated (e.g. `0,1,2`): each
    /// explores with every method and deploys its models, into one results folder; the first
    /// is every other phase's seed.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// JSON file of overrides of any preset value, e.g. `{"explore": {"iterations": 50}}`
    /// (a previous run's `config.json` reproduces that run).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Exploration methods, comma-separated (Ours, US, JDRX, RN); default all.
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// Skip finished cells and continue interrupted explorations from their last finished
    /// iteration.
    #[arg(long)]
    pub resume: bool,
    /// Run only shard I of N of the cells (explore: seed × method; deploy: seed × method ×
    /// model).
    #[arg(long, default_value = "0/1")]
    pub shard: Shard,
    /// Stop after this many exploration iterations per method in this invocation (for
    /// time-limited jobs; continue with --resume).
    #[arg(long)]
    pub budget: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Wait for another process writing this shard of `--out` to finish instead of failing (a
    /// cluster task that may run beside a duplicate of itself; combine with `--resume`).
    #[arg(long)]
    pub wait: bool,
    /// `safe`: take Ours' exploration data from this results folder (default: `--out`).
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// `wheeled`: the simulator domains, `coulomb`, `mf` or `both` (default: the
    /// configuration's).
    #[arg(long)]
    pub domain: Option<String>,
}

/// Options of `report`.
#[derive(Args, Debug, Clone)]
pub struct ReportArgs {
    /// Results folder (holding the `config.json` of the run).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

/// Parses the command line and runs it.
///
/// # Errors
/// Whatever the subcommand reports.
pub fn main() -> Result<()> {
    run(Cli::parse())
}

/// Runs a parsed command line.
///
/// # Errors
/// Invalid configuration, missing inputs, failed writes, diverged training.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Bench(args) => bench::run(&args),
        Command::Report(args) => {
            let store = Store::new(&args.out);
            let cfg: ExperimentConfig = read_json(&store.config())?
                .with_context(|| format!("{} has no config.json: nothing to report", args.out.display()))?;
            cfg.validate()
                .with_context(|| format!("{}", store.config().display()))?;
            print_claims(&report::write(&cfg, &store)?);
            println!("wrote {}", store.root.join("REPORT.md").display());
            Ok(())
        }
        Command::Explore(args) => experiment(&args, &[Phase::Explore]),
        Command::Deploy(args) => experiment(&args, &[Phase::Deploy]),
        Command::Yardstick(args) => experiment(&args, &[Phase::Yardstick]),
        Command::Speed(args) => experiment(&args, &[Phase::Speed]),
        Command::Safe(args) => experiment(&args, &[Phase::Safe]),
        Command::Wheeled(args) => experiment(&args, &[Phase::Wheeled]),
        Command::Ablate(args) => experiment(&args, &[Phase::Ablate]),
        Command::All(args) => {
            use Phase::*;
            experiment(&args, &[Explore, Deploy, Yardstick, Speed, Safe, Wheeled, Ablate])
        }
    }
}

/// The configuration of a run: preset, then the config file, then `--seed` and `--methods`,
/// validated.
///
/// # Errors
/// Unreadable file, unknown method, or any invalid value (named).
pub fn resolve(args: &RunArgs) -> Result<ExperimentConfig> {
    let mut overrides = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading config file {}", path.display()))?;
            let v: Value = serde_json::from_str(&text)
                .with_context(|| format!("parsing config file {} as JSON", path.display()))?;
            if !v.is_object() {
                bail!(
                    "config file {} must hold a JSON object of overrides",
                    path.display()
                );
            }
            v
        }
        None => Value::Object(Default::default()),
    };
    let o = overrides.as_object_mut().expect("an object");
    if let Some(seed) = args.seed {
        o.remove("seed");
        o.insert("seeds".into(), vec![seed].into());
    }
    if let Some(seeds) = &args.seeds {
        o.remove("seed");
        o.insert("seeds".into(), seeds.clone().into());
    }
    if let Some(names) = &args.methods {
        let mut methods = Vec::new();
        for n in names {
            let m = Exploration::from_name(n.trim())
                .with_context(|| format!("unknown method `{n}` in --methods (use Ours, US, JDRX, RN)"))?;
            if !methods.contains(&m) {
                methods.push(m);
            }
        }
        o.insert("methods".into(), serde_json::to_value(methods)?);
    }
    if let Some(d) = &args.domain {
        let domains = crate::config::Domain::parse_list(d)?;
        let w = o
            .entry("wheeled")
            .or_insert_with(|| Value::Object(Default::default()));
        if let Some(w) = w.as_object_mut() {
            w.insert("domains".into(), serde_json::to_value(domains)?);
        }
    }
    Ok(ExperimentConfig::resolve(&args.preset, Some(&overrides))?)
}

fn bar(args: &RunArgs, len: usize, what: &str) -> ProgressBar {
    if args.quiet {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len as u64);
    b.set_style(
        ProgressStyle::with_template(
            "{prefix:>8} [{elapsed_precise}] {wide_bar} {pos}/{len} ETA {eta_precise} {msg}",
        )
        .expect("a valid template"),
    );
    b.set_prefix(what.to_string());
    b
}

/// One phase of an experiment run; an invocation runs a set of them.
#[derive(Clone, Copy, PartialEq)]
enum Phase {
    Explore,
    Deploy,
    Yardstick,
    Speed,
    Safe,
    Wheeled,
    Ablate,
}

/// An error naming what a phase needs from the exploration and does not find in `out`.
fn require_explored(need: &str, out: &std::path::Path, missing: &[String]) -> Result<()> {
    if missing.is_empty() {
        return Ok(());
    }
    bail!(
        "{need} in {}: {} (run `explore` with the same configuration)",
        out.display(),
        missing.join(", ")
    )
}

fn experiment(args: &RunArgs, phases: &[Phase]) -> Result<()> {
    let start = Instant::now();
    let cfg = resolve(args)?;
    let store = Store::new(&args.out);
    let (do_explore, do_deploy) = (phases.contains(&Phase::Explore), phases.contains(&Phase::Deploy));
    if phases.contains(&Phase::Speed) && !do_explore && args.shard.count > 1 {
        bail!("`speed` runs in one process: drop --shard (it needs every method's exploration episodes)");
    }
    if do_explore && do_deploy && args.shard.count > 1 {
        bail!(
            "`all` cannot be sharded (deploy needs every method's models): run `explore --shard I/N` on each machine, then `deploy --shard I/N`, then `report`"
        );
    }
    // Whatever exists must belong to this configuration, `config.json` or not (checked before
    // anything is written).
    if !do_explore {
        for (seed, m) in cfg.explore_cells() {
            explore::read_progress(&cfg, &store, seed, m)?;
        }
    }
    if phases.contains(&Phase::Speed) && !do_explore {
        let missing: Vec<String> = cfg
            .methods
            .iter()
            .filter(|m| !store.progress(cfg.seed(), **m).exists())
            .map(|m| m.name().to_string())
            .collect();
        require_explored(
            "speed needs the exploration episodes first; missing",
            &args.out,
            &missing,
        )?;
    }
    if phases.contains(&Phase::Yardstick) && !do_explore {
        let missing: Vec<String> = cfg
            .explore_cells()
            .into_iter()
            .enumerate()
            .filter(|(c, _)| args.shard.has(*c))
            .filter(|(_, (s, m))| !store.model(*s, *m, cfg.explore.iterations).exists())
            .map(|(_, (s, m))| format!("{} seed {s}", m.name()))
            .collect();
        require_explored(
            "the yardstick needs every exploration model first; unfinished",
            &args.out,
            &missing,
        )?;
    }
    if do_deploy && !do_explore {
        let missing: Vec<String> = deploy::cells(&cfg)
            .into_iter()
            .enumerate()
            .filter(|(c, _)| args.shard.has(*c))
            .filter(|(_, c)| !store.model(c.seed, c.method, c.iteration).exists())
            .map(|(_, c)| format!("{} seed {} iteration {}", c.method.name(), c.seed, c.iteration))
            .collect();
        require_explored(
            "deploy needs the exploration models first; missing",
            &args.out,
            &missing,
        )?;
    }
    let source = args.from.clone().unwrap_or_else(|| args.out.clone());
    if phases.contains(&Phase::Safe) && args.from.is_some() && do_explore {
        bail!("`all` explores into --out itself: --from is for `safe` alone");
    }
    if phases.contains(&Phase::Safe) && !do_explore {
        // The data source and the course, checked before anything is written (unless every
        // trial or the trained model already exists).
        if !store.root.join("safe").join("model.json").exists() {
            safe::source_episodes(&cfg, &source).map(|_| ())?;
        }
        safe::course(&cfg)?;
    }
    if phases.contains(&Phase::Wheeled) {
        // Each domain's derived configuration (the scaled worlds) is valid, before any work.
        for &d in &cfg.wheeled.domains {
            crate::phases::wheeled::domain_config(&cfg, d)?;
        }
    }
    // One writer per shard of the folder, for the whole run (released on exit, however it ends).
    let _writer = lock::writer(&store.root, args.shard, args.wait)?;
    let swept = crate::store::sweep_stale_temps(&store.root)
        .with_context(|| format!("sweeping temporary files of {}", store.root.display()))?;
    if swept > 0 && !args.quiet {
        eprintln!("removed {swept} temporary file(s) left by interrupted saves");
    }
    // The folder must hold this configuration's results or none; the check and the write of
    // `config.json` are one step for every process starting into this folder.
    lock::with_config_lock(&store.root, || {
        match read_json::<ExperimentConfig>(&store.config()) {
            Ok(Some(old)) if old.hash() != cfg.hash() => bail!(
                "{} holds results of another configuration (hash {} vs {}); use another --out or remove the folder",
                args.out.display(),
                old.hash(),
                cfg.hash()
            ),
            // Unchanged: not rewritten (a resume on a full disk must not fail here).
            Ok(Some(_)) => Ok(()),
            Ok(None) => write_json(&store.config(), &cfg),
            Err(e) => Err(e.context(format!(
                "{} exists but is not a configuration; use another --out",
                store.config().display()
            ))),
        }
    })?;
    let mut timing = serde_json::Map::new();
    let mut explore_done = true;
    if do_explore {
        let mine = in_shard(&cfg.explore_cells(), args.shard);
        timed(
            args,
            &mut timing,
            "explore",
            "cell(s) (seed × method)",
            mine.len() * cfg.explore.iterations,
            |b| {
                for &(seed, m) in &mine {
                    let p = explore::run_method(&cfg, &store, seed, m, args.resume, args.budget, b)?;
                    explore_done &= p.finished == cfg.explore.iterations;
                }
                Ok(mine.len())
            },
        )?;
    }
    if do_deploy && !explore_done {
        eprintln!(
            "explore stopped at its --budget: deploy is skipped until it finishes (rerun with --resume)"
        );
    } else if do_deploy {
        let all = deploy::cells(&cfg);
        let mine = in_shard(&all, args.shard);
        let showcase = args.shard.has(all.len());
        timed(
            args,
            &mut timing,
            "deploy",
            "trial(s)",
            mine.len() + showcase as usize,
            |b| {
                deploy::run_cells(&cfg, &store, &mine, args.resume, b)?;
                if showcase {
                    b.set_message("showcase laps of the last Ours model");
                    deploy::run_showcase(&cfg, &store, args.resume)?;
                    b.inc(1);
                }
                Ok(mine.len())
            },
        )?;
    }
    if phases.contains(&Phase::Yardstick) && explore_done {
        let mine = in_shard(&cfg.explore_cells(), args.shard);
        timed(args, &mut timing, "yardstick", "cell(s)", mine.len(), |b| {
            crate::phases::yardstick::run_cells(&cfg, &store, &mine, args.resume, b)?;
            Ok(mine.len())
        })?;
    }
    if phases.contains(&Phase::Speed) && explore_done {
        timed(args, &mut timing, "speed", "lap(s)", 1, |b| {
            let study = speed::run(&cfg, &store, args.resume, b)?;
            Ok(study.models.len() + study.ablation.len())
        })?;
    }
    if phases.contains(&Phase::Safe) && explore_done {
        let mine = in_shard(&safe::cells(&cfg), args.shard);
        timed(args, &mut timing, "safe", "trial(s)", mine.len(), |b| {
            safe::run_cells(&cfg, &store, &source, &mine, args.resume, b)?;
            Ok(mine.len())
        })?;
    }
    if phases.contains(&Phase::Wheeled) && explore_done {
        let mine = in_shard(&cfg.wheeled.domains, args.shard);
        timed(args, &mut timing, "wheeled", "domain(s)", mine.len(), |b| {
            for d in &mine {
                crate::phases::wheeled::run_domain(&cfg, &store, *d, args.resume, b)?;
            }
            Ok(mine.len())
        })?;
    }
    if phases.contains(&Phase::Ablate) && explore_done {
        let all: Vec<usize> = (0..crate::phases::ablate::cells(&cfg).len()).collect();
        let mine = in_shard(&all, args.shard);
        timed(args, &mut timing, "ablate", "model(s)", mine.len(), |b| {
            crate::phases::ablate::run_cells(&cfg, &store, &mine, args.resume, b)?;
            Ok(mine.len())
        })?;
    }
    timing.insert("total_s".into(), start.elapsed().as_secs_f64().into());
    let name = if args.shard.count == 1 {
        "timing.json".to_string()
    } else {
        format!("timing_shard_{}_of_{}.json", args.shard.index, args.shard.count)
    };
    // Every invocation adds its phases to the folder's timing file: `explore`, then `deploy`,
    // then `speed` keep all three (a rerun of a phase replaces its own figure); `total_s` is
    // the last invocation's.
    let path = store.root.join(name);
    let mut all = match read_json::<Value>(&path) {
        Ok(Some(Value::Object(m))) => m,
        _ => serde_json::Map::new(),
    };
    all.extend(timing);
    write_json(&path, &Value::Object(all))?;
    let claims = report::write(&cfg, &store)?;
    if !args.quiet {
        print_claims(&claims);
        eprintln!(
            "wrote {} in {:.0} s",
            store.root.join("REPORT.md").display(),
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// The cells of `all` that belong to `shard` (cell c when c mod N = I).
fn in_shard<T: Clone>(all: &[T], shard: Shard) -> Vec<T> {
    all.iter()
        .enumerate()
        .filter(|(c, _)| shard.has(*c))
        .map(|(_, x)| x.clone())
        .collect()
}

/// Runs one phase under a progress bar of `steps` named `name`, records its wall time as
/// `<name>_s` and says how long the `what` it counts took (unless quiet).
fn timed(
    args: &RunArgs,
    timing: &mut serde_json::Map<String, Value>,
    name: &str,
    what: &str,
    steps: usize,
    run: impl FnOnce(&ProgressBar) -> Result<usize>,
) -> Result<()> {
    let t0 = Instant::now();
    let b = bar(args, steps, name);
    let count = run(&b)?;
    b.finish_and_clear();
    let s = t0.elapsed().as_secs_f64();
    timing.insert(format!("{name}_s"), s.into());
    if !args.quiet {
        eprintln!("{name}: {count} {what} in {s:.0} s");
    }
    Ok(())
}

fn print_claims(claims: &[crate::analysis::claims::Claim]) {
    for c in claims {
        let v = c.verdict.label();
        println!("{} {:<70} {:<14} {}", c.experiment, c.claim, v, c.ours);
    }
}
