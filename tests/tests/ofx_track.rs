//! The Body Track node through the real OFX ABI: the offline host loads the built bundle,
//! gives it a synthetic clip at every frame time, presses Track and reads the track file.

use bodyreshape_core::eval;
use bodyreshape_core::trackfile::Track;
use bodyreshape_tests::clip::{self, Clip};
use bodyreshape_tests::host::{
    plugin_ids, stat, track_plugin, Context, Depth, Img, Instance, ProgressCall, CPU_QUERIES,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::OnceLock;

const FRAMES: usize = 10;

/// 320×180, 10 frames (numbered 1..=10), exact mattes.
fn walk() -> &'static Clip {
    static C: OnceLock<Clip> = OnceLock::new();
    C.get_or_init(|| clip::clip("track-walk", 320, 180, FRAMES))
}

fn out_path(name: &str) -> PathBuf {
    let d = clip::temp_dir().join(name);
    std::fs::create_dir_all(&d).unwrap();
    d.join("clip.track")
}

/// A General-context instance with Source (RGB 8-bit) and Matte (alpha 8-bit) frames.
fn general(c: &Clip, path: &Path) -> Instance {
    let i = track_plugin()
        .create(Context::General, Depth::U8, 3, c.rod(), false)
        .expect("createInstance");
    let src = (0..c.rgb.len()).map(|f| c.image(f, Depth::U8, 3)).collect();
    let matte = (0..c.rgb.len()).map(|f| c.image(f, Depth::U8, 1)).collect();
    i.set_frames("Source", 1.0, 25.0, src);
    i.set_frames("Matte", 1.0, 25.0, matte);
    assert_eq!(i.set_string("trackFile", path.to_str().unwrap()), stat::OK);
    i
}

fn iou(c: &Clip, t: &Track) -> eval::TrackEval {
    let matte = |f: i64| c.mask.get((f - 1) as usize).cloned();
    eval::evaluate(clip::model(), t, Some(&c.track), &matte, 0)
}

