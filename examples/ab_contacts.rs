//! A/B timing of the finger-contact kernel: fingers fused per pass over each cloud against
//! one pass per finger, run alternately in one process so that a busy machine slows both
//! alike. `cargo run --release --example ab_contacts`

use _core::contacts::finger_contacts_with;
use _core::knn::CloudShape;
use _core::testing::cloud_f32;
use std::time::Instant;

const S: f64 = std::f64::consts::FRAC_1_SQRT_2;
const FINGERS: [f64; 15] = [
    S, S, 0.0, S, -S, 0.0, -S, S, 0.0, -S, -S, 0.0, -1.0, 0.0, 0.0,
];

/// User + system CPU seconds of this process so far (all threads; 10 ms ticks), a
/// steadier measure than wall time on a shared machine.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = after
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0.0))
        .collect();
    if f.len() > 13 {
        (f[11] + f[12]) / 100.0
    } else {
        f64::NAN
    }
}

fn main() {
    let (b, n) = (256, 2048);
    let s = cloud_f32(1, b * n, 1.0);
    let shape = CloudShape::new(b, n);
    let mut best = [f64::INFINITY; 2];
    let mut idx = [Vec::new(), Vec::new()];
    for _ in 0..20 {
        for (i, fused) in [true, false].into_iter().enumerate() {
            let t0 = Instant::now();
            let r = finger_contacts_with(&s, shape, &FINGERS, 0.04, fused).unwrap();
            best[i] = best[i].min(t0.elapsed().as_secs_f64());
            idx[i] = r.index;
        }
    }
    assert_eq!(idx[0], idx[1], "fused and per-finger passes disagree");
    println!("fused      {:.3} ms", best[0] * 1e3);
    println!("per finger {:.3} ms", best[1] * 1e3);
    println!("ratio      {:.2}", best[1] / best[0]);
    // Where the time goes: one finger (transposition + one pass) vs all five, fused.
    let mut one = f64::INFINITY;
    for _ in 0..20 {
        let t0 = Instant::now();
        std::hint::black_box(finger_contacts_with(&s, shape, &FINGERS[..3], 0.04, true).unwrap());
        one = one.min(t0.elapsed().as_secs_f64());
    }
    println!(
        "one finger {:.3} ms (fixed costs: checks, transposition, threads)",
        one * 1e3
    );
    for (name, fingers, fused) in [
        ("fused", &FINGERS[..], true),
        ("per finger", &FINGERS[..], false),
        ("one finger", &FINGERS[..3], true),
    ] {
        let c0 = cpu_seconds();
        for _ in 0..200 {
            std::hint::black_box(finger_contacts_with(&s, shape, fingers, 0.04, fused).unwrap());
        }
        let per_call = (cpu_seconds() - c0) / 200.0 * 1e3;
        println!("{name:<10} {per_call:.3} ms of CPU per call (all threads)");
    }
}
