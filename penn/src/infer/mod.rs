//! Tape-free batched inference of all B members on K inputs: the hot path inside MPPI rollouts.
//!
//! Samples are processed in tiles of [`TILE`] (= `NR` × 16 lanes) held feature-major in
//! registers and cache; each tile runs through every member's whole network before the next tile
//! starts, so activations never leave the core's caches, and every layer is the register-blocked
//! kernel of [`kernel`] with bias and ReLU fused into its stores. Input standardization is folded
//! into the first layer's weights; the epilogue bounds the log-variance, converts to physical
//! units and computes the per-sample uncertainty (JRD, uncertainty sampling or mixture variance)
//! vectorized across the tile, in the paper's space of the scaled next-state residual
//! Δx̃ = ẋ·Δt/s ([`crate::ResidualSpace`]).
//!
//! All memory lives in a [`Workspace`] allocated once; [`InferenceEngine::predict`] allocates
//! nothing. Work is split into fixed chunks of tiles run in parallel by rayon (for uncertainty
//! sampling, each chunk with its own random stream), and every worker thread has its own scratch,
//! which each tile overwrites before reading; so results are bit-identical whatever the thread
//! count.

pub(crate) mod kernel;
pub(crate) mod lanes;

use crate::uncertainty::{jrd_lanes, mixture_variance_lanes, sampling_variance_lanes};
use crate::{MapEncoderConfig, Penn};
use kernel::{PackedConv, PackedDense, Row};
use lanes::{LANES, Lanes, Vf};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use std::sync::Mutex;

/// Lane vectors per tile row (see `kernel::MR` for the register block they make).
pub const NR: usize = 3;
/// Samples per tile.
pub const TILE: usize = NR * LANES;
/// Samples per parallel chunk: fixed (a multiple of every tile size), so the chunks, and the
/// random stream of each under uncertainty sampling, do not depend on the thread count or the
/// instruction set; small, so the last chunk leaves little imbalance between threads.
pub const CHUNK: usize = 96;
/// Tiles per parallel chunk.
pub const CHUNK_TILES: usize = CHUNK / TILE;
const _: () = assert!(CHUNK.is_multiple_of(TILE));

/// The per-sample uncertainty to compute with the prediction, all in the paper's space of the
/// scaled next-state residual Δx̃ = ẋ·Δt/s ([`crate::ResidualSpace`]): the JRD, invariant
/// under that map, is taken over the standardized outputs; the two variances are weighted per
/// component by the squared factor from the standardized output to Δx̃.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Uncertainty {
    /// None (zeros).
    None,
    /// Closed-form Jensen-Rényi divergence, α = 2, eq. (8)–(9).
    Jrd,
    /// Uncertainty sampling, eq. (5): one draw per member, unbiased variance across members,
    /// summed over dimensions. `seed` selects the draws (vary it per call).
    Sampling {
        /// Seed of this call's draws.
        seed: u64,
    },
    /// Variance of the uniform Gaussian mixture, eq. (3), summed over dimensions (the
    /// deterministic counterpart of sampling).
    MixtureVariance,
}

/// A [`Penn`] repacked for fast inference (f32, normalization folded in).
#[derive(Clone, Debug)]
pub struct InferenceEngine {
    members: usize,
    state_dim: usize,
    history_dim: usize,
    layers: Vec<PackedDense>,
    encoder: Option<PackedEncoder>,
    target_mean: Vec<f32>,
    target_std: Vec<f32>,
    /// (c_d σ_d)² per component: the variance of Δx̃_d per unit variance of the standardized
    /// output ([`crate::ResidualSpace::from_standardized`]).
    residual_weight: Vec<f32>,
    max_logvar: Vec<f32>,
    min_logvar: Vec<f32>,
    widest: usize,
}

#[derive(Clone, Debug)]
struct PackedEncoder {
    patch_len: usize,
    conv1: PackedConv,
    conv2: PackedConv,
}

/// Scratch of one parallel chunk.
struct Scratch {
    /// First-layer input rows: history features, then map features.
    input: Vec<[Row; NR]>,
    a: Vec<[Row; NR]>,
    b: Vec<[Row; NR]>,
    /// Raw outputs of every member, `[B][2n]` rows.
    outs: Vec<[Row; NR]>,
    patch: Vec<[Row; NR]>,
    conv1: Vec<[Row; NR]>,
    normals: Vec<f32>,
    /// The epilogue's lane vectors, `B·n` each (kept here so no call zeroes them).
    lanes: EpilogueScratch,
}

/// One lane vector per (member, component) of the 16 samples the epilogue is at.
struct EpilogueScratch {
    /// Standardized means.
    mu: Vec<Vf>,
    /// Bounded log-variances.
    lv: Vec<Vf>,
    /// Their variances, `exp(lv)`.
    var: Vec<Vf>,
    /// Standard-normal draws (uncertainty sampling).
    eps: Vec<Vf>,
}

/// Buffers of [`InferenceEngine::predict`], sized for up to `capacity` samples.
pub struct Workspace {
    capacity: usize,
    /// One scratch per worker thread of the pool the workspace was made in.
    scratch: Vec<Mutex<Scratch>>,
    mean: Vec<f32>,
    variance: Vec<f32>,
    uncertainty: Vec<f32>,
    /// Sample indices grouped by member, for [`InferenceEngine::predict_selected`].
    order: Vec<u32>,
}

impl Workspace {
    /// Maximum number of samples per call.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

/// The result of [`InferenceEngine::predict`] for K samples, borrowed from the workspace.
pub struct Prediction<'w> {
    members: usize,
    state_dim: usize,
    /// Per-member mean of ẋ in physical units, `[K][B][n]`.
    pub mean: &'w [f32],
    /// Per-member variance of ẋ in physical units, `[K][B][n]`.
    pub variance: &'w [f32],
    /// Per-sample uncertainty (the paper's space, see [`Uncertainty`]), `[K]`; zeros for
    /// [`Uncertainty::None`].
    pub uncertainty: &'w [f32],
}

