//! SplitMix64, the one mixer of the workspace's random streams: a call's seed and a chunk index,
//! a controller's seed and its step, an experiment's seed and a cell's label all become
//! independent ChaCha seeds through it.

/// SplitMix64's output function (Steele, Lea & Flood 2014): a bijection of u64 that spreads
/// every input bit over the output.
#[inline]
pub fn finalize(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// SplitMix64 of two words, `finalize(a ^ b·φ)` with φ = 0x9E3779B97F4A7C15: decorrelates the
/// streams of neighbouring chunks, steps and calls.
#[inline]
pub fn mix(a: u64, b: u64) -> u64 {
    finalize(a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published SplitMix64 sequence from state 0 (state += φ, then the output function).
    #[test]
    fn finalize_reproduces_the_reference_splitmix64_sequence() {
        let phi = 0x9E37_79B9_7F4A_7C15u64;
        let outs: Vec<u64> = (1..=3u64).map(|k| finalize(phi.wrapping_mul(k))).collect();
        assert_eq!(
            outs,
            [
                0xE220_A839_7B1D_CDAF,
                0x6E78_9E6A_A1B9_65F4,
                0x06C4_5D18_8009_454F
            ]
        );
        assert_eq!(mix(0, 1), outs[0]);
    }
}