fn no_temp_files(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

#[test]
fn describes_the_node_in_both_contexts() {
    assert_eq!(
        plugin_ids(),
        ["org.bodyreshape.BodyReshape", "org.bodyreshape.BodyTrack"]
    );
    let p = track_plugin();
    assert_eq!(p.id(), "org.bodyreshape.BodyTrack");
    assert_eq!(p.version(), (1, 0));
    let d = p.descriptor();
    assert_eq!(d.str("OfxPropLabel", 0).as_deref(), Some("Body Track"));
    assert_eq!(
        d.str("OfxImageEffectPluginPropGrouping", 0).as_deref(),
        Some("Transform")
    );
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
    assert_eq!(d.int("OfxImageEffectPropTemporalClipAccess", 0), Some(1));
    assert!(
        matches!(
            d.get("OfxImageEffectPluginPropOverlayInteractV1", 0),
            Some(bodyreshape_tests::host::Value::Ptr(p)) if p != 0
        ),
        "an overlay interact"
    );
    assert_eq!(p.clip_names(Context::Filter), ["Source", "Output"]);
    let mut general = vec!["Source".to_string(), "Output".into(), "Matte".into()];
    general.extend((2..=8).map(|v| format!("View{v}")));
    assert_eq!(p.clip_names(Context::General), general);
    let view = p.clip_props(Context::General, "View2").unwrap();
    assert_eq!(view.int("OfxImageClipPropOptional", 0), Some(1));
    assert_eq!(view.int("OfxImageEffectPropTemporalClipAccess", 0), Some(1));
    for ctx in [Context::Filter, Context::General] {
        let file = p.param_props(ctx, "trackFile").unwrap();
        assert_eq!(
            file.str("OfxParamPropStringMode", 0).as_deref(),
            Some("OfxParamStringIsFilePath")
        );
        assert_eq!(
            file.int("OfxParamPropStringFilePathExists", 0),
            Some(0),
            "a file to save"
        );
        let cams = p.param_props(ctx, "cameraFile").unwrap();
        assert_eq!(cams.int("OfxParamPropStringFilePathExists", 0), Some(1));
        for n in ["wholeRange", "adaptiveSmoothing"] {
            let prm = p.param_props(ctx, n).unwrap();
            assert_eq!(
                prm.str("OfxParamPropType", 0).as_deref(),
                Some("OfxParamTypeBoolean"),
                "{n}"
            );
            assert_eq!(prm.int("OfxParamPropDefault", 0), Some(1), "{n}");
        }
        for (n, def) in [("firstFrame", 1), ("lastFrame", 100), ("keyframes", 20)] {
            let prm = p.param_props(ctx, n).unwrap();
            assert_eq!(
                prm.str("OfxParamPropType", 0).as_deref(),
                Some("OfxParamTypeInteger")
            );
            assert_eq!(prm.int("OfxParamPropDefault", 0), Some(def), "{n}");
        }
        let button = p.param_props(ctx, "track").unwrap();
        assert_eq!(
            button.str("OfxParamPropType", 0).as_deref(),
            Some("OfxParamTypePushButton")
        );
        assert_eq!(button.str("OfxPropLabel", 0).as_deref(), Some("Track"));
        for (n, label) in [
            ("trackForward", "Track Forward"),
            ("trackBackward", "Track Backward"),
            ("trackBetween", "Track Between Pins"),
            ("clearPins", "Clear Frame Pins"),
        ] {
            let b = p.param_props(ctx, n).unwrap();
            assert_eq!(
                b.str("OfxParamPropType", 0).as_deref(),
                Some("OfxParamTypePushButton")
            );
            assert_eq!(b.str("OfxPropLabel", 0).as_deref(), Some(label));
        }
        let editing = p.param_props(ctx, "pinEditing").unwrap();
        assert_eq!(editing.int("OfxParamPropDefault", 0), Some(1));
        let out = p.param_props(ctx, "output").unwrap();
        assert_eq!(out.strs("OfxParamPropChoiceOption"), ["Source", "Overlay"]);
        assert_eq!(out.int("OfxParamPropDefault", 0), Some(0));
    }
    let matte = p.clip_props(Context::General, "Matte").unwrap();
    assert_eq!(matte.int("OfxImageClipPropOptional", 0), Some(0));
    assert_eq!(
        matte.strs("OfxImageEffectPropSupportedComponents"),
        ["OfxImageComponentAlpha", "OfxImageComponentRGBA"]
    );
    let icon = p
        .bundle
        .join("Contents/Resources/org.bodyreshape.BodyTrack.png");
    assert!(icon.is_file(), "{}", icon.display());
}

#[test]
fn track_button_writes_a_track_that_fits_the_mattes() {
    let c = walk();
    let path = out_path("fits");
    let i = general(c, &path);
    let queries = CPU_QUERIES.load(Ordering::SeqCst);
    let t0 = std::time::Instant::now();
    assert_eq!(i.press("track", 1.0), stat::OK, "{:?}", i.messages());
    let secs = t0.elapsed().as_secs_f64();
    assert_eq!(i.persistent_message(), None);
    let t = Track::read(&path, Some(clip::model().hash())).expect("track file reads back");
    assert_eq!((t.first_frame, t.last_frame), (1, FRAMES as i64));
    assert_eq!(t.frames.len(), FRAMES);
    assert_eq!(t.frame_rate, 25.0);
    let e = iou(c, &t);
    println!(
        "Body Track, {FRAMES} frames 320×180: {secs:.1} s; IoU vs mattes mean {:.3} min {:.3}; \
         joint error {:.2} % of height",
        e.mean_iou,
        e.min_iou,
        e.joint_mean_pct_height.unwrap()
    );
    assert!(e.mean_iou >= 0.83, "mean IoU {}", e.mean_iou);
    assert!(e.min_iou >= 0.75, "min IoU {}", e.min_iou);
    no_temp_files(path.parent().unwrap());
    // The host's progress bar: started once, updated with rising fractions up to 1, ended,
    // all from the thread that sent instanceChanged.
    let calls = i.progress_calls();
    let me = std::thread::current().id();
    assert!(calls.iter().all(|(_, t)| *t == me), "progress off-thread");
    assert!(matches!(calls.first(), Some((ProgressCall::Start(_), _))));
    assert_eq!(calls.last().map(|c| &c.0), Some(&ProgressCall::End));
    let updates: Vec<f64> = calls
        .iter()
        .filter_map(|(c, _)| match c {
            ProgressCall::Update(f) => Some(*f),
            _ => None,
        })
        .collect();
    assert!(updates.len() > FRAMES, "{} updates", updates.len());
    assert!(updates.windows(2).all(|w| w[0] <= w[1]), "{updates:?}");
    assert_eq!(updates.last(), Some(&1.0));
    assert!(
        CPU_QUERIES.load(Ordering::SeqCst) > queries,
        "the thread pool is sized by the multithread suite"
    );
}

/// Re-tracking fits the pins of the track file it replaces: seven pins where the truth
/// projects them (`joint::PIN_SET`), at the frame the automatic track has worst, pull that
/// frame's joints towards the truth, and the new file keeps them.
#[test]
fn retracking_fits_the_pins_of_the_track_file() {
    use bodyreshape_core::model::skeleton::joint;
    let c = walk();
    let path = out_path("pins");
    let i = general(c, &path);
    let errors = |t: &Track| -> Vec<(i64, f64)> {
        iou(c, t)
            .frames
            .iter()
            .map(|e| (e.frame, e.joint_mean_px.unwrap()))
            .collect()
    };
    assert_eq!(i.press("track", 1.0), stat::OK, "{:?}", i.messages());
    let mut t = Track::read(&path, Some(clip::model().hash())).unwrap();
    let (f, before) = errors(&t)
        .into_iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let frame_error = |t: &Track| errors(t).into_iter().find(|e| e.0 == f).unwrap().1;
    t.pins = eval::pins_from_truth(clip::model(), &c.track, f, 0, &joint::PIN_SET).unwrap();
    t.write(&path).unwrap();
    assert_eq!(i.press("track", 1.0), stat::OK, "{:?}", i.messages());
    let t = Track::read(&path, Some(clip::model().hash())).unwrap();
    assert_eq!(t.pins.len(), joint::PIN_SET.len(), "the pins are kept");
    let after = frame_error(&t);
    println!("Body Track re-track with 7 pins at frame {f}: {before:.2} px → {after:.2} px");
    assert!(after < 0.8 * before, "{before} → {after} px");
}

#[test]
fn cancelling_leaves_the_previous_track_file_untouched() {
    let c = walk();
    let path = out_path("cancel");
    std::fs::copy(&c.track_path, &path).unwrap();
    let before = std::fs::read(&path).unwrap();
    // Filter context: the Source's alpha is the matte.
    let i = track_plugin()
        .create(Context::Filter, Depth::F32, 4, c.rod(), false)
        .expect("createInstance");
    let frames = (0..FRAMES).map(|f| c.keyed(f, Depth::F32)).collect();
    i.set_frames("Source", 1.0, 25.0, frames);
    assert_eq!(i.set_string("trackFile", path.to_str().unwrap()), stat::OK);
    // Cancel while the frames are fetched (one update per frame), then in the tracker (the
    // first update after the fetch).
    for (phase, n) in [("fetch", 3), ("tracker", FRAMES + 1)] {
        i.abort_progress_after(n);
        let t0 = std::time::Instant::now();
        assert_eq!(i.press("track", 1.0), stat::OK);
        println!(
            "cancelled in the {phase} after {:.2} s",
            t0.elapsed().as_secs_f64()
        );
        assert_eq!(
            std::fs::read(&path).unwrap(),
            before,
            "{phase}: file changed"
        );
        no_temp_files(path.parent().unwrap());
        let m = i.messages();
        assert!(
            m.last()
                .is_some_and(|m| m.contains("cancelled") && m.contains(path.to_str().unwrap())),
            "{phase}: {m:?}"
        );
        assert_eq!(i.persistent_message(), None, "a cancel is not an error");
        let calls = i.progress_calls();
        let start = calls
            .iter()
            .rposition(|(c, _)| matches!(c, ProgressCall::Start(_)))
            .unwrap();
        let run = &calls[start..];
        assert_eq!(run.last().map(|c| &c.0), Some(&ProgressCall::End));
        let updates = run
            .iter()
            .filter(|(c, _)| matches!(c, ProgressCall::Update(_)))
            .count();
        assert_eq!(updates, n, "{phase}: stopped at the first refused update");
    }
}

#[test]
fn bad_mattes_and_inputs_fail_with_a_message() {
    let c = walk();
    let path = out_path("bad");
    let i = general(c, &path);
    // Frames 2..=4 only; frame 3's matte is empty.
    i.set_int("wholeRange", 0);
    i.set_int("firstFrame", 2);
    i.set_int("lastFrame", 4);
    let mut mattes: Vec<Img> = (0..FRAMES).map(|f| c.image(f, Depth::U8, 1)).collect();
    mattes[2] = Img::new(Depth::U8, 1, [0, 0, c.width as i32, c.height as i32]);
    i.set_frames("Matte", 1.0, 25.0, mattes);
    assert_eq!(i.press("track", 1.0), stat::FAILED);
    let m = i.persistent_message().expect("a persistent message");
    assert!(m.contains("frame 3") && m.contains("matte is empty"), "{m}");
    assert!(!path.exists(), "no track file written");
    assert_eq!(
        i.progress_calls().last().map(|c| &c.0),
        Some(&ProgressCall::End),
        "the progress bar is closed on failure"
    );
    // Re-tracking needs a track file, and the current frame in the range.
    assert_eq!(i.press("trackForward", 3.0), stat::FAILED);
    let m = i.persistent_message().unwrap();
    assert!(m.contains("press Track first"), "{m}");
    assert_eq!(i.press("trackBackward", 7.0), stat::FAILED);
    let m = i.persistent_message().unwrap();
    assert!(
        m.contains("current frame 7 is outside the tracked range 2–4"),
        "{m}"
    );
    // A range beyond the clip: the host has no image there.
    i.set_int("lastFrame", 40);
    assert_eq!(i.press("track", 1.0), stat::FAILED);
    let m = i.persistent_message().unwrap();
    assert!(m.contains("no Source image at frame 11"), "{m}");
    // Filter context with an RGB Source: nothing to use as the matte.
    let f = track_plugin()
        .create(Context::Filter, Depth::U8, 3, c.rod(), false)
        .unwrap();
    f.set_frames(
        "Source",
        1.0,
        25.0,
        (0..2).map(|k| c.image(k, Depth::U8, 3)).collect(),
    );
    f.set_string("trackFile", path.to_str().unwrap());
    assert_eq!(f.press("track", 1.0), stat::FAILED);
    let m = f.persistent_message().unwrap();
    assert!(m.contains("no alpha"), "{m}");
    // No track file set.
    f.set_string("trackFile", "");
    assert_eq!(f.press("track", 1.0), stat::FAILED);
    assert!(f
        .persistent_message()
        .unwrap()
        .contains("no track file set"));
}

/// Distance (pixels, chessboard) from (x, y) to the nearest matte pixel of `m`, up to `r`.
fn near_matte(m: &Img, x: i32, y: i32, r: i32) -> bool {
    (y - r..=y + r).any(|yy| {
        (x - r..=x + r).any(|xx| {
            xx >= 0 && yy >= 0 && xx < m.bounds[2] && yy < m.bounds[3] && m.get(xx, yy, 0) > 0.5
        })
    })
}

#[test]
fn overlay_draws_the_model_only_near_the_body() {
    let c = walk();
    let i = track_plugin()
        .create(Context::Filter, Depth::F32, 4, c.rod(), false)
        .unwrap();
    assert_eq!(
        i.set_string("trackFile", c.track_path.to_str().unwrap()),
        stat::OK
    );
    let w = c.window(1.0);
    assert_eq!(
        i.is_identity(1.0, 1.0, w),
        Some(("Source".into(), 1.0)),
        "Source mode passes through"
    );
    i.set_int("output", 1);
    assert_eq!(i.is_identity(1.0, 1.0, w), None);
    assert_eq!(
        i.is_identity(40.0, 1.0, w),
        Some(("Source".into(), 40.0)),
        "outside the track"
    );
    for (frame, scale) in [(0usize, 1.0), (5, 1.0), (3, 0.5)] {
        let full = c.image(frame, Depth::F32, 4);
        let src = if scale == 1.0 {
            full
        } else {
            clip::half(&full)
        };
        let win = c.window(scale);
        let mut out = Img::new(Depth::F32, 4, win);
        let s = i.render(frame as f64 + 1.0, scale, win, &src, None, &mut out);
        assert_eq!(s, stat::OK, "{:?}", i.messages());
        let matte = c.image(frame, Depth::F32, 1);
        let (mut changed, mut far) = (0, 0);
        for y in win[1]..win[3] {
            for x in win[0]..win[2] {
                if (0..4).any(|ch| out.get(x, y, ch) != src.get(x, y, ch)) {
                    changed += 1;
                    let (fx, fy) = ((x as f64 / scale) as i32, (y as f64 / scale) as i32);
                    far += !near_matte(&matte, fx, fy, 3) as usize;
                }
            }
        }
        println!(
            "overlay frame {} scale {scale}: {changed} px drawn, {far} far from the body",
            frame + 1
        );
        assert!(changed > 100, "the outline is drawn: {changed} px");
        assert_eq!(far, 0, "drawn away from the body");
    }
    let (allocs, live) = i.host_allocations();
    assert!(allocs >= 3, "overlay buffers come from the memory suite");
    assert_eq!(live, 0, "and are freed");
    // An unreadable track file in overlay mode fails with a persistent message.
    i.set_string("trackFile", "/nonexistent/clip.track");
    let mut out = Img::new(Depth::F32, 4, w);
    let s = i.render(1.0, 1.0, w, &c.image(0, Depth::F32, 4), None, &mut out);
    assert_eq!(s, stat::FAILED);
    assert!(i
        .persistent_message()
        .unwrap()
        .contains("/nonexistent/clip.track"));
}

/// Canonical coordinates (y up from the bottom) of track image point `p` of clip `c`.
fn canonical(c: &Clip, p: [f64; 2]) -> [f64; 2] {
    [p[0], c.height as f64 - p[1]]
}

/// A 12-frame 320×180 jog with noisy mattes whose automatic track starts with a leg wrong
/// (frame 1: 9.6 px of mean joint error, where the pins take it to 2.2 px). Seed 4 did until
/// the fitting mesh, seed 3 until the matte contour's tangential weight
/// (`FitSettings::w_tangent`): their tracks are now 5 and 3.7 px off at worst.
fn jog() -> &'static Clip {
    use bodyreshape_core::synth::{motion::Motion, SynthOptions};
    static C: OnceLock<Clip> = OnceLock::new();
    C.get_or_init(|| {
        let opts = SynthOptions {
            motion: Motion::Jog,
            frames: 12,
            width: 320,
            height: 180,
            mask_noise: 1.5,
            seed: 8,
            ..SynthOptions::default()
        };
        clip::views("track-jog-8", &opts).swap_remove(0)
    })
}