impl Prediction<'_> {
    /// Mean of ẋ predicted by member `b` for sample `k`, physical units.
    #[inline]
    pub fn member_mean(&self, k: usize, b: usize) -> &[f32] {
        &self.mean[(k * self.members + b) * self.state_dim..][..self.state_dim]
    }

    /// Variance of ẋ predicted by member `b` for sample `k`, physical units.
    #[inline]
    pub fn member_variance(&self, k: usize, b: usize) -> &[f32] {
        &self.variance[(k * self.members + b) * self.state_dim..][..self.state_dim]
    }
}

impl InferenceEngine {
    /// Packs a model's weights (f32), folding the input standardization into the first layer:
    /// `W'ᵢₒ = Wᵢₒ/sᵢ`, `b'ₒ = bₒ − Σᵢ Wᵢₒ mᵢ/sᵢ`.
    ///
    /// # Panics
    /// If B exceeds 16 (the uncertainty epilogues keep one lane vector per member on the
    /// stack), or if the model's first layer is recurrent (the appendix's ablation models run
    /// through the graph forward only).
    pub fn new(model: &Penn) -> Self {
        let c = &model.config;
        assert!(
            c.first_layer.is_dense(),
            "fast inference runs dense first layers only, not {}",
            c.first_layer.name()
        );
        assert!(
            c.members <= 16,
            "fast inference supports B ≤ 16 members, got {}",
            c.members
        );
        let (b, hist) = (c.members, c.history_dim());
        let norm = &model.normalizer;
        let p = c.pair_dim();
        let mut layers = Vec::new();
        let last = model.layers.len() - 1;
        for (l, layer) in model.layers.iter().enumerate() {
            let (ni, no) = (layer.inputs(), layer.outputs());
            let (mut w, mut bias) = (layer.weight.data().to_vec(), layer.bias.data().to_vec());
            if l == 0 {
                for m in 0..b {
                    for o in 0..no {
                        let mut shift = 0.0f64;
                        for i in 0..ni {
                            let k = (m * ni + i) * no + o;
                            let (mean, std) = (norm.pair_mean[i % p], norm.pair_std[i % p]);
                            shift += w[k] as f64 * mean / std;
                            w[k] = (w[k] as f64 / std) as f32;
                        }
                        bias[m * no + o] = (bias[m * no + o] as f64 - shift) as f32;
                    }
                }
                if let Some(enc) = &model.encoder {
                    // The first layer's input is [history | map features]: append the map rows.
                    let nf = enc.map_weight.dims()[1];
                    let mut joined = Vec::with_capacity(b * (ni + nf) * no);
                    for m in 0..b {
                        joined.extend_from_slice(&w[m * ni * no..][..ni * no]);
                        joined.extend_from_slice(&enc.map_weight.data()[m * nf * no..][..nf * no]);
                    }
                    layers.push(PackedDense::pack(&joined, &bias, b, ni + nf, no, true));
                    continue;
                }
            }
            layers.push(PackedDense::pack(&w, &bias, b, ni, no, l < last));
        }
        let encoder = model.encoder.as_ref().map(|e| {
            let m = c
                .map_encoder
                .as_ref()
                .expect("encoder weights imply a map config");
            let k = MapEncoderConfig::KERNEL;
            let s = MapEncoderConfig::STRIDE;
            PackedEncoder {
                patch_len: m.patch_len(),
                conv1: PackedConv::pack(
                    &refs(&e.conv1_weight),
                    &refs(&e.conv1_bias),
                    1,
                    m.conv1_channels,
                    k,
                    s,
                    m.patch_cells,
                ),
                conv2: PackedConv::pack(
                    &refs(&e.conv2_weight),
                    &refs(&e.conv2_bias),
                    m.conv1_channels,
                    m.conv2_channels,
                    k,
                    s,
                    m.conv1_side(),
                ),
            }
        });
        InferenceEngine {
            members: b,
            state_dim: c.state_dim,
            history_dim: hist,
            widest: layers.iter().map(|l| l.outputs.max(l.inputs)).max().unwrap_or(0),
            layers,
            encoder,
            target_mean: norm.target_mean.iter().map(|&v| v as f32).collect(),
            target_std: norm.target_std.iter().map(|&v| v as f32).collect(),
            residual_weight: crate::ResidualSpace::of(c)
                .from_standardized(&norm.target_std)
                .iter()
                .map(|&v| (v * v) as f32)
                .collect(),
            max_logvar: model.max_logvar.data().to_vec(),
            min_logvar: model.min_logvar.data().to_vec(),
        }
    }

    /// Ensemble members B.
    pub fn members(&self) -> usize {
        self.members
    }

    /// State dimension n.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Width of an input row (history features).
    pub fn input_dim(&self) -> usize {
        self.history_dim
    }

    /// Cells per map patch (0 without an encoder).
    pub fn patch_len(&self) -> usize {
        self.encoder.as_ref().map_or(0, |e| e.patch_len)
    }

    /// Multiply-adds per sample and member of the MLP (the FLOP count of eq. 19 is twice this).
    pub fn mlp_macs(&self) -> usize {
        self.layers.iter().map(|l| l.inputs * l.outputs).sum()
    }

