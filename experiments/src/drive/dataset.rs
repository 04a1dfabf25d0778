//! The appendix's driving dataset: the scripted driver's three styles on the appendix track,
//! written to `ablate/dataset.csv` and read back (the ablation's models and the yardstick of
//! the exploration models train and score on what the file holds).

use crate::config::ExperimentConfig;
use crate::config::ScriptedConfig;
use crate::drive::scripted::scripted_runs;
use crate::drive::{Run, seed_for};
use crate::store::{Store, write_bytes};
use anyhow::Result;
use penn::Episode;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where the dataset is written.
pub fn dataset_path(store: &Store) -> PathBuf {
    store.root.join("ablate").join("dataset.csv")
}

/// The columns of the dataset file.
pub const COLUMNS: [&str; 14] = [
    "episode", "style", "step", "t", "vx", "vy", "r", "steer", "v_des", "vx_true", "vy_true", "r_true", "x",
    "y",
];

/// One episode of the dataset as read back: its style and the model's view of it.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetEpisode {
    /// The driving style's name.
    pub style: String,
    /// Observed states and executed actions.
    pub episode: Episode,
    /// The true states, `[T][3]`.
    pub truth: Vec<f32>,
}

/// A dataset file that cannot be used, naming the file and the line.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file cannot be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The header is not the documented one.
    #[error("{path}:1: the header must be `{expected}`")]
    Header {
        /// The file.
        path: PathBuf,
        /// The documented header.
        expected: String,
    },
    /// A row has the wrong number of columns.
    #[error("{path}:{line}: {found} columns, expected {expected}")]
    Columns {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Columns found.
        found: usize,
        /// Columns expected.
        expected: usize,
    },
    /// A value does not parse or is not finite.
    #[error("{path}:{line}: column `{column}` is `{text}`, not a finite number")]
    Value {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The text found.
        text: String,
    },
    /// Steps of an episode are not 0, 1, 2, … in order.
    #[error("{path}:{line}: episode {episode} step {step} does not follow its previous row")]
    Order {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Episode id.
        episode: usize,
        /// Step found.
        step: usize,
    },
    /// No rows.
    #[error("{path}: no data rows")]
    Empty {
        /// The file.
        path: PathBuf,
    },
}

/// Writes the dataset as CSV: the header [`COLUMNS`], then one row per 10 Hz sample —
/// episode id (0, 1, … in order), style name, step within the episode (0, 1, …), time [s], the
/// observed (noisy) v_x, v_y [m/s] and r [rad/s] that the models see, the executed action
/// (steering-wheel angle [rad], desired speed [m/s]; 0, 0 in an episode's last row, which has no
/// action), the true v_x, v_y, r, and the position x, y [m]. Numbers are written in the shortest
/// form that reads back to the same f32.
///
/// # Errors
/// A failed write.
pub fn write_dataset(path: &Path, runs: &[(String, Run)]) -> Result<()> {
    let mut s = COLUMNS.join(",");
    s.push('\n');
    for (e, (style, run)) in runs.iter().enumerate() {
        let rows = run
            .samples
            .iter()
            .map(|x| (x, x.u))
            .chain([(&run.last, [0.0, 0.0])]);
        for (k, (x, u)) in rows.enumerate() {
            let _ = writeln!(
                s,
                "{e},{style},{k},{},{},{},{},{},{},{},{},{},{},{}",
                x.t, x.x[0], x.x[1], x.x[2], u[0], u[1], x.truth[0], x.truth[1], x.truth[2], x.p[0], x.p[1]
            );
        }
    }
    write_bytes(path, s.as_bytes())
}

/// Reads a dataset written by [`write_dataset`] (or by hand in its format).
///
/// # Errors
/// [`DatasetError`] naming the file and line of the first problem.
pub fn read_dataset(path: &Path) -> Result<Vec<DatasetEpisode>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines();
    let expected = COLUMNS.join(",");
    if lines.next().map(str::trim) != Some(expected.as_str()) {
        return Err(DatasetError::Header {
            path: path.to_path_buf(),
            expected,
        });
    }
    let mut out: Vec<DatasetEpisode> = Vec::new();
    let mut current: Option<usize> = None;
    let mut next_step = 0;
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != COLUMNS.len() {
            return Err(DatasetError::Columns {
                path: path.to_path_buf(),
                line: line_no,
                found: f.len(),
                expected: COLUMNS.len(),
            });
        }
        let value_error = |c: usize| DatasetError::Value {
            path: path.to_path_buf(),
            line: line_no,
            column: COLUMNS[c],
            text: f[c].to_string(),
        };
        let int = |c: usize| f[c].trim().parse::<usize>().map_err(|_| value_error(c));
        let num = |c: usize| {
            f[c].trim()
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| value_error(c))
        };
        let (episode, step) = (int(0)?, int(2)?);
        let values: Vec<f32> = (3..COLUMNS.len()).map(num).collect::<Result<_, _>>()?;
        let new_episode = current != Some(episode);
        let in_order = if new_episode {
            step == 0 && current.is_none_or(|c| episode == c + 1) && (current.is_some() || episode == 0)
        } else {
            step == next_step
        };
        if !in_order {
            return Err(DatasetError::Order {
                path: path.to_path_buf(),
                line: line_no,
                episode,
                step,
            });
        }
        if new_episode {
            out.push(DatasetEpisode {
                style: f[1].trim().to_string(),
                episode: Episode::default(),
                truth: Vec::new(),
            });
            current = Some(episode);
        }
        next_step = step + 1;
        let e = out.last_mut().expect("pushed above");
        e.episode.states.extend_from_slice(&values[1..4]);
        e.episode.actions.extend_from_slice(&values[4..6]);
        e.truth.extend_from_slice(&values[6..9]);
    }
    if out.is_empty() {
        return Err(DatasetError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(out)
}

/// Drives the dataset (every style on the appendix track), seeded from the run's seed.
///
/// # Errors
/// An invalid track or vehicle.
pub fn drive_dataset(cfg: &ExperimentConfig) -> Result<Vec<(String, Run)>> {
    let world = Arc::new(cfg.ablate.track.build()?);
    let mut out = Vec::new();
    for (i, style) in cfg.ablate.styles.iter().enumerate() {
        let seed = seed_for(cfg.seed(), "ablate-dataset", i as u64, 0);
        let driving = ScriptedConfig {
            minutes: cfg.ablate.minutes / cfg.ablate.styles.len() as f64,
            ..style.driving.clone()
        };
        for run in scripted_runs(cfg, &driving, world.clone(), seed)? {
            out.push((style.name.clone(), run));
        }
    }
    Ok(out)
}

/// The dataset of the run: read from `ablate/dataset.csv`, driven and written first if absent.
///
/// # Errors
/// A failed drive or write, or a dataset file that cannot be used.
pub fn dataset(cfg: &ExperimentConfig, store: &Store) -> Result<Vec<DatasetEpisode>> {
    let path = dataset_path(store);
    if !path.exists() {
        write_dataset(&path, &drive_dataset(cfg)?)?;
    }
    Ok(read_dataset(&path)?)
}