/// The viewer workflow: the overlay draws the tracked model; the user drags the model point
/// at the worst-fitted joint of the worst frame to where that point truly is; the pen-up
/// writes the pin into the track file, and Track Forward / Track Backward from that frame
/// fit it and lower the frame's joint error, leaving the frames on the other side as they were.
#[test]
fn pins_dragged_in_the_viewer_fix_the_frame_when_retracking() {
    use bodyreshape_core::model::skeleton::joint;
    use bodyreshape_tests::host::interact::Pen;
    let c = jog();
    let model = clip::model();
    let path = out_path("viewer-pins");
    let i = general(c, &path);
    assert_eq!(i.press("track", 1.0), stat::OK, "{:?}", i.messages());
    let tracked = Track::read(&path, Some(model.hash())).unwrap();
    let errors = iou(c, &tracked);
    let worst = errors
        .frames
        .iter()
        .max_by(|a, b| {
            a.joint_mean_px
                .unwrap()
                .total_cmp(&b.joint_mean_px.unwrap())
        })
        .unwrap();
    let (frame, before) = (worst.frame, worst.joint_mean_px.unwrap());
    let cam = &tracked.views[0];
    let fit = model.pose(&tracked.frame(frame).unwrap().pose, &tracked.shape);
    let truth = model.pose(&c.track.frame(frame).unwrap().pose, &c.track.shape);
    // Each track projects through its own camera (the tracker estimates its own).
    let project = |p: [f64; 3]| {
        let q = cam.project(p);
        [q[0], q[1]]
    };
    let project_truth = |p: [f64; 3]| {
        let q = c.track.views[0].project(p);
        [q[0], q[1]]
    };
    let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let j = *joint::PIN_SET
        .iter()
        .max_by(|&&a, &&b| {
            let e = |j: usize| dist(project(fit.joints[j]), project_truth(truth.joints[j]));
            e(a).total_cmp(&e(b))
        })
        .unwrap();

    let overlay = i.overlay().expect("Body Track has an overlay");
    let time = frame as f64;
    let (s, calls) = overlay.draw(time, 1.0);
    assert_eq!(s, stat::OK, "{:?}", i.messages());
    let lines: Vec<_> = calls.iter().filter(|d| d.primitive == 0).collect();
    let loops = calls.iter().filter(|d| d.primitive == 2).count();
    let points: usize = lines.iter().map(|d| d.points.len()).sum();
    assert_eq!(loops, 15, "a marker per joint");
    assert!(points > 200, "outline and bones: {points} points");
    for p in lines.iter().flat_map(|d| &d.points) {
        assert!(
            (0.0..=c.width as f64).contains(&p[0]) && (0.0..=c.height as f64).contains(&p[1]),
            "drawn off the frame: {p:?}"
        );
    }

    // Pen down on the fitted joint grabs a visible model point near it; drag it to where that
    // same point of the body is (the truth), release.
    let down = canonical(c, project(fit.joints[j]));
    assert_eq!(overlay.pen(Pen::Down, time, down, 1.0), stat::OK);
    assert!(overlay.redraws() > 0, "the drag redraws");
    assert!(
        Track::read(&path, None).unwrap().pins.is_empty(),
        "nothing is written before the pen is released"
    );
    let grabbed = |t: &Track| t.pins.iter().find(|p| p.frame == frame).cloned();
    // The vertex the overlay grabs is not known before the pen-up; move halfway, then to the
    // truth of the vertex nearest the pen among those it may grab (within the pick radius).
    let mid = [down[0] + 3.0, down[1] + 3.0];
    assert_eq!(overlay.pen(Pen::Motion, time, mid, 1.0), stat::OK);
    let (s, calls) = overlay.draw(time, 1.0);
    assert_eq!(s, stat::OK);
    assert!(
        calls
            .iter()
            .any(|d| d.colour == [1.0, 1.0, 1.0, 1.0]
                && d.points.iter().any(|p| dist(*p, mid) < 1e-9)),
        "the dragged pin is drawn at the pen"
    );
    assert_eq!(overlay.pen(Pen::Up, time, mid, 1.0), stat::OK);
    let pin = grabbed(&Track::read(&path, None).unwrap()).expect("the pen-up pins the point");
    let v = pin.vertex as usize;
    let at_fit = project(fit.vertices[v].map(|x| x as f64));
    assert!(
        dist(canonical(c, at_fit), down) <= 8.0,
        "the grabbed vertex projects near the pen: {at_fit:?} vs {down:?}"
    );
    assert!(dist(canonical(c, pin.image), mid) < 1e-9, "{:?}", pin.image);
    // Pressing on the pin grabs it again; release it where the vertex truly is.
    let target = canonical(c, project_truth(truth.vertices[v].map(|x| x as f64)));
    assert_eq!(overlay.pen(Pen::Down, time, mid, 1.0), stat::OK);
    assert_eq!(overlay.pen(Pen::Motion, time, target, 1.0), stat::OK);
    assert_eq!(overlay.pen(Pen::Up, time, target, 1.0), stat::OK);
    let pinned = Track::read(&path, None).unwrap();
    assert_eq!(pinned.pins.len(), 1, "the pin moved, not a second one");
    assert_eq!(pinned.pins[0].vertex as usize, v);
    assert!(dist(canonical(c, pinned.pins[0].image), target) < 1e-9);
    assert_eq!(pinned.frames, tracked.frames, "pinning leaves the poses");
    let (_, calls) = overlay.draw(time, 1.0);
    assert!(
        calls.iter().any(|d| d.colour == [0.2, 0.9, 1.0, 1.0]
            && d.points.iter().any(|p| dist(*p, target) < 1e-9)),
        "the pin is drawn"
    );
    // Away from the body the pen is not the overlay's.
    assert_eq!(
        overlay.pen(Pen::Down, time, [2.0, 2.0], 1.0),
        stat::REPLY_DEFAULT
    );
    assert_eq!(
        overlay.pen(Pen::Up, time, [2.0, 2.0], 1.0),
        stat::REPLY_DEFAULT
    );
    // The user pins every other joint that is visibly off (over 6 px) the same way: a click
    // pins the model point under the pen where it is, a drag moves that pin to the truth.
    let joint_error = |j: usize| dist(project(fit.joints[j]), project_truth(truth.joints[j]));
    let others: Vec<usize> = joint::PIN_SET
        .iter()
        .copied()
        .filter(|&o| o != j && joint_error(o) > 6.0)
        .collect();
    let mut others_pinned = Vec::new();
    for &o in &others {
        let down = canonical(c, project(fit.joints[o]));
        let before = Track::read(&path, None).unwrap().pins;
        // A press near a pin grabs that pin (the user would zoom in first).
        if before
            .iter()
            .any(|p| dist(canonical(c, p.image), down) <= 10.0)
        {
            continue;
        }
        assert_eq!(overlay.pen(Pen::Down, time, down, 1.0), stat::OK);
        assert_eq!(overlay.pen(Pen::Up, time, down, 1.0), stat::OK);
        let t = Track::read(&path, None).unwrap();
        assert_eq!(t.pins.len(), before.len() + 1, "a click adds a pin");
        let pin = t.pins.last().unwrap();
        let v = pin.vertex as usize;
        let target = canonical(c, project_truth(truth.vertices[v].map(|x| x as f64)));
        let at = canonical(c, pin.image);
        assert_eq!(overlay.pen(Pen::Down, time, at, 1.0), stat::OK);
        assert_eq!(overlay.pen(Pen::Up, time, target, 1.0), stat::OK);
        others_pinned.push(o);
    }
    let pinned = Track::read(&path, None).unwrap();
    assert_eq!(pinned.pins.len(), 1 + others_pinned.len());
    let names: Vec<&str> = std::iter::once(j)
        .chain(others_pinned.iter().copied())
        .map(|j| bodyreshape_core::model::skeleton::JOINT_NAMES[j])
        .collect();

    let frame_error = |t: &Track| {
        iou(c, t)
            .frames
            .iter()
            .find(|e| e.frame == frame)
            .unwrap()
            .joint_mean_px
            .unwrap()
    };
    let last = c.rgb.len() as i64;
    // Between Pins from the pinned frame runs to the range's end from both ends.
    for (button, kept) in [
        ("trackForward", 1..frame),
        ("trackBackward", frame + 1..last + 1),
        ("trackBetween", 1..frame),
    ] {
        pinned.write(&path).unwrap();
        assert_eq!(
            i.press(button, time),
            stat::OK,
            "{button}: {:?}",
            i.messages()
        );
        let t = Track::read(&path, Some(model.hash())).unwrap();
        let after = frame_error(&t);
        println!(
            "viewer pins ({names:?}) at frame {frame}, {button}: joint error {before:.2} px → \
             {after:.2} px"
        );
        assert!(after < 0.4 * before, "{button}: {before} → {after} px");
        assert_eq!(t.pins, pinned.pins, "{button} keeps the pins");
        for f in kept {
            assert_eq!(
                t.frame(f),
                tracked.frame(f),
                "{button} left frame {f} as it was"
            );
        }
    }
    i.press("clearPins", time);
    assert!(Track::read(&path, None).unwrap().pins.is_empty());
}