    /// A workspace for up to `capacity` samples per call, with scratch for each thread of the
    /// current rayon pool.
    pub fn workspace(&self, capacity: usize) -> Workspace {
        let threads = rayon::current_num_threads().max(1);
        let rows = |n: usize| vec![[Row::default(); NR]; n];
        let (b, n) = (self.members, self.state_dim);
        let map_rows = self.encoder.as_ref().map_or(0, |e| e.conv2.output_rows());
        let scratch = (0..threads)
            .map(|_| {
                Mutex::new(Scratch {
                    input: rows(self.history_dim + map_rows),
                    a: rows(self.widest),
                    b: rows(self.widest),
                    outs: rows(b * 2 * n),
                    patch: rows(self.patch_len()),
                    conv1: rows(self.encoder.as_ref().map_or(0, |e| e.conv1.output_rows())),
                    normals: vec![0.0; TILE * b * n],
                    lanes: EpilogueScratch {
                        mu: vec![Vf::splat(0.0); b * n],
                        lv: vec![Vf::splat(0.0); b * n],
                        var: vec![Vf::splat(0.0); b * n],
                        eps: vec![Vf::splat(0.0); b * n],
                    },
                })
            })
            .collect();
        Workspace {
            capacity,
            scratch,
            mean: vec![0.0; capacity * b * n],
            variance: vec![0.0; capacity * b * n],
            uncertainty: vec![0.0; capacity],
            order: vec![0; capacity],
        }
    }

