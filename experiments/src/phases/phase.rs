//! What every phase is: the [`Phase`] trait, the invocation it runs in and the report it adds
//! to.

use crate::analysis::claims::Claim;
use crate::config::ExperimentConfig;
use crate::store::Store;
use crate::store::cells::Cells;
use anyhow::Result;
use indicatif::ProgressBar;
use std::any::{Any, TypeId};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One experiment of the paper.
pub trait Phase: Sync {
    /// Its name, help line, config section and what its progress counts.
    fn info(&self) -> &'static PhaseInfo;
    /// Its subcommand, its key in `timing.json` and the prefix of its progress bar.
    fn name(&self) -> &'static str {
        self.info().name
    }
    /// Whether it reads the finished exploration (it waits for `explore` of the same
    /// invocation to finish, and says what is missing when run alone).
    fn needs_exploration(&self) -> bool {
        true
    }
    /// Refuses, before anything is written, an invocation it cannot serve (an invalid derived
    /// configuration, a shard it cannot split, options that contradict it).
    ///
    /// # Errors
    /// What is wrong, named.
    fn check(&self, _inv: &Invocation) -> Result<()> {
        Ok(())
    }
    /// Like [`check`](Phase::check), for an invocation that does not explore: refuses it if the
    /// folder lacks the exploration results this phase reads.
    ///
    /// # Errors
    /// What is missing, named.
    fn check_inputs(&self, _inv: &Invocation) -> Result<()> {
        Ok(())
    }
    /// When this invocation does not run it: refuses results of it in the folder that belong
    /// to another configuration (the phases that run may read them).
    ///
    /// # Errors
    /// A result of another configuration, or an unreadable one.
    fn check_results(&self, _inv: &Invocation) -> Result<()> {
        Ok(())
    }
    /// The length of its progress bar in this invocation.
    fn steps(&self, inv: &Invocation) -> usize;
    /// Runs this invocation's share of its cells.
    ///
    /// # Errors
    /// Failed runs and writes.
    fn run(&self, inv: &Invocation, bar: &ProgressBar) -> Result<Ran>;
    /// Reads whatever of its cells exist, writes its tables and figures, and adds its claims,
    /// section and summary to the report.
    ///
    /// # Errors
    /// Unreadable cells or unwritable files.
    fn report(&self, r: &mut Report) -> Result<()>;
}

/// What names a phase.
#[derive(Debug)]
pub struct PhaseInfo {
    /// Its subcommand, its key in `timing.json` and the prefix of its progress bar.
    pub name: &'static str,
    /// One line of `--help`.
    pub help: &'static str,
    /// The section of [`ExperimentConfig`] it reads beyond the shared ones.
    pub config_section: &'static str,
    /// What its progress bar counts, for the line that says how long they took.
    pub counts: &'static str,
}

/// What a phase's run did.
#[derive(Clone, Copy, Debug)]
pub struct Ran {
    /// How many of what it counts ([`PhaseInfo::counts`]).
    pub count: usize,
    /// Whether it finished (false: it stopped at `--budget`; the phases that need it wait).
    pub finished: bool,
}

impl Ran {
    /// A finished run of `count` things.
    pub fn done(count: usize) -> Ran {
        Ran {
            count,
            finished: true,
        }
    }
}

/// One invocation of the experiments: the configuration, the folder and how cells run.
pub struct Invocation<'a> {
    /// The resolved configuration.
    pub cfg: &'a ExperimentConfig,
    /// The results folder.
    pub store: &'a Store,
    /// This invocation's shard and `--resume`.
    pub cells: Cells,
    /// `--budget`: exploration iterations per cell in this invocation.
    pub budget: Option<usize>,
    /// `--from`: the folder `safe` takes Ours' exploration data from, if not `store`'s.
    pub from: Option<PathBuf>,
    /// Whether `explore` runs in this invocation.
    pub explores: bool,
}

impl Invocation<'_> {
    /// The folder `safe` takes Ours' exploration data from.
    pub fn source(&self) -> &Path {
        self.from.as_deref().unwrap_or(&self.store.root)
    }
}

/// The report under construction: what the phases found (shared with later phases and the
/// report's own analyses), and what they add to `REPORT.md` and `summary.json`.
pub struct Report<'a> {
    /// The configuration of the folder.
    pub cfg: &'a ExperimentConfig,
    /// The folder.
    pub store: &'a Store,
    found: HashMap<TypeId, Box<dyn Any>>,
    /// Every claim, in phase order.
    pub claims: Vec<Claim>,
    /// Figures written: (file under `figures/`, caption).
    pub figures: Vec<(String, String)>,
    /// Sections of REPORT.md, in phase order.
    pub sections: Vec<String>,
    /// Cells not found.
    pub missing: Vec<String>,
    /// Entries of `summary.json`.
    pub summary: serde_json::Map<String, serde_json::Value>,
}

impl<'a> Report<'a> {
    /// An empty report of the folder.
    pub fn new(cfg: &'a ExperimentConfig, store: &'a Store) -> Self {
        Report {
            cfg,
            store,
            found: HashMap::new(),
            claims: Vec::new(),
            figures: Vec::new(),
            sections: Vec::new(),
            missing: Vec::new(),
            summary: serde_json::Map::new(),
        }
    }

    /// Shares what a phase read with the phases and analyses after it (one value per type).
    pub fn put<T: Any>(&mut self, found: T) {
        self.found.insert(TypeId::of::<T>(), Box::new(found));
    }

    /// What an earlier phase shared, if it ran its report.
    pub fn get<T: Any>(&self) -> Option<&T> {
        self.found.get(&TypeId::of::<T>())?.downcast_ref()
    }

    /// Adds a figure written to `figures/<file>`.
    pub fn figure(&mut self, file: impl Into<String>, caption: impl Into<String>) {
        self.figures.push((file.into(), caption.into()));
    }

    /// Adds an entry of `summary.json`.
    ///
    /// # Errors
    /// A value that does not serialize.
    pub fn summarize(&mut self, key: &str, value: impl serde::Serialize) -> Result<()> {
        self.summary.insert(key.into(), serde_json::to_value(value)?);
        Ok(())
    }
}

/// An error naming what a phase needs from the exploration and does not find in the folder.
///
/// # Errors
/// `missing` is not empty.
pub fn require_explored(need: &str, inv: &Invocation, missing: &[String]) -> Result<()> {
    if missing.is_empty() {
        return Ok(());
    }
    anyhow::bail!(
        "{need} in {}: {} (run `explore --resume` with the same configuration: it runs what is missing and rebuilds a deleted or damaged model from its episodes)",
        inv.store.root.display(),
        missing.join(", ")
    )
}
