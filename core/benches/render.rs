//! Rasterising the posed body (a walk frame at 720×576): the visibility buffer the local fit
//! reads every iteration and the bare coverage the particle search scores.

use bodyreshape_core::model::{BodyModel, DEFAULT_MODEL_FILE};
use bodyreshape_core::render;
use bodyreshape_core::synth::{Scene, SynthOptions};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let model = BodyModel::load(&root.join(DEFAULT_MODEL_FILE)).expect("committed model");
    let opts = SynthOptions {
        width: 720,
        height: 576,
        ..SynthOptions::default()
    };
    let scene = Scene::new(&model, &opts).expect("scene");
    let cam = &scene.cameras[0];
    let track = scene.track();
    let frame = &track.frames[10];
    let posed = model.pose(&frame.pose, &track.shape);
    let uvz = render::project(cam, &posed.vertices);
    let [w, h] = cam.image_size().map(|v| v as usize);
    c.bench_function("rasterize 720x576 walk frame", |b| {
        b.iter(|| {
            black_box(render::rasterize_view(
                cam,
                black_box(&uvz),
                &model.triangles,
            ))
        })
    });
    c.bench_function("coverage 720x576 walk frame", |b| {
        b.iter(|| {
            black_box(render::coverage(
                black_box(&uvz),
                &model.triangles,
                w,
                h,
                render::min_depth(cam),
                render::Faces::Front,
            ))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
