//! The Body Reshape node through the real OFX ABI: the offline host loads the built bundle
//! and renders synthetic clips with their exact tracks.

use bodyreshape_core::edit::{constraint_vertices, constraints_for_frame, posed_pair};
use bodyreshape_core::model::{Attribute, Edit};
use bodyreshape_core::render;
use bodyreshape_core::synth::SynthOptions;
use bodyreshape_tests::clip::{self, half, max_diff, Clip};
use bodyreshape_tests::host::{plugin, stat, Context, Depth, Img, Instance};
use std::sync::OnceLock;

const CPU: i32 = 2;
const GPU: i32 = 1;

/// 320×180, 8 frames (numbered 1..=8).
fn small() -> &'static Clip {
    static C: OnceLock<Clip> = OnceLock::new();
    C.get_or_init(|| clip::clip("small", 320, 180, 8))
}

fn instance(c: &Clip, depth: Depth, comps: usize) -> Instance {
    let i = plugin()
        .create(Context::Filter, depth, comps, c.rod(), false)
        .expect("createInstance");
    assert_eq!(
        i.set_string("trackFile", c.track_path.to_str().unwrap()),
        stat::OK
    );
    i.set_int("backend", CPU);
    i
}

fn render(i: &Instance, c: &Clip, frame: usize, src: &Img, scale: f64) -> Img {
    let w = c.window(scale);
    let mut out = Img::new(src.depth, src.components, w);
    let s = i.render(frame as f64 + 1.0, scale, w, src, None, &mut out);
    assert_eq!(s, stat::OK, "render: {:?}", i.messages());
    out
}

#[test]
fn describes_the_node() {
    let p = plugin();
    assert_eq!(p.id(), "org.bodyreshape.BodyReshape");
    assert_eq!(p.version(), (1, 0));
    let d = p.descriptor();
    assert_eq!(d.str("OfxPropLabel", 0).as_deref(), Some("Body Reshape"));
    assert_eq!(
        d.str("OfxImageEffectPluginPropGrouping", 0).as_deref(),
        Some("Transform")
    );
    assert!(d
        .str("OfxPropPluginDescription", 0)
        .unwrap()
        .contains("Track File"));
    assert_eq!(
        d.strs("OfxImageEffectPropSupportedContexts"),
        [
            "OfxImageEffectContextFilter",
            "OfxImageEffectContextGeneral"
        ]
    );
    assert_eq!(
        d.strs("OfxImageEffectPropSupportedPixelDepths"),
        ["OfxBitDepthByte", "OfxBitDepthShort", "OfxBitDepthFloat"]
    );
    assert_eq!(
        d.str("OfxImageEffectPluginRenderThreadSafety", 0)
            .as_deref(),
        Some("OfxImageEffectRenderFullySafe")
    );
    assert_eq!(d.int("OfxImageEffectPropSupportsTiles", 0), Some(1));
    assert_eq!(
        d.int("OfxImageEffectPropSupportsMultiResolution", 0),
        Some(1)
    );
    assert_eq!(p.clip_names(Context::Filter), ["Source", "Output"]);
    assert_eq!(p.clip_names(Context::General), ["Source", "Output", "Mask"]);
    let waist = p.param_props(Context::General, "waist_girth").unwrap();
    assert_eq!(
        waist.str("OfxPropLabel", 0).as_deref(),
        Some("Waist girth (cm)")
    );
    assert_eq!(waist.double("OfxParamPropMin", 0), Some(-60.0));
    assert_eq!(waist.double("OfxParamPropMax", 0), Some(60.0));
    assert_eq!(waist.double("OfxParamPropDisplayMin", 0), Some(-30.0));
    assert_eq!(waist.double("OfxParamPropDisplayMax", 0), Some(30.0));
    assert_eq!(waist.int("OfxParamPropAnimates", 0), Some(1));
    for a in Attribute::ALL {
        assert!(
            p.param_props(Context::Filter, a.name()).is_some(),
            "{}",
            a.name()
        );
        let f = p
            .param_props(Context::Filter, &format!("{}_fixed", a.name()))
            .unwrap();
        assert_eq!(
            f.int("OfxParamPropDefault", 0),
            Some((a == Attribute::Height) as i32)
        );
    }
    for n in [
        "trackFile",
        "mlsVariant",
        "falloff",
        "quality",
        "backend",
        "protectBackground",
        "view",
        "output",
        "mix",
        "maskInvert",
    ] {
        assert!(p.param_props(Context::General, n).is_some(), "{n}");
    }
    let icon = p
        .bundle
        .join("Contents/Resources/org.bodyreshape.BodyReshape.png");
    assert!(icon.is_file(), "{}", icon.display());
    assert!(p.bundle.join("Contents/Resources/body-model.brm").is_file());
}

