//! The track file: exact round trips, strict reading, atomic writing, and a reader that never
//! panics on arbitrary bytes.

use bodyreshape_core::camera::Camera;
use bodyreshape_core::model::{Pose, POSE_DOFS};
use bodyreshape_core::trackfile::{FrameTrack, Link, Pin, Track, TrackError, ViewFit};
use proptest::prelude::*;

const HASH: &str = "b0b6fa58b55d30ce1672abeefdf6bdee58d8292ace4b271b7e76bc7199fa2cd7";

fn sample_track(frames: usize, views: usize) -> Track {
    let cams = (0..views)
        .map(|v| {
            if views == 1 {
                Camera::ScaledOrthographic {
                    scale: 147.8,
                    principal: [320.0, 208.8],
                    image_size: [640, 360],
                }
            } else {
                let a = v as f64;
                Camera::look_at(
                    [4.5 * a.sin(), 0.3, 4.5 * a.cos()],
                    [0.0; 3],
                    [0.0, 1.0, 0.0],
                    720.0,
                    [640, 360],
                )
            }
        })
        .collect();
    let mut t = Track::new(
        HASH,
        cams,
        (0..20).map(|k| (k as f64).sin() / 3.0).collect(),
        25.0,
    );
    t.first_frame = 1;
    t.last_frame = frames as i64;
    t.frames = (0..frames)
        .map(|i| {
            let mut p = Pose::default();
            for (k, v) in p.0.iter_mut().enumerate() {
                *v = ((i * 31 + k * 7) as f64 * 0.013).sin() * 0.7;
            }
            FrameTrack {
                frame: i as i64 + 1,
                pose: p,
                views: vec![
                    ViewFit {
                        fit_error: 0.1 * i as f64,
                        confident: i % 5 != 0,
                    };
                    views
                ],
            }
        })
        .collect();
    t.pins.push(Pin {
        frame: 3,
        view: 0,
        vertex: 4242,
        image: [100.25, 80.5],
    });
    t.links.push(Link {
        view: 0,
        from_frame: 4,
        from_feature: 17,
        to_frame: 6,
        to_feature: 90,
    });
    t
}

