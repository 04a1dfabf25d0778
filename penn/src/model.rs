//! The ensemble layers and the PENN model as an `autodiff` graph (used for training and as the
//! reference for the fast inference path).

use crate::{FirstLayer, MapEncoderConfig, Normalizer, PennConfig, PennError};
use autodiff::{Activation, CellWeights, Float, Graph, Tensor, Var, init::uniform_fan_in};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One layer of all B members, eq. (18)–(19): `o_b = z_b W_b + b_b`, weights `[B, in, out]`,
/// bias `[B, out]`. Each member is initialized independently by eq. (17) — the only difference
/// between members.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnsembleLinear {
    /// W, shape `[B, in, out]`.
    pub weight: Tensor<f32>,
    /// b, shape `[B, out]`.
    pub bias: Tensor<f32>,
}

impl EnsembleLinear {
    /// A layer initialized by eq. (17) with `fan_in` = the layer's full input width.
    pub fn new(members: usize, inputs: usize, outputs: usize, fan_in: usize, rng: &mut ChaCha8Rng) -> Self {
        EnsembleLinear {
            weight: uniform_fan_in(&[members, inputs, outputs], fan_in, rng),
            bias: uniform_fan_in(&[members, outputs], fan_in, rng),
        }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.weight.dims()[1]
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.weight.dims()[2]
    }
}

/// Per-member convolution weights of the elevation-map encoder, and the first MLP layer's weights
/// on the map features (the layer's history part is `Penn`'s first [`EnsembleLinear`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapEncoder {
    /// Per member: conv1 weights `[c₁, 1, 3, 3]`.
    pub conv1_weight: Vec<Tensor<f32>>,
    /// Per member: conv1 bias `[c₁]`.
    pub conv1_bias: Vec<Tensor<f32>>,
    /// Per member: conv2 weights `[c₂, c₁, 3, 3]`.
    pub conv2_weight: Vec<Tensor<f32>>,
    /// Per member: conv2 bias `[c₂]`.
    pub conv2_bias: Vec<Tensor<f32>>,
    /// First MLP layer, map part: `[B, c₂·side², hidden₁]`.
    pub map_weight: Tensor<f32>,
}

impl MapEncoder {
    fn new(config: &PennConfig, m: &MapEncoderConfig, rng: &mut ChaCha8Rng) -> Self {
        let (b, k) = (config.members, MapEncoderConfig::KERNEL);
        let (c1, c2) = (m.conv1_channels, m.conv2_channels);
        let mut enc = MapEncoder {
            conv1_weight: Vec::new(),
            conv1_bias: Vec::new(),
            conv2_weight: Vec::new(),
            conv2_bias: Vec::new(),
            map_weight: Tensor::zeros(&[0]),
        };
        for _ in 0..b {
            enc.conv1_weight.push(uniform_fan_in(&[c1, 1, k, k], k * k, rng));
            enc.conv1_bias.push(uniform_fan_in(&[c1], k * k, rng));
            enc.conv2_weight
                .push(uniform_fan_in(&[c2, c1, k, k], c1 * k * k, rng));
            enc.conv2_bias.push(uniform_fan_in(&[c2], c1 * k * k, rng));
        }
        enc.map_weight = uniform_fan_in(&[b, m.features(), config.hidden[0]], config.mlp_input_dim(), rng);
        enc
    }
}

/// What the last training run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingMeta {
    /// Training runs so far (one per exploration iteration).
    pub runs: usize,
    /// Epochs trained over all runs.
    pub epochs_total: usize,
    /// Training transitions of the last run.
    pub train_transitions: usize,
    /// Test transitions of the last run.
    pub test_transitions: usize,
    /// Best test NLL of the last run (standardized units, per member), the kept weights' score.
    pub best_test_nll: Option<f64>,
    /// Epoch (1-based) of the last run whose weights were kept.
    pub best_epoch: Option<usize>,
    /// Test RMSE of ẋ per state component at the kept epoch, physical units.
    pub best_test_rmse: Option<Vec<f64>>,
}

