//! Criterion benches of the finger-contact kernels (plain Rust, no Python).
//!
//! Run with `cargo bench --bench contacts`. The cloud case follows the Python comparison
//! (`benches/contacts.py`): 256 clouds × 2048 points, the 5 default fingers of the grasping
//! task, radius 0.04. The mesh case casts the same 5 fingers (61 rays each) at a sphere of
//! 16 384 triangles.

use _core::contacts::{finger_contacts, mesh_contacts, ContactMesh};
use _core::knn::CloudShape;
use _core::testing::cloud_f32;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn cloud(seed: u64, n: usize) -> Vec<f32> {
    cloud_f32(seed, n, 1.0)
}

const S: f64 = std::f64::consts::FRAC_1_SQRT_2;
const FINGERS: [f64; 15] = [
    S, S, 0.0, S, -S, 0.0, -S, S, 0.0, -S, -S, 0.0, -1.0, 0.0, 0.0,
];

/// A UV sphere of radius 0.5 with `n` × `2n` quads (split in triangles).
fn sphere(n: usize) -> (Vec<f64>, Vec<u32>) {
    let mut v = Vec::new();
    for i in 0..=n {
        let th = std::f64::consts::PI * i as f64 / n as f64;
        for j in 0..2 * n {
            let ph = std::f64::consts::PI * j as f64 / n as f64;
            v.extend_from_slice(&[
                0.5 * th.sin() * ph.cos(),
                0.5 * th.sin() * ph.sin(),
                0.5 * th.cos(),
            ]);
        }
    }
    let m = 2 * n as u32;
    let mut f = Vec::new();
    for i in 0..n as u32 {
        for j in 0..m {
            let (a, b) = (i * m + j, i * m + (j + 1) % m);
            let (c, d) = (a + m, b + m);
            f.extend_from_slice(&[a, c, b, b, c, d]);
        }
    }
    (v, f)
}

fn bench(c: &mut Criterion) {
    let samples = cloud(1, 256 * 2048);
    let shape = CloudShape::new(256, 2048);
    let mut g = c.benchmark_group("finger_contacts");
    g.sample_size(20);
    g.bench_function("256x2048_5_fingers_f32", |b| {
        b.iter(|| black_box(finger_contacts(&samples, shape, &FINGERS, 0.04).unwrap()))
    });
    let s64: Vec<f64> = samples.iter().map(|&v| v as f64).collect();
    g.bench_function("256x2048_5_fingers_f64", |b| {
        b.iter(|| black_box(finger_contacts(&s64, shape, &FINGERS, 0.04).unwrap()))
    });
    g.finish();
    let (v, f) = sphere(64);
    let mut g = c.benchmark_group("finger_contacts_mesh");
    g.sample_size(20);
    g.bench_function("sphere_16k_triangles_build_and_5_fingers_61_rays", |b| {
        b.iter(|| {
            let m = ContactMesh::new(&v, &f).unwrap();
            black_box(mesh_contacts(&m, &FINGERS, 0.04, 61).unwrap())
        })
    });
    let m = ContactMesh::new(&v, &f).unwrap();
    g.bench_function("sphere_16k_triangles_5_fingers_61_rays", |b| {
        b.iter(|| black_box(mesh_contacts(&m, &FINGERS, 0.04, 61).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
