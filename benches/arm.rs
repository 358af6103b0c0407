//! Criterion benches of the arm kinematics and collision checker (plain Rust, no Python).
//!
//! Run with `cargo bench --bench arm`. The Panda's chain and capsules are written out here
//! (joint origins from pybullet_data's panda.urdf, capsules as `mace.robots` fits them) so
//! the bench needs no URDF parser; the scene is the paper's wall, base at (−0.6, 0, 0).

use _core::arm::{Checker, LinkCapsule, Scene};
use _core::geometry::{Capsule, Obb};
use _core::kinematics::{Chain, JointKind, LinkSpec, Pose, Source};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use std::f64::consts::FRAC_PI_2;
use std::hint::black_box;

#[allow(clippy::approx_constant)] // the URDF's -3.1416
const LOWER: [f64; 7] = [
    -2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671,
];
const UPPER: [f64; 7] = [2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671];

fn panda() -> Chain {
    let rev = |parent: usize, xyz: [f64; 3], roll: f64, d: usize| LinkSpec {
        parent: Some(parent),
        xyz,
        rpy: [roll, 0.0, 0.0],
        axis: [0.0, 0.0, 1.0],
        kind: JointKind::Revolute,
        source: Source::Dof(d),
    };
    let fixed = |parent: usize, xyz: [f64; 3], yaw: f64| LinkSpec {
        parent: Some(parent),
        xyz,
        rpy: [0.0, 0.0, yaw],
        axis: [0.0; 3],
        kind: JointKind::Fixed,
        source: Source::Held(0.0),
    };
    let finger = |axis_y: f64| LinkSpec {
        parent: Some(9),
        xyz: [0.0, 0.0, 0.0584],
        rpy: [0.0; 3],
        axis: [0.0, axis_y, 0.0],
        kind: JointKind::Prismatic,
        source: Source::Held(0.04),
    };
    let mut root = fixed(0, [-0.6, 0.0, 0.0], 0.0);
    root.parent = None;
    let specs = [
        root,
        rev(0, [0.0, 0.0, 0.333], 0.0, 0),
        rev(1, [0.0; 3], -FRAC_PI_2, 1),
        rev(2, [0.0, -0.316, 0.0], FRAC_PI_2, 2),
        rev(3, [0.0825, 0.0, 0.0], FRAC_PI_2, 3),
        rev(4, [-0.0825, 0.384, 0.0], -FRAC_PI_2, 4),
        rev(5, [0.0; 3], FRAC_PI_2, 5),
        rev(6, [0.088, 0.0, 0.0], FRAC_PI_2, 6),
        fixed(7, [0.0, 0.0, 0.107], 0.0),
        fixed(8, [0.0; 3], -std::f64::consts::FRAC_PI_4),
        finger(1.0),
        finger(-1.0),
        fixed(9, [0.0, 0.0, 0.105], 0.0),
    ];
    Chain::new(&specs, &LOWER, &UPPER).unwrap()
}

#[rustfmt::skip]
const CAPSULES: [(usize, [f64; 3], [f64; 3], f64); 11] = [
    (0, [-0.05668, -0.00009, 0.01414], [-0.00002, -0.00000, 0.05153], 0.10539),
    (1, [0.00006, -0.05337, 0.00096], [0.00005, -0.00016, -0.13967], 0.07727),
    (2, [-0.00014, -0.14174, 0.00003], [-0.00013, 0.00153, 0.05350], 0.07720),
    (3, [0.00190, 0.00129, -0.08260], [0.08293, 0.04257, 0.00042], 0.07031),
    (4, [-0.08155, 0.08337, 0.00050], [0.00004, -0.00005, 0.04246], 0.07047),
    (5, [0.00001, 0.06399, 0.00145], [0.00019, 0.01005, -0.24092], 0.06879),
    (6, [0.08675, 0.00805, -0.00013], [0.02138, 0.01054, 0.00555], 0.07584),
    (7, [-0.00510, -0.00515, 0.07317], [0.03282, 0.03296, 0.08107], 0.05038),
    (9, [-0.00010, -0.07586, 0.02118], [-0.00016, 0.06003, 0.03144], 0.05035),
    (10, [-0.00000, 0.01445, 0.00396], [0.00005, 0.00986, 0.04218], 0.01737),
    (11, [-0.00004, -0.00992, 0.04226], [0.00000, -0.01445, 0.00390], 0.01735),
];

fn checker(self_collision: bool) -> Checker {
    let capsules = CAPSULES
        .iter()
        .map(|&(link, a, b, radius)| LinkCapsule {
            link,
            capsule: Capsule {
                a: Vector3::from(a),
                b: Vector3::from(b),
                radius,
            },
        })
        .collect();
    // non-adjacent pairs, link7 / hand / fingers being one rigid body
    let body = |l: usize| if l >= 7 { 7 } else { l };
    let mut pairs = Vec::new();
    for &(i, ..) in &CAPSULES {
        for &(j, ..) in &CAPSULES {
            if i < j && body(j) > body(i) + 1 {
                pairs.push((i, j));
            }
        }
    }
    let mut floor = vec![true; 13];
    floor[0] = false;
    let q = [0.0, 0.0, 0.0, 1.0];
    let scene = Scene {
        boxes: vec![
            Obb::new([-0.1, 0.0, 0.5], [0.1, 0.4, 0.005], q),
            Obb::new([-0.25, 0.0, 0.8], [0.055, 0.4, 0.3], q),
        ],
        floor_z: Some(0.0),
        self_collision,
        margin: 0.0,
    };
    Checker::new(panda(), capsules, &floor, &pairs, 12, scene).unwrap()
}

fn configs(n: usize) -> Vec<f64> {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..n * 7)
        .map(|i| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let u = (s >> 11) as f64 / (1u64 << 53) as f64;
            LOWER[i % 7] + u * (UPPER[i % 7] - LOWER[i % 7])
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let chain = panda();
    let q = configs(100_000);
    let mut poses = vec![Pose::IDENTITY; chain.len()];
    let mut g = c.benchmark_group("arm");
    g.sample_size(20);
    g.bench_function("fk_one_config_13_links", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % 100_000;
            chain.fk_into(black_box(&q[i * 7..i * 7 + 7]), &mut poses);
            black_box(poses[12].pos)
        })
    });
    for self_collision in [true, false] {
        let chk = checker(self_collision);
        let name = format!("check_100k_wall_self_{self_collision}");
        g.bench_function(&name, |b| {
            b.iter(|| black_box(chk.check_batch(&q).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
