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
    /// e^x.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// ln(1 + x), accurate near 0.
    fn ln_1p(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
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
    ($t:ty) => {
        impl Float for $t {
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
            forward!($t: exp, ln, ln_1p, sqrt, tanh, abs; max, min);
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

impl_float!(f32);
impl_float!(f64);

/// Numerically stable softplus, ln(1 + eˣ) = max(x, 0) + ln(1 + e^{−|x|}).
#[inline]
pub fn softplus<T: Float>(x: T) -> T {
    x.max(T::ZERO) + (-x.abs()).exp().ln_1p()
}

/// Logistic sigmoid 1 / (1 + e^{−x}), evaluated without overflow for large |x|.
#[inline]
pub fn sigmoid<T: Float>(x: T) -> T {
    if x >= T::ZERO {
        T::ONE / (T::ONE + (-x).exp())
    } else {
        let e = x.exp();
        e / (T::ONE + e)
    }
}
