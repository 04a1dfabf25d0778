//! Safetensors model files: the weights for PyTorch and NumPy users, the rest in the metadata.
//!
//! [Safetensors](https://huggingface.co/docs/safetensors) is an 8-byte little-endian header
//! length N, N bytes of JSON header (padded with spaces to a multiple of 8 bytes), then the raw
//! tensor bytes. The header maps each tensor name to its `dtype`, `shape` and `data_offsets`
//! (`[begin, end)` into the bytes after the header), and `__metadata__` to a string map.
//!
//! A PENN's file holds every tensor of [`Penn::parameters`] under the same name, f32
//! little-endian, row-major, in the same order — the same bits as the JSON model:
//!
//! | name | shape | meaning |
//! |---|---|---|
//! | `layers.{l}.weight` | `[B, in, out]` | layer l of all B members, `o_b = z_b W_b + b_b` (eq. 18–19) |
//! | `layers.{l}.bias` | `[B, out]` | its bias |
//! | `recurrent.weight`, `recurrent.bias` | `[B, D, G·D]`, `[B, G·D]` | a recurrent first layer's hidden side (G gates) |
//! | `encoder.{b}.conv{1,2}_{weight,bias}` | `[c, c_in, 3, 3]`, `[c]` | member b's map encoder |
//! | `encoder.map_weight` | `[B, c₂·side², hidden₁]` | the first layer's map part |
//! | `max_logvar`, `min_logvar` | `[n]` | the learnable log-variance bounds (standardized) |
//!
//! The metadata (strings): `format` = [`FORMAT`], `version` = [`VERSION`], `config`
//! ([`crate::PennConfig`] as JSON), `normalizer` ([`crate::Normalizer`] as JSON), `meta`
//! ([`crate::TrainingMeta`] as JSON), `source_checksum` (the checksum of the `penn-model` JSON
//! of the same model, [`Penn::checksum`]) and two descriptions for a reader: `input` and
//! `output`, the text of [`INPUT`] and [`OUTPUT`].
//!
//! This module writes the format itself, so an export is the same bytes on every run (the
//! metadata in a fixed order); it reads with the `safetensors` crate (Hugging Face's own Rust
//! implementation), whose parser also checks every file this module writes in the tests.

use crate::persist::{assemble, check_parts};
use crate::{Normalizer, Penn, PennConfig, PennError, TrainingMeta};
use autodiff::Tensor;
use safetensors::{Dtype, SafeTensors};
use std::path::Path;

/// `format` of a PENN safetensors file.
pub const FORMAT: &str = "penn-safetensors";
/// `version` this build writes and reads.
pub const VERSION: &str = "1";

/// What the network reads (the metadata's `input`).
pub const INPUT: &str = "a window of the H newest (x, u) pairs, oldest first, each x = (v_x [m/s], v_y [m/s], r [rad/s]) then u = (steering-wheel angle [rad], desired speed [m/s]), physical units; the network sees each value standardized, (v - pair_mean[i]) / pair_std[i] with i its place in the pair (normalizer); a map-encoder model also reads a side x side elevation patch [m], not rescaled";

/// What the network computes (the metadata's `output`).
pub const OUTPUT: &str = "per member: 2n values, the standardized mean z of xdot = (x_{t+1} - x_t)/dt, then the raw log-variance r; bounded l = min + softplus(max - softplus(max - r) - min) with max_logvar, min_logvar; xdot = target_mean + target_std * z, its variance exp(l) * target_std^2; hidden layers ReLU, the last linear; the paper's scaled residual is xdot * dt / state_scale (config)";

/// Metadata keys in the order they are written.
const KEYS: [&str; 8] = [
    "format",
    "version",
    "config",
    "normalizer",
    "meta",
    "source_checksum",
    "input",
    "output",
];

impl Penn {
    /// The model as a safetensors file's bytes (see the module docs for the layout).
    pub fn to_safetensors(&self) -> Vec<u8> {
        let values = [
            FORMAT.to_string(),
            VERSION.to_string(),
            json(&self.config),
            json(&self.normalizer),
            json(&self.meta),
            self.checksum(),
            INPUT.to_string(),
            OUTPUT.to_string(),
        ];
        let metadata: Vec<(&str, &str)> = KEYS
            .iter()
            .copied()
            .zip(values.iter().map(String::as_str))
            .collect();
        let params = self.parameters();
        let tensors: Vec<(&str, &[usize], &[f32])> = params
            .iter()
            .map(|(n, t)| (n.as_str(), t.dims(), t.data()))
            .collect();
        write_safetensors(&tensors, &metadata)
    }