    /// Predicts every member's Gaussian over ẋ for K = `inputs.len() / input_dim()` samples
    /// (history windows in physical units, oldest pair first; map patches `[K, P²]` for a
    /// map-encoder model), and the per-sample uncertainty `mode`.
    ///
    /// # Panics
    /// If `inputs` is not a whole number of rows, K exceeds the workspace capacity, the workspace
    /// was made by another engine, or map patches are missing or of the wrong size.
    #[track_caller]
    pub fn predict<'w>(
        &self,
        inputs: &[f32],
        maps: Option<&[f32]>,
        mode: Uncertainty,
        ws: &'w mut Workspace,
    ) -> Prediction<'w> {
        let k = self.checked_samples("predict", inputs, maps, ws);
        let (f, b, n) = (self.history_dim, self.members, self.state_dim);
        let patch = self.patch_len();
        let bn = b * n;
        let (mean, variance, unc) = (
            &mut ws.mean[..k * bn],
            &mut ws.variance[..k * bn],
            &mut ws.uncertainty[..k],
        );
        let pool = &ws.scratch;
        mean.par_chunks_mut(CHUNK * bn)
            .zip(variance.par_chunks_mut(CHUNK * bn))
            .zip(unc.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, ((mean, variance), unc))| {
                // This worker's scratch (shared only if the pool grew since the workspace was made).
                let slot = rayon::current_thread_index().unwrap_or(0) % pool.len();
                let mut guard = pool[slot].lock().unwrap_or_else(|e| e.into_inner());
                let scratch = &mut *guard;
                let start = c * CHUNK;
                let rows = unc.len();
                let inputs = &inputs[start * f..][..rows * f];
                let maps = maps.map(|m| &m[start * patch..][..rows * patch]);
                let mut rng = match mode {
                    Uncertainty::Sampling { seed } => Some(ChaCha8Rng::seed_from_u64(chunk_seed(seed, c))),
                    _ => None,
                };
                for t in 0..rows.div_ceil(TILE) {
                    let lo = t * TILE;
                    let len = TILE.min(rows - lo);
                    let out = TileOut {
                        mean: &mut mean[lo * bn..][..len * bn],
                        variance: &mut variance[lo * bn..][..len * bn],
                        uncertainty: &mut unc[lo..lo + len],
                    };
                    self.tile(
                        &inputs[lo * f..][..len * f],
                        maps.map(|m| &m[lo * patch..][..len * patch]),
                        mode,
                        rng.as_mut(),
                        scratch,
                        out,
                    );
                }
            });
        Prediction {
            members: b,
            state_dim: n,
            mean: &ws.mean[..k * bn],
            variance: &ws.variance[..k * bn],
            uncertainty: &ws.uncertainty[..k],
        }
    }

    /// One tile of up to [`TILE`] samples through every member, then the epilogue.
    fn tile(
        &self,
        inputs: &[f32],
        maps: Option<&[f32]>,
        mode: Uncertainty,
        rng: Option<&mut ChaCha8Rng>,
        s: &mut Scratch,
        out: TileOut<'_>,
    ) {
        let (f, b) = (self.history_dim, self.members);
        let len = out.uncertainty.len();
        transpose_into(inputs, f, len, &mut s.input[..f]);
        if let (Some(maps), Some(enc)) = (maps, &self.encoder) {
            transpose_into(maps, enc.patch_len, len, &mut s.patch);
        }
        for m in 0..b {
            self.member_forward(m, s);
        }
        if let (Uncertainty::Sampling { .. }, Some(rng)) = (mode, rng) {
            for v in &mut s.normals {
                *v = StandardNormal.sample(rng);
            }
        }
        self.epilogue(mode, s, out);
    }

    /// The number of samples K of a call, after checking the rows, the workspace and the map
    /// patches against this engine (panicking with `what` in the message otherwise).
    #[track_caller]
    fn checked_samples(&self, what: &str, inputs: &[f32], maps: Option<&[f32]>, ws: &Workspace) -> usize {
        let f = self.history_dim;
        assert!(
            inputs.len().is_multiple_of(f),
            "{what}: {} input values is not a multiple of the row width {f}",
            inputs.len()
        );
        let k = inputs.len() / f;
        assert!(
            k <= ws.capacity,
            "{what}: {k} samples exceed the workspace capacity {}",
            ws.capacity
        );
        assert!(
            ws.mean.len() == ws.capacity * self.members * self.state_dim && ws.order.len() == ws.capacity,
            "{what}: workspace made for another model"
        );
        let patch = self.patch_len();
        match maps {
            Some(m) => assert!(
                m.len() == k * patch && patch > 0,
                "{what}: {} map values for {k} samples of {patch} cells",
                m.len()
            ),
            None => assert!(patch == 0, "{what}: this model needs map patches"),
        }
        k
    }

    /// Member `m`'s network on the tile in `s.input` (and `s.patch`): its raw outputs (means,
    /// then log-variances) into `s.outs[m·2n …]`.
    fn member_forward(&self, m: usize, s: &mut Scratch) {
        let (f, n) = (self.history_dim, self.state_dim);
        if let Some(enc) = &self.encoder {
            enc.conv1.run::<Vf, NR>(m, &s.patch, &mut s.conv1);
            enc.conv2.run::<Vf, NR>(m, &s.conv1, &mut s.input[f..]);
        }
        let last = self.layers.len() - 1;
        let (mut src, mut dst) = (&mut s.a, &mut s.b);
        for (l, layer) in self.layers.iter().enumerate() {
            let input: &[[Row; NR]] = if l == 0 { &s.input } else { src };
            if l == last {
                layer.run::<Vf, NR>(m, input, &mut s.outs[m * 2 * n..][..2 * n]);
            } else {
                layer.run::<Vf, NR>(m, input, dst);
                std::mem::swap(&mut src, &mut dst);
            }
        }
    }

    /// The mean of ẋ in physical units `[K][n]` of one given member per sample (`members[k]`
    /// for sample k) — eq. (4)'s propagation when no uncertainty is needed — computing only
    /// that member's network for each sample: 1/B of [`InferenceEngine::predict`]'s work, and
    /// bit for bit its `member_mean(k, members[k])` (each sample's lanes run the same kernel
    /// on the same weights). Samples are grouped by member (in order within a member), run in
    /// fixed chunks of that order in parallel, and the means scattered back; nothing is
    /// allocated.
    ///
    /// # Panics
    /// As [`InferenceEngine::predict`], and if `members` does not hold one member below B per
    /// sample.
    #[track_caller]
    pub fn predict_selected<'w>(
        &self,
        inputs: &[f32],
        maps: Option<&[f32]>,
        members: &[u8],
        ws: &'w mut Workspace,
    ) -> &'w [f32] {
        let k = self.checked_samples("predict_selected", inputs, maps, ws);
        let (f, b, n) = (self.history_dim, self.members, self.state_dim);
        assert!(
            members.len() == k && members.iter().all(|&m| (m as usize) < b),
            "predict_selected: needs one member below {b} for each of the {k} samples"
        );
        // Counting sort of the samples by member (stable: in order within a member).
        let mut starts = [0usize; 17];
        for &m in members {
            starts[m as usize + 1] += 1;
        }
        for m in 0..b {
            starts[m + 1] += starts[m];
        }
        let mut next = starts;
        let order = &mut ws.order[..k];
        for (i, &m) in members.iter().enumerate() {
            order[next[m as usize]] = i as u32;
            next[m as usize] += 1;
        }
        let order = &ws.order[..k];
        let sorted = &mut ws.variance[..k * n];
        let pool = &ws.scratch;
        sorted.par_chunks_mut(CHUNK * n).enumerate().for_each(|(c, out)| {
            let slot = rayon::current_thread_index().unwrap_or(0) % pool.len();
            let mut guard = pool[slot].lock().unwrap_or_else(|e| e.into_inner());
            let scratch = &mut *guard;
            let start = c * CHUNK;
            let rows = out.len() / n;
            // Runs of one member within the chunk, in tiles of at most TILE samples.
            let mut lo = 0;
            while lo < rows {
                let m = members[order[start + lo] as usize] as usize;
                let run_end = (starts[m + 1] - start).min(rows);
                let len = TILE.min(run_end - lo);
                let idx = &order[start + lo..][..len];
                gather_into(inputs, f, idx, &mut scratch.input[..f]);
                if let (Some(maps), Some(enc)) = (maps, &self.encoder) {
                    gather_into(maps, enc.patch_len, idx, &mut scratch.patch);
                }
                self.member_forward(m, scratch);
                for r in 0..NR {
                    let lane0 = r * LANES;
                    if lane0 >= len {
                        break;
                    }
                    for d in 0..n {
                        let mu = Vf::load(&scratch.outs[m * 2 * n + d][r].0);
                        let (sd, m0) = (self.target_std[d], self.target_mean[d]);
                        let phys = mu.mul(Vf::splat(sd)).add(Vf::splat(m0)).to_array();
                        for (l, v) in phys.iter().enumerate().take(LANES.min(len - lane0)) {
                            out[(lo + lane0 + l) * n + d] = *v;
                        }
                    }
                }
                lo += len;
            }
        });
        let mean = &mut ws.mean[..k * n];
        for (j, &i) in order.iter().enumerate() {
            mean[i as usize * n..][..n].copy_from_slice(&ws.variance[j * n..][..n]);
        }
        &ws.mean[..k * n]
    }

    /// Bounds the log-variances, writes physical means and variances sample-major, computes the
    /// uncertainty, vectorized across the tile.
    fn epilogue(&self, mode: Uncertainty, s: &mut Scratch, out: TileOut<'_>) {
        let (b, n) = (self.members, self.state_dim);
        let len = out.uncertainty.len();
        // Standardized means and bounded log-variances as lane vectors, [B·n] per lane group.
        let EpilogueScratch { mu, lv, var, eps } = &mut s.lanes;
        for r in 0..NR {
            let lane0 = r * LANES;
            if lane0 >= len {
                break;
            }
            let lanes = LANES.min(len - lane0);
            // In passes over every (member, component): within a pass the vectors are
            // independent, so the core overlaps their chains of exp and ln steps.
            for m in 0..b {
                for d in 0..n {
                    let i = m * n + d;
                    mu[i] = Vf::load(&s.outs[m * 2 * n + d][r].0);
                    lv[i] = Vf::load(&s.outs[m * 2 * n + n + d][r].0);
                }
            }
            // l = lo + softplus(hi − softplus(hi − raw) − lo), in two passes.
            for member in lv.chunks_exact_mut(n) {
                for (l, &hi) in member.iter_mut().zip(&self.max_logvar) {
                    let hi = Vf::splat(hi);
                    *l = hi.sub(lanes::softplus(hi.sub(*l)));
                }
            }
            for member in lv.chunks_exact_mut(n) {
                for (l, &lo) in member.iter_mut().zip(&self.min_logvar) {
                    let lo = Vf::splat(lo);
                    *l = lo.add(lanes::softplus(l.sub(lo)));
                }
            }
            for (v, &l) in var.iter_mut().zip(lv.iter()) {
                *v = lanes::exp(l);
            }
            for (i, (&mu, &var)) in mu.iter().zip(var.iter()).enumerate() {
                let d = i % n;
                let (sd, m0) = (self.target_std[d], self.target_mean[d]);
                let phys_mean = mu.mul(Vf::splat(sd)).add(Vf::splat(m0)).to_array();
                let phys_var = var.mul(Vf::splat(sd * sd)).to_array();
                for l in 0..lanes {
                    let o = (lane0 + l) * b * n + i;
                    out.mean[o] = phys_mean[l];
                    out.variance[o] = phys_var[l];
                }
            }
            let u = match mode {
                Uncertainty::None => Vf::splat(0.0),
                Uncertainty::Jrd => jrd_lanes::<Vf>(mu, lv, var, b, n),
                Uncertainty::MixtureVariance => {
                    mixture_variance_lanes::<Vf>(mu, var, &self.residual_weight, b, n)
                }
                Uncertainty::Sampling { .. } => {
                    for (i, e) in eps.iter_mut().enumerate() {
                        let mut a = [0.0; LANES];
                        for (l, v) in a.iter_mut().enumerate() {
                            *v = s.normals[(lane0 + l) * b * n + i];
                        }
                        *e = Vf::load(&a);
                    }
                    let w = &self.residual_weight;
                    sampling_variance_lanes::<Vf>(mu, lv, eps, w, b, n)
                }
            }
            .to_array();
            out.uncertainty[lane0..lane0 + lanes].copy_from_slice(&u[..lanes]);
        }
    }
}

