//! Model files: versioned JSON holding the config, the normalization statistics, every weight
//! tensor by name, and the training metadata; written atomically.
//!
//! f32 weights are written in the shortest decimal form that parses back to the same bits, so a
//! save → load round trip is bit-exact. The file carries an FNV-1a checksum of its model content
//! as this build serializes it: a load re-serializes what it parsed and compares, so an edited
//! weight (one changed digit) or a torn copy is an error, not a silently different model.

use crate::model::{TrainingMeta, expected_shapes};
use crate::{Normalizer, Penn, PennConfig, PennError};
use autodiff::Tensor;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// Format tag of a model file.
pub const FORMAT: &str = "penn-model";
/// Version this build writes and reads (2: the content and its checksum).
pub const VERSION: u32 = 2;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    version: u32,
    /// [`fnv1a`] of the serialized `model`, as 16 hex digits.
    checksum: String,
    model: ModelContent,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelContent {
    config: PennConfig,
    normalizer: Normalizer,
    meta: TrainingMeta,
    tensors: Vec<NamedTensor>,
}

/// The 64-bit FNV-1a hash of `bytes` (offset basis 0xcbf29ce484222325, prime 0x100000001b3).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

fn content_checksum(content: &ModelContent) -> String {
    let bytes = serde_json::to_vec(content).expect("a model always serializes");
    format!("{:016x}", fnv1a(&bytes))
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct NamedTensor {
    name: String,
    tensor: Tensor<f32>,
}

/// Writes `bytes` to `path` atomically: to a temporary file in the same directory
/// (`.NAME.HOST-PID.tmp`), flushed to disk, then renamed over `path`. An interrupted write
/// leaves either the old file or the new one, never a torn file; a write that fails (a full
/// disk) removes its temporary file, and one left by a killed process is removed by
/// [`sweep_stale_temps`].
///
/// # Errors
/// The I/O error, with the path.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("path has no file name"))?;
    let tmp = dir.join(format!(
        ".{}.{}-{}.tmp",
        name.to_string_lossy(),
        host(),
        std::process::id()
    ));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// This machine's host name (Linux: `/proc/sys/kernel/hostname`), so a shared folder's
/// temporary files name the machine whose process wrote them.
fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().replace(['/', '.'], "_"))
        .ok()
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "host".into())
}

/// Removes, anywhere under `root`, the temporary files of [`write_atomic`] left by processes
/// of this machine that no longer run (killed during a save). Files of live processes and of
/// other machines are left alone. Returns how many were removed.
///
/// # Errors
/// An unreadable folder.
pub fn sweep_stale_temps(root: &Path) -> std::io::Result<usize> {
    let suffix_host = format!(".{}-", host());
    let proc_known = Path::new("/proc/self").exists();
    let mut removed = 0;
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let path = entry.path();
            if entry.file_type()?.is_dir() {
                stack.push(path);
                continue;
            }
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(stem) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else {
                continue;
            };
            let Some(at) = stem.rfind(&suffix_host) else {
                continue;
            };
            let Ok(pid) = stem[at + suffix_host.len()..].parse::<u32>() else {
                continue;
            };
            let alive = !proc_known || Path::new(&format!("/proc/{pid}")).exists();
            if !alive && std::fs::remove_file(&path).is_ok() {
                removed += 1;
            }
        }
    }
    Ok(removed)
}

