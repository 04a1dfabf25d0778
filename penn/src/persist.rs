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

/// Writes `bytes` to `path` through a temporary file in the same folder (`.NAME.PID.tmp`,
/// flushed to disk, then renamed over `path`), so an interrupted save leaves the old file or the
/// new one, never a torn file; a failed write removes its temporary file.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let Some(name) = path.file_name() else {
        return Err(std::io::Error::other("path has no file name"));
    };
    let tmp = path.with_file_name(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let written = std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::File::open(&tmp)?.sync_all())
        .and_then(|()| std::fs::rename(&tmp, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

impl Penn {
    /// The model file's bytes, as [`Penn::save`] writes them (for a caller that writes files
    /// its own way, e.g. into a results store).
    pub fn to_json(&self) -> Vec<u8> {
        let model = self.content();
        let file = ModelFile {
            format: FORMAT.to_string(),
            version: VERSION,
            checksum: content_checksum(&model),
            model,
        };
        serde_json::to_vec(&file).expect("a model always serializes")
    }

    /// Saves the model to `path` (atomically).
    ///
    /// # Errors
    /// [`PennError::Io`] if the file cannot be written.
    pub fn save(&self, path: &Path) -> Result<(), PennError> {
        write_atomic(path, &self.to_json()).map_err(|source| PennError::Io {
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
        // Structure first (the more telling error), then the checksum of the content.
        let parts: Vec<(&str, &Tensor<f32>)> = file
            .tensors
            .iter()
            .map(|t| (t.name.as_str(), &t.tensor))
            .collect();
        check_parts(&file.config, &file.normalizer, &parts, path)?;
        let found = content_checksum(&file);
        if found != checksum {
            return Err(corrupt(format!(
                "the content's checksum is {found}, the file says {checksum}: the file was edited or damaged"
            )));
        }
        let tensors = file.tensors.into_iter().map(|t| (t.name, t.tensor)).collect();
        assemble(file.config, file.normalizer, file.meta, tensors)
    }

    /// The checksum a model file of this model carries ([`fnv1a`] of its content as this build
    /// serializes it, 16 hex digits): the same string [`Penn::to_json`] writes.
    pub fn checksum(&self) -> String {
        content_checksum(&self.content())
    }

    fn content(&self) -> ModelContent {
        ModelContent {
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
        }
    }
}

/// Checks a model's parts as read from a file (`path` for the messages): the config, every
/// tensor's name, order and shape against it, finite weights, and the normalization statistics.
///
/// # Errors
/// [`PennError::InvalidConfig`], [`PennError::DimensionMismatch`],
/// [`PennError::NonFiniteWeights`] or [`PennError::Corrupt`].
pub(crate) fn check_parts(
    config: &PennConfig,
    norm: &Normalizer,
    tensors: &[(&str, &Tensor<f32>)],
    path: &Path,
) -> Result<(), PennError> {
    let corrupt = |message: String| PennError::Corrupt {
        path: path.to_path_buf(),
        message,
    };
    config.validate()?;
    let expected = expected_shapes(config);
    if expected.len() != tensors.len() {
        return Err(PennError::DimensionMismatch {
            what: format!("number of tensors in {}", path.display()),
            expected: expected.len().to_string(),
            found: tensors.len().to_string(),
        });
    }
    for ((name, dims), &(found, t)) in expected.iter().zip(tensors) {
        if name.as_str() != found || t.dims() != dims.as_slice() {
            return Err(PennError::DimensionMismatch {
                what: format!("tensor `{found}` in {}", path.display()),
                expected: format!("`{name}` {dims:?}"),
                found: format!("`{found}` {:?}", t.dims()),
            });
        }
        if !t.all_finite() {
            return Err(PennError::NonFiniteWeights {
                path: path.to_path_buf(),
                tensor: found.to_string(),
            });
        }
    }
    let n = config.state_dim;
    let p = config.pair_dim();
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
    Ok(())
}

/// A model from parts that passed [`check_parts`].
///
/// # Errors
/// [`PennError::InvalidConfig`] (the config was checked: never in practice).
pub(crate) fn assemble(
    config: PennConfig,
    normalizer: Normalizer,
    meta: TrainingMeta,
    tensors: Vec<(String, Tensor<f32>)>,
) -> Result<Penn, PennError> {
    let mut model = Penn::new(config, 0)?;
    model.normalizer = normalizer;
    model.meta = meta;
    for (dst, (_, src)) in model.parameters_mut().into_iter().zip(tensors) {
        *dst = src;
    }
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_save_leaves_no_temporary_file() {
        let d = std::env::temp_dir().join(format!("penn-persist-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        // The rename fails: the target is a non-empty folder (an injected write error).
        let target = d.join("model.json");
        std::fs::create_dir_all(target.join("inside")).unwrap();
        assert!(write_atomic(&target, b"{}").is_err());
        write_atomic(&d.join("ok.json"), b"{}").unwrap();
        assert_eq!(std::fs::read(d.join("ok.json")).unwrap(), b"{}");
        let temps = std::fs::read_dir(&d)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .ends_with(".tmp")
            })
            .count();
        assert_eq!(temps, 0);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
