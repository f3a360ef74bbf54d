//! Per-kernel warp benchmarks at 1080p: MLS map evaluation (grid nodes,
//! exact rows), grid interpolation, resampling, the full CPU warp, and the GPU warp when an
//! adapter exists. End-to-end numbers with the peer crate and the copy
//! bound come from `bodyreshape bench warp --json`.

use bodyreshape_core::warp::grid::{NodeGrid, RowCache};
use bodyreshape_core::warp::image::{ImageView, ImageViewMut};
use bodyreshape_core::warp::resample::render_row;
use bodyreshape_core::warp::synth::{body_scene, texture};
use bodyreshape_core::warp::{prepare, warp_cpu, Filter, Quality, Rect, WarpParams};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn frame_f32(frame: Rect) -> Vec<f32> {
    let mut v = Vec::with_capacity(frame.width() * frame.height() * 4);
    for y in frame.y0..frame.y1 {
        for x in frame.x0..frame.x1 {
            v.extend((0..4).map(|c| texture(x, y, c)));
        }
    }
    v
}

fn benches(c: &mut Criterion) {
    let scene = body_scene(1920, 1080, 150, 0.1, 1);
    let frame = scene.frame;
    let cons = &scene.constraints;
    let p = WarpParams::default();
    let field = prepare(&p, cons).unwrap();
    let mut g = c.benchmark_group("warp_1080p");
    g.sample_size(10);

    g.bench_function("map_grid_nodes_k8", |b| {
        b.iter(|| black_box(NodeGrid::build(&field, frame, p.grid_k())))
    });
    g.bench_function("map_exact_row", |b| {
        let xs: Vec<f32> = (0..1920).map(|x| x as f32 + 0.5).collect();
        let mut out = vec![[0f32; 2]; xs.len()];
        b.iter(|| field.displacement_row(&xs, 540.5, &mut out))
    });

    let src = frame_f32(frame);
    let sv = ImageView::packed(&src, frame, 4).unwrap();
    let mut dst = vec![0f32; src.len()];
    g.bench_function("resample_bilinear_rgba_f32", |b| {
        // Resampling alone: a precomputed constant displacement row.
        let disp = vec![[0.3f32, -0.7]; 1920];
        b.iter(|| {
            let mut dv = ImageViewMut::packed(&mut dst, frame, 4).unwrap();
            for (y, row) in dv.rows_mut(frame) {
                render_row::<f32, f32, 4>(&sv, Filter::Bilinear, &disp, y, frame.x0, row);
            }
        })
    });
    let grid = NodeGrid::build(&field, frame, p.grid_k());
    g.bench_function("interp_grid_rows", |b| {
        let (mut cache, mut disp) = (RowCache::default(), Vec::new());
        b.iter(|| {
            for y in frame.y0..frame.y1 {
                grid.row(y, frame.x0, frame.x1, &mut cache, &mut disp);
                black_box(&disp);
            }
        })
    });
    for (name, q) in [
        ("warp_cpu_grid_rgba_f32", Quality::default()),
        ("warp_cpu_exact_rgba_f32", Quality::Exact),
    ] {
        let p = WarpParams { quality: q, ..p };
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut dv = ImageViewMut::packed(&mut dst, frame, 4).unwrap();
                warp_cpu(&p, cons, &sv, &mut dv, frame).unwrap();
            })
        });
    }
    g.bench_function("copy_rgba_f32", |b| {
        b.iter(|| dst.copy_from_slice(black_box(&src)))
    });

    #[cfg(feature = "gpu")]
    match bodyreshape_core::warp::gpu::GpuWarper::new(true) {
        Ok(mut gpu) => {
            let name = format!("warp_gpu_grid_rgba_f32 [{}]", gpu.adapter_name());
            g.bench_function(&name, |b| {
                b.iter(|| {
                    let mut dv = ImageViewMut::packed(&mut dst, frame, 4).unwrap();
                    gpu.warp(&p, cons, &sv, &mut dv, frame).unwrap();
                })
            });
        }
        Err(e) => eprintln!("no GPU benchmark: {e}"),
    }
    g.finish();
}

criterion_group!(warp, benches);
criterion_main!(warp);
