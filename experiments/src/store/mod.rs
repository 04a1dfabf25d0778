//! The results folder: where every cell writes, atomically, and how a run finds what is done.
//!
//! ```text
//! <out>/config.json                                the resolved configuration (+ hash)
//! <out>/explore/seed_S/<method>/progress.json      last finished iteration, hull vertices, rows
//! <out>/explore/seed_S/<method>/runs/iter_NNNN.json    the episode of iteration N
//! <out>/explore/seed_S/<method>/models/iter_NNNN.json  the PENN after iteration N
//! <out>/explore/seed_S/<method>/iterations.csv     the rows as CSV
//! <out>/deploy/seed_S/<method>/iter_NNNN.json      the trial of model N of seed S
//! <out>/deploy/seed_S/<method>/laps.json          the laps of its last model
//! <out>/figures/*.svg, <out>/REPORT.md, <out>/timing.json
//! ```

mod atomic;
pub mod cells;
mod finite;
pub mod lock;

use anyhow::{Context, Result, bail};
pub use atomic::sweep_stale_temps;
pub use finite::first_non_finite;
use mppi::strategy::Exploration;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// Paths of a results folder.
#[derive(Clone, Debug)]
pub struct Store {
    /// The folder.
    pub root: PathBuf,
}

impl Store {
    /// A store at `root` (created on first write).
    pub fn new(root: &Path) -> Self {
        Store {
            root: root.to_path_buf(),
        }
    }

    /// `<out>/config.json`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.json")
    }

    /// The folder of an exploration cell: method `m` with seed `seed`.
    pub fn explore_dir(&self, seed: u64, m: Exploration) -> PathBuf {
        self.root
            .join("explore")
            .join(format!("seed_{seed}"))
            .join(m.name())
    }

    /// Its progress file.
    pub fn progress(&self, seed: u64, m: Exploration) -> PathBuf {
        self.explore_dir(seed, m).join("progress.json")
    }

    /// The episode of iteration `i`.
    pub fn run(&self, seed: u64, m: Exploration, i: usize) -> PathBuf {
        self.explore_dir(seed, m)
            .join("runs")
            .join(format!("iter_{i:04}.json"))
    }

    /// The model after iteration `i`.
    pub fn model(&self, seed: u64, m: Exploration, i: usize) -> PathBuf {
        self.explore_dir(seed, m)
            .join("models")
            .join(format!("iter_{i:04}.json"))
    }

    /// The trial of model `i` of the exploration cell (`seed`, `m`).
    pub fn trial(&self, seed: u64, m: Exploration, i: usize) -> PathBuf {
        self.root
            .join("deploy")
            .join(format!("seed_{seed}"))
            .join(m.name())
            .join(format!("iter_{i:04}.json"))
    }

    /// The laps the last model of the exploration cell (`seed`, `m`) drove.
    pub fn laps(&self, seed: u64, m: Exploration) -> PathBuf {
        self.root
            .join("deploy")
            .join(format!("seed_{seed}"))
            .join(m.name())
            .join("laps.json")
    }

    /// A figure.
    pub fn figure(&self, name: &str) -> PathBuf {
        self.root.join("figures").join(name)
    }
}

/// Writes `value` as pretty JSON to `path` atomically (temp file + rename), creating folders.
/// Every results file is written here, so every float in one reads back: a NaN or infinite
/// value is refused before anything is written, naming its path in the value
/// ([`first_non_finite`]; JSON has no such numbers, `serde_json` would write `null`).
///
/// # Errors
/// A non-finite float, or a failed write.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    if let Some((field, v)) = first_non_finite(value) {
        bail!(
            "refusing to write {}: `{field}` is {v} (a results file holds finite numbers only; the run produced a \
             non-finite value there: check the configuration values that feed it)",
            path.display()
        );
    }
    let bytes = serde_json::to_vec_pretty(value)?;
    write_bytes(path, &bytes)
}

/// Writes bytes atomically, creating folders.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    atomic::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Reads JSON from `path`, or `None` if the file does not exist.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<Option<T>> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(
            serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?,
        )),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// A shard `I/N` of the cells: cell `c` belongs to it when `c % N == I`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard's index I.
    pub index: usize,
    /// Number of shards N.
    pub count: usize,
}

impl Shard {
    /// Everything.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether cell `c` is in this shard.
    pub fn has(&self, c: usize) -> bool {
        c % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard `{s}` is not I/N"))?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| format!("bad shard index `{i}`"))?,
            n.trim().parse().map_err(|_| format!("bad shard count `{n}`"))?,
        );
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 ≤ I < N"));
        }
        Ok(Shard { index, count })
    }
}
