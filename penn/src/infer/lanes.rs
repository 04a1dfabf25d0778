//! Sixteen f32 lanes: the vector type of the inference kernels, with the few operations they use
//! and polynomial `exp`/`ln` built from them.
//!
//! With AVX-512 enabled in the build (`target-cpu=native` on a CPU that has it, see
//! `.cargo/config.toml`) a lane vector is one `__m512` register; otherwise it is a `[f32; 16]`
//! array whose element-wise loops the compiler vectorizes for whatever the CPU offers. Both run
//! the same algorithms, so results agree to rounding.

/// Lanes per vector.
pub const LANES: usize = 16;

/// Sixteen f32 lanes.
pub trait Lanes: Copy {
    /// All lanes equal to `x`.
    fn splat(x: f32) -> Self;
    /// Loads 16 values.
    fn load(src: &[f32; LANES]) -> Self;
    /// Stores 16 values.
    fn store(self, dst: &mut [f32; LANES]);
    /// self + a·b, fused.
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// Lane-wise sum.
    fn add(self, o: Self) -> Self;
    /// Lane-wise difference.
    fn sub(self, o: Self) -> Self;
    /// Lane-wise product.
    fn mul(self, o: Self) -> Self;
    /// Lane-wise quotient.
    fn div(self, o: Self) -> Self;
    /// Lane-wise maximum.
    fn max(self, o: Self) -> Self;
    /// Lane-wise minimum.
    fn min(self, o: Self) -> Self;
    /// Lane-wise |x|.
    fn abs(self) -> Self;
    /// Round to the nearest integer (ties to even).
    fn round(self) -> Self;
    /// self · 2ⁿ for integral-valued n in the normal exponent range.
    fn scale_pow2(self, n: Self) -> Self;
    /// Splits positive normal x into (m, e) with x = m·2ᵉ, m ∈ [0.75, 1.5).
    fn frexp(self) -> (Self, Self);
    /// Lanes as an array.
    fn to_array(self) -> [f32; LANES] {
        let mut a = [0.0; LANES];
        self.store(&mut a);
        a
    }
}

/// e^x for x ∈ [−87, 88] (clamped outside), relative error ≈ 2e-7.
///
/// x = n·ln 2 + r with n = round(x/ln 2), |r| ≤ ln 2 / 2 (ln 2 split in two parts for an exact
/// reduction), e^r by its degree-6 Taylor polynomial, then scaled by 2ⁿ.
#[inline(always)]
pub fn exp<V: Lanes>(x: V) -> V {
    let x = x.max(V::splat(-87.0)).min(V::splat(88.0));
    let n = x.mul(V::splat(std::f32::consts::LOG2_E)).round();
    let r = x
        .sub(n.mul(V::splat(0.693_145_75)))
        .sub(n.mul(V::splat(1.428_606_8e-6)));
    let mut p = V::splat(1.0 / 720.0);
    for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = V::splat(c).mul_add(p, r);
    }
    p.scale_pow2(n)
}

/// ln x for positive normal x, absolute error ≈ 1e-7.
///
/// x = m·2ᵉ with m ∈ [0.75, 1.5); ln m = 2·atanh(t) with t = (m − 1)/(m + 1), |t| ≤ 0.2, by its
/// odd series to t¹¹; ln x = ln m + e·ln 2.
#[inline(always)]
pub fn ln<V: Lanes>(x: V) -> V {
    let (m, e) = x.frexp();
    let t = m.sub(V::splat(1.0)).div(m.add(V::splat(1.0)));
    let t2 = t.mul(t);
    let mut p = V::splat(2.0 / 11.0);
    for c in [2.0 / 9.0, 2.0 / 7.0, 2.0 / 5.0, 2.0 / 3.0, 2.0] {
        p = V::splat(c).mul_add(p, t2);
    }
    p.mul(t).mul_add(e, V::splat(std::f32::consts::LN_2))
}

/// ln(1 + t) for t ∈ [0, 1] (the range of e^{−|z|}), relative error ≈ 1.1e-7 (absolute
/// ≈ 8e-8): t·q(t) with q(t) = ln(1 + t)/t by its degree-9 polynomial, the interpolant at the
/// ten Chebyshev nodes of [0, 1] (coefficients rounded to f32), in Horner's steps. No range
/// reduction and no division: one product and nine fused multiply-adds, where [`ln`] of 1 + t
/// takes a division and the exponent split. Exactly 0 at t = 0 and positive above; callers that
/// need ln 2 to cancel exactly take it as `ln_1p_unit(1)`.
#[inline(always)]
pub fn ln_1p_unit<V: Lanes>(t: V) -> V {
    const Q: [f32; 10] = [
        1.0,
        -0.499_998_93,
        0.333_297_1,
        -0.249_516_16,
        0.196_632_74,
        -0.152_696_67,
        0.105_436_236,
        -0.056_373_61,
        0.019_542_527,
        -0.003_176_057,
    ];
    let mut p = V::splat(Q[9]);
    for &c in Q[..9].iter().rev() {
        p = V::splat(c).mul_add(p, t);
    }
    p.mul(t)
}

