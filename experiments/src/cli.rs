//! The command line: `experiments explore|deploy|yardstick|speed|safe|wheeled|ablate|all|report|bench|export`.

use crate::bench::{self, BenchArgs};
use crate::config::ExperimentConfig;
use crate::export::{self, ExportArgs};
use crate::phases::phase::{Invocation, Phase, Ran};
use crate::phases::{self, explore};
use crate::report;
use crate::store::cells::Cells;
use crate::store::lock;
use crate::store::{Shard, Store, read_json, write_json};
use anyhow::{Context, Result, bail};
use clap::{ArgMatches, Args, CommandFactory, FromArgMatches, Parser};
use indicatif::{ProgressBar, ProgressStyle};
use mppi::strategy::Exploration;
use serde_json::Value;
use std::path::PathBuf;
use std::time::Instant;

/// The parsed command line: `experiments <phase>|all|report|bench [options]`.
#[derive(Debug)]
pub struct Cli {
    /// What to run.
    pub command: Command,
}

/// The subcommands: one per [`phases::ALL`] entry, then `all`, `report`, `bench`, `export`
/// and `ranges`.
pub enum Command {
    /// One experiment.
    Phase(&'static dyn Phase, RunArgs),
    /// Every phase in order, then the report.
    All(RunArgs),
    /// Merge whatever cells a results folder holds into figures and REPORT.md.
    Report(ReportArgs),
    /// Performance figures, each beside the FMA peak measured in the same run.
    Bench(BenchArgs),
    /// A model file as safetensors (and a check file for the Python reference).
    Export(ExportArgs),
    /// The documented range of every numeric configuration value.
    Ranges,
}

impl std::fmt::Debug for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Command::Phase(p, a) => f.debug_tuple(p.name()).field(a).finish(),
            Command::All(a) => f.debug_tuple("all").field(a).finish(),
            Command::Report(a) => f.debug_tuple("report").field(a).finish(),
            Command::Bench(a) => f.debug_tuple("bench").field(a).finish(),
            Command::Export(a) => f.debug_tuple("export").field(a).finish(),
            Command::Ranges => f.write_str("ranges"),
        }
    }
}

impl CommandFactory for Cli {
    fn command() -> clap::Command {
        let names: Vec<&str> = phases::ALL.iter().map(|p| p.name()).collect();
        let mut c = clap::Command::new("experiments")
            .version(env!("CARGO_PKG_VERSION"))
            .about("Reproduce the experiments of the PENN exploration/deployment paper.")
            .subcommand_required(true)
            .arg_required_else_help(true);
        for p in phases::ALL {
            // `about` after the arguments: theirs would replace the phase's.
            c = c.subcommand(RunArgs::augment_args(clap::Command::new(p.name())).about(p.info().help));
        }
        let all = format!("{}, then report.", names.join(", then "));
        c.subcommand(RunArgs::augment_args(clap::Command::new("all")).about(all))
            .subcommand(
                ReportArgs::augment_args(clap::Command::new("report"))
                    .about("Merge whatever cells a results folder holds into figures and REPORT.md."),
            )
            .subcommand(
                BenchArgs::augment_args(clap::Command::new("bench"))
                    .about("Performance figures, each beside the FMA peak measured in the same run."),
            )
            .subcommand(
                ExportArgs::augment_args(clap::Command::new("export")).about(
                    "Write a model file as safetensors (weights + metadata) for PyTorch and NumPy users.",
                ),
            )
            .subcommand(clap::Command::new("ranges").about(
                "Print the documented range of every numeric configuration value (what `--config` may set).",
            ))
    }

    fn command_for_update() -> clap::Command {
        Self::command()
    }
}

impl FromArgMatches for Cli {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let Some((name, sub)) = m.subcommand() else {
            return Err(clap::Error::new(clap::error::ErrorKind::MissingSubcommand));
        };
        let command = match name {
            "all" => Command::All(RunArgs::from_arg_matches(sub)?),
            "report" => Command::Report(ReportArgs::from_arg_matches(sub)?),
            "bench" => Command::Bench(BenchArgs::from_arg_matches(sub)?),
            "export" => Command::Export(ExportArgs::from_arg_matches(sub)?),
            "ranges" => Command::Ranges,
            n => match phases::by_name(n) {
                Some(p) => Command::Phase(p, RunArgs::from_arg_matches(sub)?),
                None => return Err(clap::Error::new(clap::error::ErrorKind::InvalidSubcommand)),
            },
        };
        Ok(Cli { command })
    }

    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

