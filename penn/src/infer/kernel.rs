//! Register-blocked kernels over tiles of samples held feature-major in lane vectors: one row per
//! feature, `NR` vectors of 16 samples per row. A block of `MR` outputs keeps `MR × NR`
//! accumulators in registers while it streams the input rows once, broadcasting one weight per
//! output and row: `MR·NR` fused multiply-adds per `NR` loads and `MR` broadcasts.
//!
//! Dense layers stream their input rows in order; the map encoder's convolutions are the same
//! kernel streaming a gathered list of rows (the 3×3 taps of each output pixel).

use super::lanes::{LANES, Lanes};

/// One lane vector of a tile row: 16 samples, aligned to a cache line so vector loads never
/// straddle two lines.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct Row(pub [f32; LANES]);

/// Outputs per register block: 8 with AVX-512 (8 × `NR` = 24 accumulators in the 32 zmm
/// registers; blocks of 8 cover 40, 80 and 120 exactly). Otherwise 2: a 16-lane vector is two
/// ymm registers, so 2 × `NR` = 6 vectors are 12 ymm accumulators, and with the row's two
/// broadcast weights and the input vector being used (its two halves) all 16 ymm registers
/// are taken, none spilled (see [`block`]'s loop order). Measured on a Zen 3 core with AVX2
/// (K = 5000): 2 × 3 runs the paired-peak share of `ensemble_forward_pct_peak` at 83.6 %
/// against 81.6 % for 2 × 2 (4 alternating runs each; 2 × 2's 8 accumulators are exactly the
/// FMA latency × throughput, with no slack), and earlier with `NR` = 2: 6 × 1 6.2 ms, 5 × 1 and
/// 4 × 1 6.5, 4 × 2 12.3, 3 × 3 27 ms against 2 × 2's 6.0 (the last three spilled). The shape
/// does not change any result: every output is its bias plus the input rows' products summed
/// in row order, whatever the block.
#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
pub const MR: usize = 8;
/// Outputs per register block (see the AVX-512 case).
#[cfg(not(all(target_arch = "x86_64", target_feature = "avx512f")))]
pub const MR: usize = 2;

/// `MR_ × NR` accumulators = bias + Σ_rows w·x over `rows`, zipped with one weight row each.
///
/// The loop order per row fits the register file: with AVX-512 the row's `NR` input vectors
/// are loaded first and each output's weight is broadcast in turn (24 accumulators, 3 inputs
/// and 1 weight of the 32 zmm); otherwise the `MR_` weights are broadcast first and each input
/// vector is loaded in turn and used by every output (12, 2 and 2 of the 16 ymm). Either way
/// each accumulator adds the rows in order.
#[inline(always)]
fn block<'a, V: Lanes, const MR_: usize, const NR: usize>(
    rows: impl Iterator<Item = &'a [Row; NR]>,
    weights: &[[f32; MR_]],
    bias: &[f32],
) -> [[V; NR]; MR_] {
    let mut acc = [[V::splat(0.0); NR]; MR_];
    for (a, &b) in acc.iter_mut().zip(bias) {
        *a = [V::splat(b); NR];
    }
    for (x, w) in rows.zip(weights) {
        if cfg!(all(target_arch = "x86_64", target_feature = "avx512f")) {
            let xv: [V; NR] = std::array::from_fn(|c| V::load(&x[c].0));
            for (a, &wr) in acc.iter_mut().zip(w) {
                let wv = V::splat(wr);
                for (ac, &xc) in a.iter_mut().zip(&xv) {
                    *ac = ac.mul_add(wv, xc);
                }
            }
        } else {
            let wv: [V; MR_] = std::array::from_fn(|o| V::splat(w[o]));
            for (c, r) in x.iter().enumerate() {
                let xc = V::load(&r.0);
                for (a, &wo) in acc.iter_mut().zip(&wv) {
                    a[c] = a[c].mul_add(wo, xc);
                }
            }
        }
    }
    acc
}

/// Stores accumulator row r into `dst[row(r)]`, applying ReLU if asked.
#[inline(always)]
fn store<V: Lanes, const MR_: usize, const NR: usize>(
    acc: [[V; NR]; MR_],
    relu: bool,
    dst: &mut [[Row; NR]],
    row: impl Fn(usize) -> usize,
) {
    for (r, a) in acc.into_iter().enumerate() {
        let out = &mut dst[row(r)];
        for (o, v) in out.iter_mut().zip(a) {
            let v = if relu { v.max(V::splat(0.0)) } else { v };
            v.store(&mut o.0);
        }
    }
}

/// Weights of one layer for all members, packed per member into blocks of [`MR`] outputs (the
/// last block narrower when the width is not a multiple): block k holds `[in][mr]` contiguously,
/// the order the kernel streams them.
#[derive(Clone, Debug)]
pub struct PackedDense {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Whether ReLU follows.
    pub relu: bool,
    weights: Vec<f32>,
    bias: Vec<f32>,
}

impl PackedDense {
    /// Packs `w` `[B, in, out]` row-major and `b` `[B, out]`.
    pub fn pack(w: &[f32], b: &[f32], members: usize, inputs: usize, outputs: usize, relu: bool) -> Self {
        assert_eq!(w.len(), members * inputs * outputs);
        assert_eq!(b.len(), members * outputs);
        let mut weights = Vec::with_capacity(w.len());
        for m in 0..members {
            let wm = &w[m * inputs * outputs..][..inputs * outputs];
            for o0 in (0..outputs).step_by(MR) {
                let mr = MR.min(outputs - o0);
                for i in 0..inputs {
                    weights.extend_from_slice(&wm[i * outputs + o0..][..mr]);
                }
            }
        }
        PackedDense {
            inputs,
            outputs,
            relu,
            weights,
            bias: b.to_vec(),
        }
    }

