//! Warp engine tests: MLS maths, grid accuracy, resampling formats, tiling,
//! background protection, degenerate input, and (feature `gpu`) the GPU
//! backend against the CPU on lavapipe or a real adapter.

use bodyreshape_core::warp::grid::NodeGrid;
use bodyreshape_core::warp::image::{ImageView, ImageViewMut, Sample};
use bodyreshape_core::warp::protect::{anchors, Protection};
use bodyreshape_core::warp::synth::{body_scene, texture, Scene};
use bodyreshape_core::warp::{
    prepare, warp_cpu, Constraints, FieldKind, Filter, Mls, MlsField, Quality, Rect, WarpError,
    WarpParams, DEFAULT_GRID_K,
};

const VARIANTS: [Mls; 3] = [Mls::Affine, Mls::Similarity, Mls::Rigid];

fn params(variant: Mls, quality: Quality, filter: Filter) -> WarpParams {
    WarpParams {
        variant,
        quality,
        filter,
        ..WarpParams::default()
    }
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Packed test image over `b`, values `texture × full`.
fn image<T: Sample>(b: Rect, c: usize, full: f32) -> Vec<T> {
    let mut v = Vec::with_capacity(b.width() * b.height() * c);
    for y in b.y0..b.y1 {
        for x in b.x0..b.x1 {
            for ch in 0..c {
                v.push(T::from_f32(texture(x, y, ch) * full));
            }
        }
    }
    v
}

/// Packed CPU warp of a packed source into a packed window-sized output.
fn warp_packed<T: Sample>(
    p: &WarpParams,
    cons: &Constraints,
    src: &[T],
    sb: Rect,
    c: usize,
    window: Rect,
) -> Vec<T> {
    let sv = ImageView::packed(src, sb, c).unwrap();
    let mut out = vec![T::default(); window.width() * window.height() * c];
    let mut dv = ImageViewMut::packed(&mut out, window, c).unwrap();
    warp_cpu(p, cons, &sv, &mut dv, window).unwrap();
    out
}

/// Small scene used by the image tests (256×192, 60 constraints).
fn small_scene() -> Scene {
    body_scene(256, 192, 60, 0.12, 7)
}

#[test]
fn small_scene_exercises_refined_cells() {
    // Image and GPU tests on this scene cover both grid paths.
    let sc = small_scene();
    let f = prepare(&WarpParams::default(), &sc.constraints).unwrap();
    let g = NodeGrid::build(&f, sc.frame, DEFAULT_GRID_K);
    let refined = g.refine.iter().filter(|&&r| r).count();
    assert!(
        refined > 10 && refined < g.refine.len() / 2,
        "{refined} refined cells"
    );
}

fn full_scene(protected: bool) -> (Scene, Constraints) {
    let s = body_scene(1920, 1080, 150, 0.1, 1);
    let c = if protected {
        s.constraints.with_anchors(&anchors(
            &s.constraints.src,
            &Protection::for_frame(s.frame),
        ))
    } else {
        s.constraints.clone()
    };
    (s, c)
}

// ---------------------------------------------------------------- MLS maths

#[test]
fn no_movement_is_identity() {
    let (s, _) = full_scene(true);
    let still = Constraints {
        src: s.constraints.src.clone(),
        dst: s.constraints.src.clone(),
    };
    for v in VARIANTS {
        let f = prepare(&params(v, Quality::Exact, Filter::Bilinear), &still).unwrap();
        let mut worst = 0f32;
        for y in (0..1080).step_by(7) {
            for x in (0..1920).step_by(7) {
                let d = f.displacement([x as f32 + 0.5, y as f32 + 0.5]);
                worst = worst.max(d[0].abs()).max(d[1].abs());
            }
        }
        assert!(worst <= 1e-6, "{v:?}: identity off by {worst} px");
    }
    // And the rendered image is the input, bit for bit.
    let sc = small_scene();
    let still = Constraints {
        src: sc.constraints.src.clone(),
        dst: sc.constraints.src.clone(),
    };
    let src = image::<f32>(sc.frame, 4, 1.0);
    for q in [Quality::Exact, Quality::Grid { k: 8 }] {
        let out = warp_packed(
            &params(Mls::Rigid, q, Filter::Bilinear),
            &still,
            &src,
            sc.frame,
            4,
            sc.frame,
        );
        assert!(out == src, "{q:?}: still constraints changed the image");
    }
}

/// Nine fixed points around one moved point.
fn one_moved(u: [f32; 2]) -> Constraints {
    let mut src = vec![[100.0, 80.0]];
    let mut dst = vec![[100.0 + u[0], 80.0 + u[1]]];
    for i in 0..8 {
        let a = i as f32 * std::f32::consts::FRAC_PI_4;
        let p = [100.0 + 70.0 * a.cos(), 80.0 + 60.0 * a.sin()];
        src.push(p);
        dst.push(p);
    }
    Constraints { src, dst }
}

#[test]
fn moved_constraint_is_reproduced_and_field_smooth() {
    let u = [6.0, -3.5];
    let cons = one_moved(u);
    let t = cons.dst[0];
    for v in VARIANTS {
        let f = prepare(&params(v, Quality::Exact, Filter::Bilinear), &cons).unwrap();
        // Backward map at the target point is exactly s − t.
        let d = f.displacement(t);
        assert_eq!(d, [-u[0], -u[1]], "{v:?}");
        // Fixed points stay fixed.
        assert_eq!(f.displacement(cons.dst[3]), [0.0, 0.0], "{v:?}");
        // Continuous at the constraint: |d(t + ε) − d(t)| shrinks with ε.
        for eps in [1e-1f32, 1e-2, 1e-3] {
            let e = dist(f.displacement([t[0] + eps, t[1] - eps]), d);
            assert!(e <= 2.0 * eps, "{v:?}: jump {e} at ε = {eps}");
        }
        // Smooth: bounded first and second differences on a 1 px lattice.
        let mut g1 = 0f32;
        let mut g2 = 0f32;
        for y in (10..150).step_by(3) {
            for x in (10..190).step_by(3) {
                let p = [x as f32 + 0.37, y as f32 + 0.21];
                let [a, b, c] = [-1.0, 0.0, 1.0].map(|h| f.displacement([p[0] + h, p[1]]));
                g1 = g1.max(dist(a, b));
                let sec = [a[0] - 2.0 * b[0] + c[0], a[1] - 2.0 * b[1] + c[1]];
                g2 = g2.max(dist(sec, [0.0, 0.0]));
            }
        }
        assert!(g1 < 0.35, "{v:?}: gradient {g1} px/px");
        assert!(g2 < 0.1, "{v:?}: second difference {g2} px/px²");
    }
}

#[test]
fn lane_evaluation_matches_scalar_bitwise() {
    let (_, cons) = full_scene(true);
    for v in VARIANTS {
        let f = prepare(&params(v, Quality::Exact, Filter::Bilinear), &cons).unwrap();
        let xs: Vec<f32> = (0..37).map(|i| 3.5 + 51.0 * i as f32).collect();
        // One lane lands exactly on a constraint.
        let mut xs = xs;
        xs[5] = f.points[0][0];
        let y = f.points[0][1];
        let mut row = vec![[0f32; 2]; xs.len()];
        f.displacement_row(&xs, y, &mut row);
        for (x, d) in xs.iter().zip(&row) {
            assert_eq!(*d, f.displacement([*x, y]), "{v:?} at x = {x}");
        }
    }
}

/// Rows that meet no constraint skip the snap test; lanes run on AVX where
/// the CPU has it, `displacement` on baseline x86-64: both bit-identical.
#[test]
fn lane_evaluation_matches_scalar_bitwise_between_constraints() {
    let (_, cons) = full_scene(true);
    for v in VARIANTS {
        for alpha in [1.0, 1.5] {
            let p = WarpParams {
                alpha,
                ..params(v, Quality::Exact, Filter::Bilinear)
            };
            let f = prepare(&p, &cons).unwrap();
            let xs: Vec<f32> = (0..45).map(|i| -20.25 + 43.7 * i as f32).collect();
            for y in [-7.5f32, 333.3, 540.5, 1100.0] {
                let mut row = vec![[0f32; 2]; xs.len()];
                f.displacement_row(&xs, y, &mut row);
                for (x, d) in xs.iter().zip(&row) {
                    assert_eq!(*d, f.displacement([*x, y]), "{v:?} α {alpha} at ({x}, {y})");
                }
            }
        }
    }
}

#[test]
fn render_scale_scales_the_field() {
    let (_, cons) = full_scene(false);
    let full = prepare(&WarpParams::default(), &cons).unwrap();
    let half = prepare(
        &WarpParams {
            render_scale: [0.5, 0.5],
            ..WarpParams::default()
        },
        &cons,
    )
    .unwrap();
    let mut worst = 0f32;
    for y in (0..540).step_by(11) {
        for x in (0..960).step_by(11) {
            let v = [x as f32 + 0.5, y as f32 + 0.5];
            let a = half.displacement(v);
            let b = full.displacement([2.0 * v[0], 2.0 * v[1]]);
            worst = worst.max(dist(a, [0.5 * b[0], 0.5 * b[1]]));
        }
    }
    assert!(worst < 1e-3, "half-scale field deviates by {worst} px");
    let p = WarpParams {
        render_scale: [0.5, 0.5],
        ..WarpParams::default()
    };
    assert_eq!(p.grid_k(), DEFAULT_GRID_K / 2);
}

// ------------------------------------------------------------- grid accuracy

/// Max |grid − exact| displacement (px) over the frame, sampled on a 3 px
/// lattice that is not aligned with the nodes.
fn grid_deviation(field: &MlsField, frame: Rect, k: u32) -> f32 {
    let g = NodeGrid::build(field, frame, k);
    let mut worst = 0f32;
    for y in (frame.y0 + 1..frame.y1).step_by(3) {
        for x in (frame.x0 + 1..frame.x1).step_by(3) {
            let e = field.displacement([x as f32 + 0.5, y as f32 + 0.5]);
            worst = worst.max(dist(e, g.displacement(x, y)));
        }
    }
    worst
}

#[test]
fn grid_deviation_within_quarter_pixel_at_default_k() {
    for protected in [false, true] {
        let (s, cons) = full_scene(protected);
        for v in VARIANTS {
            let f = prepare(&params(v, Quality::Exact, Filter::Bilinear), &cons).unwrap();
            let ks: &[u32] = &[4, 8, 12, 16];
            for &k in ks {
                let dev = grid_deviation(&f, s.frame, k);
                println!("protected={protected} {v:?} k={k}: max deviation {dev:.4} px");
                if k == DEFAULT_GRID_K {
                    assert!(dev <= 0.25, "{v:?} k={k} protected={protected}: {dev} px");
                }
            }
        }
    }
}

#[test]
fn exact_mode_samples_the_source_point() {
    // A coordinate ramp: channel 0 = x, channel 1 = y. Bilinear sampling of a
    // linear ramp returns the sampled position.
    let frame = Rect::new(0, 0, 200, 160);
    let mut src = Vec::new();
    for y in 0..160 {
        for x in 0..200 {
            src.extend([x as f32, y as f32, 0.0, 1.0]);
        }
    }
    let mut cons = one_moved([4.0, 2.5]);
    cons.dst[0] = [100.5, 80.5]; // a pixel centre: pixel (100, 80)
    for v in VARIANTS {
        let out = warp_packed(
            &params(v, Quality::Exact, Filter::Bilinear),
            &cons,
            &src,
            frame,
            4,
            frame,
        );
        let px = &out[(80 * 200 + 100) * 4..][..2];
        // Output pixel (100, 80) is centred on t; it must read the source at
        // s = (100, 80), i.e. index position s − ½.
        let want = [cons.src[0][0] - 0.5, cons.src[0][1] - 0.5];
        assert!(
            (px[0] - want[0]).abs() < 1e-4 && (px[1] - want[1]).abs() < 1e-4,
            "{v:?}: {px:?} vs {want:?}"
        );
    }
}

// ----------------------------------------------------- formats and tiling

/// All pixel formats: packed vs padded negative-stride views with offset
/// bounds give identical pixels, and tiles give the whole.
fn check_formats<T: Sample + PartialEq + std::fmt::Debug>(full: f32) {
    let sc = small_scene();
    // Source bounds offset from the frame and not equal to the window.
    let sb = Rect::new(-13, 5, 250, 190);
    let window = Rect::new(3, 2, 241, 187);
    for c in [1, 3, 4] {
        let src = image::<T>(sb, c, full);
        for filter in [Filter::Bilinear, Filter::Bicubic] {
            let p = params(Mls::Rigid, Quality::default(), filter);
            let whole = warp_packed(&p, &sc.constraints, &src, sb, c, window);
            // Bottom-up padded copies of source and destination.
            let (w, pad) = (sb.width() * c, 7);
            let mut rev = vec![T::default(); (w + pad) * sb.height()];
            for (i, row) in src.chunks(w).enumerate() {
                let r = sb.height() - 1 - i;
                rev[r * (w + pad)..][..w].copy_from_slice(row);
            }
            let rb = -(((w + pad) * std::mem::size_of::<T>()) as isize);
            let sv = ImageView::new(&rev, sb, c, rb).unwrap();
            let db = Rect::new(0, 0, 256, 192);
            let dw = db.width() * c + 5;
            let mut dst = vec![T::default(); dw * db.height()];
            let drb = -((dw * std::mem::size_of::<T>()) as isize);
            // Render as four uneven tiles.
            for t in [
                Rect::new(3, 2, 120, 91),
                Rect::new(120, 2, 241, 91),
                Rect::new(3, 91, 77, 187),
                Rect::new(77, 91, 241, 187),
            ] {
                let mut dv = ImageViewMut::new(&mut dst, db, c, drb).unwrap();
                warp_cpu(&p, &sc.constraints, &sv, &mut dv, t).unwrap();
            }
            // Compare row by row (destination is bottom-up).
            for y in window.y0..window.y1 {
                let r = (db.height() - 1 - y as usize) * dw;
                let got = &dst[r + (window.x0 as usize) * c..][..window.width() * c];
                let want =
                    &whole[(y - window.y0) as usize * window.width() * c..][..window.width() * c];
                assert!(
                    got == want,
                    "c={c} {filter:?}: row {y} differs between tiled/strided and whole"
                );
            }
        }
    }
}

#[test]
fn formats_strides_and_tiles_f32() {
    check_formats::<f32>(1.0);
}

#[test]
fn formats_strides_and_tiles_u16() {
    check_formats::<u16>(65535.0);
}

#[test]
fn formats_strides_and_tiles_u8() {
    check_formats::<u8>(255.0);
}

#[test]
fn outside_source_is_transparent_black() {
    // Translate everything by +40 px in x: the last 40 columns read outside.
    let frame = Rect::new(0, 0, 64, 32);
    let cons = Constraints {
        src: vec![[50.0, 10.0]],
        dst: vec![[10.0, 10.0]],
    };
    let src = vec![1.0f32; 64 * 32 * 4];
    let out = warp_packed(&WarpParams::default(), &cons, &src, frame, 4, frame);
    assert_eq!(&out[(5 * 64 + 10) * 4..][..4], &[1.0; 4]);
    assert_eq!(&out[(5 * 64 + 30) * 4..][..4], &[0.0; 4]);
}

#[test]
fn one_constraint_translates_exactly() {
    // s − t = (3, −2): output (x, y) reads source (x + 3, y − 2).
    let frame = Rect::new(0, 0, 48, 40);
    let src = image::<f32>(frame, 3, 1.0);
    let cons = Constraints {
        src: vec![[20.0, 20.0]],
        dst: vec![[17.0, 22.0]],
    };
    let out = warp_packed(&WarpParams::default(), &cons, &src, frame, 3, frame);
    for y in 2..40 {
        for x in 0..45 {
            let o = &out[(y * 48 + x) * 3..][..3];
            assert_eq!(
                o,
                &src[((y - 2) * 48 + x + 3) * 3..][..3],
                "pixel ({x},{y})"
            );
        }
    }
}

// --------------------------------------------------- background protection

/// Output x where the source line x = x_src lands in row y (solve
/// v + d(v) = x_src by fixed-point iteration on the exact field).
fn line_image(f: &MlsField, x_src: f32, y: f32) -> f32 {
    let mut x = x_src;
    for _ in 0..30 {
        x = x_src - f.displacement([x, y])[0];
    }
    x
}

/// Max deviation (px) of the warped vertical line from its least-squares
/// straight fit, and its max shift.
fn line_bend(f: &MlsField, x_src: f32, h: f32) -> (f32, f32) {
    let ys: Vec<f32> = (0..=100).map(|i| h * i as f32 / 100.0).collect();
    let xs: Vec<f32> = ys.iter().map(|&y| line_image(f, x_src, y)).collect();
    let n = ys.len() as f32;
    let (my, mx) = (ys.iter().sum::<f32>() / n, xs.iter().sum::<f32>() / n);
    let sxy: f32 = ys.iter().zip(&xs).map(|(y, x)| (y - my) * (x - mx)).sum();
    let syy: f32 = ys.iter().map(|y| (y - my).powi(2)).sum();
    let slope = sxy / syy;
    let bend = ys
        .iter()
        .zip(&xs)
        .map(|(y, x)| (x - mx - slope * (y - my)).abs())
        .fold(0.0, f32::max);
    let shift = xs.iter().map(|x| (x - x_src).abs()).fold(0.0, f32::max);
    (bend, shift)
}

#[test]
fn protection_keeps_background_lines_straight() {
    for v in VARIANTS {
        let mut bends = [[0f32; 2]; 2];
        for (i, protected) in [false, true].into_iter().enumerate() {
            let (s, cons) = full_scene(protected);
            let f = prepare(&params(v, Quality::Exact, Filter::Bilinear), &cons).unwrap();
            let w = s.body_width;
            for (j, x) in [s.body_box[0] - 2.0 * w, s.body_box[2] + 2.0 * w]
                .into_iter()
                .enumerate()
            {
                let (bend, shift) = line_bend(&f, x, 1080.0);
                println!("{v:?} protected={protected} line x={x:.0}: bend {bend:.3} px, shift {shift:.3} px");
                bends[i][j] = bend;
            }
        }
        let [open, shielded] = bends;
        for (o, p) in open.iter().zip(&shielded) {
            assert!(*p <= 0.5, "{v:?}: protected line bends {p} px");
            assert!(p < o, "{v:?}: protection did not help ({o} → {p} px)");
        }
    }
}

#[test]
fn anchors_keep_clear_of_the_body() {
    let (s, _) = full_scene(false);
    let p = Protection::for_frame(s.frame);
    let a = anchors(&s.constraints.src, &p);
    assert!(a.len() > 100, "only {} anchors", a.len());
    for q in &a {
        for b in &s.constraints.src {
            assert!(dist(*q, *b) >= p.margin);
        }
    }
    // The ring closes around the body: anchors on both sides at mid height.
    let mid = 0.5 * (s.body_box[1] + s.body_box[3]);
    let near = |side: f32| {
        a.iter().any(|q| {
            (q[1] - mid).abs() < p.spacing && (q[0] - side).abs() < p.margin + 2.0 * p.spacing
        })
    };
    assert!(near(s.body_box[0]) && near(s.body_box[2]));
}

// ------------------------------------------------------------ degenerate

#[test]
fn degenerate_inputs_are_defined() {
    let p = WarpParams::default();
    let none = Constraints::default();
    assert_eq!(prepare(&p, &none).unwrap().kind, FieldKind::Identity);
    let frame = Rect::new(0, 0, 32, 24);
    let src = image::<u8>(frame, 4, 255.0);
    assert!(warp_packed(&p, &none, &src, frame, 4, frame) == src);

    let one = Constraints {
        src: vec![[3.0, 4.0]],
        dst: vec![[5.0, 1.0]],
    };
    let f = prepare(&p, &one).unwrap();
    assert_eq!(f.kind, FieldKind::Translation);
    assert_eq!(f.displacement([100.0, -50.0]), [-2.0, 3.0]);

    let two = Constraints {
        src: vec![[0.0, 0.0], [10.0, 0.0]],
        dst: vec![[1.0, 0.0], [11.0, 2.0]],
    };
    for v in [Mls::Similarity, Mls::Rigid] {
        let f = prepare(&params(v, Quality::Exact, Filter::Bilinear), &two).unwrap();
        assert_eq!(f.displacement([1.0, 0.0]), [-1.0, 0.0]);
        let d = f.displacement([30.0, 40.0]);
        assert!(d[0].is_finite() && d[1].is_finite());
    }
    let affine = params(Mls::Affine, Quality::Exact, Filter::Bilinear);
    assert_eq!(
        prepare(&affine, &two).unwrap_err(),
        WarpError::CollinearAffine
    );
    // Positions of the backward map are the targets: collinear targets.
    let line = Constraints {
        src: vec![[0.0, 0.0], [1.0, 1.5], [2.0, 2.0]],
        dst: vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]],
    };
    assert_eq!(
        prepare(&affine, &line).unwrap_err(),
        WarpError::CollinearAffine
    );

    // Coincident constraints: identical ones merge, conflicting ones are refused.
    let dup = Constraints {
        src: vec![[1.0, 1.0], [5.0, 5.0], [1.0, 1.0], [9.0, 2.0]],
        dst: vec![[2.0, 1.0], [5.0, 5.0], [2.0, 1.0], [9.0, 2.0]],
    };
    assert_eq!(prepare(&p, &dup).unwrap().points.len(), 3);
    let mut clash = dup.clone();
    clash.src[2] = [1.5, 1.0];
    assert_eq!(
        prepare(&p, &clash).unwrap_err(),
        WarpError::Conflicting {
            first: 0,
            second: 2
        }
    );

    let mut nan = dup.clone();
    nan.dst[1][0] = f32::NAN;
    assert_eq!(
        prepare(&p, &nan).unwrap_err(),
        WarpError::NonFinite { index: 1 }
    );
    let mut inf = dup.clone();
    inf.src[3][1] = f32::INFINITY;
    assert_eq!(
        prepare(&p, &inf).unwrap_err(),
        WarpError::NonFinite { index: 3 }
    );
    let mut huge = dup.clone();
    huge.src[0] = [1e30, 0.0];
    assert_eq!(
        prepare(&p, &huge).unwrap_err(),
        WarpError::OutOfRange { index: 0 }
    );
    let short = Constraints {
        src: vec![[0.0, 0.0]],
        dst: vec![],
    };
    assert_eq!(
        prepare(&p, &short).unwrap_err(),
        WarpError::LengthMismatch { src: 1, dst: 0 }
    );
    for bad in [
        WarpParams { alpha: 0.0, ..p },
        WarpParams {
            alpha: f32::NAN,
            ..p
        },
        WarpParams {
            render_scale: [0.0, 1.0],
            ..p
        },
        WarpParams {
            quality: Quality::Grid { k: 0 },
            ..p
        },
    ] {
        assert!(
            matches!(prepare(&bad, &dup), Err(WarpError::Param(_))),
            "{bad:?}"
        );
    }

    // Constraints far outside the frame: finite, and they barely matter (with
    // α = 1 a point at any distance still adds ≈ 1 to Σ w|p̂|², which damps
    // the local rotation by a few percent; translation leaks ~w only).
    let mut far = small_scene().constraints;
    far.src.push([1e6, -1e6]);
    far.dst.push([1e6 + 50.0, -1e6]);
    let sc = small_scene();
    let src = image::<f32>(sc.frame, 4, 1.0);
    let a = warp_packed(&p, &far, &src, sc.frame, 4, sc.frame);
    let b = warp_packed(&p, &sc.constraints, &src, sc.frame, 4, sc.frame);
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert!(
        a.iter().all(|v| v.is_finite()) && worst < 0.05,
        "far constraint changed pixels by {worst}"
    );
}

