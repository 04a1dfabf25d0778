//! Seeded Gaussian noise for a batch, generated in fixed chunks with their own streams, so the
//! same seed gives the same noise with any number of threads.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// Values per independently seeded chunk.
const CHUNK: usize = 4096;

pub(crate) use penn::seed::mix;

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