fn refs(v: &[autodiff::Tensor<f32>]) -> Vec<&[f32]> {
    v.iter().map(|t| t.data()).collect()
}

struct TileOut<'a> {
    mean: &'a mut [f32],
    variance: &'a mut [f32],
    uncertainty: &'a mut [f32],
}

/// Row-major `[len, width]` into feature-major tile rows (zeros past `len`).
fn transpose_into(src: &[f32], width: usize, len: usize, dst: &mut [[Row; NR]]) {
    rows_into(width, dst, |s| (s < len).then(|| &src[s * width..][..width]));
}

/// Rows `idx` of row-major `[·, width]` into feature-major tile rows (zeros past `idx.len()`).
fn gather_into(src: &[f32], width: usize, idx: &[u32], dst: &mut [[Row; NR]]) {
    rows_into(width, dst, |s| {
        idx.get(s).map(|&i| &src[i as usize * width..][..width])
    });
}

/// Sample rows `row(s)` (`None`: zeros) of `width` features into feature-major tile rows. With
/// AVX2, eight samples at a time along their rows (eight read streams, which the hardware
/// prefetcher follows), in 8 × 8 blocks transposed in registers. The remaining features (and every feature without AVX2) in
/// blocks of [`LANES`]: each sample's block one contiguous read, the block's destination rows
/// (`LANES × NR` vectors) kept in L1 while the tile's samples fill them. (Going feature by feature
/// instead reads the samples at a stride of `width` floats, which for a 32×32 map patch is 4 KiB:
/// every read lands in the same L1 set and misses.)
#[inline(always)]
fn rows_into<'a>(width: usize, dst: &mut [[Row; NR]], row: impl Fn(usize) -> Option<&'a [f32]>) {
    let dst = &mut dst[..width];
    let rows: [Option<&[f32]>; TILE] = std::array::from_fn(|s| row(s).map(|r| &r[..width]));
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    let done = {
        let done = width / 8 * 8;
        for (c, eight) in rows.chunks_exact(8).enumerate() {
            for (g, group) in dst[..done].chunks_exact_mut(8).enumerate() {
                // SAFETY: AVX2 is enabled for the whole build (the `cfg`).
                unsafe { transpose_8x8(eight, g * 8, group, c * 8) };
            }
        }
        done
    };
    // Without AVX2 every feature takes the blocks below.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    let done = 0;
    for (b, block) in dst[done..].chunks_mut(LANES).enumerate() {
        let j0 = done + b * LANES;
        for (s, x) in rows.iter().enumerate() {
            let (r, l) = (s / LANES, s % LANES);
            match x {
                Some(x) => {
                    for (d, &v) in block.iter_mut().zip(&x[j0..]) {
                        d[r].0[l] = v;
                    }
                }
                None => {
                    for d in block.iter_mut() {
                        d[r].0[l] = 0.0;
                    }
                }
            }
        }
    }
}

