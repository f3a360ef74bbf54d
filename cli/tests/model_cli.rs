//! `bodyreshape model report|build` through the real binary.

use std::process::Command;

fn bodyreshape() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bodyreshape"))
}

/// A temporary directory, removed when dropped.
fn tmp() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("br-cli-")
        .tempdir()
        .unwrap()
}

#[test]
fn report_meets_the_model_acceptance() {
    let dir = tmp();
    let png = dir.path().join("sheet.png");
    let out = bodyreshape()
        .args(["model", "report", "--json", "--png"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(r["vertices"], 13380);
    assert_eq!(r["joints"], 15);
    assert_eq!(r["pose_dofs"], 28);
    assert_eq!(r["pca_components"], 20);
    assert!(r["population"].as_u64().unwrap() >= 2000);
    assert!(r["variance_explained"].as_f64().unwrap() >= 0.97);
    assert!(r["heldout_vertex_rmse_mm"].as_f64().unwrap() <= 5.0);
    assert!(
        r["local_variance_share"].as_f64().unwrap() > 0.05,
        "real local variation"
    );
    assert_eq!(r["attribute_rmse"].as_object().unwrap().len(), 7);
    let checks = r["edit_checks"].as_array().unwrap();
    let names: Vec<&str> = checks
        .iter()
        .map(|c| c["attribute"].as_str().unwrap())
        .collect();
    for a in [
        "height",
        "waist_girth",
        "weight",
        "muscularity",
        "leg_length",
    ] {
        assert!(names.contains(&a), "edit check for {a}");
    }
    for c in checks {
        assert!(c["pass"].as_bool().unwrap(), "{c}");
    }
    let img = image::open(&png).expect("a PNG").to_rgb8();
    assert!(img.width() >= 600 && img.height() >= 800);
    // Both silhouettes and background are present.
    let dark = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(dark > 10_000 && dark < (img.width() * img.height()) as usize / 2);
}

#[test]
fn bad_inputs_fail_with_a_clear_message() {
    let dir = tmp();
    let out = bodyreshape()
        .args(["model", "build", "--assets", "/nonexistent", "--out"])
        .arg(dir.path().join("x.brm"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a MakeHuman asset folder"));

    let junk = dir.path().join("junk.brm");
    std::fs::write(&junk, b"BRMODEL\0\x01\0\0\0garbage").unwrap();
    let out = bodyreshape()
        .args(["model", "report", "--model"])
        .arg(&junk)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("body model"), "{err}");
}