#[test]
fn identity_cases_and_keyframes() {
    let c = small();
    let i = instance(c, Depth::F32, 4);
    let w = c.window(1.0);
    assert_eq!(
        i.is_identity(1.0, 1.0, w),
        Some(("Source".into(), 1.0)),
        "all-zero offsets"
    );
    i.set_double("waist_girth", 20.0);
    assert_eq!(i.is_identity(1.0, 1.0, w), None, "an edit is not identity");
    assert_eq!(
        i.is_identity(40.0, 1.0, w),
        Some(("Source".into(), 40.0)),
        "outside the track"
    );
    i.set_double("mix", 0.0);
    assert_eq!(
        i.is_identity(1.0, 1.0, w),
        Some(("Source".into(), 1.0)),
        "mix 0"
    );
    i.set_double("mix", 1.0);
    i.set_keys("waist_girth", &[(2.0, 0.0), (4.0, 20.0)]);
    assert!(i.is_identity(2.0, 1.0, w).is_some(), "key at 0");
    assert!(i.is_identity(3.0, 1.0, w).is_none(), "interpolated key");
    // The interpolated value is what renders: frame 3 at keys 0→20 equals a constant 10.
    let src = c.image(2, Depth::F32, 4);
    let keyed = render(&i, c, 2, &src, 1.0);
    i.set_double("waist_girth", 10.0);
    assert_eq!(keyed, render(&i, c, 2, &src, 1.0));
    let (s, prefs) = i.clip_preferences();
    assert_eq!(s, stat::OK);
    assert_eq!(
        prefs.str("OfxImageClipPropComponents_Output", 0).as_deref(),
        Some("OfxImageComponentRGBA")
    );
    let (s, rod) = i.region_of_definition(1.0, 1.0);
    assert_eq!((s, rod), (stat::OK, c.rod()));
    assert_eq!(i.begin_sequence((1.0, 8.0), 1.0), stat::OK);
    assert_eq!(i.end_sequence((1.0, 8.0), 1.0), stat::OK);
}

/// Run of matte pixels (> ½) through column `x` on row `y`: (left, right) exclusive.
fn run(img: &Img, x: i32, y: i32) -> (i32, i32) {
    let on = |x: i32| x >= img.bounds[0] && x < img.bounds[2] && img.get(x, y, 0) > 0.5;
    assert!(on(x), "centre ({x},{y}) is on the body");
    let (mut l, mut r) = (x, x);
    while on(l - 1) {
        l -= 1;
    }
    while on(r + 1) {
        r += 1;
    }
    (l, r + 1)
}

