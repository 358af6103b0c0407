//! Run-time SIMD level selection, shared by the vectorised kernels ([`crate::knn`],
//! [`crate::contacts`], [`crate::hull`]).
//!
//! The kernels are compiled once per level (AVX-512, AVX2+FMA, baseline) and dispatch on the
//! widest level this CPU supports, detected once per process. The `MACE_SIMD` environment
//! variable can narrow it (`avx2`, or `none`/`baseline`), never widen it.

use std::sync::OnceLock;

/// SIMD level the kernels are compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Simd {
    Avx512,
    Avx2,
    Baseline,
}

/// The widest level this CPU supports (or the `MACE_SIMD` override), detected once.
pub fn simd_level() -> Simd {
    static LEVEL: OnceLock<Simd> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let detected = detect_simd();
        match std::env::var("MACE_SIMD").ok().as_deref() {
            Some("none") | Some("baseline") => Simd::Baseline,
            Some("avx2") if detected != Simd::Baseline => Simd::Avx2,
            _ => detected,
        }
    })
}

/// The widest level this CPU supports, ignoring `MACE_SIMD` (the tests run every level the
/// CPU has, whatever the override).
pub(crate) fn detect_simd() -> Simd {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512dq")
            && is_x86_feature_detected!("avx2")
            && is_x86_feature_detected!("fma")
        {
            return Simd::Avx512;
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            return Simd::Avx2;
        }
    }
    Simd::Baseline
}