#[test]
fn malformed_images_are_refused() {
    let b = Rect::new(0, 0, 8, 4);
    let data = vec![0f32; 8 * 4 * 4];
    assert!(matches!(
        ImageView::packed(&data, b, 2),
        Err(WarpError::Image(_))
    ));
    assert!(matches!(
        ImageView::new(&data, b, 4, 8 * 4 * 4 - 4),
        Err(WarpError::Image(_))
    ));
    assert!(matches!(
        ImageView::new(&data, b, 4, 130),
        Err(WarpError::Image(_))
    ));
    assert!(matches!(
        ImageView::new(&data[1..], b, 4, 128),
        Err(WarpError::Image(_))
    ));
    // Sizes that overflow address arithmetic are refused, not wrapped.
    let huge = Rect::new(0, 0, 8, i32::MAX);
    assert!(matches!(
        ImageView::new(&data, huge, 4, isize::MAX / 4 * 4),
        Err(WarpError::Image(_))
    ));
    assert!(matches!(
        ImageView::packed(&data, Rect::new(0, 0, 0, 4), 4),
        Err(WarpError::Image(_))
    ));
    let src = ImageView::packed(&data, b, 4).unwrap();
    let mut out = vec![0f32; 8 * 4 * 3];
    let mut dv = ImageViewMut::packed(&mut out, b, 3).unwrap();
    let p = WarpParams::default();
    let c = Constraints::default();
    assert!(matches!(
        warp_cpu(&p, &c, &src, &mut dv, b),
        Err(WarpError::Image(_))
    ));
    let mut out = vec![0f32; 8 * 4 * 4];
    let mut dv = ImageViewMut::packed(&mut out, b, 4).unwrap();
    assert!(matches!(
        warp_cpu(&p, &c, &src, &mut dv, Rect::new(0, 0, 9, 4)),
        Err(WarpError::Image(_))
    ));
}