    /// `out[o] = act(bias[o] + Σ_i W[i][o] · input[i])` for member `member` over one tile.
    /// `input` holds `inputs` rows and `out` `outputs` rows, `NR` vectors each.
    #[inline]
    pub fn run<V: Lanes, const NR: usize>(&self, member: usize, input: &[[Row; NR]], out: &mut [[Row; NR]]) {
        let (ni, no) = (self.inputs, self.outputs);
        let input = &input[..ni];
        let weights = &self.weights[member * ni * no..][..ni * no];
        let bias = &self.bias[member * no..][..no];
        for o0 in (0..no).step_by(MR) {
            let mr = MR.min(no - o0);
            let w = &weights[o0 * ni..][..mr * ni];
            let b = &bias[o0..o0 + mr];
            dispatch::<V, NR>(mr, input.iter(), (w, b), self.relu, &mut out[o0..o0 + mr], |r| r);
        }
    }
}

macro_rules! by_width {
    ($mr:expr, $f:ident $args:tt) => {
        by_width!(@ $mr, $f $args; 12 11 10 9 8 7 6 5 4 3 2 1)
    };
    (@ $mr:expr, $f:ident $args:tt; $($n:literal)+) => {
        match $mr {
            $($n => $f::<V, $n, NR> $args,)+
            _ => unreachable!("block widths are 1..=MR"),
        }
    };
}

/// One `mr × NR` register block: accumulates `rows` against `w` (`[rows][mr]`) from the bias
/// `b`, applies ReLU if asked and stores accumulator row r into `out[slot(r)]`.
#[inline(always)]
fn dispatch<'a, V: Lanes, const NR: usize>(
    mr: usize,
    rows: impl Iterator<Item = &'a [Row; NR]>,
    (w, b): (&[f32], &[f32]),
    relu: bool,
    out: &mut [[Row; NR]],
    slot: impl Fn(usize) -> usize,
) {
    by_width!(mr, register_block(rows, w, b, relu, out, slot))
}

#[inline(always)]
fn register_block<'a, V: Lanes, const MR_: usize, const NR: usize>(
    rows: impl Iterator<Item = &'a [Row; NR]>,
    w: &[f32],
    b: &[f32],
    relu: bool,
    out: &mut [[Row; NR]],
    slot: impl Fn(usize) -> usize,
) {
    let (w, _) = w.as_chunks::<MR_>();
    let acc = block::<V, MR_, NR>(rows, w, b);
    store::<V, MR_, NR>(acc, relu, out, slot);
}

/// A 3×3 (generally k×k), stride-s, unpadded convolution of all members over a tile, as the
/// register-blocked kernel streaming each output pixel's gathered input rows.
#[derive(Clone, Debug)]
pub struct PackedConv {
    /// Output channels.
    pub c_out: usize,
    /// Output side (square).
    pub side_out: usize,
    taps: usize,
    /// For each output pixel, the input rows of its taps (channel-major, then kernel row, col).
    index: Vec<usize>,
    /// Per member, blocks of [`MR`] output channels: `[taps][mr]`.
    weights: Vec<f32>,
    bias: Vec<f32>,
}

impl PackedConv {
    /// Packs per-member weights `[c_out, c_in, k, k]` and biases `[c_out]` for an input of side
    /// `side_in` (rows laid out channel, then y, then x, as NCHW).
    pub fn pack(
        w: &[&[f32]],
        b: &[&[f32]],
        c_in: usize,
        c_out: usize,
        k: usize,
        stride: usize,
        side_in: usize,
    ) -> Self {
        let side_out = (side_in - k) / stride + 1;
        let taps = c_in * k * k;
        let mut index = Vec::with_capacity(side_out * side_out * taps);
        for i in 0..side_out {
            for j in 0..side_out {
                for c in 0..c_in {
                    for u in 0..k {
                        for v in 0..k {
                            index.push((c * side_in + i * stride + u) * side_in + j * stride + v);
                        }
                    }
                }
            }
        }
        let mut weights = Vec::new();
        for wm in w {
            assert_eq!(wm.len(), c_out * taps);
            for o0 in (0..c_out).step_by(MR) {
                let mr = MR.min(c_out - o0);
                for t in 0..taps {
                    for o in o0..o0 + mr {
                        weights.push(wm[o * taps + t]);
                    }
                }
            }
        }
        PackedConv {
            c_out,
            side_out,
            taps,
            index,
            weights,
            bias: b.iter().flat_map(|b| b.iter().copied()).collect(),
        }
    }

    /// Output rows: `c_out · side_out²`, laid out channel, then y, then x.
    pub fn output_rows(&self) -> usize {
        self.c_out * self.side_out * self.side_out
    }

    /// ReLU(conv(input)) for member `member` over one tile.
    #[inline]
    pub fn run<V: Lanes, const NR: usize>(&self, member: usize, input: &[[Row; NR]], out: &mut [[Row; NR]]) {
        let pixels = self.side_out * self.side_out;
        let weights = &self.weights[member * self.c_out * self.taps..][..self.c_out * self.taps];
        let bias = &self.bias[member * self.c_out..][..self.c_out];
        for (p, idx) in self.index.chunks_exact(self.taps).enumerate() {
            for o0 in (0..self.c_out).step_by(MR) {
                let mr = MR.min(self.c_out - o0);
                let w = &weights[o0 * self.taps..][..mr * self.taps];
                let rows = idx.iter().map(|&i| &input[i]);
                let slot = |r| (o0 + r) * pixels + p;
                dispatch::<V, NR>(mr, rows, (w, &bias[o0..o0 + mr]), true, out, slot);
            }
        }
    }
}
