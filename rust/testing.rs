//! Deterministic pseudo-random clouds for tests, benches and examples (xorshift64, no
//! extra dependency). Not part of the scoring API.

/// `n` points, coordinates uniform in `[-scale/2, scale/2)`, xyz interleaved.
pub fn cloud(seed: u64, n: usize, scale: f64) -> Vec<f64> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n * 3)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * scale
        })
        .collect()
}

/// [`cloud`] in f32.
pub fn cloud_f32(seed: u64, n: usize, scale: f64) -> Vec<f32> {
    cloud(seed, n, scale)
        .into_iter()
        .map(|v| v as f32)
        .collect()
}
