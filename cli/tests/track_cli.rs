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

/// `bodyreshape track` on the clip in folder `d` (4 keyframes), with `extra` arguments.
fn track_clip(d: &str, extra: &[&str]) -> std::process::Output {
    let (frames, masks) = (format!("{d}/frames"), format!("{d}/masks"));
    let args = [
        "track",
        "--frames",
        &frames,
        "--masks",
        &masks,
        "--keyframes",
        "4",
    ];
    run(&[&args[..], extra].concat())
}

/// `bodyreshape eval track --json` of `track` against the truth and mattes of the clip in `d`.
fn eval_clip(d: &str, track: &str) -> std::process::Output {
    let (truth, masks) = (format!("{d}/truth.track"), format!("{d}/masks"));
    run(&[
        "eval", "track", "--track", track, "--truth", &truth, "--masks", &masks, "--json",
    ])
}

/// `bodyreshape synth` of a 320×180 clip with 1 px matte noise into `d`, with `extra` options.
fn synth(d: &str, extra: &[&str]) {
    let base = ["synth", "--size", "320x180", "--mask-noise", "1", "-o", d];
    let out = run(&[&base[..], extra].concat());
    assert_ok(&out);
}

/// Fails with the command's stderr unless it succeeded.
fn assert_ok(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("br-track-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Seed 7: its automatic track is off at the start (frame 2 1.92 px; pinned 0.97 px), so the
/// pins have something to pull. Seed 3's was 6.74 px until settling counted the steps it
/// takes (1.13 px since, pinned 0.95 px); seed 6's worst frame was 1.06 px once the contour
/// term lost its half pixel, and seven pins only took it to 0.87 px.
#[test]
fn tracks_a_synthetic_walk_and_evaluates_it() {
    let dir = tmp("walk");
    let d = dir.to_str().unwrap();
    synth(d, &["--motion", "walk", "--frames", "8", "--seed", "7"]);
    let fit = format!("{d}/fit.track");
    let out = track_clip(d, &["-o", &fit]);
    assert_ok(&out);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["frames"], 8);
    assert!(summary["stages"]["local"].as_f64().unwrap() > 0.0);
    let out = eval_clip(d, &fit);
    assert_ok(&out);
    let ev: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(ev["frames"].as_array().unwrap().len(), 8);
    let iou = ev["mean_iou_truth"].as_f64().unwrap();
    let joints = ev["joint_mean_pct_height"].as_f64().unwrap();
    assert!(iou > 0.75, "mean IoU against the true silhouette {iou}");
    assert!(joints < 6.0, "mean joint error {joints} % of body height");
    pins_pull_the_pinned_frame_to_the_truth(d, &ev);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Joint error (px) of frame `f` in an `eval track` report.
fn frame_error(ev: &serde_json::Value, f: i64) -> f64 {
    ev["frames"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["frame"] == f)
        .unwrap()["joint_mean_px"]
        .as_f64()
        .unwrap()
}

/// Re-track the clip in `d` with seven pins (`joint::PIN_SET`: the vertices nearest the head,
/// elbows, knees and ankles, where the truth projects them) at the frame after the first that
/// the unpinned fit (`ev`) has worst: that frame's joint error must drop well below the
/// unpinned fit's, the pins must be kept in the track file, and a bad pin is named.
fn pins_pull_the_pinned_frame_to_the_truth(d: &str, ev: &serde_json::Value) {
    use bodyreshape_core::model::{skeleton::joint, BodyModel};
    use bodyreshape_core::trackfile::Track;
    let model = BodyModel::from_bytes(include_bytes!("../../resources/body-model.brm")).unwrap();
    let truth = Track::read(format!("{d}/truth.track").as_ref(), None).unwrap();
    let frame = (2..=8)
        .max_by(|&a, &b| frame_error(ev, a).total_cmp(&frame_error(ev, b)))
        .unwrap();
    let pins =
        bodyreshape_core::eval::pins_from_truth(&model, &truth, frame, 0, &joint::PIN_SET).unwrap();
    let pin_file = format!("{d}/pins.json");
    std::fs::write(&pin_file, serde_json::to_string(&pins).unwrap()).unwrap();
    let pinned = format!("{d}/pinned.track");
    let out = track_clip(d, &["--pins", &pin_file, "-o", &pinned]);
    assert_ok(&out);
    assert_eq!(Track::read(pinned.as_ref(), None).unwrap().pins.len(), 7);
    let out = eval_clip(d, &pinned);
    let ev_pinned: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (before, after) = (frame_error(ev, frame), frame_error(&ev_pinned, frame));
    println!("frame {frame} joint error: {before:.2} px unpinned, {after:.2} px pinned");
    assert!(
        after < 0.8 * before,
        "pins at frame {frame}: {before} → {after} px"
    );
    // Re-tracking the unpinned fit forward from the pinned frame fits the pins there and
    // leaves the earlier frames as they were.
    let fit = format!("{d}/fit.track");
    let re = format!("{d}/retracked.track");
    let out = track_clip(
        d,
        &[
            "--retrack",
            &fit,
            "--from",
            &frame.to_string(),
            "--pins",
            &pin_file,
            "-o",
            &re,
        ],
    );
    assert_ok(&out);
    let out = eval_clip(d, &re);
    let ev_re: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let again = frame_error(&ev_re, frame);
    println!("frame {frame} joint error re-tracked forward from it: {again:.2} px");
    assert!(again < 0.8 * before, "--retrack: {before} → {again} px");
    let (old, new) = (
        Track::read(fit.as_ref(), None).unwrap(),
        Track::read(re.as_ref(), None).unwrap(),
    );
    let before_pins = frame as usize - 1;
    assert_eq!(old.frames[..before_pins], new.frames[..before_pins]);
    assert_eq!(new.pins.len(), 7);
    let out = track_clip(
        d,
        &[
            "--retrack",
            &fit,
            "--from",
            "5",
            "--direction",
            "between",
            "-o",
            &re,
        ],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs --to FRAME"));
    // A vertex the model does not have is named.
    std::fs::write(
        &pin_file,
        r#"[{"frame": 5, "view": 0, "vertex": 999999, "image": [10, 10]}]"#,
    )
    .unwrap();
    let out = track_clip(d, &["--pins", &pin_file, "-o", &pinned]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("pin 0: vertex 999999"), "{err}");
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
    // A bad σ is named before any frame is read.
    let out = run(&[
        "track",
        "--frames",
        "/x",
        "--masks",
        "/x",
        "--smooth",
        "NaN",
        "-o",
        "/tmp/x.track",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("--smooth must be a finite σ ≥ 0 (frames), not NaN"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bench_track_reports_seconds_per_frame_per_stage() {
    let out = run(&[
        "bench", "track", "--json", "--count", "3", "--size", "200x150",
    ]);
    assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], 3);
    assert_eq!(v["size"], serde_json::json!([200, 150]));
    let stages = &v["stages_seconds_per_frame"];
    for s in [
        "features",
        "keyframes",
        "local",
        "global",
        "repair",
        "turns",
        "smoothing",
    ] {
        assert!(stages[s].as_f64().is_some(), "stage {s} missing: {v}");
    }
    assert!(stages["local"].as_f64().unwrap() > 0.0);
    assert!(stages["smoothing"].as_f64().unwrap() > 0.0);
    assert!(v["seconds_per_frame"].as_f64().unwrap() > 0.0);
}

/// `bodyreshape track --views` on four calibrated views: the 3D joints and the body height
/// come out near the truth (a regression guard on a 6-frame 320×180 clip: 1.2 cm and 0.2 cm
/// measured; issue 6's figures are measured on 48-frame 640×360 clips), and mismatched
/// inputs are named.
#[test]
fn tracks_four_calibrated_views_in_3d() {
    let dir = tmp("views");
    let d = dir.to_str().unwrap();
    synth(d, &["--views", "4", "--frames", "6", "--seed", "1"]);
    let cams = format!("{d}/cameras.json");
    let mut args: Vec<String> = ["track", "--views", &cams, "--keyframes", "3"]
        .map(String::from)
        .to_vec();
    for v in 1..=4 {
        args.extend([
            "--frames".into(),
            format!("{d}/frames/view{v}"),
            "--masks".into(),
            format!("{d}/masks/view{v}"),
        ]);
    }
    let fit = format!("{d}/fit.track");
    let with = |extra: &[&str]| {
        let a: Vec<&str> = args
            .iter()
            .map(String::as_str)
            .chain(extra.iter().copied())
            .collect();
        run(&a)
    };
    let out = with(&["-o", &fit]);
    assert_ok(&out);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["views"], 4);
    let track = bodyreshape_core::trackfile::Track::read(fit.as_ref(), None).unwrap();
    assert_eq!(track.views.len(), 4);
    let out = run(&[
        "eval",
        "track",
        "--track",
        &fit,
        "--truth",
        &format!("{d}/truth.track"),
        "--masks",
        &format!("{d}/masks/view3"),
        "--view",
        "3",
    ]);
    assert_ok(&out);
    let ev: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let a = &ev["accuracy_3d"];
    let (joints, height) = (
        a["joint_mean_cm"].as_f64().unwrap(),
        a["height_error_cm"].as_f64().unwrap(),
    );
    println!("3D joint error {joints:.2} cm, height error {height:.2} cm");
    assert!(joints < 4.0, "mean 3D joint error {joints} cm");
    assert!(height < 2.0, "height error {height} cm");
    assert!(ev["mean_iou_truth"].as_f64().unwrap() > 0.8, "{ev}");
    // Inputs that do not match are named.
    let (f1, m1) = (format!("{d}/frames/view1"), format!("{d}/masks/view1"));
    let out = run(&[
        "track", "--views", &cams, "--frames", &f1, "--masks", &m1, "-o", &fit,
    ]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("the camera file has 4 views"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pins = format!("{d}/pins.json");
    std::fs::write(
        &pins,
        r#"[{"frame": 2, "view": 4, "vertex": 0, "image": [10, 10]}]"#,
    )
    .unwrap();
    let out = with(&["--pins", &pins, "-o", &fit]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("pin 0: view 4 (the clip has views 0 to 3)"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