/// A probabilistic ensemble neural network: B members, each an MLP mapping a history window (and
/// optionally an elevation patch) to a diagonal Gaussian over ẋ, eq. (1); together a uniform
/// mixture, eq. (3).
#[derive(Clone, Debug, PartialEq)]
pub struct Penn {
    pub(crate) config: PennConfig,
    pub(crate) layers: Vec<EnsembleLinear>,
    /// The hidden-to-gates side of a recurrent first layer (whose input-to-gates side is
    /// `layers[0]`).
    pub(crate) recurrent: Option<EnsembleLinear>,
    pub(crate) encoder: Option<MapEncoder>,
    /// Learnable upper bound of the standardized log-variance, `[n]`, shared by members (PETS).
    pub(crate) max_logvar: Tensor<f32>,
    /// Learnable lower bound, `[n]`.
    pub(crate) min_logvar: Tensor<f32>,
    pub(crate) normalizer: Normalizer,
    pub(crate) meta: TrainingMeta,
}

/// Graph leaves of a [`Penn`]'s parameters, in [`Penn::parameters`] order.
pub struct ParamVars(pub Vec<Var>);

/// The inputs of a graph forward pass.
pub enum ForwardInput {
    /// The same standardized inputs `[N, F]` (and map patches `[N, 1, P, P]`) for every member.
    Shared {
        /// History features.
        inputs: Var,
        /// Map patches (map-encoder models only).
        maps: Option<Var>,
    },
    /// One minibatch per member: inputs `[B, N, F]`, map patches one `[N, 1, P, P]` per member.
    PerMember {
        /// History features.
        inputs: Var,
        /// Map patches, one per member (map-encoder models only).
        maps: Vec<Var>,
    },
}