/// Features `j0..j0 + 8` of the eight sample rows `rows` (`None`: zeros) into lanes
/// `s0..s0 + 8` (s0 a multiple of 8) of the eight feature rows `dst`: the 8×8 transpose by
/// unpacks, shuffles and lane permutes, every value moved, none computed.
///
/// # Safety
/// AVX2 must be available.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[target_feature(enable = "avx2")]
unsafe fn transpose_8x8(rows: &[Option<&[f32]>], j0: usize, dst: &mut [[Row; NR]], s0: usize) {
    use std::arch::x86_64::*;
    let zeros = [0.0f32; 8];
    let load = |i: usize| {
        let src: &[f32; 8] = rows[i].map_or(&zeros, |x| x[j0..j0 + 8].try_into().expect("eight"));
        // SAFETY: `src` holds eight f32.
        unsafe { _mm256_loadu_ps(src.as_ptr()) }
    };
    let r: [__m256; 8] = std::array::from_fn(load);
    // t: pairs of rows interleaved; u: four rows' column k (low half) and k + 4 (high half).
    let t = [
        _mm256_unpacklo_ps(r[0], r[1]),
        _mm256_unpackhi_ps(r[0], r[1]),
        _mm256_unpacklo_ps(r[2], r[3]),
        _mm256_unpackhi_ps(r[2], r[3]),
        _mm256_unpacklo_ps(r[4], r[5]),
        _mm256_unpackhi_ps(r[4], r[5]),
        _mm256_unpacklo_ps(r[6], r[7]),
        _mm256_unpackhi_ps(r[6], r[7]),
    ];
    let u = [
        _mm256_shuffle_ps::<0x44>(t[0], t[2]),
        _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
        _mm256_shuffle_ps::<0x44>(t[1], t[3]),
        _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
        _mm256_shuffle_ps::<0x44>(t[4], t[6]),
        _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
        _mm256_shuffle_ps::<0x44>(t[5], t[7]),
        _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
    ];
    let columns = [
        _mm256_permute2f128_ps::<0x20>(u[0], u[4]),
        _mm256_permute2f128_ps::<0x20>(u[1], u[5]),
        _mm256_permute2f128_ps::<0x20>(u[2], u[6]),
        _mm256_permute2f128_ps::<0x20>(u[3], u[7]),
        _mm256_permute2f128_ps::<0x31>(u[0], u[4]),
        _mm256_permute2f128_ps::<0x31>(u[1], u[5]),
        _mm256_permute2f128_ps::<0x31>(u[2], u[6]),
        _mm256_permute2f128_ps::<0x31>(u[3], u[7]),
    ];
    let (v, l) = (s0 / LANES, s0 % LANES);
    for (d, col) in dst.iter_mut().zip(columns) {
        let out: &mut [f32; 8] = (&mut d[v].0[l..l + 8]).try_into().expect("eight lanes");
        // SAFETY: `out` holds eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), col) };
    }
}