// ------------------------------------------------------------------- GPU

#[cfg(feature = "gpu")]
mod gpu {
    use super::*;
    use bodyreshape_core::warp::gpu::GpuWarper;
    use bodyreshape_core::warp::{Backend, Warper};

    /// The GPU, or `None` with a skip line; a failure when CI requires it.
    fn gpu() -> Option<GpuWarper> {
        match GpuWarper::new(true) {
            Ok(g) => {
                println!("GPU adapter: {}", g.adapter_name());
                Some(g)
            }
            Err(e) => {
                if std::env::var("BODYRESHAPE_REQUIRE_GPU").as_deref() == Ok("1") {
                    panic!("BODYRESHAPE_REQUIRE_GPU=1 but no GPU: {e}");
                }
                println!("skipping GPU test: {e}");
                None
            }
        }
    }

    fn gpu_packed<T: Sample>(
        g: &mut GpuWarper,
        p: &WarpParams,
        cons: &Constraints,
        src: &[T],
        sb: Rect,
        c: usize,
        window: Rect,
    ) -> Vec<T> {
        let sv = ImageView::packed(src, sb, c).unwrap();
        let mut out = vec![T::default(); window.width() * window.height() * c];
        let mut dv = ImageViewMut::packed(&mut out, window, c).unwrap();
        g.warp(p, cons, &sv, &mut dv, window).unwrap();
        out
    }

