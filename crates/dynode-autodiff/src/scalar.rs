//! The element types a [`Tape`](crate::Tape) computes in: `f32` (training) and `f64` (gradient
//! checks, users who need precision). Matrix products go to faer through this trait, so faer
//! never appears in the public API.

use std::fmt::{Debug, Display};
use std::iter::Sum;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use serde::Serialize;
use serde::de::DeserializeOwned;

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A floating-point element type: implemented for `f32` and `f64` only.
pub trait Scalar:
    sealed::Sealed
    + Copy
    + Default
    + PartialOrd
    + Debug
    + Display
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + Sum
    + Serialize
    + DeserializeOwned
    + crate::arrays::Element
{
    /// `"f32"` or `"f64"`: recorded in checkpoints so a mismatch is a clear error.
    const NAME: &'static str;
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// Converts (rounding) from `f64`.
    fn from_f64(x: f64) -> Self;
    /// Converts (exactly) to `f64`.
    fn to_f64(self) -> f64;
    /// `e^x`. For `f32` a branch-free polynomial (within 2 ulp of `f32::exp` on normal
    /// results) that the compiler vectorises; NaN and infinities behave as in `f32::exp`.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
    /// `ln(1 + x)`, accurate near 0.
    fn ln_1p(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// True when neither NaN nor infinite.
    fn is_finite(self) -> bool;
    /// The larger of two values (NaN-propagating is not guaranteed; used on finite data).
    fn max(self, other: Self) -> Self;
    /// The smaller of two values.
    fn min(self, other: Self) -> Self;

    /// `dst = alpha op(a) op(b)` (or `dst += ...` when `accumulate`), all row-major; each
    /// [`Operand`] is the values, the shape as stored and whether `op` transposes it. Shapes
    /// are checked by the caller. Products from the size the machine's
    /// [`ParallelPlan`](crate::ParallelPlan) for `threads` names run on `threads` threads.
    #[doc(hidden)]
    fn gemm(
        dst: &mut [Self],
        accumulate: bool,
        a: Operand<'_, Self>,
        b: Operand<'_, Self>,
        alpha: Self,
        threads: usize,
    );
}

/// An operand of a product: its values (row-major), its shape as stored, and whether the
/// product uses its transpose.
pub(crate) type Operand<'a, T> = (&'a [T], (usize, usize), bool);

macro_rules! impl_gemm {
    () => {
        fn gemm(
            dst: &mut [Self],
            accumulate: bool,
            (a, a_shape, transpose_a): Operand<'_, Self>,
            (b, b_shape, transpose_b): Operand<'_, Self>,
            alpha: Self,
            threads: usize,
        ) {
            let a = MatRef::from_row_major_slice(a, a_shape.0, a_shape.1);
            let b = MatRef::from_row_major_slice(b, b_shape.0, b_shape.1);
            let a = if transpose_a { a.transpose() } else { a };
            let b = if transpose_b { b.transpose() } else { b };
            let dst = MatMut::from_row_major_slice_mut(dst, a.nrows(), b.ncols());
            let accum = if accumulate {
                Accum::Add
            } else {
                Accum::Replace
            };
            let macs = a.nrows() * a.ncols() * b.ncols();
            let par = if threads > 1 && macs >= crate::parallel::split_from(threads) {
                Par::rayon(threads)
            } else {
                Par::Seq
            };
            matmul(dst, accum, a, b, alpha, par);
        }
    };
}

impl Scalar for f32 {
    const NAME: &'static str = "f32";
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn exp(self) -> Self {
        exp_f32(self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        f32::ln(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f32::tanh(self)
    }
    #[inline(always)]
    fn ln_1p(self) -> Self {
        f32::ln_1p(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        if self >= other { self } else { other }
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if self <= other { self } else { other }
    }
    impl_gemm!();
}

impl Scalar for f64 {
    const NAME: &'static str = "f64";
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    #[inline(always)]
    fn ln_1p(self) -> Self {
        f64::ln_1p(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        if self >= other { self } else { other }
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if self <= other { self } else { other }
    }
    impl_gemm!();
}

/// Branch-free `e^x` for `f32` (Cephes polynomial on `[-ln2/2, ln2/2]` and an exponent
/// bit-shift), written so that loops over slices vectorise. Results below the normal range
/// flush to 0; NaN propagates; overflow gives +inf.
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Round to nearest integer without calling `round` (a libm call on baseline x86_64).
    const SHIFTER: f32 = 12_582_912.0; // 1.5 * 2^23
    const MAX: f32 = 88.722_83; // ln(f32::MAX)
    const MIN: f32 = -87.336_55; // ln(smallest normal f32)
    let xc = x.clamp(MIN, MAX);
    let shifted = xc * LOG2E + SHIFTER;
    let n = shifted - SHIFTER;
    // The integer n sits in the low mantissa bits of `shifted`: read it there instead of
    // converting float to int (a saturating `as` that does not vectorise).
    let n_int = shifted.to_bits() as i32 - SHIFTER.to_bits() as i32;
    let r = xc - n * LN2_HI - n * LN2_LO;
    let r2 = r * r;
    let p = 1.987_569_1e-4_f32;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 5e-1;
    let y = p * r2 + r + 1.0;
    // 2^n in two factors: n spans [-126, 128] and each half stays a normal float.
    let n = n_int;
    let half = n >> 1;
    let s1 = f32::from_bits(((half + 127) as u32) << 23);
    let s2 = f32::from_bits(((n - half + 127) as u32) << 23);
    let y = y * s1 * s2;
    // Edge cases as selects, so the loop stays branch-free.
    let y = if x > MAX { f32::INFINITY } else { y };
    let y = if x < MIN { 0.0 } else { y };
    if x.is_nan() { x } else { y }
}

#[cfg(test)]
mod tests {
    use super::exp_f32;

    #[test]
    fn fast_exp_matches_std_within_two_ulp() {
        let mut worst = 0.0f64;
        let mut x = -87.3f32;
        while x < 88.72 {
            let fast = exp_f32(x) as f64;
            let exact = (x as f64).exp();
            let rel = ((fast - exact) / exact).abs();
            worst = worst.max(rel);
            x += 0.0137;
        }
        // 2 ulp of f32 is 2 * 2^-23 ≈ 2.4e-7 relative.
        assert!(worst < 2.4e-7, "worst relative error {worst:e}");
    }

    #[test]
    fn fast_exp_edge_cases() {
        assert_eq!(exp_f32(0.0), 1.0);
        assert!(exp_f32(f32::NAN).is_nan());
        assert_eq!(exp_f32(f32::INFINITY), f32::INFINITY);
        assert_eq!(exp_f32(100.0), f32::INFINITY);
        assert_eq!(exp_f32(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp_f32(-200.0), 0.0);
    }
}