/// Seed of chunk `c`'s random stream for a call seeded `seed` (SplitMix64 of both).
fn chunk_seed(seed: u64, c: usize) -> u64 {
    crate::seed::mix(seed, c as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tile rows hold every sample's features where the feature-by-feature loop puts them,
    /// zeros past the samples, for widths with and without a remainder of 8 and of 16, whole and
    /// partial tiles, and rows gathered out of order.
    #[test]
    fn tile_rows_hold_each_samples_features() {
        for width in [1, 5, 8, 20, 23, 144, 1024] {
            let src: Vec<f32> = (0..(TILE + 3) * width).map(|k| k as f32 * 0.5 - 7.0).collect();
            let reversed: Vec<u32> = (0..TILE as u32 + 3).rev().collect();
            for len in [TILE, TILE - 1, 9, 1] {
                let mut got = vec![[Row::default(); NR]; width];
                let mut gathered = vec![[Row::default(); NR]; width];
                transpose_into(&src, width, len, &mut got);
                gather_into(&src, width, &reversed[..len], &mut gathered);
                for j in 0..width {
                    for s in 0..TILE {
                        let (r, l) = (s / LANES, s % LANES);
                        let want = if s < len { src[s * width + j] } else { 0.0 };
                        assert_eq!(
                            got[j][r].0[l], want,
                            "width {width}, len {len}, feature {j}, sample {s}"
                        );
                        let want = if s < len {
                            src[reversed[s] as usize * width + j]
                        } else {
                            0.0
                        };
                        assert_eq!(
                            gathered[j][r].0[l], want,
                            "gathered: width {width}, len {len}, {j}, {s}"
                        );
                    }
                }
            }
        }
    }
    use crate::model::tests::test_model;
    use crate::{ForwardInput, PennConfig, uncertainty};
    use autodiff::{Graph, Tensor, bounded_log_variance};
    use rand::RngExt;

    fn random_inputs(k: usize, width: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..k * width).map(|_| rng.random_range(-3.0..3.0)).collect()
    }

    /// Per-member predictions from the f64 autodiff graph, each `[K][B][n]`.
    struct Reference {
        /// Physical mean and variance of ẋ.
        mean: Vec<f64>,
        variance: Vec<f64>,
        /// Standardized means and bounded log-variances.
        std_mean: Vec<f32>,
        std_logvar: Vec<f32>,
        /// Means and log-variances of the paper's Δx̃ = ẋ·Δt/s.
        residual_mean: Vec<f32>,
        residual_logvar: Vec<f32>,
    }

    fn reference(model: &Penn, inputs: &[f32], maps: Option<&[f32]>) -> Reference {
        let c = model.config();
        let space = crate::ResidualSpace::of(c);
        let (b, n, f) = (c.members, c.state_dim, c.history_dim());
        let k = inputs.len() / f;
        let mut std_in = inputs.to_vec();
        for row in std_in.chunks_exact_mut(f) {
            model.normalizer().standardize_input(row, f);
        }
        let mut g = Graph::<f64>::untracked();
        let pv = model.param_vars(&mut g, false);
        let x = g.constant(Tensor::from_vec(
            &[k, f],
            std_in.iter().map(|&v| v as f64).collect(),
        ));
        let maps = maps.map(|m| {
            let side = c.map_encoder.as_ref().unwrap().patch_cells;
            g.constant(Tensor::from_vec(
                &[k, 1, side, side],
                m.iter().map(|&v| v as f64).collect(),
            ))
        });
        let (mean, raw) = model.forward(&mut g, &pv, &ForwardInput::Shared { inputs: x, maps });
        let (hi, lo) = model.logvar_bounds();
        let norm = model.normalizer();
        let (mut pm, mut pv_, mut sm, mut sl) = (
            vec![0.0; k * b * n],
            vec![0.0; k * b * n],
            vec![0.0; k * b * n],
            vec![0.0; k * b * n],
        );
        let (mut rm, mut rl) = (vec![0.0; k * b * n], vec![0.0; k * b * n]);
        for s in 0..k {
            for m in 0..b {
                for d in 0..n {
                    let gi = (m * k + s) * n + d;
                    let o = (s * b + m) * n + d;
                    let mu = g.value(mean).data()[gi];
                    let lv = bounded_log_variance(
                        g.value(raw).data()[gi],
                        hi.data()[d] as f64,
                        lo.data()[d] as f64,
                    );
                    pm[o] = mu * norm.target_std[d] + norm.target_mean[d];
                    pv_[o] = lv.exp() * norm.target_std[d].powi(2);
                    sm[o] = mu as f32;
                    sl[o] = lv as f32;
                    rm[o] = space.residual(d, pm[o]) as f32;
                    rl[o] = space.variance(d, pv_[o]).ln() as f32;
                }
            }
        }
        Reference {
            mean: pm,
            variance: pv_,
            std_mean: sm,
            std_logvar: sl,
            residual_mean: rm,
            residual_logvar: rl,
        }
    }

    fn assert_close(fast: &[f32], reference: &[f64], what: &str) {
        let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (i, (&a, &b)) in fast.iter().zip(reference).enumerate() {
            assert!(
                (a as f64 - b).abs() <= 2e-5 * scale + 1e-4 * b.abs(),
                "{what}[{i}]: fast {a} vs f64 {b}"
            );
        }
    }

    #[test]
    fn fast_inference_equals_the_f64_graph_forward() {
        let model = test_model(PennConfig::paper(), 11);
        let engine = InferenceEngine::new(&model);
        // Several chunks, a partial chunk and a partial tile.
        let k = 2 * CHUNK + TILE + 7;
        let inputs = random_inputs(k, 20, 12);
        let mut ws = engine.workspace(k);
        let p = engine.predict(&inputs, None, Uncertainty::Jrd, &mut ws);
        let Reference {
            mean,
            variance: var,
            std_mean: sm,
            std_logvar: sl,
            residual_mean: rm,
            residual_logvar: rl,
        } = reference(&model, &inputs, None);
        assert_close(p.mean, &mean, "mean");
        assert_close(p.variance, &var, "variance");
        for s in 0..k {
            let f64s = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<f64>>();
            let jrd = uncertainty::jrd(&f64s(&sm[s * 15..][..15]), &f64s(&sl[s * 15..][..15]), 5, 3);
            // The same number in the paper's space (the invariance the engine relies on).
            let jrd_residual = uncertainty::jrd(&f64s(&rm[s * 15..][..15]), &f64s(&rl[s * 15..][..15]), 5, 3);
            assert!(
                (jrd - jrd_residual).abs() < 1e-5 * jrd.abs().max(1.0),
                "{jrd} vs {jrd_residual}"
            );
            assert!(
                (p.uncertainty[s] as f64 - jrd).abs() < 1e-4 * jrd.abs().max(1.0),
                "JRD of sample {s}: {} vs {jrd}",
                p.uncertainty[s]
            );
        }
    }

    /// A wide ensemble, B·n = 16 × 5 = 80 vectors per lane group (beyond what the epilogue once
    /// held on the stack): means, variances, the JRD and the mixture variance as the f64 graph.
    #[test]
    fn a_wide_ensemble_equals_the_f64_graph_forward() {
        let config = PennConfig {
            members: 16,
            state_dim: 5,
            hidden: vec![24, 16],
            fallback_scales: crate::PhysicalScales {
                state: vec![10.0, 1.0, 0.5, 2.0, 3.0],
                action: vec![4.0, 10.0],
                state_rate: vec![3.0, 3.0, 1.0, 2.0, 2.0],
            },
            state_scale: vec![10.0, 5.0, 1.0, 2.0, 3.0],
            ..PennConfig::paper()
        };
        let model = test_model(config, 5);
        let engine = InferenceEngine::new(&model);
        let (b, n) = (16, 5);
        let k = TILE + 9;
        let inputs = random_inputs(k, engine.input_dim(), 6);
        let mut ws = engine.workspace(k);
        let reference = reference(&model, &inputs, None);
        let f64s = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<f64>>();
        let p = engine.predict(&inputs, None, Uncertainty::Jrd, &mut ws);
        assert_close(p.mean, &reference.mean, "mean");
        assert_close(p.variance, &reference.variance, "variance");
        for s in 0..k {
            let (m, l) = (
                &reference.std_mean[s * b * n..][..b * n],
                &reference.std_logvar[s * b * n..][..b * n],
            );
            let jrd = uncertainty::jrd(&f64s(m), &f64s(l), b, n);
            assert!(
                (p.uncertainty[s] as f64 - jrd).abs() < 1e-4 * jrd.abs().max(1.0),
                "JRD of sample {s}: {} vs {jrd}",
                p.uncertainty[s]
            );
        }
        let p = engine.predict(&inputs, None, Uncertainty::MixtureVariance, &mut ws);
        for s in 0..k {
            let (m, l) = (
                &reference.residual_mean[s * b * n..][..b * n],
                &reference.residual_logvar[s * b * n..][..b * n],
            );
            let want = uncertainty::mixture_variance(m, l, b, n);
            assert!(
                (p.uncertainty[s] as f64 - want).abs() < 1e-4 * want.abs().max(1e-6),
                "mixture variance of sample {s}: {} vs {want}",
                p.uncertainty[s]
            );
        }
    }

    #[test]
    fn fast_inference_with_map_encoder_equals_the_f64_graph_forward() {
        let mut config = PennConfig::paper_with_map();
        config.map_encoder.as_mut().unwrap().patch_cells = 12;
        let model = test_model(config, 13);
        let engine = InferenceEngine::new(&model);
        let k = TILE + 5;
        let inputs = random_inputs(k, 20, 14);
        let maps = random_inputs(k, 144, 15);
        let mut ws = engine.workspace(k);
        let p = engine.predict(&inputs, Some(&maps), Uncertainty::MixtureVariance, &mut ws);
        let Reference {
            mean,
            variance: var,
            residual_mean: rm,
            residual_logvar: rl,
            ..
        } = reference(&model, &inputs, Some(&maps));
        assert_close(p.mean, &mean, "mean");
        assert_close(p.variance, &var, "variance");
        for s in 0..k {
            let mv = uncertainty::mixture_variance(&rm[s * 15..][..15], &rl[s * 15..][..15], 5, 3);
            assert!(
                (p.uncertainty[s] as f64 - mv).abs() < 1e-4 * mv,
                "mixture variance of sample {s}: {} vs {mv}",
                p.uncertainty[s]
            );
        }
    }

    #[test]
    fn sampling_matches_the_scalar_formula_with_the_same_draws() {
        let model = test_model(PennConfig::paper(), 16);
        let engine = InferenceEngine::new(&model);
        let k = TILE;
        let inputs = random_inputs(k, 20, 17);
        let mut ws = engine.workspace(k);
        let seed = 99;
        let p = engine.predict(&inputs, None, Uncertainty::Sampling { seed }, &mut ws);
        // The draws of chunk 0, tile 0, in sample-major order.
        let mut rng = ChaCha8Rng::seed_from_u64(chunk_seed(seed, 0));
        let normals: Vec<f32> = (0..TILE * 15).map(|_| StandardNormal.sample(&mut rng)).collect();
        let Reference {
            residual_mean: rm,
            residual_logvar: rl,
            ..
        } = reference(&model, &inputs, None);
        for s in 0..k {
            let us = uncertainty::uncertainty_sampling(
                &rm[s * 15..][..15],
                &rl[s * 15..][..15],
                &normals[s * 15..][..15],
                5,
                3,
            );
            assert!(
                (p.uncertainty[s] as f64 - us).abs() < 1e-4 * us + 1e-9,
                "sample {s}: {} vs {us}",
                p.uncertainty[s]
            );
        }
    }

    #[test]
    fn the_selected_members_mean_is_predicts_bit_for_bit() {
        // Without and with a map encoder; K below a tile, between tiles, over several chunks;
        // members drawn at random, all one member, and runs shorter than a tile.
        let plain = test_model(PennConfig::paper(), 21);
        let mut config = PennConfig::paper_with_map();
        config.map_encoder.as_mut().unwrap().patch_cells = 12;
        let mapped = test_model(config, 22);
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for (model, patch) in [(&plain, 0usize), (&mapped, 144)] {
            let engine = InferenceEngine::new(model);
            for k in [1, TILE - 3, TILE + 5, 3 * CHUNK + 11] {
                let inputs = random_inputs(k, 20, k as u64);
                let maps = (patch > 0).then(|| random_inputs(k, patch, 7 + k as u64));
                let mut ws = engine.workspace(k);
                let full = engine
                    .predict(&inputs, maps.as_deref(), Uncertainty::None, &mut ws)
                    .mean
                    .to_vec();
                let choices: [Vec<u8>; 3] = [
                    (0..k).map(|_| rng.random_range(0..5u8)).collect(),
                    vec![3; k],
                    (0..k).map(|i| ((i / 7) % 5) as u8).collect(),
                ];
                for members in choices {
                    let sel = engine.predict_selected(&inputs, maps.as_deref(), &members, &mut ws);
                    for (i, &m) in members.iter().enumerate() {
                        let want = &full[(i * 5 + m as usize) * 3..][..3];
                        assert!(
                            sel[i * 3..][..3] == *want,
                            "k {k}, sample {i}, member {m}: {:?} vs {want:?}",
                            &sel[i * 3..][..3]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn results_are_bit_identical_with_one_or_two_threads() {
        let model = test_model(PennConfig::paper(), 18);
        let engine = InferenceEngine::new(&model);
        let k = 3 * CHUNK + 11;
        let inputs = random_inputs(k, 20, 19);
        let in_pool = |threads: usize, f: &(dyn Fn() -> Vec<Vec<f32>> + Sync)| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(f)
        };
        let run = |threads: usize, mode: Uncertainty| {
            in_pool(threads, &|| {
                let mut ws = engine.workspace(k);
                let p = engine.predict(&inputs, None, mode, &mut ws);
                vec![p.mean.to_vec(), p.variance.to_vec(), p.uncertainty.to_vec()]
            })
        };
        for mode in [
            Uncertainty::Jrd,
            Uncertainty::Sampling { seed: 5 },
            Uncertainty::MixtureVariance,
        ] {
            let (a, b) = (run(1, mode), run(2, mode));
            assert!(a == b, "{mode:?} differs between 1 and 2 threads");
        }
        let members: Vec<u8> = (0..k).map(|i| (i * 7 % 5) as u8).collect();
        let selected = |threads: usize| {
            in_pool(threads, &|| {
                let mut ws = engine.workspace(k);
                vec![engine.predict_selected(&inputs, None, &members, &mut ws).to_vec()]
            })
        };
        assert!(
            selected(1) == selected(2),
            "predict_selected differs between 1 and 2 threads"
        );
    }

    #[test]
    fn inputs_differing_only_in_the_newest_action_are_predicted_like_any_others() {
        // The first rollout step: K copies of one history, newest action varied.
        let model = test_model(PennConfig::paper(), 20);
        let engine = InferenceEngine::new(&model);
        let base = random_inputs(1, 20, 21);
        let k = 100;
        let mut inputs = Vec::new();
        for s in 0..k {
            let mut row = base.clone();
            row[18] = -2.0 + 0.04 * s as f32;
            row[19] = 0.1 * s as f32;
            inputs.extend(row);
        }
        let mut ws = engine.workspace(k);
        let p = engine.predict(&inputs, None, Uncertainty::None, &mut ws);
        let mean = reference(&model, &inputs, None).mean;
        assert_close(p.mean, &mean, "mean");
        assert!(p.uncertainty.iter().all(|&u| u == 0.0));
    }
}
