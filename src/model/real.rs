//! The float abstraction: the model is written once over [`Real`] and built as f64 (the
//! reference engine) and f32 (the precision of the GPU engine, to separate rounding from
//! shader bugs). The 2-D types are glam's, so the arm reads like WGSL's `vec2`/`mat2x2`.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Mul, Neg, Sub};

use num_traits::Float;

/// A float type the model can be built in, with its glam 2-vector and 2×2 matrix.
pub trait Real: Float + Default + Debug + Send + Sync + AddAssign + 'static {
    type V2: Copy
        + Debug
        + Send
        + Sync
        + Add<Output = Self::V2>
        + Sub<Output = Self::V2>
        + Neg<Output = Self::V2>
        + Mul<Self, Output = Self::V2>;
    type M2: Copy + Mul<Self::V2, Output = Self::V2>;

    fn c(x: f64) -> Self;
    fn f64(self) -> f64;
    fn v2(x: Self, y: Self) -> Self::V2;
    fn x(v: Self::V2) -> Self;
    fn y(v: Self::V2) -> Self;
    /// Column-major like glam and WGSL: `m2(c0, c1)`.
    fn m2(c0: Self::V2, c1: Self::V2) -> Self::M2;
    fn inverse(m: Self::M2) -> Self::M2;

    /// `tanh` as the step loop evaluates it (f64: `fastmath::tanh`; f32: the library's).
    fn tanh_m(self) -> Self;
    /// `(sin, cos)` as the model evaluates them (f64: `fastmath::sin_cos`; f32: the
    /// library's).
    fn sin_cos_m(self) -> (Self, Self);
    /// [`Real::sin_cos_m`] of each of `N` lanes (f64: branch-free across the lanes, so the
    /// loop vectorizes, with a lane beyond `fastmath::SIN_COS_MAX` mended after).
    #[inline(always)]
    fn sin_cos_lanes<const N: usize>(x: &[Self; N]) -> ([Self; N], [Self; N]) {
        let (mut s, mut c) = ([Self::zero(); N], [Self::zero(); N]);
        for l in 0..N {
            (s[l], c[l]) = x[l].sin_cos_m();
        }
        (s, c)
    }
    /// `(sin(a + d), cos(a + d))` from `(sin a, cos a)` for `|d| ≤ fastmath::SHIFT_MAX`.
    fn sin_cos_shift(s: Self, c: Self, d: Self) -> (Self, Self) {
        let one = Self::one();
        let d2 = d * d;
        let sd =
            d * (one - d2 / Self::c(6.0) * (one - d2 / Self::c(20.0) * (one - d2 / Self::c(42.0))));
        let cdm1 = -d2 / Self::c(2.0)
            * (one - d2 / Self::c(12.0) * (one - d2 / Self::c(30.0) * (one - d2 / Self::c(56.0))));
        (s + (s * cdm1 + c * sd), c + (c * cdm1 - s * sd))
    }

    fn splat(a: Self) -> Self::V2 {
        Self::v2(a, a)
    }
    fn from2(a: [f64; 2]) -> Self::V2 {
        Self::v2(Self::c(a[0]), Self::c(a[1]))
    }
    fn to2(v: Self::V2) -> [f64; 2] {
        [Self::x(v).f64(), Self::y(v).f64()]
    }
    /// Component-wise product (WGSL's `a * b` on vectors).
    fn cmul(a: Self::V2, b: Self::V2) -> Self::V2 {
        Self::v2(Self::x(a) * Self::x(b), Self::y(a) * Self::y(b))
    }
    fn dot(a: Self::V2, b: Self::V2) -> Self {
        Self::x(a) * Self::x(b) + Self::y(a) * Self::y(b)
    }
}

impl Real for f64 {
    type V2 = glam::DVec2;
    type M2 = glam::DMat2;
    #[inline(always)]
    fn c(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn tanh_m(self) -> Self {
        super::fastmath::tanh(self)
    }
    #[inline(always)]
    fn sin_cos_m(self) -> (Self, Self) {
        super::fastmath::sin_cos(self)
    }
    #[inline(always)]
    fn sin_cos_lanes<const N: usize>(x: &[Self; N]) -> ([Self; N], [Self; N]) {
        use super::fastmath::{SIN_COS_MAX, sin_cos, sin_cos_in_range};
        let (mut s, mut c) = ([0.0; N], [0.0; N]);
        let mut outside = false;
        for l in 0..N {
            (s[l], c[l]) = sin_cos_in_range(x[l]);
            outside |= !(x[l].abs() <= SIN_COS_MAX);
        }
        if outside {
            for l in 0..N {
                (s[l], c[l]) = sin_cos(x[l]);
            }
        }
        (s, c)
    }
    #[inline(always)]
    fn sin_cos_shift(s: Self, c: Self, d: Self) -> (Self, Self) {
        super::fastmath::sin_cos_shift(s, c, d)
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn v2(x: Self, y: Self) -> Self::V2 {
        glam::DVec2::new(x, y)
    }
    #[inline(always)]
    fn x(v: Self::V2) -> Self {
        v.x
    }
    #[inline(always)]
    fn y(v: Self::V2) -> Self {
        v.y
    }
    #[inline(always)]
    fn m2(c0: Self::V2, c1: Self::V2) -> Self::M2 {
        glam::DMat2::from_cols(c0, c1)
    }
    #[inline(always)]
    fn inverse(m: Self::M2) -> Self::M2 {
        m.inverse()
    }
}

impl Real for f32 {
    type V2 = glam::Vec2;
    type M2 = glam::Mat2;
    #[inline(always)]
    fn c(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn tanh_m(self) -> Self {
        self.tanh()
    }
    #[inline(always)]
    fn sin_cos_m(self) -> (Self, Self) {
        self.sin_cos()
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn v2(x: Self, y: Self) -> Self::V2 {
        glam::Vec2::new(x, y)
    }
    #[inline(always)]
    fn x(v: Self::V2) -> Self {
        v.x
    }
    #[inline(always)]
    fn y(v: Self::V2) -> Self {
        v.y
    }
    #[inline(always)]
    fn m2(c0: Self::V2, c1: Self::V2) -> Self::M2 {
        glam::Mat2::from_cols(c0, c1)
    }
    #[inline(always)]
    fn inverse(m: Self::M2) -> Self::M2 {
        m.inverse()
    }
}