/// Waist widths (px) of the matte `src`, the render `out` and the silhouettes of the tracked
/// and edited bodies seen by `c`'s camera: (before, measured widening, projected widening).
/// The waist is the rows round the spine joint, the torso run through its column.
fn waist_widening(c: &Clip, edit: &Edit, src: &Img, out: &Img) -> (f64, f64, f64) {
    let m = clip::model();
    let ft = c.track.frame(1).unwrap();
    let (tracked, edited) = posed_pair(m, &c.track.shape, &ft.pose, edit);
    let cam = &c.track.views[c.view];
    let joint =
        m.pose(&ft.pose, &c.track.shape).joints[bodyreshape_core::model::skeleton::joint::SPINE];
    let [u, v, _] = cam.project(joint);
    let (x, y) = (u as i32, c.height as i32 - 1 - v as i32);
    let sil = |verts: &[[f32; 3]]| {
        let uvz = render::project(cam, verts);
        let s = render::rasterize(
            &uvz,
            &m.triangles,
            c.width,
            c.height,
            render::min_depth(cam),
            render::Faces::Front,
        )
        .mask();
        let mut img = Img::new(Depth::F32, 1, [0, 0, c.width as i32, c.height as i32]);
        for yy in 0..c.height {
            for xx in 0..c.width {
                img.set(
                    xx as i32,
                    (c.height - 1 - yy) as i32,
                    0,
                    s[yy * c.width + xx] as f32 / 255.0,
                );
            }
        }
        img
    };
    // Mean over the waist band (±BAND rows) of the torso run's coverage (sum of matte values
    // over the run and one pixel beyond each end, so warped edges count fractionally).
    const BAND: i32 = 6;
    let width = |img: &Img| {
        (y - BAND..=y + BAND)
            .map(|yy| {
                let (l, r) = run(img, x, yy);
                (l - 1..=r).map(|xx| img.get(xx, yy, 0) as f64).sum::<f64>()
            })
            .sum::<f64>()
            / (2 * BAND + 1) as f64
    };
    let (st, se) = (sil(&tracked), sil(&edited));
    let before = width(src);
    let projected = width(&se) - width(&st);
    let measured = width(out) - before;
    println!(
        "view {}, waist rows {}..={}: width {before:.2} px, widening measured {measured:.2} px, projected {projected:.2} px",
        c.view,
        y - BAND,
        y + BAND
    );
    (before, measured, projected)
}

