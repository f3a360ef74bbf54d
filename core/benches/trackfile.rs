//! Loading a 2000-frame monocular track (target: well under 100 ms).

use bodyreshape_core::camera::Camera;
use bodyreshape_core::model::Pose;
use bodyreshape_core::trackfile::{FrameTrack, Track, ViewFit};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let cam = Camera::ScaledOrthographic {
        scale: 150.0,
        principal: [960.0, 540.0],
        image_size: [1920, 1080],
    };
    let mut t = Track::new(&"ab".repeat(32), vec![cam], vec![0.1; 20], 25.0);
    t.first_frame = 1;
    t.last_frame = 2000;
    t.frames = (0..2000)
        .map(|i| {
            let mut p = Pose::default();
            for (k, v) in p.0.iter_mut().enumerate() {
                *v = ((i * 28 + k) as f64 * 0.0137).sin();
            }
            FrameTrack {
                frame: i as i64 + 1,
                pose: p,
                views: vec![ViewFit {
                    fit_error: 0.5,
                    confident: true,
                }],
            }
        })
        .collect();
    let text = t.to_json().unwrap();
    eprintln!("2000-frame track: {} bytes", text.len());
    c.bench_function("read 2000-frame track", |b| {
        b.iter(|| Track::from_json(black_box(&text), None).unwrap())
    });
    c.bench_function("write 2000-frame track (to string)", |b| {
        b.iter(|| black_box(&t).to_json().unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