/// Calibrated multi-view footage in the host: Source and Matte are view 1, the View 2–4 inputs
/// the other views (keyed RGBA); with the Camera File, Track writes a calibrated 4-view track
/// whose joints and body height match the truth in metres.
#[test]
fn tracks_calibrated_views_from_the_view_inputs() {
    use bodyreshape_core::synth::SynthOptions;
    let opts = SynthOptions {
        views: 4,
        frames: 6,
        width: 320,
        height: 180,
        mask_noise: 1.0,
        ..SynthOptions::default()
    };
    let clips = clip::views("track-4views", &opts);
    let path = out_path("views");
    let i = general(&clips[0], &path);
    i.set_int("keyframes", 3);
    for (v, c) in clips.iter().enumerate().skip(1) {
        let name = format!("View{}", v + 1);
        i.connect(&name, true);
        i.set_frames(
            &name,
            1.0,
            25.0,
            (0..6).map(|f| c.keyed(f, Depth::U8)).collect(),
        );
    }
    assert_eq!(i.press("track", 1.0), stat::FAILED);
    let m = i.persistent_message().unwrap();
    assert!(
        m.contains("4 views are connected but no Camera File is set"),
        "{m}"
    );
    let cameras = |n: usize| {
        let views = &clips[0].track.views[..n];
        let json = serde_json::json!({ "views": views });
        let f = path.with_file_name(format!("cameras{n}.json"));
        std::fs::write(&f, json.to_string()).unwrap();
        f
    };
    assert_eq!(
        i.set_string("cameraFile", cameras(3).to_str().unwrap()),
        stat::OK
    );
    assert_eq!(i.press("track", 1.0), stat::FAILED);
    let m = i.persistent_message().unwrap();
    assert!(
        m.contains("the Camera File has 3 cameras but 4 views are connected (Source and View 2–4)"),
        "{m}"
    );
    i.connect("View3", false);
    assert_eq!(i.press("track", 1.0), stat::FAILED);
    let m = i.persistent_message().unwrap();
    assert!(m.contains("View 4 is connected but View 3 is not"), "{m}");
    i.connect("View3", true);
    assert_eq!(
        i.set_string("cameraFile", cameras(4).to_str().unwrap()),
        stat::OK
    );
    let t0 = std::time::Instant::now();
    assert_eq!(i.press("track", 1.0), stat::OK, "{:?}", i.messages());
    let secs = t0.elapsed().as_secs_f64();
    let t = Track::read(&path, Some(clip::model().hash())).unwrap();
    assert_eq!((t.views.len(), t.frames.len()), (4, 6));
    let a = eval::accuracy_3d(clip::model(), &t, &clips[0].track).expect("a calibrated track");
    println!(
        "Body Track, 4 views × 6 frames 320×180: {secs:.1} s; 3D joint error {:.2} cm, \
         body height error {:.2} cm",
        a.joint_mean_cm, a.height_error_cm
    );
    assert!(a.joint_mean_cm < 4.0, "{} cm", a.joint_mean_cm);
    assert!(a.height_error_cm < 2.0, "{} cm", a.height_error_cm);
}