#[test]
fn waist_edit_widens_the_silhouette_by_the_projected_amount() {
    let c = clip::clip("waist", 640, 360, 1);
    let i = instance(&c, Depth::F32, 1);
    i.set_double("waist_girth", 20.0);
    let src = c.image(0, Depth::F32, 1);
    let out = render(&i, &c, 0, &src, 1.0);
    let edit = Edit::single(Attribute::WaistGirth, 20.0);
    let (before, measured, projected) = waist_widening(&c, &edit, &src, &out);
    assert!(projected > 3.0, "the edit is visible: {projected} px");
    assert!(
        (measured - projected).abs() <= 0.15 * projected,
        "measured {measured} vs projected {projected}"
    );
    // Background ≥ 2 body widths from the body is unchanged (protection on).
    let rgb = c.image(0, Depth::F32, 4);
    let i4 = instance(&c, Depth::F32, 4);
    i4.set_double("waist_girth", 20.0);
    let out4 = render(&i4, &c, 0, &rgb, 1.0);
    let reach = 2.0 * before;
    // Pixels farther than `reach` from the body's bounding box are at least that far from it.
    let (mut bx0, mut by0, mut bx1, mut by1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for yy in 0..c.height as i32 {
        for xx in 0..c.width as i32 {
            if src.get(xx, yy, 0) > 0.5 {
                (bx0, by0, bx1, by1) = (bx0.min(xx), by0.min(yy), bx1.max(xx), by1.max(yy));
            }
        }
    }
    let (mut worst, mut count) = (0.0f32, 0);
    for yy in 0..c.height as i32 {
        for xx in 0..c.width as i32 {
            let dx = (bx0 - xx).max(xx - bx1).max(0) as f64;
            let dy = (by0 - yy).max(yy - by1).max(0) as f64;
            if dx.hypot(dy) < reach {
                continue;
            }
            count += 1;
            for ch in 0..3 {
                worst = worst.max((out4.get(xx, yy, ch) - rgb.get(xx, yy, ch)).abs());
            }
        }
    }
    println!("background ≥ {reach} px from the body: {count} px, max change {worst}");
    assert!(count > 1000);
    assert!(worst == 0.0, "background changed by {worst}");
}

#[test]
fn depths_agree() {
    let c = small();
    let f = {
        let i = instance(c, Depth::F32, 4);
        i.set_double("waist_girth", 20.0);
        render(&i, c, 0, &c.image(0, Depth::F32, 4), 1.0)
    };
    for depth in [Depth::U8, Depth::U16] {
        let i = instance(c, depth, 4);
        i.set_double("waist_girth", 20.0);
        let out = render(&i, c, 0, &c.image(0, depth, 4), 1.0);
        let d = max_diff(&out.convert(Depth::F32), &f);
        println!("{depth:?} vs float: max diff {d}");
        assert!(d <= 1.0 / 255.0 + 1e-6, "{depth:?}: {d}");
    }
    // RGB and Alpha images render too, matching the RGBA channels.
    let i = instance(c, Depth::F32, 3);
    i.set_double("waist_girth", 20.0);
    let rgb = render(&i, c, 0, &c.image(0, Depth::F32, 3), 1.0);
    for (x, y) in [(100, 50), (160, 90), (200, 120)] {
        for ch in 0..3 {
            assert_eq!(rgb.get(x, y, ch), f.get(x, y, ch));
        }
    }
}

#[test]
fn render_scale_half_matches_downscaled_full_render() {
    let c = small();
    let i = instance(c, Depth::F32, 4);
    i.set_double("waist_girth", 20.0);
    let src = c.image(0, Depth::F32, 4);
    let full = half(&render(&i, c, 0, &src, 1.0));
    let low = render(&i, c, 0, &half(&src), 0.5);
    let reference = half(&src);
    let (mut err, mut base, mut n) = (0.0f64, 0.0f64, 0usize);
    for y in 0..low.bounds[3] {
        for x in 0..low.bounds[2] {
            for ch in 0..3 {
                err += (low.get(x, y, ch) - full.get(x, y, ch)).abs() as f64;
                base += (reference.get(x, y, ch) - full.get(x, y, ch)).abs() as f64;
                n += 1;
            }
        }
    }
    let (err, base) = (err / n as f64, base / n as f64);
    println!("scale 0.5 vs downscaled full: mean abs {err:.5} (edit itself changes {base:.5})");
    assert!(
        err < 0.5 * base && err < 0.003,
        "scaled render off: {err} vs edit {base}"
    );
}

#[test]
fn tiles_equal_whole_and_roi_suffices() {
    let c = small();
    let i = instance(c, Depth::F32, 4);
    i.set_double("waist_girth", 20.0);
    let src = c.image(0, Depth::F32, 4);
    let whole = render(&i, c, 0, &src, 1.0);
    let mut tiled = Img::new(Depth::F32, 4, c.window(1.0));
    for ty in (0..180).step_by(64) {
        for tx in (0..320).step_by(64) {
            let t = [tx, ty, (tx + 64).min(320), (ty + 64).min(180)];
            assert_eq!(i.render(1.0, 1.0, t, &src, None, &mut tiled), stat::OK);
        }
    }
    assert!(
        tiled == whole,
        "tiled differs by {}",
        max_diff(&tiled, &whole)
    );
    // A tile rendered from only the source region its RoI asks for is the same.
    let (cx, cy) = (150, 90);
    let tile = [cx - 20, cy - 20, cx + 20, cy + 20];
    let (s, roi) = i.region_of_interest(1.0, 1.0, tile.map(|v| v as f64));
    assert_eq!(s, stat::OK);
    assert!(roi[0] <= tile[0] as f64 && roi[2] >= tile[2] as f64);
    let b = [
        roi[0].floor().max(0.0) as i32,
        roi[1].floor().max(0.0) as i32,
        roi[2].ceil().min(320.0) as i32,
        roi[3].ceil().min(180.0) as i32,
    ];
    let mut crop = Img::new(Depth::F32, 4, b);
    for y in b[1]..b[3] {
        for x in b[0]..b[2] {
            for ch in 0..4 {
                crop.set(x, y, ch, src.get(x, y, ch));
            }
        }
    }
    let mut a = Img::new(Depth::F32, 4, tile);
    let mut full = Img::new(Depth::F32, 4, tile);
    assert_eq!(i.render(1.0, 1.0, tile, &crop, None, &mut a), stat::OK);
    assert_eq!(i.render(1.0, 1.0, tile, &src, None, &mut full), stat::OK);
    println!("RoI of tile {tile:?}: {roi:?}");
    assert!(a == full, "RoI too small: {}", max_diff(&a, &full));
}

#[test]
fn concurrent_renders_are_bit_identical_to_serial() {
    let c = small();
    let i = instance(c, Depth::U8, 4);
    i.set_double("waist_girth", 20.0);
    let srcs: Vec<Img> = (0..8).map(|f| c.image(f, Depth::U8, 4)).collect();
    let serial: Vec<Img> = (0..8).map(|f| render(&i, c, f, &srcs[f], 1.0)).collect();
    let parallel: Vec<Img> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..8)
            .map(|f| {
                let (i, srcs) = (&i, &srcs);
                s.spawn(move || render(i, c, f, &srcs[f], 1.0))
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for f in 0..8 {
        assert!(serial[f] == parallel[f], "frame {}", f + 1);
    }
    assert!(serial[0] != srcs[0], "the edit changed the frame");
}

#[test]
fn gpu_and_cpu_backends_agree() {
    let c = small();
    let i = instance(c, Depth::F32, 4);
    i.set_double("waist_girth", 20.0);
    let src = c.image(0, Depth::F32, 4);
    let cpu = render(&i, c, 0, &src, 1.0);
    i.set_int("backend", GPU);
    let mut out = Img::new(Depth::F32, 4, c.window(1.0));
    let s = i.render(1.0, 1.0, c.window(1.0), &src, None, &mut out);
    if s != stat::OK && std::env::var("BODYRESHAPE_REQUIRE_GPU").as_deref() != Ok("1") {
        println!("skipping: no GPU ({:?})", i.persistent_message());
        return;
    }
    assert_eq!(s, stat::OK, "{:?}", i.messages());
    let d = max_diff(&cpu, &out);
    println!("GPU vs CPU max diff {d}");
    assert!(d < 2e-3, "GPU vs CPU {d}");
}

#[test]
fn mix_mask_and_overlay() {
    let c = small();
    let i = plugin()
        .create(Context::General, Depth::F32, 4, c.rod(), true)
        .unwrap();
    i.set_string("trackFile", c.track_path.to_str().unwrap());
    i.set_int("backend", CPU);
    i.set_double("waist_girth", 20.0);
    let src = c.image(0, Depth::F32, 4);
    let w = c.window(1.0);
    let full_mask = {
        let mut m = Img::new(Depth::F32, 1, w);
        for y in 0..w[3] {
            for x in 0..w[2] {
                m.set(x, y, 0, 1.0);
            }
        }
        m
    };
    let mut reshaped = Img::new(Depth::F32, 4, w);
    assert_eq!(
        i.render(1.0, 1.0, w, &src, Some(&full_mask), &mut reshaped),
        stat::OK
    );
    i.set_double("mix", 0.5);
    let mut halfway = Img::new(Depth::F32, 4, w);
    assert_eq!(
        i.render(1.0, 1.0, w, &src, Some(&full_mask), &mut halfway),
        stat::OK
    );
    let mut worst = 0.0f32;
    for y in 0..w[3] {
        for x in 0..w[2] {
            for ch in 0..4 {
                let want = 0.5 * (src.get(x, y, ch) + reshaped.get(x, y, ch));
                worst = worst.max((halfway.get(x, y, ch) - want).abs());
            }
        }
    }
    assert!(worst < 1e-5, "mix 0.5 off by {worst}");
    i.set_double("mix", 1.0);
    i.set_int("maskInvert", 1);
    let mut inverted = Img::new(Depth::F32, 4, w);
    assert_eq!(
        i.render(1.0, 1.0, w, &src, Some(&full_mask), &mut inverted),
        stat::OK
    );
    assert!(inverted == src, "inverted full mask keeps the source");
    i.set_int("maskInvert", 0);
    i.set_int("output", 1);
    let mut overlay = Img::new(Depth::F32, 4, w);
    assert_eq!(i.render(1.0, 1.0, w, &src, None, &mut overlay), stat::OK);
    let count = |rgb: [f32; 3]| {
        (0..w[3])
            .flat_map(|y| (0..w[2]).map(move |x| (x, y)))
            .filter(|&(x, y)| (0..3).all(|ch| overlay.get(x, y, ch) == rgb[ch]))
            .count()
    };
    let m = clip::model();
    let fe = constraints_for_frame(
        m,
        &constraint_vertices(m),
        &c.track,
        1,
        0,
        &Edit::single(Attribute::WaistGirth, 20.0),
    )
    .unwrap()
    .unwrap();
    let (red, green) = (count([1.0, 0.0, 0.0]), count([0.0, 1.0, 0.0]));
    println!(
        "overlay: {} constraints, {red} red px, {green} green px",
        fe.constraints.src.len()
    );
    assert!(red >= fe.constraints.src.len() && green >= fe.constraints.src.len());
}

#[test]
fn bad_track_files_fail_cleanly_with_a_message() {
    let c = small();
    let dir = clip::temp_dir();
    let good = std::fs::read_to_string(&c.track_path).unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let json: serde_json::Value = serde_json::from_str(&good).unwrap();
    let with = |k: &str, v: serde_json::Value| {
        let mut j = json.clone();
        j[k] = v;
        serde_json::to_string(&j).unwrap()
    };
    let cases = [
        (
            "missing",
            dir.join("nope.brtrack").to_str().unwrap().to_string(),
        ),
        ("corrupt", write("corrupt.brtrack", "this is not a track")),
        (
            "truncated",
            write("truncated.brtrack", &good[..good.len() / 2]),
        ),
        (
            "wrong version",
            write("version.brtrack", &with("version", 99.into())),
        ),
        (
            "wrong model",
            write("model.brtrack", &with("model_hash", "0123abcd".into())),
        ),
        ("empty path", String::new()),
    ];
    let i = instance(c, Depth::F32, 4);
    i.set_double("waist_girth", 20.0);
    let src = c.image(0, Depth::F32, 4);
    for (what, path) in &cases {
        i.set_string("trackFile", path);
        let mut out = Img::new(Depth::F32, 4, c.window(1.0));
        let s = i.render(1.0, 1.0, c.window(1.0), &src, None, &mut out);
        let msg = i.persistent_message();
        println!("{what}: status {s}, message {msg:?}");
        assert_eq!(s, stat::FAILED, "{what}");
        assert!(
            msg.as_deref()
                .is_some_and(|m| m.starts_with("Body Reshape:")),
            "{what}: {msg:?}"
        );
    }
    i.set_string("trackFile", c.track_path.to_str().unwrap());
    assert_eq!(
        i.persistent_message(),
        None,
        "fixing the parameter clears the message"
    );
    render(&i, c, 0, &src, 1.0);
    // A view the track does not have.
    i.set_int("view", 2);
    let mut out = Img::new(Depth::F32, 4, c.window(1.0));
    assert_eq!(
        i.render(1.0, 1.0, c.window(1.0), &src, None, &mut out),
        stat::FAILED
    );
    let msg = i.persistent_message().unwrap_or_default();
    assert!(
        msg.contains("view 2 requested but the track has 1 view"),
        "{msg}"
    );
    i.set_int("view", 1);
    render(&i, c, 0, &src, 1.0);
    assert_eq!(
        i.persistent_message(),
        None,
        "a good render clears the message"
    );
}

#[test]
fn negative_row_bytes_render_the_same() {
    let c = small();
    let i = instance(c, Depth::U16, 4);
    i.set_double("waist_girth", 20.0);
    let src = c.image(0, Depth::U16, 4);
    let up = render(&i, c, 0, &src, 1.0);
    let mut flipped_src = src.clone();
    flipped_src.negative_row_bytes = true;
    let flipped_src = src.convert_layout_into(flipped_src);
    let mut out = Img::new(Depth::U16, 4, c.window(1.0));
    out.negative_row_bytes = true;
    assert_eq!(
        i.render(1.0, 1.0, c.window(1.0), &flipped_src, None, &mut out),
        stat::OK
    );
    assert_eq!(max_diff(&out, &up), 0.0);
    assert!(
        out.data != up.data,
        "the rows really are stored the other way round"
    );
}

/// Bilinear sample of RGB at canonical point `q` (pixel centres at +0.5).
fn sample(img: &Img, q: [f64; 2], ch: usize) -> f64 {
    let (x, y) = (q[0] - 0.5, q[1] - 0.5);
    let (x0, y0) = (x.floor() as i32, y.floor() as i32);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |x: i32, y: i32| {
        let x = x.clamp(img.bounds[0], img.bounds[2] - 1);
        let y = y.clamp(img.bounds[1], img.bounds[3] - 1);
        img.get(x, y, ch) as f64
    };
    let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
    let bottom = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Mean RGB difference, over the constraints of `view` that move by more than 1 px, between
/// the output near each target and the source at the matching point near its tracked
/// position: the backward MLS map carries the source at s_i to t_i (README, MLS warp).
fn constraint_error(c: &Clip, view: usize, edit: &Edit, src: &Img, out: &Img) -> f64 {
    let m = clip::model();
    let fe = constraints_for_frame(m, &constraint_vertices(m), &c.track, 1, view, edit)
        .unwrap()
        .unwrap();
    let (mut sum, mut n) = (0.0, 0);
    for (s, t) in fe.constraints.src.iter().zip(&fe.constraints.dst) {
        let d = [(s[0] - t[0]) as f64, (s[1] - t[1]) as f64];
        if d[0].hypot(d[1]) <= 1.0 {
            continue;
        }
        let (x, y) = (t[0].floor() as i32, t[1].floor() as i32);
        let q = [x as f64 + 0.5 + d[0], y as f64 + 0.5 + d[1]];
        sum += (0..3)
            .map(|ch| (out.get(x, y, ch) as f64 - sample(src, q, ch)).abs())
            .sum::<f64>()
            / 3.0;
        n += 1;
    }
    assert!(n >= 10, "view {view}: {n} moving constraints");
    sum / n as f64
}

#[test]
fn each_view_of_a_multi_view_track_warps_with_its_camera() {
    let opts = SynthOptions {
        views: 2,
        frames: 1,
        width: 640,
        height: 360,
        ..SynthOptions::default()
    };
    let views = clip::views("two-views", &opts);
    let edit = Edit::single(Attribute::WaistGirth, 20.0);
    for c in &views {
        let src = c.image(0, Depth::F32, 4);
        let i = instance(c, Depth::F32, 4);
        i.set_double("waist_girth", 20.0);
        let rendered = |view: usize| {
            i.set_int("view", view as i32 + 1);
            render(&i, c, 0, &src, 1.0)
        };
        let (right, wrong) = (rendered(c.view), rendered(1 - c.view));
        // Constraint residuals with this view's camera: of the right render, of the render
        // with the other camera, and of the unwarped source.
        let e_right = constraint_error(c, c.view, &edit, &src, &right);
        let e_wrong = constraint_error(c, c.view, &edit, &src, &wrong);
        let e_none = constraint_error(c, c.view, &edit, &src, &src);
        println!(
            "view {}: constraint residual {e_right:.4} (other camera {e_wrong:.4}, no warp {e_none:.4})",
            c.view
        );
        assert!(e_right < 0.1 * e_wrong.min(e_none), "view {}", c.view);
    }
}

/// A CPU instance on a copy of `c`'s true track with a pin at the head at `frame` (written to
/// `name`), and that track.
fn head_pinned(c: &Clip, frame: i64, name: &str) -> (Instance, bodyreshape_core::trackfile::Track) {
    use bodyreshape_core::model::skeleton::joint;
    let mut track = c.track.clone();
    track.pins =
        bodyreshape_core::eval::pins_from_truth(clip::model(), &track, frame, 0, &[joint::HEAD])
            .unwrap();
    let path = clip::temp_dir().join(name);
    track.write(&path).unwrap();
    let i = instance(c, Depth::F32, 4);
    assert_eq!(i.set_string("trackFile", path.to_str().unwrap()), stat::OK);
    (i, track)
}

/// Whether pixel (x, y) (rows down) is inside `c`'s matte at `frame`.
fn in_matte(c: &Clip, frame: i64) -> impl Fn(i64, i64) -> bool + '_ {
    let mask = &c.mask[(frame - 1) as usize];
    move |x, y| {
        x >= 0
            && y >= 0
            && (x as usize) < c.width
            && (y as usize) < c.height
            && mask[y as usize * c.width + x as usize] != 0
    }
}

/// Body Reshape's overlay is read-only: it draws the tracked model's outline along the
/// actor's silhouette, a marker per joint and the frame's pins, and leaves the pen to the host.
#[test]
fn overlay_draws_the_track_and_its_pins_read_only() {
    use bodyreshape_tests::host::interact::Pen;
    let c = small();
    let frame = 3;
    let (i, track) = head_pinned(c, frame, "reshape-overlay.track");
    let overlay = i.overlay().expect("Body Reshape has an overlay");
    let (s, calls) = overlay.draw(frame as f64, 1.0);
    assert_eq!(s, stat::OK, "{:?}", i.messages());
    assert_eq!(calls.iter().filter(|d| d.primitive == 2).count(), 15);
    // Outline segment ends lie on the silhouette's boundary: the four pixels around each
    // lattice point are not all inside or all outside the actor's matte.
    let inside = in_matte(c, frame);
    let outline: Vec<[f64; 2]> = calls
        .iter()
        .filter(|d| d.colour == [1.0, 1.0, 0.0, 1.0])
        .flat_map(|d| d.points.clone())
        .collect();
    let on_edge = outline
        .iter()
        .filter(|p| {
            let (x, y) = (p[0] as i64, c.height as i64 - p[1] as i64);
            let n = [(x - 1, y - 1), (x, y - 1), (x - 1, y), (x, y)]
                .iter()
                .filter(|&&(a, b)| inside(a, b))
                .count();
            n > 0 && n < 4
        })
        .count();
    println!(
        "Body Reshape overlay: {} outline points, {on_edge} on the matte's boundary",
        outline.len()
    );
    assert!(outline.len() > 100);
    assert!(on_edge as f64 >= 0.95 * outline.len() as f64);
    let pin = track.pins[0].image;
    let at = [pin[0], c.height as f64 - pin[1]];
    assert!(calls.iter().any(|d| d.colour == [0.2, 0.9, 1.0, 1.0]
        && d.points
            .iter()
            .any(|p| (p[0] - at[0]).hypot(p[1] - at[1]) < 1e-9)));
    assert_eq!(
        overlay.pen(Pen::Down, frame as f64, at, 1.0),
        stat::REPLY_DEFAULT
    );
    assert_eq!(
        overlay.pen(Pen::Up, frame as f64, at, 1.0),
        stat::REPLY_DEFAULT
    );
    // Outside the track there is nothing to draw.
    let (s, calls) = overlay.draw(40.0, 1.0);
    assert_eq!((s, calls.len()), (stat::OK, 0));
}

/// Without the Draw Suite the overlay draws with OpenGL in the host's current context (here an
/// offscreen Mesa one, as Natron gives): the outline's pixels lie along the actor's silhouette
/// and the pin's cross is drawn at the pin.
#[test]
fn overlay_draws_with_opengl_where_the_host_has_no_draw_suite() {
    use bodyreshape_tests::host::gl::GlContext;
    let c = small();
    let gl = match GlContext::new(c.width, c.height) {
        Ok(gl) => gl,
        Err(e) if std::env::var_os("BODYRESHAPE_REQUIRE_GL").is_none() => {
            println!("skipped: no offscreen OpenGL ({e})");
            return;
        }
        Err(e) => panic!("no offscreen OpenGL: {e}"),
    };
    let frame = 4;
    let (i, track) = head_pinned(c, frame, "reshape-overlay-gl.track");
    let overlay = i.overlay().unwrap();
    assert_eq!(
        overlay.draw_gl(frame as f64, 1.0),
        stat::OK,
        "{:?}",
        i.messages()
    );
    let px = gl.pixels().unwrap();
    // Canonical y is up; the matte's rows go down.
    let inside = in_matte(c, frame);
    let (mut yellow, mut near, mut cyan_at_pin) = (0, 0, 0);
    let pin = track.pins[0].image;
    for gy in 0..c.height {
        for x in 0..c.width {
            let p = &px[(gy * c.width + x) * 4..][..4];
            let y = (c.height - 1 - gy) as i64;
            if p[0] > 200 && p[1] > 200 && p[2] < 60 {
                yellow += 1;
                let edge = (-1..=1).any(|dy| (-1..=1).any(|dx| inside(x as i64 + dx, y + dy)))
                    && (-1..=1).any(|dy| (-1..=1).any(|dx| !inside(x as i64 + dx, y + dy)));
                near += edge as usize;
            }
            let d = (x as f64 + 0.5 - pin[0]).hypot(y as f64 + 0.5 - pin[1]);
            if p[0] < 100 && p[1] > 180 && p[2] > 200 && d <= 7.0 {
                cyan_at_pin += 1;
            }
        }
    }
    println!("OpenGL overlay: {yellow} outline pixels, {near} on the silhouette's edge, {cyan_at_pin} pin pixels");
    assert!(yellow > 100, "{yellow} outline pixels");
    assert!(
        near as f64 >= 0.9 * yellow as f64,
        "{near} of {yellow} on the edge"
    );
    assert!(cyan_at_pin >= 8, "{cyan_at_pin} pin pixels");
}