    /// Writes [`Penn::to_safetensors`] to `path` (atomically).
    ///
    /// # Errors
    /// [`PennError::Io`] if the file cannot be written.
    pub fn save_safetensors(&self, path: &Path) -> Result<(), PennError> {
        crate::persist::write_atomic(path, &self.to_safetensors()).map_err(|source| PennError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads a model from a safetensors file: the metadata's `config`, `normalizer` (and `meta`,
    /// optional), every tensor of the config by name with its shape, f32. A `source_checksum`,
    /// when present, must be the imported model's [`Penn::checksum`] (the file is an unmodified
    /// export); a file made elsewhere (a fine-tuned model) may leave it out.
    ///
    /// # Errors
    /// [`PennError::Io`]; [`PennError::Corrupt`] naming what is wrong (not safetensors, a
    /// truncated body, a missing metadata key or tensor, a dtype other than F32, a checksum that
    /// does not match); [`PennError::DimensionMismatch`] for a wrong shape;
    /// [`PennError::NonFiniteWeights`]; [`PennError::InvalidConfig`].
    pub fn load_safetensors(path: &Path) -> Result<Penn, PennError> {
        let bytes = std::fs::read(path).map_err(|source| PennError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_safetensors(&bytes, path)
    }

    /// [`Penn::load_safetensors`] from bytes (`path` names the source in errors).
    ///
    /// # Errors
    /// As [`Penn::load_safetensors`].
    pub fn from_safetensors(bytes: &[u8], path: &Path) -> Result<Penn, PennError> {
        let corrupt = |message: String| PennError::Corrupt {
            path: path.to_path_buf(),
            message,
        };
        let file = SafeTensors::deserialize(bytes)
            .map_err(|e| corrupt(format!("not a readable safetensors file: {e:?}")))?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| corrupt(format!("not a readable safetensors file: {e:?}")))?;
        let empty = Default::default();
        let meta = header.metadata().as_ref().unwrap_or(&empty);
        let get = |key: &str| {
            meta.get(key)
                .ok_or_else(|| corrupt(format!("the metadata has no `{key}`")))
        };
        if get("format")? != FORMAT {
            return Err(corrupt(format!("the metadata's `format` is not `{FORMAT}`")));
        }
        if get("version")? != VERSION {
            return Err(corrupt(format!(
                "the metadata's `version` is {}, this build reads {VERSION}",
                get("version")?
            )));
        }
        let parse = |key: &str| -> Result<serde_json::Value, PennError> {
            serde_json::from_str(get(key)?).map_err(|e| corrupt(format!("the metadata's `{key}`: {e}")))
        };
        let config: PennConfig = serde_json::from_value(parse("config")?)
            .map_err(|e| corrupt(format!("the metadata's `config`: {e}")))?;
        let normalizer: Normalizer = serde_json::from_value(parse("normalizer")?)
            .map_err(|e| corrupt(format!("the metadata's `normalizer`: {e}")))?;
        let training: TrainingMeta = match meta.get("meta") {
            Some(_) => serde_json::from_value(parse("meta")?)
                .map_err(|e| corrupt(format!("the metadata's `meta`: {e}")))?,
            None => TrainingMeta::default(),
        };
        config.validate()?;
        let expected = crate::model::expected_shapes(&config);
        let names: std::collections::HashSet<&str> = expected.iter().map(|(n, _)| n.as_str()).collect();
        if let Some(extra) = file.names().into_iter().find(|n| !names.contains(n)) {
            return Err(corrupt(format!(
                "tensor `{extra}` is not part of this config's model"
            )));
        }
        let mut tensors = Vec::with_capacity(expected.len());
        for (name, _) in &expected {
            let view = file
                .tensor(name)
                .map_err(|_| corrupt(format!("tensor `{name}` is missing")))?;
            if view.dtype() != Dtype::F32 {
                return Err(corrupt(format!("tensor `{name}` is {:?}, not F32", view.dtype())));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.push((name.clone(), Tensor::from_vec(view.shape(), data)));
        }
        let parts: Vec<(&str, &Tensor<f32>)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        check_parts(&config, &normalizer, &parts, path)?;
        let model = assemble(config, normalizer, training, tensors)?;
        if let Some(expected) = meta.get("source_checksum") {
            let found = model.checksum();
            if &found != expected {
                return Err(corrupt(format!(
                    "the model's checksum is {found}, the metadata's `source_checksum` says {expected}: the weights or statistics differ from the exported model (remove `source_checksum` from a model changed on purpose)"
                )));
            }
        }
        Ok(model)
    }
}

/// A safetensors file of f32 tensors `(name, shape, values)`, in the given order, with the
/// metadata in the given order: the same bytes for the same arguments.
///
/// # Panics
/// If a tensor's values do not fill its shape.
pub fn write_safetensors(tensors: &[(&str, &[usize], &[f32])], metadata: &[(&str, &str)]) -> Vec<u8> {
    let mut header = String::from("{\"__metadata__\":{");
    for (i, (k, v)) in metadata.iter().enumerate() {
        if i > 0 {
            header.push(',');
        }
        header.push_str(&quote(k));
        header.push(':');
        header.push_str(&quote(v));
    }
    header.push('}');
    let mut offset = 0usize;
    for (name, dims, data) in tensors {
        assert_eq!(dims.iter().product::<usize>(), data.len(), "tensor `{name}`");
        let bytes = 4 * data.len();
        header.push_str(&format!(
            ",{}:{{\"dtype\":\"F32\",\"shape\":{:?},\"data_offsets\":[{},{}]}}",
            quote(name),
            dims,
            offset,
            offset + bytes
        ));
        offset += bytes;
    }
    header.push('}');
    // Pad the header with spaces so the data start 8-byte aligned, as the crate does.
    while !header.len().is_multiple_of(8) {
        header.push(' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + offset);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for (_, _, data) in tensors {
        for v in *data {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// A JSON string literal of `s`.
fn quote(s: &str) -> String {
    serde_json::to_string(s).expect("a string always serializes")
}

/// A metadata value: the JSON of one of the model's parts.
fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("the model's parts always serialize")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{InferenceEngine, Uncertainty};

    fn model() -> Penn {
        let config = PennConfig {
            members: 3,
            hidden: vec![8, 6],
            history: 2,
            ..PennConfig::paper()
        };
        let mut m = Penn::new(config, 7).unwrap();
        m.set_normalizer(Normalizer {
            pair_mean: vec![8.0, -0.03, -0.05, -0.4, 10.7],
            pair_std: vec![3.7, 0.48, 0.39, 4.3, 5.0],
            target_mean: vec![0.14, -0.04, -0.018],
            target_std: vec![8.7, 4.3, 1.15],
            fitted: true,
        });
        m
    }

    fn path() -> &'static Path {
        Path::new("model.safetensors")
    }

    #[test]
    fn an_export_reads_back_as_the_same_model_predicting_the_same_bits() {
        let m = model();
        let back = Penn::from_safetensors(&m.to_safetensors(), path()).unwrap();
        assert_eq!(back, m);
        let (a, b) = (InferenceEngine::new(&m), InferenceEngine::new(&back));
        let (mut wa, mut wb) = (a.workspace(4), b.workspace(4));
        let inputs: Vec<f32> = (0..4 * a.input_dim())
            .map(|i| ((i * 37) % 23) as f32 * 0.3 - 3.0)
            .collect();
        let (pa, pb) = (
            a.predict(&inputs, None, Uncertainty::Jrd, &mut wa),
            b.predict(&inputs, None, Uncertainty::Jrd, &mut wb),
        );
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(pa.mean), bits(pb.mean));
        assert_eq!(bits(pa.variance), bits(pb.variance));
        assert_eq!(bits(pa.uncertainty), bits(pb.uncertainty));
        // The same bytes on every export (the metadata in a fixed order).
        assert_eq!(m.to_safetensors(), back.to_safetensors());
    }

    #[test]
    fn the_bytes_follow_the_format_specification() {
        let m = model();
        let bytes = m.to_safetensors();
        // 8 bytes of little-endian header length, the header, then the data.
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0, "the data start 8-byte aligned");
        let text = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
        assert!(text.starts_with('{') && text.trim_end_matches(' ').ends_with('}'));
        let header: serde_json::Value = serde_json::from_str(text).unwrap();
        let obj = header.as_object().unwrap();
        let meta = obj["__metadata__"].as_object().unwrap();
        for k in KEYS {
            assert!(meta[k].is_string(), "metadata `{k}` is a string");
        }
        assert_eq!(meta["source_checksum"], m.checksum().as_str());
        // Every tensor F32 with its shape, back to back in parameter order from offset 0.
        let data = &bytes[8 + n..];
        let mut at = 0u64;
        for (name, t) in m.parameters() {
            let info = obj[&name].as_object().unwrap();
            assert_eq!(info["dtype"], "F32");
            let shape: Vec<usize> = serde_json::from_value(info["shape"].clone()).unwrap();
            assert_eq!(shape, t.dims());
            let [lo, hi]: [u64; 2] = serde_json::from_value(info["data_offsets"].clone()).unwrap();
            assert_eq!((lo, hi), (at, at + 4 * t.numel() as u64), "{name}");
            let raw = &data[lo as usize..hi as usize];
            for (v, b) in t.data().iter().zip(raw.chunks_exact(4)) {
                assert_eq!(v.to_bits(), u32::from_le_bytes(b.try_into().unwrap()));
            }
            at = hi;
        }
        assert_eq!(at as usize, data.len(), "no bytes after the last tensor");
        assert_eq!(obj.len(), m.parameters().len() + 1);
        // Hugging Face's parser agrees.
        let parsed = SafeTensors::deserialize(&bytes).unwrap();
        assert_eq!(parsed.len(), m.parameters().len());
    }

    /// A file written by the `safetensors` crate from `m`'s tensors and metadata, with `edit`
    /// applied to the (name, dtype, shape, bytes) list and the metadata first.
    fn crafted(
        m: &Penn,
        edit: impl FnOnce(
            &mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
            &mut std::collections::HashMap<String, String>,
        ),
    ) -> Vec<u8> {
        let bytes = m.to_safetensors();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let mut meta = header.metadata().clone().unwrap();
        let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = m
            .parameters()
            .into_iter()
            .map(|(n, t)| {
                let raw = t.data().iter().flat_map(|v| v.to_le_bytes()).collect();
                (n, Dtype::F32, t.dims().to_vec(), raw)
            })
            .collect();
        edit(&mut tensors, &mut meta);
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
            .iter()
            .map(|(n, d, s, b)| {
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
                )
            })
            .collect();
        safetensors::serialize(views, Some(meta)).unwrap()
    }

    fn error(bytes: &[u8]) -> String {
        Penn::from_safetensors(bytes, path()).unwrap_err().to_string()
    }

    #[test]
    fn a_file_written_by_the_reference_crate_loads() {
        let m = model();
        let back = Penn::from_safetensors(&crafted(&m, |_, _| {}), path()).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn bad_files_are_refused_with_what_is_wrong() {
        let m = model();
        let e = error(&crafted(&m, |t, _| {
            t.retain(|x| x.0 != "layers.1.bias");
        }));
        assert!(e.contains("`layers.1.bias` is missing"), "{e}");
        let e = error(&crafted(&m, |t, _| {
            let x = t.iter_mut().find(|x| x.0 == "layers.0.bias").unwrap();
            x.2 = vec![x.2[1], x.2[0]];
        }));
        assert!(e.contains("layers.0.bias") && e.contains("[3, 8]"), "{e}");
        let e = error(&crafted(&m, |t, _| {
            let x = t.iter_mut().find(|x| x.0 == "max_logvar").unwrap();
            x.1 = Dtype::F64;
            x.2 = vec![1, 3];
            x.3.extend(vec![0u8; 12]);
        }));
        assert!(e.contains("`max_logvar` is F64, not F32"), "{e}");
        let e = error(&crafted(&m, |_, meta| {
            meta.remove("normalizer");
        }));
        assert!(e.contains("no `normalizer`"), "{e}");
        let e = error(&crafted(&m, |t, _| {
            t[0].3[0] ^= 1;
        }));
        assert!(e.contains("source_checksum"), "{e}");
        let e = error(&crafted(&m, |t, _| {
            t.push(("extra".into(), Dtype::F32, vec![1], vec![0; 4]));
        }));
        assert!(e.contains("`extra` is not part"), "{e}");
        let e = error(&crafted(&m, |_, meta| {
            meta.insert("config".into(), "{\"members\": 3".into());
        }));
        assert!(e.contains("`config`"), "{e}");
        // A truncated body, a truncated header, a file of another kind.
        let bytes = m.to_safetensors();
        for cut in [bytes.len() - 3, 20, 4] {
            let e = error(&bytes[..cut]);
            assert!(e.contains("not a readable safetensors file"), "{cut}: {e}");
        }
        let e = error(&crafted(&m, |_, meta| {
            meta.insert("format".into(), "penn-model".into());
        }));
        assert!(e.contains("`format`"), "{e}");
        // A changed model without its checksum loads (a fine-tuned export).
        let back = Penn::from_safetensors(
            &crafted(&m, |t, meta| {
                t[0].3[0] ^= 1;
                meta.remove("source_checksum");
            }),
            path(),
        )
        .unwrap();
        assert_ne!(back, m);
    }
}
