//! Pose + shape evaluation of every vertex (target ≤ 1 ms on one core for 13k vertices).

use bodyreshape_core::model::{BodyModel, Pose, RestShape, DEFAULT_MODEL_FILE};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn model() -> BodyModel {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    BodyModel::load(&root.join(DEFAULT_MODEL_FILE)).expect("committed model")
}

fn bench(c: &mut Criterion) {
    let m = model();
    let shape: Vec<f64> = (0..20).map(|k| 0.3 * ((k as f64) * 1.3).sin()).collect();
    let mut pose = Pose::default();
    for (i, v) in pose.0.iter_mut().enumerate().skip(6) {
        *v = 0.2 * ((i as f64) * 0.7).cos();
    }
    let mut flat = Vec::new();
    let mut out = Vec::new();
    c.bench_function("shape+pose 13380 vertices", |b| {
        b.iter(|| {
            m.rest_shape_into(black_box(&shape), &mut flat);
            let rest = RestShape::from_flat(&flat, m.vertex_count);
            m.pose_rest(black_box(&pose), &rest, &mut out);
            black_box(&out);
        })
    });
    let rest = m.rest_shape(&shape);
    c.bench_function("pose only (LBS) 13380 vertices", |b| {
        b.iter(|| {
            m.pose_rest(black_box(&pose), &rest, &mut out);
            black_box(&out);
        })
    });
    c.bench_function("shape only 13380 vertices", |b| {
        b.iter(|| {
            m.rest_shape_into(black_box(&shape), &mut flat);
            black_box(&flat);
        })
    });
    c.bench_function("measure 7 attributes", |b| {
        b.iter(|| black_box(m.measure(&rest.vertices)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
