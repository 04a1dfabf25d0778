//! Seeded Gaussian noise for a batch, generated in fixed chunks with their own streams, so the
//! same seed gives the same noise with any number of threads.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// Values per independently seeded chunk.
const CHUNK: usize = 4096;

/// SplitMix64 of two words: decorrelates the streams of neighbouring chunks and calls.
pub(crate) fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Fills `out` with N(0, std[i % m]²) draws, where m = `std.len()`.
pub(crate) fn gaussian(out: &mut [f32], std: &[f32], seed: u64) {
    let m = std.len();
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, chunk)| {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, c as u64));
        let base = c * CHUNK;
        for (i, v) in chunk.iter_mut().enumerate() {
            let z: f32 = StandardNormal.sample(&mut rng);
            *v = z * std[(base + i) % m];
        }
    });
}