    fn max_diff<T: Sample>(a: &[T], b: &[T]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x.to_f32() - y.to_f32()).abs())
            .fold(0.0, f32::max)
    }

    fn compare<T: Sample + PartialEq>(g: &mut GpuWarper, full: f32, tol: f32) {
        let sc = small_scene();
        let prot = sc.constraints.with_anchors(&anchors(
            &sc.constraints.src,
            &Protection {
                margin: 8.0,
                spacing: 6.0,
                lattice: 24.0,
                frame: sc.frame,
            },
        ));
        let sb = Rect::new(-13, 5, 250, 190);
        let window = Rect::new(3, 2, 241, 187);
        for c in [1, 3, 4] {
            let src = image::<T>(sb, c, full);
            for (v, q, f, cons) in [
                (
                    Mls::Rigid,
                    Quality::default(),
                    Filter::Bilinear,
                    &sc.constraints,
                ),
                (Mls::Rigid, Quality::Exact, Filter::Bicubic, &prot),
                (
                    Mls::Similarity,
                    Quality::Grid { k: 5 },
                    Filter::Bicubic,
                    &sc.constraints,
                ),
                (
                    Mls::Affine,
                    Quality::Exact,
                    Filter::Bilinear,
                    &sc.constraints,
                ),
            ] {
                let p = params(v, q, f);
                let cpu = warp_packed(&p, cons, &src, sb, c, window);
                let gpu = gpu_packed(g, &p, cons, &src, sb, c, window);
                assert!(gpu.iter().any(|v| v.to_f32() > 0.0), "GPU output is blank");
                assert!(
                    cpu != warp_packed(
                        &params(v, q, f),
                        &Constraints::default(),
                        &src,
                        sb,
                        c,
                        window
                    )
                );
                let d = max_diff(&cpu, &gpu);
                println!("c={c} {v:?} {q:?} {f:?}: max |gpu − cpu| = {d}");
                assert!(d <= tol, "c={c} {v:?} {q:?} {f:?}: GPU differs by {d}");
            }
        }
    }

    #[test]
    fn gpu_matches_cpu_f32() {
        let Some(mut g) = gpu() else { return };
        compare::<f32>(&mut g, 1.0, 1e-3);
    }

    #[test]
    fn gpu_matches_cpu_u16() {
        let Some(mut g) = gpu() else { return };
        compare::<u16>(&mut g, 65535.0, 65535.0 * 1e-3);
    }

    #[test]
    fn gpu_matches_cpu_u8() {
        let Some(mut g) = gpu() else { return };
        compare::<u8>(&mut g, 255.0, 1.0);
    }

    #[test]
    fn gpu_map_matches_cpu_and_tiles_equal_whole() {
        let Some(mut g) = gpu() else { return };
        // Coordinate ramp: output channels 0/1 are the sampled source position.
        let sc = small_scene();
        let frame = sc.frame;
        let mut src = Vec::new();
        for y in frame.y0..frame.y1 {
            for x in frame.x0..frame.x1 {
                src.extend([x as f32, y as f32]);
                src.push(0.0);
            }
        }
        for v in VARIANTS {
            for q in [Quality::Exact, Quality::default()] {
                let p = params(v, q, Filter::Bilinear);
                let cpu = warp_packed(&p, &sc.constraints, &src, frame, 3, frame);
                let whole = gpu_packed(&mut g, &p, &sc.constraints, &src, frame, 3, frame);
                let d = max_diff(&cpu, &whole);
                assert!(d <= 1e-3, "{v:?} {q:?}: GPU map differs by {d} px");
                let (wl, wr) = (Rect::new(0, 0, 101, 192), Rect::new(101, 0, 256, 192));
                let left = gpu_packed(&mut g, &p, &sc.constraints, &src, frame, 3, wl);
                let right = gpu_packed(&mut g, &p, &sc.constraints, &src, frame, 3, wr);
                for y in 0..192usize {
                    let row = &whole[y * 256 * 3..][..256 * 3];
                    assert!(
                        row[..101 * 3] == left[y * 101 * 3..][..101 * 3],
                        "{v:?} {q:?} row {y}"
                    );
                    assert!(
                        row[101 * 3..] == right[y * 155 * 3..][..155 * 3],
                        "{v:?} {q:?} row {y}"
                    );
                }
            }
        }
    }

    #[test]
    fn gpu_matches_cpu_on_degenerate_constraints() {
        let Some(mut g) = gpu() else { return };
        let frame = Rect::new(0, 0, 64, 48);
        let src = image::<f32>(frame, 4, 1.0);
        let mut far = small_scene().constraints;
        far.src.push([1e6, -1e6]);
        far.dst.push([1e6 + 50.0, -1e6]);
        let sets = [
            Constraints::default(),
            Constraints {
                src: vec![[20.0, 20.0]],
                dst: vec![[17.0, 22.0]],
            },
            Constraints {
                src: vec![[0.0, 0.0], [10.0, 0.0]],
                dst: vec![[1.0, 0.0], [11.0, 2.0]],
            },
            Constraints {
                src: vec![[5.0, 5.0], [5.0, 5.0], [40.0, 9.0]],
                dst: vec![[6.0, 5.0], [6.0, 5.0], [40.0, 9.0]],
            },
            far,
        ];
        for (i, cons) in sets.iter().enumerate() {
            for q in [Quality::Exact, Quality::default()] {
                let p = params(Mls::Rigid, q, Filter::Bilinear);
                let cpu = warp_packed(&p, cons, &src, frame, 4, frame);
                let gpu = gpu_packed(&mut g, &p, cons, &src, frame, 4, frame);
                let d = max_diff(&cpu, &gpu);
                assert!(d <= 1e-3, "set {i} {q:?}: GPU differs by {d}");
            }
        }
    }

    #[test]
    fn gpu_reuses_context_across_frame_sizes() {
        let Some(mut g) = gpu() else { return };
        let p = WarpParams::default();
        for (w, h, n) in [(64, 48, 20), (256, 192, 60), (96, 200, 30), (256, 192, 60)] {
            let sc = body_scene(w, h, n, 0.1, 3);
            let src = image::<u8>(sc.frame, 4, 255.0);
            let cpu = warp_packed(&p, &sc.constraints, &src, sc.frame, 4, sc.frame);
            let gpu = gpu_packed(&mut g, &p, &sc.constraints, &src, sc.frame, 4, sc.frame);
            assert!(max_diff(&cpu, &gpu) <= 1.0, "{w}×{h}");
        }
    }

    #[test]
    fn warper_falls_back_to_cpu_when_the_device_is_lost() {
        let Some(g) = gpu() else { return };
        drop(g);
        let mut w = Warper::new(Backend::Gpu).unwrap();
        assert_ne!(w.device_name(), "cpu");
        let sc = small_scene();
        let src = image::<f32>(sc.frame, 4, 1.0);
        let p = WarpParams::default();
        let cpu = warp_packed(&p, &sc.constraints, &src, sc.frame, 4, sc.frame);
        let run = |w: &mut Warper| {
            let sv = ImageView::packed(&src, sc.frame, 4).unwrap();
            let mut out = vec![0f32; src.len()];
            let mut dv = ImageViewMut::packed(&mut out, sc.frame, 4).unwrap();
            w.warp(&p, &sc.constraints, &sv, &mut dv, sc.frame).unwrap();
            out
        };
        assert!(max_diff(&run(&mut w), &cpu) <= 1e-3);
        w.lose_device();
        assert!(run(&mut w) == cpu, "fallback must be the CPU result");
        assert_eq!(w.device_name(), "cpu");
        // Input errors still surface as errors, not fallbacks.
        let bad = Constraints {
            src: vec![[f32::NAN, 0.0]],
            dst: vec![[0.0, 0.0]],
        };
        let sv = ImageView::packed(&src, sc.frame, 4).unwrap();
        let mut out = vec![0f32; src.len()];
        let mut dv = ImageViewMut::packed(&mut out, sc.frame, 4).unwrap();
        assert_eq!(
            w.warp(&p, &bad, &sv, &mut dv, sc.frame),
            Err(WarpError::NonFinite { index: 0 })
        );
    }
}