impl Penn {
    /// A freshly initialized model (eq. 17 per member, seeded) with fallback normalization.
    ///
    /// # Errors
    /// [`PennError::InvalidConfig`] if the config does not validate.
    pub fn new(config: PennConfig, seed: u64) -> Result<Self, PennError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sizes = config.layer_sizes();
        let mut layers = Vec::new();
        let gates = config.first_layer.gates();
        for (l, w) in sizes.windows(2).enumerate() {
            if l == 0 && gates > 0 {
                // A recurrent cell's gates, input side; fan-in its width, as PyTorch initializes.
                let cell =
                    EnsembleLinear::new(config.members, config.pair_dim(), gates * w[1], w[1], &mut rng);
                layers.push(cell);
                continue;
            }
            // The first layer's history part has only the history inputs, but its fan-in is the
            // full input width (the map part is the same layer).
            let inputs = if l == 0 { config.history_dim() } else { w[0] };
            layers.push(EnsembleLinear::new(config.members, inputs, w[1], w[0], &mut rng));
        }
        let d = config.hidden[0];
        let recurrent = (gates > 0).then(|| EnsembleLinear::new(config.members, d, gates * d, d, &mut rng));
        let encoder = config
            .map_encoder
            .as_ref()
            .map(|m| MapEncoder::new(&config, m, &mut rng));
        let n = config.state_dim;
        Ok(Penn {
            max_logvar: Tensor::full(&[n], config.init_max_logvar),
            min_logvar: Tensor::full(&[n], config.init_min_logvar),
            normalizer: Normalizer::fallback(&config),
            meta: TrainingMeta::default(),
            layers,
            recurrent,
            encoder,
            config,
        })
    }

    /// The architecture.
    pub fn config(&self) -> &PennConfig {
        &self.config
    }

    /// The standardization statistics.
    pub fn normalizer(&self) -> &Normalizer {
        &self.normalizer
    }

    /// Replaces the standardization statistics (training refits them; this is for models whose
    /// scales are known, and for tests).
    ///
    /// # Panics
    /// If the statistics have the wrong number of components.
    pub fn set_normalizer(&mut self, normalizer: Normalizer) {
        assert!(
            normalizer.pair_mean.len() == self.config.pair_dim()
                && normalizer.target_mean.len() == self.config.state_dim,
            "set_normalizer: statistics do not match the config"
        );
        self.normalizer = normalizer;
    }

    /// What training has done so far.
    pub fn meta(&self) -> &TrainingMeta {
        &self.meta
    }

    /// The MLP layers (the first one's history part when there is a map encoder).
    pub fn layers(&self) -> &[EnsembleLinear] {
        &self.layers
    }

    /// The map encoder, if any.
    pub fn encoder(&self) -> Option<&MapEncoder> {
        self.encoder.as_ref()
    }

    /// The learnable log-variance bounds (max, min), standardized units.
    pub fn logvar_bounds(&self) -> (&Tensor<f32>, &Tensor<f32>) {
        (&self.max_logvar, &self.min_logvar)
    }

    /// Every trainable tensor with its name, in a fixed order (the order of persistence and of
    /// the optimizer).
    pub fn parameters(&self) -> Vec<(String, &Tensor<f32>)> {
        self.parameter_names().into_iter().zip(self.tensors()).collect()
    }

    /// The trainable tensors in [`Penn::parameters`] order, without their names (no
    /// formatting: the training loop's per-minibatch view).
    pub fn tensors(&self) -> Vec<&Tensor<f32>> {
        let mut p = Vec::with_capacity(2 * self.layers.len() + 4 * self.config.members + 3);
        for layer in &self.layers {
            p.push(&layer.weight);
            p.push(&layer.bias);
        }
        if let Some(r) = &self.recurrent {
            p.push(&r.weight);
            p.push(&r.bias);
        }
        if let Some(e) = &self.encoder {
            for b in 0..self.config.members {
                p.push(&e.conv1_weight[b]);
                p.push(&e.conv1_bias[b]);
                p.push(&e.conv2_weight[b]);
                p.push(&e.conv2_bias[b]);
            }
            p.push(&e.map_weight);
        }
        p.push(&self.max_logvar);
        p.push(&self.min_logvar);
        p
    }

    /// The names of [`Penn::tensors`], in order (the keys of a model file).
    fn parameter_names(&self) -> Vec<String> {
        let mut p = Vec::new();
        for l in 0..self.layers.len() {
            p.push(format!("layers.{l}.weight"));
            p.push(format!("layers.{l}.bias"));
        }
        if self.recurrent.is_some() {
            p.push("recurrent.weight".to_string());
            p.push("recurrent.bias".to_string());
        }
        if self.encoder.is_some() {
            for b in 0..self.config.members {
                for n in ["conv1_weight", "conv1_bias", "conv2_weight", "conv2_bias"] {
                    p.push(format!("encoder.{b}.{n}"));
                }
            }
            p.push("encoder.map_weight".to_string());
        }
        p.push("max_logvar".to_string());
        p.push("min_logvar".to_string());
        p
    }

    /// Mutable trainable tensors, in [`Penn::parameters`] order.
    pub fn parameters_mut(&mut self) -> Vec<&mut Tensor<f32>> {
        let mut p = Vec::new();
        for layer in &mut self.layers {
            p.push(&mut layer.weight);
            p.push(&mut layer.bias);
        }
        if let Some(r) = &mut self.recurrent {
            p.push(&mut r.weight);
            p.push(&mut r.bias);
        }
        if let Some(e) = &mut self.encoder {
            let MapEncoder {
                conv1_weight,
                conv1_bias,
                conv2_weight,
                conv2_bias,
                map_weight,
            } = e;
            for (((a, b), c), d) in conv1_weight
                .iter_mut()
                .zip(conv1_bias)
                .zip(conv2_weight)
                .zip(conv2_bias)
            {
                p.extend([a, b, c, d]);
            }
            p.push(map_weight);
        }
        p.push(&mut self.max_logvar);
        p.push(&mut self.min_logvar);
        p
    }

    /// Puts the parameters on a graph as leaves: trainable (`param`) or fixed (`constant`),
    /// converted to `T` (f64 for reference computations).
    pub fn param_vars<T: Float>(&self, g: &mut Graph<T>, trainable: bool) -> ParamVars {
        ParamVars(
            self.tensors()
                .into_iter()
                .map(|t| {
                    let t = t.cast::<T>();
                    if trainable { g.param(t) } else { g.constant(t) }
                })
                .collect(),
        )
    }

    /// Forward pass on a graph: per-member mean and raw (unbounded) log-variance of the
    /// standardized ẋ, each `[B, N, n]`. Bound the log-variance with
    /// [`autodiff::bounded_log_variance`] (the fused NLL does it itself).
    ///
    /// # Panics
    /// If the inputs do not match the architecture.
    pub fn forward<T: Float>(&self, g: &mut Graph<T>, p: &ParamVars, input: &ForwardInput) -> (Var, Var) {
        let p = &p.0;
        let inputs = match input {
            ForwardInput::Shared { inputs, .. } | ForwardInput::PerMember { inputs, .. } => *inputs,
        };
        let mut h = match &self.encoder {
            None if self.recurrent.is_some() => self.recurrent_layer(g, p, inputs),
            None => g.ensemble_linear(inputs, p[0], p[1], Activation::Relu),
            Some(_) => {
                let hist = g.ensemble_linear(inputs, p[0], p[1], Activation::Identity);
                let feats = self.encode_maps(g, p, input);
                let w_map = p[2 * self.layers.len() + 4 * self.config.members];
                let from_map = g.ensemble_matmul(feats, w_map);
                let pre = g.add(hist, from_map);
                g.relu(pre)
            }
        };
        let last = self.layers.len() - 1;
        for l in 1..=last {
            let act = if l < last {
                Activation::Relu
            } else {
                Activation::Identity
            };
            h = g.ensemble_linear(h, p[2 * l], p[2 * l + 1], act);
        }
        let n = self.config.state_dim;
        let mean = g.slice_last(h, 0, n);
        let raw_logvar = g.slice_last(h, n, 2 * n);
        (mean, raw_logvar)
    }

    /// A recurrent first layer over the H pairs of the window, oldest first, from zero state:
    /// the last hidden state `[B, N, D]`.
    fn recurrent_layer<T: Float>(&self, g: &mut Graph<T>, p: &[Var], inputs: Var) -> Var {
        let pair = self.config.pair_dim();
        let base = 2 * self.layers.len();
        let w = CellWeights {
            w_x: p[0],
            b_x: p[1],
            w_h: p[base],
            b_h: p[base + 1],
        };
        // The first step starts from the zero state (its h side is the bias alone).
        let x = g.slice_last(inputs, 0, pair);
        let (mut h, mut c) = match self.config.first_layer {
            FirstLayer::Gru => (g.gru_cell_from_zero(x, &w), None),
            FirstLayer::Lstm => {
                let (h, c) = g.lstm_cell_from_zero(x, &w);
                (h, Some(c))
            }
            FirstLayer::Dense => unreachable!("a dense first layer has no recurrent part"),
        };
        for t in 1..self.config.history {
            let x = g.slice_last(inputs, t * pair, (t + 1) * pair);
            match c {
                None => h = g.gru_cell(x, h, &w),
                Some(cc) => {
                    let (hn, cn) = g.lstm_cell(x, h, cc, &w);
                    (h, c) = (hn, Some(cn));
                }
            }
        }
        h
    }

    /// Encoder features `[B, N, c₂·side²]` of the map patches.
    fn encode_maps<T: Float>(&self, g: &mut Graph<T>, p: &[Var], input: &ForwardInput) -> Var {
        let m = self.config.map_encoder.as_ref().expect("map encoder present");
        let base = 2 * self.layers.len() + if self.recurrent.is_some() { 2 } else { 0 };
        let (stride, feats) = (MapEncoderConfig::STRIDE, m.features());
        let per_member: Vec<Var> = (0..self.config.members)
            .map(|b| {
                let patch = match input {
                    ForwardInput::Shared { maps, .. } => maps.expect("map patches for a map-encoder model"),
                    ForwardInput::PerMember { maps, .. } => maps[b],
                };
                let n = g.shape(patch).dim(0);
                let q = &p[base + 4 * b..][..4];
                let c1 = g.conv2d(patch, q[0], Some(q[1]), stride, 0);
                let c1 = g.relu(c1);
                let c2 = g.conv2d(c1, q[2], Some(q[3]), stride, 0);
                let c2 = g.relu(c2);
                g.reshape(c2, &[n, feats])
            })
            .collect();
        g.stack(&per_member)
    }

    /// Index of `max_logvar` and `min_logvar` in [`Penn::parameters`].
    pub(crate) fn bound_indices(&self) -> (usize, usize) {
        let n = self.tensors().len();
        (n - 2, n - 1)
    }
}

