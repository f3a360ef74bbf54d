//! `bodyreshape reshape` and `bodyreshape demo`: the warped matte of a +20 cm waist edit takes
//! the edited body's silhouette; float (EXR) and 8-bit sequences agree; the background stays;
//! bad input names the problem; the demo writes every output it promises.

use bodyreshape_core::edit::posed_pair;
use bodyreshape_core::model::{Attribute, BodyModel, Edit};
use bodyreshape_core::render;
use bodyreshape_core::trackfile::Track;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bodyreshape"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> String {
    let o = bin(args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// A folder `name`, not yet made, in a temporary directory removed with it.
struct Scratch {
    path: PathBuf,
    _dir: tempfile::TempDir,
}

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

fn tmp(name: &str) -> Scratch {
    let dir = tempfile::Builder::new()
        .prefix("br-reshape-")
        .tempdir()
        .unwrap();
    Scratch {
        path: dir.path().join(name),
        _dir: dir,
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn model() -> BodyModel {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    BodyModel::load(&root.join(bodyreshape_core::model::DEFAULT_MODEL_FILE)).unwrap()
}

/// A 6-frame 320×180 walk with exact mattes.
fn clip(name: &str) -> Scratch {
    let d = tmp(name);
    ok(&[
        "synth",
        "--frames",
        "6",
        "--size",
        "320x180",
        "--seed",
        "3",
        "-o",
        s(&d),
    ]);
    d
}

fn inside(p: &Path) -> Vec<bool> {
    let img = image::open(p).unwrap().to_luma32f();
    img.pixels().map(|p| p.0[0] >= 0.5).collect()
}

fn iou(a: &[bool], b: &[bool]) -> f64 {
    let i = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let u = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
    i as f64 / u as f64
}

#[test]
fn warped_matte_takes_the_edited_silhouette() {
    let d = clip("matte");
    let out = d.join("waist");
    let report = ok(&[
        "reshape",
        "--frames",
        s(&d.join("masks")),
        "--track",
        s(&d.join("truth.track")),
        "--set",
        "waist=+20",
        "--backend",
        "cpu",
        "-o",
        s(&out),
    ]);
    let r: serde_json::Value = serde_json::from_str(&report).unwrap();
    assert_eq!(r["reshaped"], 6);
    let m = model();
    let track = Track::read(&d.join("truth.track"), Some(m.hash())).unwrap();
    let cam = &track.views[0];
    let edit = Edit::single(Attribute::WaistGirth, 20.0);
    for f in &track.frames {
        let name = format!("{:04}.png", f.frame);
        let (_, dst) = posed_pair(&m, &track.shape, &f.pose, &edit);
        let want = render::rasterize_view(cam, &render::project(cam, &dst), &m.triangles).mask();
        let want: Vec<bool> = want.iter().map(|&v| v > 0).collect();
        let before = iou(&inside(&d.join("masks").join(&name)), &want);
        let after = iou(&inside(&out.join(&name)), &want);
        println!(
            "frame {}: IoU with the edited body {before:.3} → {after:.3}",
            f.frame
        );
        assert!(
            after > before + 0.02,
            "frame {}: {before} → {after}",
            f.frame
        );
        assert!(after >= 0.93, "frame {}: {after}", f.frame);
    }
}

#[test]
fn float_and_8bit_sequences_agree_and_the_background_stays() {
    let d = clip("depth");
    let (frames, track) = (d.join("frames"), d.join("truth.track"));
    // A zero edit is the identity: it converts the clip to EXR unchanged.
    let exr = d.join("exr");
    ok(&[
        "reshape",
        "--frames",
        s(&frames),
        "--track",
        s(&track),
        "--set",
        "hip=0",
        "--format",
        "exr",
        "-o",
        s(&exr),
    ]);
    let edit = [
        "--set",
        "muscularity=+20",
        "--set",
        "waist=+10",
        "--backend",
        "cpu",
    ];
    let (o8, of) = (d.join("o8"), d.join("of"));
    let run = |src: &Path, out: &Path| {
        let mut a = vec![
            "reshape",
            "--frames",
            s(src),
            "--track",
            s(&track),
            "-o",
            s(out),
        ];
        a.extend(edit);
        ok(&a);
    };
    run(&frames, &o8);
    run(&exr, &of);
    for i in 1..=6 {
        let name = format!("{i:04}");
        let a = image::open(o8.join(&name).with_extension("png"))
            .unwrap()
            .to_rgba8();
        let b = image::open(of.join(&name).with_extension("exr"))
            .unwrap()
            .to_rgba32f();
        let src = image::open(frames.join(&name).with_extension("png"))
            .unwrap()
            .to_rgba8();
        let mut worst: f32 = 0.0;
        let mut changed = 0;
        for ((p, q), o) in a.pixels().zip(b.pixels()).zip(src.pixels()) {
            for c in 0..3 {
                worst = worst.max((p.0[c] as f32 - q.0[c] * 255.0).abs());
            }
            changed += (p != o) as usize;
        }
        // 8-bit rounds each bilinear tap's result once: at most one level apart.
        assert!(
            worst <= 1.0 + 1e-3,
            "frame {i}: 8-bit vs float {worst} levels"
        );
        assert!(changed > 100, "frame {i}: only {changed} pixels changed");
        // Columns beyond two body widths of the matte are untouched.
        let m = inside(&d.join("masks").join(&name).with_extension("png"));
        let w = a.width() as usize;
        let cols: Vec<usize> = (0..w)
            .filter(|x| m.iter().skip(*x).step_by(w).any(|b| *b))
            .collect();
        let (lo, hi) = (cols[0], *cols.last().unwrap());
        let far = 2 * (hi - lo);
        for (x, y, p) in a.enumerate_pixels() {
            let x = x as usize;
            if x + far < lo || x > hi + far {
                assert_eq!(p, src.get_pixel(x as u32, y), "background moved at {x},{y}");
            }
        }
    }
}

#[test]
fn bad_input_names_the_problem() {
    let d = clip("bad");
    let track = d.join("truth.track");
    let err = |a: &[&str]| {
        let o = bin(a);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let missing = d.join("nope");
    let e = err(&[
        "reshape",
        "--frames",
        s(&missing),
        "--track",
        s(&track),
        "--set",
        "waist=5",
        "-o",
        s(&d.join("o")),
    ]);
    assert!(
        e.contains(s(&missing)) && e.contains("frames folder"),
        "{e}"
    );
    let e = err(&[
        "reshape",
        "--frames",
        s(&d.join("frames")),
        "--track",
        s(&track),
        "--set",
        "belly=5",
        "-o",
        s(&d.join("o")),
    ]);
    assert!(e.contains("unknown attribute `belly`"), "{e}");
    let e = err(&[
        "reshape",
        "--frames",
        s(&d.join("frames")),
        "--track",
        s(&d.join("frames/0001.png")),
        "--set",
        "waist=5",
        "-o",
        s(&d.join("o")),
    ]);
    assert!(e.contains("track file") && e.contains("0001.png"), "{e}");
    // Frames of another size than the track's camera.
    let small = d.join("small");
    std::fs::create_dir_all(&small).unwrap();
    image::RgbImage::new(100, 50)
        .save(small.join("0001.png"))
        .unwrap();
    let e = err(&[
        "reshape",
        "--frames",
        s(&small),
        "--track",
        s(&track),
        "--set",
        "waist=5",
        "-o",
        s(&d.join("o")),
    ]);
    assert!(e.contains("100×50") && e.contains("320×180"), "{e}");
    // Frames outside the track are copied, and counted.
    let shifted = d.join("shifted");
    let r = ok(&[
        "reshape",
        "--frames",
        s(&d.join("frames")),
        "--track",
        s(&track),
        "--set",
        "waist=5",
        "--first-frame",
        "4",
        "-o",
        s(&shifted),
    ]);
    let r: serde_json::Value = serde_json::from_str(&r).unwrap();
    assert_eq!(
        (r["reshaped"].as_u64(), r["copied_outside_track"].as_u64()),
        (Some(3), Some(3))
    );
    let a = std::fs::read(d.join("frames/0006.png")).unwrap();
    let b = image::open(shifted.join("0006.png")).unwrap().to_rgb8();
    assert_eq!(image::load_from_memory(&a).unwrap().to_rgb8(), b);
}

#[test]
fn demo_writes_every_output() {
    let d = tmp("demo");
    let text = ok(&["demo", "--frames", "4", "--no-bundle", "-o", s(&d)]);
    assert!(
        text.contains("silhouette IoU") && text.contains("joint error"),
        "{text}"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("summary.txt")).unwrap(),
        text
    );
    let m = model();
    let fit = Track::read(&d.join("fit.track"), Some(m.hash())).unwrap();
    assert_eq!((fit.first_frame, fit.last_frame), (1, 4));
    for preset in ["muscularity+20", "waist+20", "height+10"] {
        let n = std::fs::read_dir(d.join("reshaped").join(preset))
            .unwrap()
            .count();
        assert_eq!(n, 4, "{preset}");
    }
    let sheet = image::open(d.join("contact-sheet.png")).unwrap();
    assert_eq!((sheet.width(), sheet.height()), (3 * 320, 9 * 180));
    use image::AnimationDecoder;
    let gif = std::io::BufReader::new(std::fs::File::open(d.join("before-after.gif")).unwrap());
    let frames = image::codecs::gif::GifDecoder::new(gif)
        .unwrap()
        .into_frames()
        .count();
    assert_eq!(frames, 4);
}