/// softplus(z) = max(z, 0) + ln(1 + e^{−|z|}), never overflowing.
#[inline(always)]
pub fn softplus<V: Lanes>(z: V) -> V {
    let e = exp(V::splat(0.0).sub(z.abs()));
    z.max(V::splat(0.0)).add(ln_1p_unit(e))
}

/// Inside `impl Lanes`: the lane-wise `fn f(self, o: Self) -> Self` methods, each as one
/// AVX-512 intrinsic (`intrinsics:`) or as the portable vector's `zip` with a scalar function (`zip:`).
macro_rules! binary_ops {
    (intrinsics: $($f:ident $intrinsic:ident),+) => {
        $(
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                F32x16(unsafe { $intrinsic(self.0, o.0) })
            }
        )+
    };
    (zip: $($f:ident $op:expr),+) => {
        $(
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                zip(self, o, $op)
            }
        )+
    };
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
mod avx512 {
    use super::{LANES, Lanes};
    use std::arch::x86_64::*;

    /// One AVX-512 register of 16 f32 lanes.
    #[derive(Clone, Copy)]
    pub struct F32x16(__m512);

    // SAFETY (every `unsafe` block below): this module is compiled only when the build enables
    // AVX-512F for the whole crate (`cfg(target_feature = "avx512f")`), so the intrinsics are
    // available wherever this code runs; loads and stores touch exactly the 16 floats of the
    // `[f32; 16]` they are given.
    impl Lanes for F32x16 {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            F32x16(unsafe { _mm512_set1_ps(x) })
        }
        #[inline(always)]
        fn load(src: &[f32; LANES]) -> Self {
            F32x16(unsafe { _mm512_loadu_ps(src.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, dst: &mut [f32; LANES]) {
            unsafe { _mm512_storeu_ps(dst.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn mul_add(self, a: Self, b: Self) -> Self {
            F32x16(unsafe { _mm512_fmadd_ps(a.0, b.0, self.0) })
        }
        binary_ops!(intrinsics:
            add _mm512_add_ps, sub _mm512_sub_ps, mul _mm512_mul_ps, div _mm512_div_ps,
            max _mm512_max_ps, min _mm512_min_ps);
        #[inline(always)]
        fn abs(self) -> Self {
            F32x16(unsafe { _mm512_abs_ps(self.0) })
        }
        #[inline(always)]
        fn round(self) -> Self {
            F32x16(unsafe {
                _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(self.0)
            })
        }
        #[inline(always)]
        fn scale_pow2(self, n: Self) -> Self {
            F32x16(unsafe { _mm512_scalef_ps(self.0, n.0) })
        }
        #[inline(always)]
        fn frexp(self) -> (Self, Self) {
            // getmant normalizes to [0.75, 1.5) and getexp returns the matching exponent.
            unsafe {
                let m = _mm512_getmant_ps::<_MM_MANT_NORM_P75_1P5, _MM_MANT_SIGN_SRC>(self.0);
                let e = _mm512_getexp_ps(_mm512_div_ps(self.0, m));
                (F32x16(m), F32x16(e))
            }
        }
    }
}

// Compiled where it is the lane vector, and in tests (which compare it with the AVX-512 one).
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "avx512f"))))]
mod portable {
    use super::{LANES, Lanes};

    /// Sixteen f32 lanes as an array; element-wise loops the compiler vectorizes.
    #[derive(Clone, Copy)]
    pub struct Array16(pub [f32; LANES]);

    #[inline(always)]
    fn zip(a: Array16, b: Array16, f: impl Fn(f32, f32) -> f32) -> Array16 {
        let mut o = [0.0; LANES];
        for ((o, &x), &y) in o.iter_mut().zip(&a.0).zip(&b.0) {
            *o = f(x, y);
        }
        Array16(o)
    }

