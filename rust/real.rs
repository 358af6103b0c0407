//! The float types the kernels run on (`f32`, `f64`).

use std::ops::{Add, Mul, Sub};

/// A float type the kernels are generic over.
pub trait Real:
    Copy
    + Send
    + Sync
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + std::fmt::Debug
    + 'static
{
    const ZERO: Self;
    const INFINITY: Self;
    const NEG_INFINITY: Self;
    /// An integer key that orders like the float for values ≥ 0 (its IEEE bit pattern).
    /// The selection networks run on keys: integer min/max lower to `vpmins*` and are not
    /// rewritten into masked stores the way float selects of loaded values are.
    type Key: Copy + Ord + Send + Sync + std::fmt::Debug + 'static;
    /// The key of +inf.
    const INFINITY_KEY: Self::Key;
    fn key(self) -> Self::Key;
    fn from_key(k: Self::Key) -> Self;
    fn to_f64(self) -> f64;
    fn from_f64(v: f64) -> Self;
    fn is_finite(self) -> bool;
    /// Fused multiply-add `self * a + b` (only called where the CPU has FMA).
    fn mul_add(self, a: Self, b: Self) -> Self;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const INFINITY: Self = f32::INFINITY;
    const NEG_INFINITY: Self = f32::NEG_INFINITY;
    type Key = i32;
    const INFINITY_KEY: i32 = f32::INFINITY.to_bits() as i32;
    #[inline(always)]
    fn key(self) -> i32 {
        self.to_bits() as i32
    }
    #[inline(always)]
    fn from_key(k: i32) -> Self {
        f32::from_bits(k as _)
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f32::mul_add(self, a, b)
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const INFINITY: Self = f64::INFINITY;
    const NEG_INFINITY: Self = f64::NEG_INFINITY;
    type Key = i64;
    const INFINITY_KEY: i64 = f64::INFINITY.to_bits() as i64;
    #[inline(always)]
    fn key(self) -> i64 {
        self.to_bits() as i64
    }
    #[inline(always)]
    fn from_key(k: i64) -> Self {
        f64::from_bits(k as _)
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
}

/// Branch-free minimum (maps to `minps`/`minpd` when vectorised).
#[inline(always)]
pub fn fmin<T: Real>(a: T, b: T) -> T {
    if a < b {
        a
    } else {
        b
    }
}

/// Branch-free maximum.
#[inline(always)]
pub fn fmax<T: Real>(a: T, b: T) -> T {
    if a < b {
        b
    } else {
        a
    }
}