/// Checks that a loaded or constructed model's tensors have the shapes its config implies.
pub(crate) fn expected_shapes(config: &PennConfig) -> Vec<(String, Vec<usize>)> {
    let b = config.members;
    let sizes = config.layer_sizes();
    let mut s = Vec::new();
    let gates = config.first_layer.gates();
    for (l, w) in sizes.windows(2).enumerate() {
        let (inputs, outputs) = match l {
            0 if gates > 0 => (config.pair_dim(), gates * w[1]),
            0 => (config.history_dim(), w[1]),
            _ => (w[0], w[1]),
        };
        s.push((format!("layers.{l}.weight"), vec![b, inputs, outputs]));
        s.push((format!("layers.{l}.bias"), vec![b, outputs]));
    }
    if gates > 0 {
        let d = config.hidden[0];
        s.push(("recurrent.weight".to_string(), vec![b, d, gates * d]));
        s.push(("recurrent.bias".to_string(), vec![b, gates * d]));
    }
    if let Some(m) = &config.map_encoder {
        let (k, c1, c2) = (MapEncoderConfig::KERNEL, m.conv1_channels, m.conv2_channels);
        for i in 0..b {
            s.push((format!("encoder.{i}.conv1_weight"), vec![c1, 1, k, k]));
            s.push((format!("encoder.{i}.conv1_bias"), vec![c1]));
            s.push((format!("encoder.{i}.conv2_weight"), vec![c2, c1, k, k]));
            s.push((format!("encoder.{i}.conv2_bias"), vec![c2]));
        }
        s.push((
            "encoder.map_weight".to_string(),
            vec![b, m.features(), config.hidden[0]],
        ));
    }
    s.push(("max_logvar".to_string(), vec![config.state_dim]));
    s.push(("min_logvar".to_string(), vec![config.state_dim]));
    s
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::RngExt;

    /// A model with non-trivial normalization, as after training.
    pub(crate) fn test_model(config: PennConfig, seed: u64) -> Penn {
        let mut m = Penn::new(config, seed).unwrap();
        let p = m.config.pair_dim();
        let n = m.config.state_dim;
        m.set_normalizer(Normalizer {
            pair_mean: (0..p).map(|i| 0.3 * i as f64 - 0.5).collect(),
            pair_std: (0..p).map(|i| 0.5 + 0.4 * i as f64).collect(),
            target_mean: (0..n).map(|i| 0.2 - 0.1 * i as f64).collect(),
            target_std: (0..n).map(|i| 1.5 + i as f64).collect(),
            fitted: true,
        });
        m
    }

    #[test]
    fn batched_ensemble_forward_equals_per_member_forward() {
        let model = test_model(PennConfig::paper(), 1);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let x: Tensor<f64> = Tensor::from_fn(&[7, 20], |_| rng.random_range(-2.0..2.0));
        let mut g = Graph::<f64>::untracked();
        let pv = model.param_vars(&mut g, false);
        let xv = g.constant(x.clone());
        let (mean, raw) = model.forward(
            &mut g,
            &pv,
            &ForwardInput::Shared {
                inputs: xv,
                maps: None,
            },
        );
        for b in 0..model.config.members {
            // Member b alone, with plain 2-D products.
            let mut h = g.constant(x.clone());
            let last = model.layers.len() - 1;
            for (l, layer) in model.layers.iter().enumerate() {
                let (i, o) = (layer.inputs(), layer.outputs());
                let w = Tensor::from_vec(
                    &[i, o],
                    layer.weight.cast::<f64>().data()[b * i * o..][..i * o].to_vec(),
                );
                let bias = Tensor::from_vec(&[o], layer.bias.cast::<f64>().data()[b * o..][..o].to_vec());
                let (wv, bv) = (g.constant(w), g.constant(bias));
                let p = g.matmul(h, wv);
                h = g.add(p, bv);
                if l < last {
                    h = g.relu(h);
                }
            }
            let out = g.value(h).data().to_vec();
            for r in 0..7 {
                for d in 0..3 {
                    let (m_ref, lv_ref) = (out[r * 6 + d], out[r * 6 + 3 + d]);
                    assert!((g.value(mean).data()[(b * 7 + r) * 3 + d] - m_ref).abs() < 1e-12);
                    assert!((g.value(raw).data()[(b * 7 + r) * 3 + d] - lv_ref).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn members_are_initialized_independently() {
        let model = Penn::new(PennConfig::paper(), 3).unwrap();
        let w = model.layers[0].weight.data();
        let per = 20 * 40;
        for b in 1..5 {
            assert_ne!(&w[..per], &w[b * per..][..per]);
        }
        // Eq. (17): |w| < √(1/n_in) with n_in = 20 for the first layer.
        let bound = (1.0f32 / 20.0).sqrt();
        assert!(w.iter().all(|v| v.abs() < bound));
    }
}
