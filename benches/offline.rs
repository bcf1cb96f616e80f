//! Offline pipeline benchmarks: one frame's T_F_M and one transformed point per basis, C3D
//! decoding, and the whole evaluation of 140 acquisitions × 4 markers × 1000 frames — the
//! paper's, the fixed defaults, and the recommended one whose cross-validated model
//! selection is the difference between the last two.
//!
//! `cargo bench --bench offline`; criterion prints the median and spread of each.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Rotation3, Vector3};
use robcap::core::frames::{plate_pose, Basis, PlateGeometry};
use robcap::pipeline::evaluate::EvaluateOptions;
use robcap::sim::dataset::{write_dataset, SimConfig, Subject};

fn frame_and_point(c: &mut Criterion) {
    let plate = PlateGeometry::from_shape(0.1, 0.1, 90.3f64.to_radians());
    let r = Rotation3::from_euler_angles(0.1, -0.2, 0.7).into_inner();
    let t = Vector3::new(1.0, 2.0, 1.5);
    let [o, a, b] = [plate.o, plate.a, plate.b].map(|p| r * p + t);
    let p_m = Vector3::new(0.2, 2.9, 0.4);
    for basis in Basis::ALL {
        c.bench_function(&format!("frame+point/{}", basis.name()), |bch| {
            bch.iter(|| {
                let pose = plate_pose(
                    basis,
                    black_box(&plate),
                    black_box(&o),
                    black_box(&a),
                    black_box(&b),
                )
                .unwrap();
                black_box(pose.t_f_m.apply(black_box(&p_m)))
            })
        });
    }
}

fn c3d_decode(c: &mut Criterion) {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/data/Vicon.c3d")).unwrap();
    c.bench_function("c3d/parse Vicon.c3d (580 frames × 51 points)", |b| {
        b.iter(|| robcap::io::c3d::parse_c3d(black_box(&bytes)).unwrap())
    });
}

fn evaluate_140(c: &mut Criterion) {
    let ds = tempfile::tempdir().unwrap();
    let cfg = SimConfig {
        acquisitions: 140,
        subject: Subject::Synthetic {
            frames: 1000,
            rate_hz: 100.0,
        },
        ..SimConfig::default()
    };
    write_dataset(ds.path(), &cfg).unwrap();
    let out = tempfile::tempdir().unwrap();
    let mut g = c.benchmark_group("evaluate");
    g.sample_size(10);
    for (name, opts) in [
        ("paper", EvaluateOptions::paper()),
        (
            "fixed (±25 frames, similarity, first acquisition)",
            EvaluateOptions::fixed_default(),
        ),
        (
            "recommended (model selection by cross-validation)",
            EvaluateOptions::default(),
        ),
    ] {
        g.bench_function(
            format!("140 acquisitions × 4 markers × 1000 frames, read → report + outputs, {name}"),
            |b| b.iter(|| robcap::pipeline::run_evaluate(ds.path(), out.path(), &opts).unwrap()),
        );
    }
    g.finish();
}

criterion_group!(benches, frame_and_point, c3d_decode, evaluate_140);
criterion_main!(benches);
