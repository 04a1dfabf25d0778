//! The floating-point element type of tensors: `f32` (fast inference, training) or `f64`
//! (gradient checks and reference computations).

use std::fmt::{Debug, Display};
use std::iter::Sum;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// A real scalar that faer can multiply and our kernels can evaluate.
///
/// Implemented for `f32` and `f64` only; the trait is sealed in spirit (its methods mirror the
/// inherent float methods) so that ops stay generic without a numeric-traits dependency.
pub trait Float:
    faer::traits::ComplexField
    + Copy
    + Send
    + Sync
    + Debug
    + Display
    + Default
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Sum
    + 'static
{
    /// Additive identity.
    const ZERO: Self;
    /// Multiplicative identity.
    const ONE: Self;
    /// Name of the type, for messages.
    const NAME: &'static str;
    /// Conversion from `f64` (rounding for `f32`).
    fn from_f64(x: f64) -> Self;
    /// Conversion to `f64` (exact).
    fn to_f64(self) -> f64;
    /// e^x: libm's for f64; for f32 a branch-free polynomial (`exp_f32`, within 1 ulp; 0 below
    /// −87, where libm's would be subnormal), which loops vectorize.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// ln(1 + x), accurate near 0: libm's for f64; for f32 branch-free (`ln_1p_f32`, within
    /// 1.5 ulp), which loops vectorize.
    fn ln_1p(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Hyperbolic tangent: libm's for f64; for f32 a branch-free polynomial (`tanh_f32`, within
    /// 1.5 ulp), which loops vectorize.
    fn tanh(self) -> Self;
    /// Logistic sigmoid 1 / (1 + e^{−x}), evaluated without overflow for large |x|: for f64 by
    /// libm's exponential, for f32 branch-free (`sigmoid_f32`, within 2.5 ulp), which loops
    /// vectorize.
    fn sigmoid(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// Larger of two values (NaN-ignoring, as `f64::max`).
    fn max(self, other: Self) -> Self;
    /// Smaller of two values (NaN-ignoring, as `f64::min`).
    fn min(self, other: Self) -> Self;
    /// Neither NaN nor infinite.
    fn is_finite(self) -> bool;
}

macro_rules! impl_float {
    ($t:ty; $($own:item)*) => {
        impl Float for $t {
            $($own)*
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const NAME: &'static str = stringify!($t);
            #[inline(always)]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            forward!($t: ln, sqrt, abs; max, min);
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
        }
    };
}

/// Inside `impl Float for T`: the methods `fn f(self) -> Self` (before `;`) and
/// `fn f(self, other: Self) -> Self` (after it) as T's inherent ones.
macro_rules! forward {
    ($t:ty: $($unary:ident),+; $($binary:ident),+) => {
        $(
            #[inline(always)]
            fn $unary(self) -> Self {
                <$t>::$unary(self)
            }
        )+
        $(
            #[inline(always)]
            fn $binary(self, other: Self) -> Self {
                <$t>::$binary(self, other)
            }
        )+
    };
}

impl_float! { f32;
    #[inline(always)]
    fn exp(self) -> Self {
        exp_f32(self)
    }
    #[inline(always)]
    fn ln_1p(self) -> Self {
        ln_1p_f32(self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        tanh_f32(self)
    }
    #[inline(always)]
    fn sigmoid(self) -> Self {
        sigmoid_f32(self)
    }
}

impl_float! { f64;
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn ln_1p(self) -> Self {
        f64::ln_1p(self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    #[inline(always)]
    fn sigmoid(self) -> Self {
        if self >= 0.0 {
            1.0 / (1.0 + (-self).exp())
        } else {
            let e = self.exp();
            e / (1.0 + e)
        }
    }
}

/// e^x in f32 without a libm call, so that loops over it vectorize: Cephes' `expf`
/// (S. L. Moshier), x = n·ln 2 + r with |r| ≤ ln 2 / 2 (ln 2 in two parts, n rounded to nearest
/// by the 1.5·2²³ shift), e^r by its degree-7 polynomial (Horner's steps as fused multiply-adds,
/// correctly rounded on every CPU, so the values do not depend on the machine), times 2ⁿ built in
/// the exponent bits as two exact factors 2^⌊n/2⌋·2^⌈n/2⌉ (so that n = 128, near the top of the
/// range, does not overflow the exponent field). Below −87 (where e^x < 1.7·10⁻³⁸, the smallest
/// normal floats) it returns 0; above ln(f32::MAX) ≈ 88.72 it returns +∞, as libm's; NaN stays
/// NaN. Within 1 ulp of e^x elsewhere (test: 0.97 at worst, near −60).
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    // The largest x whose e^x rounds to a finite f32 (ln of f32::MAX, rounded down).
    const TOP: f32 = 88.722_83;
    // `clamp` keeps NaN (a clamp by max/min would not).
    let c = x.clamp(-87.0, TOP);
    let (m, k) = exp_parts(c);
    let (a, b) = (k >> 1, k - (k >> 1));
    let e = m * pow2(a) * pow2(b);
    if x < -87.0 {
        0.0
    } else if x > TOP {
        f32::INFINITY
    } else {
        e
    }
}

/// [`exp_f32`] for c ∈ [−87, 88] (or NaN), where 2ⁿ is one normal float: the same bits, with
/// fewer operations (no clamp, no overflow case, one scaling).
#[inline(always)]
fn exp_in_range(c: f32) -> f32 {
    let (m, k) = exp_parts(c);
    m * pow2(k)
}

/// [`exp_f32`]'s reduction and polynomial: e^c = m·2ᵏ.
#[inline(always)]
fn exp_parts(c: f32) -> (f32, i32) {
    const SHIFT: f32 = 12_582_912.0;
    let t = c * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let k = (t.to_bits() as i32).wrapping_sub(SHIFT.to_bits() as i32);
    let r = c - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_2e-4f32;
    for k in [1.398_199_9e-3, 8.333_452e-3, 4.166_579_6e-2, 0.166_666_65, 0.5] {
        p = p.mul_add(r, k);
    }
    (p * (r * r) + r + 1.0, k)
}

/// 2ᵉ for e ∈ [−126, 127], built in the exponent bits.
#[inline(always)]
fn pow2(e: i32) -> f32 {
    f32::from_bits((e.wrapping_add(127) as u32) << 23)
}

/// ln(1 + x) in f32 without a libm call, so that loops over it vectorize: u = 1 + x rounded,
/// ln u by Cephes' `logf` (S. L. Moshier: u = m·2ᵉ with m ∈ [√½, √2), ln m by its degree-9
/// polynomial in m − 1 as fused multiply-adds, ln 2 in two parts), plus the first-order
/// correction (x − (u − 1))/u for the rounding of 1 + x (for |x| so small that u = 1 it returns x
/// itself). Within 1.5 ulp of ln(1 + x) (test: 1.44 at worst, near −9·10⁻⁸, on a grid from
/// −1 + 2⁻²⁴ to 10³⁸); −1 gives −∞, below −1 or NaN gives NaN, +∞ gives +∞.
#[inline(always)]
pub fn ln_1p_f32(x: f32) -> f32 {
    let u = 1.0 + x;
    // u = m·2ᵉ, m ∈ [1, 2) from the bits (u is 0, normal or ∞ here: 1 + x ≥ 2⁻²⁴ when x > −1),
    // then m ∈ [√½, √2) by moving a factor 2 into e.
    let bits = u.to_bits();
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let high = m > std::f32::consts::SQRT_2;
    let (m, e) = if high { (0.5 * m, e + 1) } else { (m, e) };
    let (f, e) = (m - 1.0, e as f32);
    let z = f * f;
    let mut p = 7.037_683_6e-2f32;
    for c in [
        -1.151_461e-1,
        1.167_699_9e-1,
        -1.242_014_1e-1,
        1.424_932_3e-1,
        -1.666_805_8e-1,
        2.000_071_5e-1,
        -2.499_999_4e-1,
        3.333_333e-1,
    ] {
        p = p.mul_add(f, c);
    }
    let y = e.mul_add(-2.121_944_4e-4, (f * z).mul_add(p, -0.5 * z));
    let ln_u = e.mul_add(0.693_359_4, f + y);
    let v = ln_u + (x - (u - 1.0)) / u;
    if u == 1.0 || x == f32::INFINITY {
        x
    } else if x == -1.0 {
        f32::NEG_INFINITY
    } else if x < -1.0 || x.is_nan() {
        f32::NAN
    } else {
        v
    }
}

/// tanh x in f32 without a libm call, so that loops over it vectorize: Cephes' `tanhf`, an odd
/// degree-11 polynomial for |x| < 0.625, else ±(1 − 2 / (e^{2|x|} + 1)) with [`exp_f32`]'s
/// exponential. Within
/// 1.5 ulp of tanh x (test: 1.29 at worst, near 0.627); NaN stays NaN, ±∞ gives ±1.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    let z = x * x;
    let small = ((((-5.704_988_7e-3 * z + 2.063_909e-2) * z - 5.373_971_6e-2) * z + 0.133_314_42) * z
        - 0.333_332_8)
        * z
        * x
        + x;
    let a = x.abs();
    // Above |x| = 10, 2 / (e^{2|x|} + 1) < 4.2·10⁻⁹ is below half an ulp of 1, so 1 − it is 1
    // whatever e^{2|x|} is (∞ included): clamping there keeps the exponential in range.
    let e = exp_in_range((2.0 * a).clamp(0.0, 20.0));
    let large = (1.0 - 2.0 / (e + 1.0)).copysign(x);
    if a < 0.625 { small } else { large }
}

/// The logistic sigmoid in f32 without a libm call, so that loops over it vectorize:
/// 1 / (1 + e) for x ≥ 0, else e / (1 + e), with e = e^{−|x|} by [`exp_f32`] (0 below x = −87,
/// where σ(x) < 1.7·10⁻³⁸). Within 2.5 ulp of σ(x) elsewhere (test: 2.31 at worst, near −1.95);
/// NaN stays NaN.
#[inline(always)]
pub fn sigmoid_f32(x: f32) -> f32 {
    // e^{−|x|} as exp_f32 gives it: 0 below −87, else in range (NaN kept by the clamp).
    let m = -x.abs();
    let e = if m < -87.0 {
        0.0
    } else {
        exp_in_range(m.clamp(-87.0, 0.0))
    };
    let (hi, lo) = (1.0 / (1.0 + e), e / (1.0 + e));
    if x >= 0.0 { hi } else { lo }
}

/// Numerically stable softplus, ln(1 + eˣ) = max(x, 0) + ln(1 + e^{−|x|}).
#[inline]
pub fn softplus<T: Float>(x: T) -> T {
    x.max(T::ZERO) + (-x.abs()).exp().ln_1p()
}

/// Logistic sigmoid 1 / (1 + e^{−x}) ([`Float::sigmoid`]).
#[inline(always)]
pub fn sigmoid<T: Float>(x: T) -> T {
    x.sigmoid()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The distance from `got` to the exact `want`, in units of the f32 spacing at `want`.
    fn ulps(got: f32, want: f64) -> f64 {
        let w = want as f32;
        let spacing = (f32::from_bits(w.abs().to_bits() + 1) - w.abs()) as f64;
        (got as f64 - want).abs() / spacing
    }

    /// Every 61st f32 between `lo` and `hi` of either sign (≈ 10⁶ per decade pair), and the ends.
    fn grid(lo: f32, hi: f32) -> impl Iterator<Item = f32> {
        let (a, b) = (lo.to_bits(), hi.to_bits());
        (a..=b).step_by(61).chain([b]).flat_map(|bits| {
            let x = f32::from_bits(bits);
            [x, -x]
        })
    }

    /// The worst error in ulps of `f` against `exact` over `xs`, and where.
    fn worst(
        xs: impl Iterator<Item = f32>,
        f: impl Fn(f32) -> f32,
        exact: impl Fn(f64) -> f64,
    ) -> (f64, f32) {
        xs.map(|x| (ulps(f(x), exact(x as f64)), x))
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
    }

    #[test]
    fn the_f32_exponential_is_within_one_ulp() {
        let (e, at) = worst(grid(1e-6, 87.0).filter(|&x| x <= 88.0), exp_f32, f64::exp);
        assert!(e <= 1.0, "exp: {e} ulp at {at}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert_eq!(exp_f32(-87.5), 0.0);
        assert!(exp_f32(f32::NAN).is_nan());
    }

    #[test]
    fn the_f32_exponential_overflows_as_libm_does() {
        let (e, at) = worst(grid(87.0, 88.722_83).filter(|&x| x > 0.0), exp_f32, f64::exp);
        assert!(e <= 1.0, "exp: {e} ulp at {at}");
        assert!(exp_f32(88.722_83).is_finite() && (88.722_83f64).exp() < f32::MAX as f64);
        for x in [88.722_84f32, 89.0, 1e30, f32::INFINITY] {
            assert_eq!(exp_f32(x), f32::INFINITY, "at {x}");
            assert_eq!(x.exp(), f32::INFINITY, "libm at {x}");
        }
        assert_eq!(exp_f32(f32::NEG_INFINITY), 0.0);
    }

    #[test]
    fn the_f32_ln_1p_is_within_one_and_a_half_ulp() {
        let exact = |x: f64| x.ln_1p();
        // Both signs from 10⁻³⁰ up to (but not including) 1 in magnitude, then positive x to 10³⁸.
        let small = grid(1e-30, 0.999_999_94);
        let large = grid(1.0, 1e38).filter(|&x| x > 0.0);
        let (e, at) = worst(small.chain(large), ln_1p_f32, exact);
        assert!(e <= 1.5, "ln_1p: {e} ulp at {at}");
        // The closest value to −1, where 1 + x rounds to 2⁻²⁴ exactly.
        let x = -1.0 + f32::EPSILON / 2.0;
        assert!(ulps(ln_1p_f32(x), exact(x as f64)) <= 1.5);
        assert_eq!(ln_1p_f32(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(ln_1p_f32(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(ln_1p_f32(1e-30), 1e-30);
        assert_eq!(ln_1p_f32(-1.0), f32::NEG_INFINITY);
        assert_eq!(ln_1p_f32(f32::INFINITY), f32::INFINITY);
        for x in [-1.5f32, f32::NEG_INFINITY, f32::NAN] {
            assert!(ln_1p_f32(x).is_nan(), "at {x}");
        }
        // The trait's f32 methods are these; f64's are libm's.
        assert_eq!(Float::ln_1p(0.3f32), ln_1p_f32(0.3));
        assert_eq!(Float::exp(-2.5f32), exp_f32(-2.5));
        assert_eq!(Float::ln_1p(0.3f64), 0.3f64.ln_1p());
    }

    /// tanh and σ take the exponential in range, and give the bits of the formulas with the full
    /// [`exp_f32`], at every 61st f32 of either sign (NaN, ±∞ and the clamps' edges included).
    #[test]
    fn tanh_and_sigmoid_give_the_bits_of_the_full_exponential() {
        let tanh = |x: f32| {
            let z = x * x;
            let small = ((((-5.704_988_7e-3 * z + 2.063_909e-2) * z - 5.373_971_6e-2) * z + 0.133_314_42)
                * z
                - 0.333_332_8)
                * z
                * x
                + x;
            let a = x.abs();
            let large = (1.0 - 2.0 / (exp_f32(2.0 * a) + 1.0)).copysign(x);
            if a < 0.625 { small } else { large }
        };
        let sigmoid = |x: f32| {
            let e = exp_f32(-x.abs());
            let (hi, lo) = (1.0 / (1.0 + e), e / (1.0 + e));
            if x >= 0.0 { hi } else { lo }
        };
        let specials = [
            f32::NAN,
            f32::INFINITY,
            10.0,
            10.000_001,
            9.999_999,
            43.5,
            44.5,
            87.0,
            87.5,
            89.0,
        ];
        let xs = (0..=f32::INFINITY.to_bits())
            .step_by(61)
            .map(f32::from_bits)
            .chain(specials);
        for x in xs.flat_map(|x| [x, -x]) {
            assert_eq!(tanh_f32(x).to_bits(), tanh(x).to_bits(), "tanh at {x}");
            assert_eq!(sigmoid_f32(x).to_bits(), sigmoid(x).to_bits(), "sigmoid at {x}");
        }
    }

    #[test]
    fn the_f32_tanh_is_within_one_and_a_half_ulp() {
        let (e, at) = worst(grid(1e-30, 12.0), tanh_f32, f64::tanh);
        assert!(e <= 1.5, "tanh: {e} ulp at {at}");
        assert_eq!(tanh_f32(0.0), 0.0);
        assert_eq!(
            (tanh_f32(f32::INFINITY), tanh_f32(f32::NEG_INFINITY)),
            (1.0, -1.0)
        );
        assert_eq!((tanh_f32(50.0), tanh_f32(-50.0)), (1.0, -1.0));
        assert!(tanh_f32(f32::NAN).is_nan());
    }

    #[test]
    fn the_f32_sigmoid_is_within_two_and_a_half_ulp() {
        let exact = |x: f64| 1.0 / (1.0 + (-x).exp());
        let (e, at) = worst(grid(1e-30, 87.0), sigmoid_f32, exact);
        assert!(e <= 2.5, "sigmoid: {e} ulp at {at}");
        // Below −87 σ is below the smallest normal float: 0.
        for x in [-87.5f32, -100.0, -1e30, f32::NEG_INFINITY] {
            assert!(sigmoid_f32(x) == 0.0 && exact(x as f64) < 1.7e-38);
        }
        assert_eq!((sigmoid_f32(0.0), sigmoid_f32(f32::INFINITY)), (0.5, 1.0));
        assert!(sigmoid_f32(f32::NAN).is_nan());
        // The trait's f64 sigmoid is the same formula with libm's exponential.
        for x in [-3.0f64, -0.1, 0.0, 0.7, 40.0] {
            assert!((x.sigmoid() - exact(x)).abs() < 1e-16);
        }
    }
}
