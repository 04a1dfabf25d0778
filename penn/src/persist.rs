//! Model files: versioned JSON holding the config, the normalization statistics, every weight
//! tensor by name, and the training metadata; written atomically.
//!
//! f32 weights are written in the shortest decimal form that parses back to the same bits, so a
//! save → load round trip is bit-exact.

use crate::model::{TrainingMeta, expected_shapes};
use crate::{Normalizer, Penn, PennConfig, PennError};
use autodiff::Tensor;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// Format tag of a model file.
pub const FORMAT: &str = "penn-model";
/// Version this build writes and reads.
pub const VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    version: u32,
    config: PennConfig,
    normalizer: Normalizer,
    meta: TrainingMeta,
    tensors: Vec<NamedTensor>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct NamedTensor {
    name: String,
    tensor: Tensor<f32>,
}

/// Writes `bytes` to `path` atomically: to a temporary file in the same directory, flushed to
/// disk, then renamed over `path`. An interrupted write leaves either the old file or the new
/// one, never a torn file.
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
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

impl Penn {
    /// Saves the model to `path` (atomically).
    ///
    /// # Errors
    /// [`PennError::Io`] if the file cannot be written.
    pub fn save(&self, path: &Path) -> Result<(), PennError> {
        let file = ModelFile {
            format: FORMAT.to_string(),
            version: VERSION,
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
        let file: ModelFile = serde_json::from_value(header).map_err(|e| corrupt(e.to_string()))?;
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
        let mut model = Penn::new(file.config, 0)?;
        model.normalizer = file.normalizer;
        model.meta = file.meta;
        for (dst, src) in model.parameters_mut().into_iter().zip(file.tensors) {
            *dst = src.tensor;
        }
        Ok(model)
    }
}
