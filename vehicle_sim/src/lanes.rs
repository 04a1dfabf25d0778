//! Four f64 lanes, one per wheel: the tyre model is evaluated for all four wheels at once, in
//! one AVX register when the build has AVX2 (element-wise arrays otherwise). The fast
//! transcendental functions of [`crate::fastmath`] are written once, generically, for both
//! `f64` and `F4`.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// `impl $tr for F4` as `$f`: one AVX intrinsic of the two registers, or the scalar operator
/// lane by lane.
macro_rules! lane_op {
    ($tr:ident, $f:ident, intrinsic $intr:ident) => {
        impl $tr for F4 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: F4) -> F4 {
                F4(unsafe { $intr(self.0, o.0) })
            }
        }
    };
    ($tr:ident, $f:ident, operator $op:tt) => {
        impl $tr for F4 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: F4) -> F4 {
                F4([self.0[0] $op o.0[0], self.0[1] $op o.0[1], self.0[2] $op o.0[2], self.0[3] $op o.0[3]])
            }
        }
    };
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod imp {
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// Four lanes in one AVX register.
    #[derive(Clone, Copy, Debug)]
    pub struct F4(pub __m256d);

    // SAFETY (every `unsafe` block in this module): compiled only when the build enables AVX2
    // for the whole crate (`cfg(target_feature = "avx2")`, see `.cargo/config.toml`), so these
    // intrinsics are available wherever the code runs; they touch no memory but their operands.
    lane_op!(Add, add, intrinsic _mm256_add_pd);
    lane_op!(Sub, sub, intrinsic _mm256_sub_pd);
    lane_op!(Mul, mul, intrinsic _mm256_mul_pd);
    lane_op!(Div, div, intrinsic _mm256_div_pd);

    impl Neg for F4 {
        type Output = F4;
        #[inline(always)]
        fn neg(self) -> F4 {
            F4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }

    impl F4 {
        /// Lanes from an array.
        #[inline(always)]
        pub fn new(a: [f64; 4]) -> F4 {
            F4(unsafe { _mm256_setr_pd(a[0], a[1], a[2], a[3]) })
        }
        /// All lanes `v`.
        #[inline(always)]
        pub fn splat(v: f64) -> F4 {
            F4(unsafe { _mm256_set1_pd(v) })
        }
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f64; 4] {
            let mut a = [0.0; 4];
            unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        pub(super) fn abs_(self) -> F4 {
            F4(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        #[inline(always)]
        pub(super) fn sqrt_(self) -> F4 {
            F4(unsafe { _mm256_sqrt_pd(self.0) })
        }
        #[inline(always)]
        pub(super) fn max_(self, o: F4) -> F4 {
            F4(unsafe { _mm256_max_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub(super) fn copysign_(self, s: F4) -> F4 {
            unsafe {
                let sign = _mm256_set1_pd(-0.0);
                F4(_mm256_or_pd(
                    _mm256_andnot_pd(sign, self.0),
                    _mm256_and_pd(sign, s.0),
                ))
            }
        }
        #[inline(always)]
        pub(super) fn select_gt_(self, t: f64, a: F4, b: F4) -> F4 {
            unsafe {
                let m = _mm256_cmp_pd::<_CMP_GT_OQ>(self.0, _mm256_set1_pd(t));
                F4(_mm256_blendv_pd(b.0, a.0, m))
            }
        }
    }
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
mod imp {
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// Four lanes as an array (element-wise loops).
    #[derive(Clone, Copy, Debug)]
    pub struct F4(pub [f64; 4]);

    lane_op!(Add, add, operator+);
    lane_op!(Sub, sub, operator -);
    lane_op!(Mul, mul, operator *);
    lane_op!(Div, div, operator /);

    impl Neg for F4 {
        type Output = F4;
        #[inline(always)]
        fn neg(self) -> F4 {
            F4(self.0.map(|v| -v))
        }
    }

    impl F4 {
        /// Lanes from an array.
        #[inline(always)]
        pub fn new(a: [f64; 4]) -> F4 {
            F4(a)
        }
        /// All lanes `v`.
        #[inline(always)]
        pub fn splat(v: f64) -> F4 {
            F4([v; 4])
        }
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f64; 4] {
            self.0
        }
        #[inline(always)]
        pub(super) fn abs_(self) -> F4 {
            F4(self.0.map(f64::abs))
        }
        #[inline(always)]
        pub(super) fn sqrt_(self) -> F4 {
            F4(self.0.map(f64::sqrt))
        }
        #[inline(always)]
        pub(super) fn max_(self, o: F4) -> F4 {
            F4([0, 1, 2, 3].map(|i| self.0[i].max(o.0[i])))
        }
        #[inline(always)]
        pub(super) fn copysign_(self, s: F4) -> F4 {
            F4([0, 1, 2, 3].map(|i| self.0[i].copysign(s.0[i])))
        }
        #[inline(always)]
        pub(super) fn select_gt_(self, t: f64, a: F4, b: F4) -> F4 {
            F4([0, 1, 2, 3].map(|i| if self.0[i] > t { a.0[i] } else { b.0[i] }))
        }
    }
}

pub use imp::F4;

/// The arithmetic the fast functions need, for scalars and lanes.
pub trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    /// A constant.
    fn c(v: f64) -> Self;
    /// |x|.
    fn abs(self) -> Self;
    /// √x.
    fn sqrt(self) -> Self;
    /// Lane-wise max.
    fn max(self, o: Self) -> Self;
    /// Magnitude of self with the sign of `s`.
    fn copysign(self, s: Self) -> Self;
    /// `if self > t { a } else { b }` per lane.
    fn select_gt(self, t: f64, a: Self, b: Self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn c(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f64::max(self, o)
    }
    #[inline(always)]
    fn copysign(self, s: Self) -> Self {
        f64::copysign(self, s)
    }
    #[inline(always)]
    fn select_gt(self, t: f64, a: Self, b: Self) -> Self {
        if self > t { a } else { b }
    }
}

impl Real for F4 {
    #[inline(always)]
    fn c(v: f64) -> Self {
        F4::splat(v)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.abs_()
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.sqrt_()
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.max_(o)
    }
    #[inline(always)]
    fn copysign(self, s: Self) -> Self {
        self.copysign_(s)
    }
    #[inline(always)]
    fn select_gt(self, t: f64, a: Self, b: Self) -> Self {
        self.select_gt_(t, a, b)
    }
}