impl Penn {
    /// Saves the model to `path` (atomically).
    ///
    /// # Errors
    /// [`PennError::Io`] if the file cannot be written.
    pub fn save(&self, path: &Path) -> Result<(), PennError> {
        let model = ModelContent {
            config: self.config.clone(),
            normalizer: self.normalizer.clone(),
            meta: self.meta.clone(),
            tensors: self
                .parameters()
                .into_iter()
                .map(|(name, t)| NamedTensor {
                    name,
                    tensor: t.clone(),
                })
                .collect(),
        };
        let file = ModelFile {
            format: FORMAT.to_string(),
            version: VERSION,
            checksum: content_checksum(&model),
            model,
        };
        let json = serde_json::to_vec(&file).expect("a model always serializes");
        write_atomic(path, &json).map_err(|source| PennError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Loads a model saved by [`Penn::save`], checking the format, the version, every tensor's
    /// name and shape against the config, and that all weights are finite.
    ///
    /// # Errors
    /// [`PennError::Io`], [`PennError::Corrupt`], [`PennError::VersionMismatch`],
    /// [`PennError::DimensionMismatch`] or [`PennError::NonFiniteWeights`].
    pub fn load(path: &Path) -> Result<Self, PennError> {
        let bytes = std::fs::read(path).map_err(|source| PennError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let corrupt = |message: String| PennError::Corrupt {
            path: path.to_path_buf(),
            message,
        };
        // Read the header first so a file of another version is reported as such, not as a
        // parse error of fields that changed.
        let header: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| corrupt(e.to_string()))?;
        if header.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
            return Err(corrupt(format!("not a `{FORMAT}` file")));
        }
        let version = header
            .get("version")
            .and_then(|v| v.as_u64())
            .ok_or_else(|| corrupt("no version".into()))?;
        if version != VERSION as u64 {
            return Err(PennError::VersionMismatch {
                path: path.to_path_buf(),
                found: version as u32,
                expected: VERSION,
            });
        }
        let ModelFile {
            checksum,
            model: file,
            ..
        } = serde_json::from_value(header).map_err(|e| corrupt(e.to_string()))?;
        file.config.validate()?;
        let expected = expected_shapes(&file.config);
        if expected.len() != file.tensors.len() {
            return Err(PennError::DimensionMismatch {
                what: format!("number of tensors in {}", path.display()),
                expected: expected.len().to_string(),
                found: file.tensors.len().to_string(),
            });
        }
        for ((name, dims), t) in expected.iter().zip(&file.tensors) {
            if *name != t.name || t.tensor.dims() != dims.as_slice() {
                return Err(PennError::DimensionMismatch {
                    what: format!("tensor `{}` in {}", t.name, path.display()),
                    expected: format!("`{name}` {dims:?}"),
                    found: format!("`{}` {:?}", t.name, t.tensor.dims()),
                });
            }
            if !t.tensor.all_finite() {
                return Err(PennError::NonFiniteWeights {
                    path: path.to_path_buf(),
                    tensor: t.name.clone(),
                });
            }
        }
        let n = file.config.state_dim;
        let p = file.config.pair_dim();
        let norm = &file.normalizer;
        if norm.pair_mean.len() != p
            || norm.pair_std.len() != p
            || norm.target_mean.len() != n
            || norm.target_std.len() != n
        {
            return Err(PennError::DimensionMismatch {
                what: format!("normalization statistics in {}", path.display()),
                expected: format!("{p} input and {n} target components"),
                found: format!("{} and {}", norm.pair_mean.len(), norm.target_mean.len()),
            });
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let spread = |v: &[f64]| v.iter().all(|&x| x.is_finite() && x > 0.0);
        if !(finite(&norm.pair_mean) && finite(&norm.target_mean)) {
            return Err(corrupt("a normalization mean is not finite".into()));
        }
        if !(spread(&norm.pair_std) && spread(&norm.target_std)) {
            return Err(corrupt(
                "a normalization standard deviation is not a positive finite number".into(),
            ));
        }
        // Structure first (the more telling error), then the checksum of the content.
        let found = content_checksum(&file);
        if found != checksum {
            return Err(corrupt(format!(
                "the content's checksum is {found}, the file says {checksum}: the file was edited or damaged"
            )));
        }
        let mut model = Penn::new(file.config, 0)?;
        model.normalizer = file.normalizer;
        model.meta = file.meta;
        for (dst, src) in model.parameters_mut().into_iter().zip(file.tensors) {
            *dst = src.tensor;
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("penn-persist-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn temps(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn a_failed_write_leaves_no_temporary_file() {
        let d = scratch("failed");
        // The rename fails: the target is a non-empty folder (an injected write error).
        let target = d.join("model.json");
        std::fs::create_dir_all(target.join("inside")).unwrap();
        assert!(write_atomic(&target, b"{}").is_err());
        assert!(temps(&d).is_empty(), "{:?}", temps(&d));
        write_atomic(&d.join("ok.json"), b"{}").unwrap();
        assert_eq!(std::fs::read(d.join("ok.json")).unwrap(), b"{}");
        assert!(temps(&d).is_empty());
    }

    #[test]
    fn sweeping_removes_dead_writers_temporaries_only() {
        let d = scratch("sweep");
        std::fs::create_dir_all(d.join("sub")).unwrap();
        // PID 0 never names a user process; our own PID is alive.
        let dead = d.join("sub").join(format!(".a.json.{}-0.tmp", host()));
        let live = d.join(format!(".b.json.{}-{}.tmp", host(), std::process::id()));
        let other_host = d.join(".c.json.elsewhere-0.tmp");
        for p in [&dead, &live, &other_host] {
            std::fs::write(p, b"x").unwrap();
        }
        assert_eq!(sweep_stale_temps(&d).unwrap(), 1);
        assert!(!dead.exists() && live.exists() && other_host.exists());
    }
}