    impl Lanes for Array16 {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            Array16([x; LANES])
        }
        #[inline(always)]
        fn load(src: &[f32; LANES]) -> Self {
            Array16(*src)
        }
        #[inline(always)]
        fn store(self, dst: &mut [f32; LANES]) {
            *dst = self.0;
        }
        #[inline(always)]
        fn mul_add(self, a: Self, b: Self) -> Self {
            let mut o = self.0;
            for ((o, &x), &y) in o.iter_mut().zip(&a.0).zip(&b.0) {
                // A true fused multiply-add only when the CPU has one; otherwise mul_add would
                // call a slow software routine.
                *o = if cfg!(target_feature = "fma") {
                    x.mul_add(y, *o)
                } else {
                    x * y + *o
                };
            }
            Array16(o)
        }
        binary_ops!(zip:
            add |x, y| x + y, sub |x, y| x - y, mul |x, y| x * y, div |x, y| x / y,
            max f32::max, min f32::min);
        #[inline(always)]
        fn abs(self) -> Self {
            zip(self, self, |a, _| a.abs())
        }
        #[inline(always)]
        fn round(self) -> Self {
            zip(self, self, |a, _| a.round_ties_even())
        }
        #[inline(always)]
        fn scale_pow2(self, n: Self) -> Self {
            // 2ⁿ's biased exponent n + 127 read off the mantissa of 2²³ + 127 + n (exact for
            // integral n in the normal range), so no float-to-int conversion is needed: `as i32`
            // saturates, which the compiler does not vectorize.
            zip(self, n, |a, n| {
                let biased = (n + 8_388_735.0).to_bits() & 0x007f_ffff;
                a * f32::from_bits(biased << 23)
            })
        }
        #[inline(always)]
        fn frexp(self) -> (Self, Self) {
            let mut m = [0.0; LANES];
            let mut e = [0.0; LANES];
            for i in 0..LANES {
                let bits = self.0[i].to_bits();
                let mut exp = ((bits >> 23) & 0xff) as i32 - 127;
                let mut mant = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000); // [1, 2)
                if mant >= 1.5 {
                    mant *= 0.5;
                    exp += 1;
                }
                m[i] = mant;
                e[i] = exp as f32;
            }
            (Array16(m), Array16(e))
        }
    }
}

/// The lane vector used by this build.
#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
pub type Vf = avx512::F32x16;
/// The lane vector used by this build.
#[cfg(not(all(target_arch = "x86_64", target_feature = "avx512f")))]
pub type Vf = portable::Array16;

/// The portable lane vector, available in every build (tests compare it with [`Vf`]).
#[cfg(test)]
pub type Portable = portable::Array16;

/// Name of the instruction set the inference kernels were built for (behind their lane
/// vector), for reports.
pub const ISA: &str = if cfg!(all(target_arch = "x86_64", target_feature = "avx512f")) {
    "avx512f"
} else if cfg!(target_feature = "avx2") {
    "portable (auto-vectorized, avx2)"
} else {
    "portable (auto-vectorized)"
};

#[cfg(test)]
mod tests {
    use super::*;

    fn check_math<V: Lanes>() {
        let xs: Vec<f32> = (0..4000).map(|i| -86.0 + i as f32 * 0.0435).collect();
        for chunk in xs.chunks_exact(LANES) {
            let x = V::load(chunk.try_into().unwrap());
            let e = exp(x).to_array();
            for (i, &v) in chunk.iter().enumerate() {
                let want = (v as f64).exp();
                assert!(
                    ((e[i] as f64 - want) / want).abs() < 5e-7,
                    "exp({v}) = {} vs {want}",
                    e[i]
                );
            }
            let pos = V::splat(0.0).add(x.abs()).add(V::splat(1e-3));
            let l = ln(pos).to_array();
            let p = pos.to_array();
            for i in 0..LANES {
                let want = (p[i] as f64).ln();
                assert!(
                    (l[i] as f64 - want).abs() < 2e-6 * want.abs().max(1.0),
                    "ln({}) = {} vs {want}",
                    p[i],
                    l[i]
                );
            }
            let t = V::splat(0.0)
                .add(x.abs())
                .mul(V::splat(1.0 / 86.0))
                .min(V::splat(1.0));
            let lp = ln_1p_unit(t).to_array();
            for (&t, &got) in t.to_array().iter().zip(&lp) {
                let want = (t as f64).ln_1p();
                assert!(
                    (got as f64 - want).abs() <= 1.5e-7 * want,
                    "ln_1p_unit({t}) = {got} vs {want}"
                );
            }
            let s = softplus(x).to_array();
            for (i, &v) in chunk.iter().enumerate() {
                let want = (v as f64).max(0.0) + (-(v as f64).abs()).exp().ln_1p();
                assert!((s[i] as f64 - want).abs() < 1e-6 * want.max(1.0), "softplus({v})");
            }
        }
    }

    #[test]
    fn vector_math_matches_f64_for_the_build_vector() {
        check_math::<Vf>();
    }

    #[test]
    fn vector_math_matches_f64_for_the_portable_vector() {
        check_math::<Portable>();
    }

    #[test]
    fn scale_pow2_is_exact_over_the_normal_exponent_range() {
        // Every integral n in [−126, 127], for mantissas in [0.75, 1.5) (exp's and ln's range).
        fn check<V: Lanes>() {
            let a: [f32; LANES] = std::array::from_fn(|i| 0.75 + i as f32 * 0.046);
            for n in -126..=127 {
                let got = V::load(&a).scale_pow2(V::splat(n as f32)).to_array();
                for (g, &x) in got.iter().zip(&a) {
                    assert_eq!(*g, (x as f64 * 2f64.powi(n)) as f32, "{x} · 2^{n}");
                }
            }
        }
        check::<Vf>();
        check::<Portable>();
    }
}