#[test]
fn cpu_backend_warper_matches_warp_cpu() {
    use bodyreshape_core::warp::{Backend, Warper};
    let mut w = Warper::new(Backend::Cpu).unwrap();
    assert_eq!(w.device_name(), "cpu");
    let sc = small_scene();
    let src = image::<u16>(sc.frame, 3, 65535.0);
    let p = WarpParams::default();
    let want = warp_packed(&p, &sc.constraints, &src, sc.frame, 3, sc.frame);
    let sv = ImageView::packed(&src, sc.frame, 3).unwrap();
    let mut out = vec![0u16; src.len()];
    let mut dv = ImageViewMut::packed(&mut out, sc.frame, 3).unwrap();
    w.warp(&p, &sc.constraints, &sv, &mut dv, sc.frame).unwrap();
    assert!(out == want);
}

#[test]
fn auto_backend_never_fails() {
    use bodyreshape_core::warp::{Backend, Warper};
    // GPU when there is one, else the CPU with a log line: same pixels.
    let mut w = Warper::new(Backend::Auto).unwrap();
    println!("auto backend: {}", w.device_name());
    let sc = small_scene();
    let src = image::<f32>(sc.frame, 4, 1.0);
    let p = WarpParams::default();
    let want = warp_packed(&p, &sc.constraints, &src, sc.frame, 4, sc.frame);
    let sv = ImageView::packed(&src, sc.frame, 4).unwrap();
    let mut out = vec![0f32; src.len()];
    let mut dv = ImageViewMut::packed(&mut out, sc.frame, 4).unwrap();
    w.warp(&p, &sc.constraints, &sv, &mut dv, sc.frame).unwrap();
    let d = out
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(d <= 1e-3, "auto backend differs from the CPU by {d}");
}
