//! `bodyreshape track` and `eval track` on a short synthetic clip through the real binary.
//! The thresholds here guard against regressions; the tracker's acceptance figures (issue 5)
//! are measured on 640×360 clips with `eval` and reported in the README.

use std::path::PathBuf;
use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bodyreshape"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("br-track-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn tracks_a_synthetic_walk_and_evaluates_it() {
    let dir = tmp("walk");
    let d = dir.to_str().unwrap();
    let out = run(&[
        "synth",
        "--motion",
        "walk",
        "--frames",
        "8",
        "--size",
        "320x180",
        "--seed",
        "6",
        "--mask-noise",
        "1",
        "-o",
        d,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fit = format!("{d}/fit.track");
    let out = run(&[
        "track",
        "--frames",
        &format!("{d}/frames"),
        "--masks",
        &format!("{d}/masks"),
        "--keyframes",
        "4",
        "-o",
        &fit,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["frames"], 8);
    assert!(summary["stages"]["local"].as_f64().unwrap() > 0.0);
    let out = run(&[
        "eval",
        "track",
        "--track",
        &fit,
        "--truth",
        &format!("{d}/truth.track"),
        "--masks",
        &format!("{d}/masks"),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ev: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(ev["frames"].as_array().unwrap().len(), 8);
    let iou = ev["mean_iou_truth"].as_f64().unwrap();
    let joints = ev["joint_mean_pct_height"].as_f64().unwrap();
    assert!(iou > 0.75, "mean IoU against the true silhouette {iou}");
    assert!(joints < 6.0, "mean joint error {joints} % of body height");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_inputs_are_named() {
    let dir = tmp("missing");
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    let d = dir.to_str().unwrap();
    let out = run(&[
        "track",
        "--frames",
        &format!("{d}/frames"),
        "--masks",
        &format!("{d}/masks"),
        "-o",
        &format!("{d}/x.track"),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("holds no PNG frames"));
    let out = run(&[
        "track",
        "--frames",
        "/nonexistent/frames",
        "--masks",
        "/x",
        "-o",
        "/tmp/x.track",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/frames"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bench_track_reports_seconds_per_frame_per_stage() {
    let out = run(&[
        "bench", "track", "--json", "--count", "3", "--size", "200x150",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], 3);
    assert_eq!(v["size"], serde_json::json!([200, 150]));
    let stages = &v["stages_seconds_per_frame"];
    for s in ["features", "keyframes", "local", "global"] {
        assert!(stages[s].as_f64().is_some(), "stage {s} missing: {v}");
    }
    assert!(stages["local"].as_f64().unwrap() > 0.0);
    assert!(v["seconds_per_frame"].as_f64().unwrap() > 0.0);
}