fn tmp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("br-track-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn write_then_read_round_trips_exactly() {
    for views in [1, 4] {
        let t = sample_track(40, views);
        let dir = tmp_dir(&format!("rt{views}"));
        let p = dir.join("a.track");
        t.write(&p).unwrap();
        let back = Track::read(&p, Some(HASH)).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.frame(7).unwrap().frame, 7);
        assert!(back.frame(99).is_none());
        // Nothing but the track is left in the folder.
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

fn err(text: &str) -> TrackError {
    Track::from_json(text, Some(HASH)).unwrap_err()
}

fn edit(f: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut v: serde_json::Value =
        serde_json::from_str(&sample_track(10, 1).to_json().unwrap()).unwrap();
    f(&mut v);
    v.to_string()
}

#[test]
fn bad_files_give_errors_that_name_the_problem() {
    let good = sample_track(10, 1).to_json().unwrap();
    let e = err(&edit(|v| v["version"] = 2.into()));
    assert_eq!(
        e,
        TrackError::Version {
            found: 2,
            expected: 1
        }
    );
    assert!(e.to_string().contains("version 2"));

    let e = err(&edit(|v| v["format"] = "something-else".into()));
    assert!(matches!(e, TrackError::NotATrack(_)), "{e}");

    let other = "0".repeat(64);
    let e = Track::from_json(&good, Some(&other)).unwrap_err();
    assert!(matches!(e, TrackError::ModelMismatch { .. }));
    assert!(e.to_string().contains("re-track"));

    let e = err(&good[..good.len() / 2]);
    assert!(matches!(e, TrackError::Truncated(_)), "{e}");
    assert!(e.to_string().contains("truncated"));

    let e = err(&good.replacen("\"pose\":[", "\"pose\":[x", 1));
    assert!(matches!(e, TrackError::Corrupt(_)), "{e}");

    // JSON has no NaN: a null where a number belongs is corrupt; the writer refuses NaN.
    let e = err(&edit(|v| {
        v["frames"][2]["pose"][5] = serde_json::Value::Null
    }));
    assert!(matches!(e, TrackError::Corrupt(_)), "{e}");
    let mut nan = sample_track(10, 1);
    nan.frames[3].pose.0[9] = f64::NAN;
    let e = nan.to_json().unwrap_err();
    assert!(
        e.to_string()
            .contains("frame 4: pose parameter 9 (neck.x) is not finite"),
        "{e}"
    );
    let mut nan_shape = sample_track(10, 1);
    nan_shape.shape[2] = f64::INFINITY;
    assert!(nan_shape
        .to_json()
        .unwrap_err()
        .to_string()
        .contains("shape coefficient 2"));

    let e = err(&edit(|v| {
        let f = v["frames"].as_array_mut().unwrap();
        f.swap(3, 4);
    }));
    assert!(
        e.to_string()
            .contains("frames out of order: entry 4 is frame 4 after frame 5"),
        "{e}"
    );

    let e = err(&edit(|v| v["frames"][9]["frame"] = 11.into()));
    assert!(e.to_string().contains("outside the range"), "{e}");

    let e = err(&edit(|v| v["frames"][1]["views"] = serde_json::json!([])));
    assert!(e.to_string().contains("fits for 0 views"), "{e}");

    let e = err(&edit(|v| {
        v["frames"][1]["pose"] = serde_json::json!([0.0, 1.0])
    }));
    assert!(matches!(e, TrackError::Corrupt(_)), "{e}");

    let e = err(&edit(|v| v["views"][0]["scale"] = (-3.0).into()));
    assert!(e.to_string().contains("view 0"), "{e}");

    let e = err(&edit(|v| v["surprise"] = 1.into()));
    assert!(matches!(e, TrackError::Corrupt(_)), "{e}");

    let e = Track::read(std::path::Path::new("/nonexistent/x.track"), None).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/x.track"));
}

#[test]
fn a_failed_write_keeps_the_old_track() {
    let dir = tmp_dir("atomic");
    let p = dir.join("b.track");
    let t = sample_track(5, 1);
    t.write(&p).unwrap();
    let before = std::fs::read(&p).unwrap();
    let mut bad = t.clone();
    bad.frames[0].pose.0[0] = f64::NAN;
    assert!(bad.write(&p).is_err());
    assert_eq!(std::fs::read(&p).unwrap(), before);
    // Writing into a folder that does not exist fails cleanly too.
    assert!(t.write(&dir.join("missing/c.track")).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

fn arb_track() -> impl Strategy<Value = Track> {
    (
        1usize..4,
        proptest::collection::vec(-1e6f64..1e6, 0..24),
        proptest::collection::vec(
            (
                proptest::array::uniform28(any::<f64>()),
                0.0f64..1e9,
                any::<bool>(),
            ),
            0..30,
        ),
        -1000i64..1000,
    )
        .prop_map(|(views, shape, frames, first)| {
            let mut t = sample_track(1, views);
            t.shape = shape;
            t.pins.clear();
            t.links.clear();
            t.first_frame = first;
            t.last_frame = first + frames.len() as i64;
            t.frames = frames
                .into_iter()
                .enumerate()
                .map(|(i, (pose, err, ok))| FrameTrack {
                    frame: first + i as i64,
                    pose: Pose(pose.map(|v| if v.is_finite() { v } else { 0.5 })),
                    views: vec![
                        ViewFit {
                            fit_error: err,
                            confident: ok,
                        };
                        views
                    ],
                })
                .collect();
            t
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn round_trips_are_bit_exact(t in arb_track()) {
        let text = t.to_json().unwrap();
        let back = Track::from_json(&text, Some(HASH)).unwrap();
        for (a, b) in back.frames.iter().zip(&t.frames) {
            for k in 0..POSE_DOFS {
                prop_assert_eq!(a.pose.0[k].to_bits(), b.pose.0[k].to_bits());
            }
        }
        prop_assert_eq!(back, t);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = Track::from_json(&text, Some(HASH));
    }

    #[test]
    fn damaged_tracks_never_panic(cut in 0usize..4000, flip in 0usize..4000, byte in any::<u8>()) {
        let mut text = sample_track(12, 2).to_json().unwrap().into_bytes();
        let n = text.len();
        text[flip % n] = byte;
        text.truncate(cut.max(1) % n + 1);
        let _ = Track::from_json(&String::from_utf8_lossy(&text), Some(HASH));
    }
}
