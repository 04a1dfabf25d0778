//! Fast, deterministic atan, sin and cos for the tyre model's inner loop: the Magic Formula needs
//! a dozen of them per wheel and evaluation, and the library calls cost 15–20 ns each. Each is a
//! single minimax-style polynomial (fitted by iteratively reweighted least squares) without data-
//! dependent branches on the common path; errors are below 1e-8 — far below any tyre-data
//! uncertainty — and, being pure arithmetic, the results are the same on every run.

use crate::lanes::Real;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// atan(x), |error| < 6e-9: atan(t) for t = min(|x|, 1/|x|) ∈ [0, 1] as t·P(t²) of degree 8
/// in t², then π/2 − atan(1/|x|) for |x| > 1 and the sign of x.
#[inline(always)]
pub fn atan<R: Real>(x: R) -> R {
    const C: [f64; 9] = [
        0.999_999_886_383_132_2,
        -0.333_325_970_272_947_86,
        0.199_859_067_415_537_52,
        -0.141_612_289_728_254_13,
        0.104_989_451_474_079_62,
        -0.072_348_552_730_252_42,
        0.039_781_197_579_845_176,
        -0.014_401_341_190_080_111,
        0.002_456_720_221_812_849_2,
    ];
    let a = x.abs();
    let t = a.select_gt(1.0, R::c(1.0) / a, a);
    let r = t * horner(t * t, &C);
    let r = a.select_gt(1.0, R::c(FRAC_PI_2) - r, r);
    r.copysign(x)
}

/// sin(x), |error| < 1e-9 for |x| ≤ π by an odd polynomial of degree 15; larger arguments are
/// first reduced to [−π, π].
#[inline]
pub fn sin(x: f64) -> f64 {
    sin_reduced(reduce(x))
}

/// x shifted by a multiple of 2π into [−π, π] (unchanged there).
#[inline(always)]
fn reduce(x: f64) -> f64 {
    if x.abs() > PI {
        x - TAU * (x / TAU).round()
    } else {
        x
    }
}

/// [`sin`] for arguments already in [−π, π] (lanes: no reduction).
#[inline(always)]
pub fn sin_reduced<R: Real>(x: R) -> R {
    const S: [f64; 8] = [
        0.999_999_997_575_475_6,
        -0.166_666_662_738_199_4,
        0.008_333_330_511_206_966,
        -0.000_198_411_617_211_595_07,
        2.755_487_319_462_473e-6,
        -2.501_822_812_215_766_5e-8,
        1.577_534_939_928_034e-10,
        -6.315_230_705_360_663e-13,
    ];
    x * horner(x * x, &S)
}

/// cos(x), |error| < 2e-9 for |x| ≤ π by an even polynomial of degree 14; larger arguments are
/// first reduced to [−π, π].
#[inline]
pub fn cos(x: f64) -> f64 {
    cos_reduced(reduce(x))
}

/// [`cos`] for arguments already in [−π, π] (lanes: no reduction).
#[inline(always)]
pub fn cos_reduced<R: Real>(x: R) -> R {
    const K: [f64; 8] = [
        1.000_000_001_418_831,
        -0.499_999_998_432_890_56,
        0.041_666_663_410_806_9,
        -0.001_388_886_253_106_288_3,
        2.480_053_088_068_449e-5,
        -2.753_429_032_585_219_4e-7,
        2.059_829_872_791_52e-9,
        -9.702_562_647_365_05e-12,
    ];
    horner(x * x, &K)
}

/// Σ cᵢ yⁱ by Horner's rule, highest coefficient last in `c`.
#[inline(always)]
fn horner<R: Real, const N: usize>(y: R, c: &[f64; N]) -> R {
    let mut p = R::c(c[N - 1]);
    for &ci in c[..N - 1].iter().rev() {
        p = p * y + R::c(ci);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atan_matches_the_library() {
        for i in -20_000..=20_000 {
            let x = i as f64 * 0.0013 * (1.0 + (i as f64 / 3000.0).powi(4));
            assert!((atan(x) - x.atan()).abs() < 1e-8, "atan({x})");
            let lanes = atan(crate::lanes::F4::new([x, -x, 0.5 * x, 2.0 * x])).to_array();
            assert_eq!(lanes[0], atan(x));
            assert_eq!(lanes[1], atan(-x));
            assert_eq!(lanes[3], atan(2.0 * x));
        }
        assert_eq!(atan(0.0f64), 0.0);
        assert!((atan(1e12f64) - FRAC_PI_2).abs() < 1e-8);
        assert!((atan(-1e12f64) + FRAC_PI_2).abs() < 1e-8);
    }

    #[test]
    fn sin_and_cos_match_the_library() {
        for i in -12_000..=12_000 {
            let x = i as f64 * 0.001;
            assert!((sin(x) - x.sin()).abs() < 3e-9, "sin({x})");
            assert!((cos(x) - x.cos()).abs() < 3e-9, "cos({x})");
        }
    }
}
