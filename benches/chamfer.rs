//! Criterion benches of the scoring kernels (plain Rust, no Python).
//!
//! Run with `cargo bench --bench chamfer`. Cases follow the Python comparison
//! (`benches/compare.py`): 256 clouds × 2048 points against a 1024-point target, k = 5, both
//! directions; one-sided against 700 points; and the VAE loss's knn (64 × 2048 vs 2048).

use _core::chamfer::{chamfer_k, ChamferOptions};
use _core::knn::{knn, CloudShape};
use _core::testing::cloud_f32;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let samples = cloud_f32(1, 256 * 2048, 1.0);
    let target = cloud_f32(2, 1024, 1.0);
    let partial = cloud_f32(3, 700, 1.0);
    let shape = CloudShape::new(256, 2048);
    let mut g = c.benchmark_group("chamfer_k");
    g.sample_size(10);
    g.bench_function("256x2048_vs_1024_k5_two_sided", |b| {
        b.iter(|| {
            let o = ChamferOptions::new(5, false);
            black_box(chamfer_k(&samples, shape, &target, 1024, false, None, o).unwrap())
        })
    });
    g.bench_function("256x2048_vs_700_k5_one_sided", |b| {
        b.iter(|| {
            let o = ChamferOptions::new(5, true);
            black_box(chamfer_k(&samples, shape, &partial, 700, false, None, o).unwrap())
        })
    });
    g.finish();
    let recon = cloud_f32(4, 64 * 2048, 1.0);
    let input = cloud_f32(5, 64 * 2048, 1.0);
    let mut g = c.benchmark_group("knn");
    g.sample_size(10);
    g.bench_function("64x2048_vs_64x2048_k1", |b| {
        b.iter(|| black_box(knn(&recon, CloudShape::new(64, 2048), &input, 2048, true, 1).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
