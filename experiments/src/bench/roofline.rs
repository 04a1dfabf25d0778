//! The roofline probe of `experiments bench`: the core's f32 fused-multiply-add peak for the
//! instruction set the inference kernels were built for ([`penn::ISA`]), against which every
//! speed figure is reported.
//!
//! Independent accumulator vectors are updated by fused multiply-adds in a loop, entirely in
//! registers (no loads or stores), as many as the register file holds beside the two constants
//! and enough to cover the FMA latency on two FMA pipes: 24 `__m512` when the build enables
//! AVX-512F (32 vector registers), 12 `__m256` with AVX2 + FMA (16 registers: 24 vectors would
//! spill, and the probe would measure the store port — half the peak on a Zen 3 core), otherwise
//! 12 arrays of 8 lanes whose loops the compiler vectorizes as it can.

#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
mod shape {
    /// Independent accumulators.
    pub const ACCUMULATORS: usize = 24;
    /// f32 lanes per accumulator.
    pub const LANES: usize = 16;
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "avx512f")))]
mod shape {
    /// Independent accumulators.
    pub const ACCUMULATORS: usize = 12;
    /// f32 lanes per accumulator.
    pub const LANES: usize = 8;
}

use shape::{ACCUMULATORS, LANES};

/// Fused multiply-adds executed per iteration of [`fma_peak_probe`] (2 flops each).
pub const PROBE_FMAS_PER_ITER: usize = ACCUMULATORS * LANES;

/// [`fma_peak_probe`] over one register type, given its broadcast, fused multiply-add, add and
/// unaligned-store intrinsics.
#[cfg(all(
    target_arch = "x86_64",
    any(
        target_feature = "avx512f",
        all(target_feature = "avx2", target_feature = "fma")
    )
))]
macro_rules! register_probe {
    ($set1:ident, $fmadd:ident, $add:ident, $store:ident) => {
        /// Runs `iterations` probe iterations and returns a value derived from the accumulators,
        /// so the work cannot be optimized away.
        #[inline(never)]
        pub fn fma_peak_probe(iterations: u64, seed: f32) -> f32 {
            use std::arch::x86_64::{$add, $fmadd, $set1, $store};
            // SAFETY: compiled only when the build enables the intrinsics' instruction set for
            // the whole crate (the `cfg` of the invocation), so they exist wherever it runs; the
            // store writes one register's LANES f32 into a LANES-element array.
            unsafe {
                let mut acc = [$set1(0.0); ACCUMULATORS];
                for (i, a) in acc.iter_mut().enumerate() {
                    *a = $set1(seed + i as f32);
                }
                let (m, c) = ($set1(0.999_999), $set1(1e-7));
                for _ in 0..iterations {
                    for a in acc.iter_mut() {
                        *a = $fmadd(*a, m, c);
                    }
                }
                let mut s = $set1(0.0);
                for a in acc {
                    s = $add(s, a);
                }
                let mut lanes = [0.0f32; LANES];
                $store(lanes.as_mut_ptr(), s);
                lanes.iter().sum()
            }
        }
    };
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
register_probe!(_mm512_set1_ps, _mm512_fmadd_ps, _mm512_add_ps, _mm512_storeu_ps);

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma",
    not(target_feature = "avx512f")
))]
register_probe!(_mm256_set1_ps, _mm256_fmadd_ps, _mm256_add_ps, _mm256_storeu_ps);

/// Runs `iterations` probe iterations and returns a value derived from the accumulators, so the
/// work cannot be optimized away.
#[cfg(not(all(
    target_arch = "x86_64",
    any(
        target_feature = "avx512f",
        all(target_feature = "avx2", target_feature = "fma")
    )
)))]
#[inline(never)]
pub fn fma_peak_probe(iterations: u64, seed: f32) -> f32 {
    let mut acc = [[0.0f32; LANES]; ACCUMULATORS];
    for (i, a) in acc.iter_mut().enumerate() {
        *a = [seed + i as f32; LANES];
    }
    let (m, c) = (0.999_999f32, 1e-7f32);
    for _ in 0..iterations {
        for a in acc.iter_mut() {
            for x in a.iter_mut() {
                // A true fused multiply-add only when the CPU has one, as in the kernels.
                *x = if cfg!(target_feature = "fma") {
                    x.mul_add(m, c)
                } else {
                    *x * m + c
                };
            }
        }
    }
    acc.iter().flatten().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_computes_its_recurrence() {
        // Each lane runs x ← 0.999999·x + 1e-7 from its accumulator's seed; compare with f64.
        let n = 1000;
        let want: f64 = (0..ACCUMULATORS)
            .map(|i| {
                let mut x = i as f64 + 0.5;
                for _ in 0..n {
                    x = 0.999_999 * x + 1e-7;
                }
                x * LANES as f64
            })
            .sum();
        let got = fma_peak_probe(n, 0.5) as f64;
        assert!((got / want - 1.0).abs() < 1e-4, "{got} vs {want}");
    }
}
