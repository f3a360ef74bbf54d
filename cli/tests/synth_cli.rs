//! `bodyreshape synth`: the written mattes are exactly what the model, posed and projected from
//! `truth.track`, covers; clips are deterministic for a seed.

use bodyreshape_core::model::BodyModel;
use bodyreshape_core::render;
use bodyreshape_core::trackfile::Track;
use std::path::{Path, PathBuf};
use std::process::Command;

fn synth(args: &[&str], out: &Path) {
    let status = Command::new(env!("CARGO_BIN_EXE_bodyreshape"))
        .arg("synth")
        .args(args)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("br-synth-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn model() -> BodyModel {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    BodyModel::load(&root.join(bodyreshape_core::model::DEFAULT_MODEL_FILE)).unwrap()
}

fn mask(p: &Path) -> Vec<u8> {
    image::open(p).unwrap().to_luma8().into_raw()
}

/// Re-project every frame of every view and compare with the written matte.
fn worst_iou(dir: &Path, views: usize) -> f64 {
    let m = model();
    let track = Track::read(&dir.join("truth.track"), Some(m.hash())).unwrap();
    assert_eq!(track.views.len(), views);
    let mut worst: f64 = 1.0;
    for f in &track.frames {
        for (v, cam) in track.views.iter().enumerate() {
            let name = format!("{:04}.png", f.frame);
            let p = if views == 1 {
                dir.join("masks").join(&name)
            } else {
                dir.join("masks").join(format!("view{}", v + 1)).join(&name)
            };
            let written = mask(&p);
            let reprojected = render::silhouette(&m, &f.pose, &track.shape, cam);
            assert!(
                written.iter().filter(|&&x| x != 0).count() > 500,
                "the body is in view"
            );
            worst = worst.min(render::iou(&written, &reprojected));
        }
    }
    worst
}

#[test]
fn monocular_mattes_match_the_reprojected_truth() {
    let dir = tmp("mono");
    synth(
        &[
            "--motion", "walk", "--frames", "10", "--size", "320x180", "--seed", "4",
        ],
        &dir,
    );
    let iou = worst_iou(&dir, 1);
    assert!(iou >= 0.999, "worst IoU {iou}");
    let rgb = image::open(dir.join("frames/0001.png")).unwrap();
    assert_eq!((rgb.width(), rgb.height()), (320, 180));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn multi_view_mattes_match_the_reprojected_truth() {
    let dir = tmp("multi");
    synth(
        &[
            "--motion", "jog", "--views", "4", "--frames", "4", "--size", "320x180", "--seed", "5",
        ],
        &dir,
    );
    let iou = worst_iou(&dir, 4);
    assert!(iou >= 0.999, "worst IoU {iou}");
    let cams: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cameras.json")).unwrap()).unwrap();
    assert_eq!(cams["views"].as_array().unwrap().len(), 4);
    assert_eq!(cams["views"][0]["kind"], "perspective");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn clips_are_deterministic_for_a_seed() {
    let (a, b, c) = (tmp("det-a"), tmp("det-b"), tmp("det-c"));
    let args = [
        "--motion",
        "arms",
        "--frames",
        "3",
        "--size",
        "160x96",
        "--mask-noise",
        "2",
        "--sensor-noise",
        "0.02",
    ];
    synth(&[&args[..], &["--seed", "9"]].concat(), &a);
    synth(&[&args[..], &["--seed", "9"]].concat(), &b);
    synth(&[&args[..], &["--seed", "10"]].concat(), &c);
    for f in ["frames/0002.png", "masks/0002.png", "truth.track"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    assert_ne!(
        std::fs::read(a.join("truth.track")).unwrap(),
        std::fs::read(c.join("truth.track")).unwrap()
    );
    // Mask noise moves edges but keeps the body.
    let m = model();
    let track = Track::read(&a.join("truth.track"), None).unwrap();
    let f = &track.frames[1];
    let exact = render::silhouette(&m, &f.pose, &track.shape, &track.views[0]);
    let noisy = mask(&a.join("masks/0002.png"));
    let iou = render::iou(&exact, &noisy);
    assert!((0.6..0.99).contains(&iou), "noisy matte IoU {iou}");
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn bad_options_fail_cleanly() {
    let out = Command::new(env!("CARGO_BIN_EXE_bodyreshape"))
        .args(["synth", "--motion", "moonwalk", "-o", "/tmp/never"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown motion"));
    let out = Command::new(env!("CARGO_BIN_EXE_bodyreshape"))
        .args(["synth", "--size", "10x10", "-o", "/tmp/never"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
}