impl Parser for Cli {}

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
    /// (a previous run's `config.json` reproduces that run); every numeric value must lie in
    /// its documented range (`experiments ranges` lists them).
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
    /// Run even if the estimated work is beyond the limit (60 days of compute on 2 cores; see
    /// `experiments::config::work`).
    #[arg(long)]
    pub force: bool,
}

/// Options of `report`.
#[derive(Args, Debug, Clone)]
pub struct ReportArgs {
    /// Results folder (holding the `config.json` of the run).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

/// Whether `root` holds no file but `config.json` (and the runs' hidden lock and temporary
/// files).
fn holds_only_config(root: &std::path::Path) -> bool {
    std::fs::read_dir(root).is_ok_and(|entries| {
        entries.flatten().all(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name == "config.json" || name.starts_with('.')
        })
    })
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
        Command::Export(args) => export::run(&args),
        Command::Ranges => {
            print!("{}", crate::config::ranges::markdown());
            Ok(())
        }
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
        Command::Phase(p, args) => experiment(&args, &[p]),
        Command::All(args) => experiment(&args, &phases::ALL),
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
            let m = Exploration::from_name(n.trim()).with_context(|| {
                format!(
                    "unknown method `{}` in --methods (use Ours, US, JDRX, RN)",
                    crate::config::clip_echo(n)
                )
            })?;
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

/// Runs `phases` in order over one results folder: every check before anything is written,
/// then the folder's writer lock and configuration, each phase under its progress bar (a phase
/// that needs the exploration waits for it to finish), `timing.json`, the report.
fn experiment(args: &RunArgs, phases: &[&'static dyn Phase]) -> Result<()> {
    let start = Instant::now();
    let cfg = resolve(args)?;
    // The work estimate, before anything is written (the memory estimate is in `validate`).
    cfg.check_work(args.force)?;
    let store = Store::new(&args.out);
    let explore: &dyn Phase = &explore::Explore;
    let explores = phases.iter().any(|p| p.name() == explore.name());
    if phases.len() > 1 && args.shard.count > 1 {
        bail!(
            "`all` cannot be sharded (deploy needs every method's models): run `explore --shard I/N` on each machine, then `deploy --shard I/N`, then `report`"
        );
    }
    let inv = Invocation {
        cfg: &cfg,
        store: &store,
        cells: Cells {
            shard: args.shard,
            resume: args.resume,
        },
        budget: args.budget,
        from: args.from.clone(),
        explores,
    };
    // Whatever exists must belong to this configuration, `config.json` or not, and every phase
    // must find what it needs (checked before anything is written).
    for p in phases::ALL
        .iter()
        .filter(|p| !phases.iter().any(|q| q.name() == p.name()))
    {
        p.check_results(&inv)?;
    }
    for p in phases {
        p.check(&inv)?;
        if !explores {
            p.check_inputs(&inv)?;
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
            // A folder that holds nothing but its configuration (a run refused or stopped
            // before its first result) takes the corrected one.
            Ok(Some(old)) if old.hash() != cfg.hash() && holds_only_config(&store.root) => {
                if !args.quiet {
                    eprintln!(
                        "{} held only a config.json of another configuration (hash {}) and no results: replaced by this one",
                        args.out.display(),
                        old.hash()
                    );
                }
                write_json(&store.config(), &cfg)
            }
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
    let mut explored = true;
    let mut waiting = Vec::new();
    for p in phases {
        if p.needs_exploration() && !explored {
            waiting.push(p.name());
            continue;
        }
        let ran = timed(args, &mut timing, *p, &inv)?;
        if !p.needs_exploration() {
            explored &= ran.finished;
        }
    }
    if !waiting.is_empty() {
        eprintln!(
            "explore stopped at its --budget: {} skipped until it finishes (rerun with --resume)",
            waiting.join(", ")
        );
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

/// Runs one phase under a progress bar, records its wall time as `<name>_s` and says how long
/// the things it counts took (unless quiet).
fn timed(
    args: &RunArgs,
    timing: &mut serde_json::Map<String, Value>,
    phase: &dyn Phase,
    inv: &Invocation,
) -> Result<Ran> {
    let t0 = Instant::now();
    let name = phase.name();
    let b = bar(args, phase.steps(inv), name);
    let ran = phase.run(inv, &b)?;
    b.finish_and_clear();
    let s = t0.elapsed().as_secs_f64();
    timing.insert(format!("{name}_s"), s.into());
    if !args.quiet {
        eprintln!("{name}: {} {} in {s:.0} s", ran.count, phase.info().counts);
    }
    Ok(ran)
}

fn print_claims(claims: &[crate::analysis::claims::Claim]) {
    for c in claims {
        let v = c.verdict.label();
        println!("{} {:<70} {:<14} {}", c.experiment, c.claim, v, c.ours);
    }
}
