//! The tracker's parts: exact Jacobians (against finite differences) and a short synthetic clip.

mod common;

use bodyreshape_core::camera::Camera;
use bodyreshape_core::model::{Pose, DOFS, POSE_DOFS};
use bodyreshape_core::synth::{motion::Motion, Scene, SynthOptions};
use bodyreshape_core::track::kinematics::{apply_step, Kinematics};
use bodyreshape_core::track::{image::Gray, mask::Mask, track_views, CalibratedView, TrackOptions};
use bodyreshape_core::trackfile::Track;
use common::model;

#[test]
fn pose_and_shape_jacobians_match_finite_differences() {
    let m = model();
    let shape: Vec<f64> = (0..20).map(|k| 0.4 * ((k as f64) * 0.9).sin()).collect();
    let mut pose = Pose::default();
    for (i, v) in pose.0.iter_mut().enumerate() {
        *v = 0.25 * ((i as f64) * 1.7).cos();
    }
    pose.0[Pose::dof("l_knee").unwrap()] = 0.8;
    pose.0[Pose::dof("r_elbow").unwrap()] = 0.9;
    // Strictly inside the limits, so central differences are not cut by the clamp.
    for (v, d) in pose.0.iter_mut().zip(DOFS.iter()) {
        *v = v.clamp(d.min + 0.05, d.max - 0.05);
    }
    let rest = m.rest_shape(&shape);
    let kin = Kinematics::new(m, &rest, &pose, true);
    let h = 1e-4;
    let mut worst: f64 = 0.0;
    for v in (0..m.vertex_count).step_by(331) {
        let mut jac = [[0.0; 3]; POSE_DOFS];
        let mut sj = Vec::new();
        let p = kin.vertex(m, &rest, v, &mut jac, Some(&mut sj));
        let here = m.pose(&pose, &shape).vertices[v];
        assert!((p.x - here[0] as f64).abs() < 1e-5);
        for d in 0..POSE_DOFS {
            let mut step = [0.0; POSE_DOFS];
            step[d] = h;
            let plus = m.pose(&apply_step(&pose, &step), &shape).vertices[v];
            step[d] = -h;
            let minus = m.pose(&apply_step(&pose, &step), &shape).vertices[v];
            for c in 0..3 {
                let fd = (plus[c] as f64 - minus[c] as f64) / (2.0 * h);
                let e = (fd - jac[d][c]).abs();
                if e > 0.01 {
                    eprintln!(
                        "vertex {v} dof {d} ({}) axis {c}: fd {fd} analytic {}",
                        DOFS[d].name, jac[d][c]
                    );
                }
                worst = worst.max(e);
            }
        }
        for k in 0..20 {
            let mut s2 = shape.clone();
            s2[k] += 1e-3;
            let plus = m.pose(&pose, &s2).vertices[v];
            s2[k] -= 2e-3;
            let minus = m.pose(&pose, &s2).vertices[v];
            for c in 0..3 {
                let fd = (plus[c] as f64 - minus[c] as f64) / 2e-3;
                let e = (fd - sj[k][c]).abs();
                if e > 0.01 {
                    eprintln!(
                        "vertex {v} shape {k} axis {c}: fd {fd} analytic {}",
                        sj[k][c]
                    );
                }
                worst = worst.max(e);
            }
        }
    }
    // f32 vertices limit central differences to about 1e-7 m / 1e-4 = 1e-3 m per unit.
    assert!(worst < 0.005, "largest Jacobian mismatch {worst}");
}
/// The prediction carries a turn on (the root rotation composed, not added) and damps the
/// joints' swing.
#[test]
fn prediction_continues_a_turn_and_damps_the_limbs() {
    use bodyreshape_core::track::kinematics::predict;
    let (ry, knee) = (Pose::dof("root.ry").unwrap(), Pose::dof("l_knee").unwrap());
    let mut a = Pose::standing();
    let mut b = a;
    a.0[ry] = 3.0;
    b.0[ry] = -3.1; // just past π: the turn continues the same way
    a.0[knee] = 0.2;
    b.0[knee] = 0.4;
    let p = predict(&a, &b, 0.5);
    assert!((p.0[knee] - 0.5).abs() < 1e-12);
    let rot = |p: &Pose| {
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(p.0[3], p.0[4], p.0[5]))
    };
    // The rotation from b to the prediction equals the one from a to b.
    let step_ab = rot(&b) * rot(&a).inverse();
    let step_bp = rot(&p) * rot(&b).inverse();
    assert!(
        step_ab.angle_to(&step_bp) < 1e-9,
        "{}",
        step_ab.angle_to(&step_bp)
    );
    assert!(step_ab.angle() > 0.1 && step_ab.angle() < 0.3);
    assert!(p.0[ry] < -2.9 && p.0[ry] > -3.0, "yaw {}", p.0[ry]);
}

#[test]
fn calibrated_views_that_do_not_fit_are_named() {
    let m = model();
    let (w, h) = (96, 64);
    let opts = SynthOptions {
        views: 2,
        frames: 2,
        width: w,
        height: h,
        ..Default::default()
    };
    let scene = Scene::new(m, &opts).unwrap();
    let (c0, c1) = (scene.tracker_inputs(0), scene.tracker_inputs(1));
    let empty = vec![Mask::from_alpha(w, h, &vec![0; w * h]); 2];
    let go = |cams: [&bodyreshape_core::camera::Camera; 2], second: (&[Gray], &[Mask])| {
        let views = [
            CalibratedView {
                camera: cams[0].clone(),
                frames: &c0.0,
                mattes: &c0.1,
            },
            CalibratedView {
                camera: cams[1].clone(),
                frames: second.0,
                mattes: second.1,
            },
        ];
        track_views(m, &views, 1, 25.0, &TrackOptions::default(), &|_, _, _| {
            true
        })
        .err()
        .map(|e| e.to_string())
    };
    let cams = [&scene.cameras[0], &scene.cameras[1]];
    assert_eq!(
        go(cams, (&c1.0[..1], &c1.1[..1])).as_deref(),
        Some("view 1: 1 frames, view 0 has 2")
    );
    assert_eq!(
        go(cams, (&c1.0, &empty)).as_deref(),
        Some("view 1: frame 0: the matte is empty (no person to track)")
    );
    let small = bodyreshape_core::camera::Camera::look_at(
        [0.0, 1.0, 4.0],
        [0.0; 3],
        [0.0, 1.0, 0.0],
        100.0,
        [48, 32],
    );
    assert_eq!(
        go([cams[0], &small], (&c1.0, &c1.1)).as_deref(),
        Some("view 1: frames are 96×64, the camera expects 48×32")
    );
}

#[test]
fn retracking_replaces_one_side_of_the_start_frame_only() {
    use bodyreshape_core::track::retrack::{retrack, Direction};
    use bodyreshape_core::track::track;
    let m = model();
    let (w, h, n) = (160, 90, 6);
    let opts = SynthOptions {
        frames: n,
        width: w,
        height: h,
        ..Default::default()
    };
    let scene = Scene::new(m, &opts).unwrap();
    let (frames, mattes) = scene.tracker_inputs(0);
    let go = |_: &str, _: usize, _: usize| true;
    let o = TrackOptions {
        keyframes: 3,
        ..TrackOptions::default()
    };
    let (t, _) = track(m, &frames, &mattes, 1, 25.0, &o, &go).unwrap();
    // Forward from frame 3: frames 1–2 keep their poses bit for bit.
    let (f, _) = retrack(
        m,
        &t,
        &frames[2..],
        &mattes[2..],
        3,
        Direction::Forward,
        &o,
        &go,
    )
    .unwrap();
    assert_eq!(f.frames.len(), n);
    assert_eq!(f.frames[..2], t.frames[..2]);
    assert_eq!(
        (f.shape.clone(), f.views.clone()),
        (t.shape.clone(), t.views.clone())
    );
    // Backward from frame 4: frames 5–6 keep theirs.
    let (b, _) = retrack(
        m,
        &t,
        &frames[..4],
        &mattes[..4],
        1,
        Direction::Backward,
        &o,
        &go,
    )
    .unwrap();
    assert_eq!(b.frames[4..], t.frames[4..]);
    // Between frames 2 and 5: frames 1 and 6 keep theirs.
    let (m2, _) = retrack(
        m,
        &t,
        &frames[1..5],
        &mattes[1..5],
        2,
        Direction::Between,
        &o,
        &go,
    )
    .unwrap();
    assert_eq!(
        (m2.frames[0].clone(), m2.frames[5].clone()),
        (t.frames[0].clone(), t.frames[5].clone())
    );
    // The re-tracked frames stay on the body: their joints project within a few pixels of
    // the first track's (the body is 60 px tall here).
    let cam = &t.views[0];
    for r in [&f, &b, &m2] {
        for (a, b) in r.frames.iter().zip(&t.frames) {
            let (ja, jb) = (
                m.pose(&a.pose, &t.shape).joints,
                m.pose(&b.pose, &t.shape).joints,
            );
            let d = ja
                .iter()
                .zip(&jb)
                .map(|(p, q)| {
                    let (u, v) = (cam.project(*p), cam.project(*q));
                    (u[0] - v[0]).hypot(u[1] - v[1])
                })
                .sum::<f64>()
                / ja.len() as f64;
            assert!(d < 3.0, "frame {}: joints moved {d} px", a.frame);
        }
    }
    // A start frame the track lacks, and frames of another size, are named.
    let mut short = t.clone();
    short.frames.retain(|f| f.frame != 3);
    let e = retrack(
        m,
        &short,
        &frames[2..],
        &mattes[2..],
        3,
        Direction::Forward,
        &o,
        &go,
    );
    assert_eq!(
        e.err().unwrap().to_string(),
        "cannot re-track: frame 3 is not in the track: track it first"
    );
    let tiny = vec![Gray::new(8, 8); 2];
    let tiny_m = vec![Mask::from_alpha(8, 8, &[255; 64]); 2];
    let e = retrack(m, &t, &tiny, &tiny_m, 1, Direction::Forward, &o, &go);
    assert_eq!(
        e.err().unwrap().to_string(),
        "cannot re-track: the frames are 8×8 but the track's camera is 160×90"
    );
}

#[test]
fn the_picked_vertex_is_on_the_visible_surface_under_the_pen() {
    use bodyreshape_core::render::{pick_vertex, visibility, NO_TRIANGLE};
    let m = model();
    let scene = Scene::new(m, &SynthOptions::default()).unwrap();
    let truth = scene.track();
    let (cam, shape, pose) = (&truth.views[0], &truth.shape, truth.frames[0].pose);
    let w = cam.image_size()[0] as usize;
    let posed = m.pose(&pose, shape);
    let vis = visibility(m, &pose, shape, cam);
    // The pelvis's projection is on the body; the pick there is a corner of a triangle seen
    // within the radius, near the pen, and on the visible surface (not the far side).
    let c = cam.project(posed.joints[0]);
    let at = [c[0], c[1]];
    let i = at[1] as usize * w + at[0] as usize;
    assert_ne!(vis.triangle(i), NO_TRIANGLE, "the body covers the pelvis");
    let v = pick_vertex(m, &pose, shape, cam, at, 8.0).expect("a vertex under the pen");
    let p = cam.project(posed.vertices[v as usize].map(|c| c as f64));
    assert!((p[0] - at[0]).hypot(p[1] - at[1]) <= 8.0);
    let seen = vis.depth(p[1] as usize * w + p[0] as usize);
    assert!(
        (p[2] - seen).abs() < 0.05,
        "depth {} vs visible {seen}",
        p[2]
    );
    // Away from the body nothing is picked.
    assert_eq!(pick_vertex(m, &pose, shape, cam, [2.0, 2.0], 8.0), None);
}

/// A 12-frame 320×180 jog seen by four calibrated views, with 1.5 px of matte noise, its
/// truth and its track with the default options.
struct FourViewJog {
    truth: Track,
    cameras: Vec<Camera>,
    clips: Vec<(Vec<Gray>, Vec<Mask>)>,
    tracked: Track,
}

/// Calibrated views (frames and mattes per camera) tracked with options changed by `change`.
fn track_clips(
    clips: &[(Vec<Gray>, Vec<Mask>)],
    cameras: &[Camera],
    first_frame: i64,
    change: impl Fn(&mut TrackOptions),
) -> Track {
    let views: Vec<CalibratedView> = clips
        .iter()
        .zip(cameras)
        .map(|((frames, mattes), camera)| CalibratedView {
            camera: camera.clone(),
            frames,
            mattes,
        })
        .collect();
    let mut o = TrackOptions::default();
    change(&mut o);
    track_views(model(), &views, first_frame, 25.0, &o, &|_, _, _| true)
        .unwrap()
        .0
}

/// One view's frames and mattes tracked monocularly with options `o`.
fn track_monocular(frames: &[Gray], mattes: &[Mask], first_frame: i64, o: &TrackOptions) -> Track {
    bodyreshape_core::track::track(model(), frames, mattes, first_frame, 25.0, o, &|_, _, _| {
        true
    })
    .unwrap()
    .0
}

/// The jog, rendered and tracked once for the tests that share it.
fn four_view_jog() -> &'static FourViewJog {
    static JOG: std::sync::OnceLock<FourViewJog> = std::sync::OnceLock::new();
    JOG.get_or_init(FourViewJog::new)
}

impl FourViewJog {
    fn new() -> Self {
        let (w, h, n) = (320, 180, 12);
        let opts = SynthOptions {
            motion: Motion::Jog,
            views: 4,
            frames: n,
            width: w,
            height: h,
            mask_noise: 1.5,
            ..Default::default()
        };
        let scene = Scene::new(model(), &opts).unwrap();
        let clips: Vec<(Vec<Gray>, Vec<Mask>)> = (0..4).map(|v| scene.tracker_inputs(v)).collect();
        let (truth, cameras) = (scene.track(), scene.cameras.clone());
        let tracked = track_clips(&clips, &cameras, truth.first_frame, |_| {});
        FourViewJog {
            truth,
            cameras,
            clips,
            tracked,
        }
    }

    fn track(&self, change: impl Fn(&mut TrackOptions)) -> Track {
        track_clips(&self.clips, &self.cameras, self.truth.first_frame, change)
    }

    fn joint_error_cm(&self, t: &Track) -> f64 {
        bodyreshape_core::eval::accuracy_3d(model(), t, &self.truth)
            .unwrap()
            .joint_mean_cm
    }
}

/// The twist prior: silhouettes hardly see rotations about the vertical through the spine,
/// shoulders and hips, and without the prior the fit trades them against the root and the
/// limbs' bends (a thigh twisted in place of a hip swing, the pelvis turned and the hips
/// twisted back). Four calibrated views of a jog, with and without it.
#[test]
fn the_twist_prior_keeps_the_spine_and_limbs_from_twisting() {
    use bodyreshape_core::track::fit::TWISTS;
    let jog = four_view_jog();
    let twists: Vec<usize> = TWISTS.iter().map(|n| Pose::dof(n).unwrap()).collect();
    let yaw = Pose::dof("root.ry").unwrap();
    let measure = |t: &Track| {
        let pairs = || t.frames.iter().zip(&jog.truth.frames);
        let worst_yaw = pairs()
            .map(|(a, b)| (a.pose.0[yaw] - b.pose.0[yaw]).abs().to_degrees())
            .fold(0.0, f64::max);
        let twist = pairs()
            .flat_map(|(a, b)| twists.iter().map(|&d| (a.pose.0[d] - b.pose.0[d]).abs()))
            .sum::<f64>()
            .to_degrees()
            / (t.frames.len() * twists.len()) as f64;
        (jog.joint_error_cm(t), twist, worst_yaw)
    };
    let (with, twist_with, yaw_with) = measure(&jog.tracked);
    let (without, twist_without, yaw_without) = measure(&jog.track(|o| o.fit.w_twist = 0.0));
    println!(
        "4-view jog: 3D joint error {without:.2} cm → {with:.2} cm with the twist prior; mean \
         twist error {twist_without:.1}° → {twist_with:.1}°; worst pelvis yaw error \
         {yaw_without:.1}° → {yaw_with:.1}°"
    );
    // Measured: 2.50 → 2.42 cm, 22.8° → 0.8°, 8.8° → 9.1°. Rendering the full skin it was
    // 3.31 → 2.01 cm, 17.8° → 0.5°, 3.7° → 1.6°: on this short clip the joint error moves by
    // more than that with any small change to the fit, so only the twists are held to a
    // ratio (before the arm prior, which does part of its work: 6.44 → 2.58 cm, 25.4° → 0.8°,
    // 6.5° → 5.1°).
    assert!(with < 3.5 && with <= without, "{without} → {with} cm");
    assert!(
        twist_with < 3.0 && twist_with < 0.2 * twist_without,
        "{twist_without}° → {twist_with}°"
    );
    assert!(yaw_with < 12.0, "pelvis yaw off by {yaw_with}°");
}

/// Several calibrated views see the pose in depth, so the smoothness prior towards the
/// predicted pose is weaker there than with one view: at the monocular weight it holds a
/// jog's swinging limbs back.
#[test]
fn several_views_follow_a_jog_with_a_weaker_smoothness_prior() {
    let jog = four_view_jog();
    let weak = jog.joint_error_cm(&jog.tracked);
    let mono = jog.joint_error_cm(&jog.track(|o| o.fit.w_smooth_views = o.fit.w_smooth));
    println!("4-view jog: 3D joint error {mono:.2} cm at the monocular weight → {weak:.2} cm");
    // Measured: 2.07 → 1.88 cm since settling is one solve over the track (3.60 → 2.01 cm
    // with its Gauss-Seidel sweeps, 4.26 → 2.58 cm before the arm prior): the solve holds the
    // monocular weight's lag back itself.
    assert!(weak < 0.95 * mono, "{mono} → {weak} cm");
}

/// The arm prior: an arm in front of or behind the torso is hardly seen by one view's
/// silhouette, and without the prior the fit folds it out of sight (the upper arm raised, the
/// elbow fully bent). A 16-frame 320×180 monocular jog (seed 6, whose far arm folded away
/// first; 1.5 px of matte noise) with and without it: the elbows' mean 2D error against the
/// truth (measured 22.1 → 2.3 px). Seed 1 folded it too until the matte contour's tangential
/// weight (`FitSettings::w_tangent`); now 8.7 → 4.6 px.
#[test]
fn the_arm_prior_keeps_hidden_arms_from_folding_away() {
    use bodyreshape_core::model::skeleton::joint::{L_ELBOW, R_ELBOW};
    let opts = SynthOptions {
        motion: Motion::Jog,
        frames: 16,
        width: 320,
        height: 180,
        mask_noise: 1.5,
        seed: 6,
        ..Default::default()
    };
    let scene = Scene::new(model(), &opts).unwrap();
    let (frames, mattes) = scene.tracker_inputs(0);
    let truth = scene.track();
    let tracked = |w_arm: f64| {
        let mut o = TrackOptions::default();
        o.fit.w_arm = w_arm;
        track_monocular(&frames, &mattes, truth.first_frame, &o)
    };
    // Mean 2D error (pixels) of joints `joints` over the clip.
    let error = |t: &Track, joints: &[usize]| {
        let (cam, tcam) = (&t.views[0], &truth.views[0]);
        let mut sum = 0.0;
        for (f, g) in t.frames.iter().zip(&truth.frames) {
            let a = model().pose(&f.pose, &t.shape).joints;
            let b = model().pose(&g.pose, &truth.shape).joints;
            for &j in joints {
                let (p, q) = (cam.project(a[j]), tcam.project(b[j]));
                sum += (p[0] - q[0]).hypot(p[1] - q[1]);
            }
        }
        sum / (t.frames.len() * joints.len()) as f64
    };
    let all: Vec<usize> = (0..bodyreshape_core::model::JOINT_COUNT).collect();
    let (with, without) = (tracked(0.5), tracked(0.0));
    let elbows = [L_ELBOW, R_ELBOW];
    let (e_with, e_without) = (error(&with, &elbows), error(&without, &elbows));
    let (j_with, j_without) = (error(&with, &all), error(&without, &all));
    println!(
        "monocular jog: elbows {e_without:.2} → {e_with:.2} px with the arm prior, all joints \
         {j_without:.2} → {j_with:.2} px"
    );
    assert!(e_with < 0.5 * e_without, "elbows {e_without} → {e_with} px");
    assert!(j_with < j_without, "all joints {j_without} → {j_with} px");
}

/// A track must not depend on the machine's core count. Settling refits the frames of one
/// parity in parallel batches of 8 per thread, and the last frame's anchor reads the frame two
/// before it, of its own parity. With 34 frames and one thread that frame fell in a batch of
/// its own, after the other was refitted, and with three threads in the same batch, before:
/// the two tracks differed. Same-parity neighbours are now read as they were before the half
/// sweep.
#[test]
fn the_track_does_not_depend_on_the_thread_count() {
    let opts = SynthOptions {
        frames: 34,
        width: 320,
        height: 180,
        mask_noise: 1.5,
        ..Default::default()
    };
    let scene = Scene::new(model(), &opts).unwrap();
    let (frames, mattes) = scene.tracker_inputs(0);
    let first = scene.track().first_frame;
    let on_threads = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| track_monocular(&frames, &mattes, first, &TrackOptions::default()))
    };
    let (one, three) = (on_threads(1), on_threads(3));
    assert_eq!(one.shape, three.shape);
    for (a, b) in one.frames.iter().zip(&three.frames) {
        assert_eq!(a.pose.0, b.pose.0, "frame {}", a.frame);
    }
}

/// The tracker's smoothing (filter, refit against the images, filter) against the filter
/// alone, on a noisy 24-frame 640×360 jog, whose fast swings the filter rounds off: the
/// refit jitters less than the filter and fits closer (joint error and IoU against the
/// truth). A re-track's frames are smoothed so too. Against the settled track unsmoothed it
/// no longer gains here: since settling is one solve over the track, that jitters 1.19 px
/// (2.23 before), and the smoothing raises the jitter to 1.45 px and the joint error by 7 %
/// (0.758 → 0.814 %; the filter alone: 2.14 px, 0.858 %; with the knees filtered too, 1.73 px
/// and 0.840 %). On walks it still halves the jitter at the same joint error (README,
/// "Temporal smoothing").
#[test]
fn smoothing_refits_the_filtered_track_to_the_images() {
    use bodyreshape_core::track::smooth::{smooth_track, DEFAULT_SMOOTHING};
    let m = model();
    let (truth, frames, mattes) = noisy_jog(1);
    let raw = track_monocular(
        &frames,
        &mattes,
        truth.first_frame,
        &TrackOptions {
            smoothing: 0.0,
            ..TrackOptions::default()
        },
    );
    let mut filtered = raw.clone();
    smooth_track(&mut filtered, DEFAULT_SMOOTHING);
    // The refit at the filter's σ everywhere; the adaptive σ is tested below.
    let fixed = TrackOptions {
        adaptive_smoothing: false,
        ..TrackOptions::default()
    };
    let refitted = track_monocular(&frames, &mattes, truth.first_frame, &fixed);
    let measure = |t: &Track| accuracy(t, &truth, &mattes);
    let [r, f, s] = [&raw, &filtered, &refitted].map(measure);
    println!("joint error %, IoU vs truth, error jitter px: raw {r:?}, filter {f:?}, refit {s:?}");
    assert!(
        s.2 < f.2,
        "jitter: raw {}, filter {}, refit {}",
        r.2,
        f.2,
        s.2
    );
    assert!(s.0 < f.0, "joint error: filter {}, refit {}", f.0, s.0);
    assert!(
        s.1 > f.1,
        "IoU against the truth: filter {}, refit {}",
        f.1,
        s.1
    );
    // A re-track forward from frame 5 smooths its frames so too, from themselves only.
    use bodyreshape_core::track::retrack::{retrack, Direction};
    use bodyreshape_core::track::smooth::smooth_frames;
    let again = |smoothing: f64| {
        let o = TrackOptions {
            smoothing,
            ..fixed.clone()
        };
        let (frames, mattes) = (&frames[4..], &mattes[4..]);
        let first = truth.first_frame + 4;
        let go = |_: &str, _: usize, _: usize| true;
        retrack(
            m,
            &refitted,
            frames,
            mattes,
            first,
            Direction::Forward,
            &o,
            &go,
        )
        .unwrap()
        .0
    };
    let mut filtered = again(0.0);
    let (lo, hi) = (truth.first_frame + 4, truth.last_frame);
    smooth_frames(&mut filtered, lo..=hi, DEFAULT_SMOOTHING);
    let [f, s] = [&filtered, &again(DEFAULT_SMOOTHING)].map(measure);
    println!("re-tracked from frame 5: filter {f:?}, refit {s:?}");
    assert!(s.0 < f.0 && s.1 > f.1, "filter {f:?}, refit {s:?}");
}

/// The default smoothing lowers σ where the filter rounds off a jog's strides, which the
/// mattes show: closer to the truth than σ everywhere, and no more jitter.
#[test]
fn adaptive_smoothing_follows_a_jog_closer_than_a_fixed_sigma() {
    let [f, a] = off_and_on(noisy_jog(2), |o, on| o.adaptive_smoothing = on);
    println!("joint error %, IoU vs truth, error jitter px: fixed σ {f:?}, adaptive {a:?}");
    assert!(
        a.0 < f.0 && a.1 > f.1 && a.2 <= f.2,
        "fixed σ {f:?}, adaptive {a:?}"
    );
}

/// The default settling lowers its weight where the full weight rounds off a jog's strides
/// (the mattes show it): closer to the truth than the weight everywhere (jog seed 3, 48
/// frames: mean joint error 0.456 → 0.441 %, IoU vs the truth 0.9538 → 0.9576, error jitter
/// 0.997 → 0.880 px).
#[test]
fn adaptive_settling_follows_a_jog_closer_than_a_fixed_weight() {
    let [f, a] = off_and_on(noisy_clip(Motion::Jog, 48, 3), |o, on| {
        o.adaptive_settling = on
    });
    println!("joint error %, IoU vs truth, error jitter px: fixed weight {f:?}, adaptive {a:?}");
    assert!(
        a.0 < f.0 && a.1 > f.1 + 0.002 && a.2 < f.2,
        "fixed weight {f:?}, adaptive {a:?}"
    );
}

/// Settling counts the steps it takes as its iterations, not the trials its cost rejects: a
/// jog (seed 8, 48 frames) whose frame 32 settled at 0.838 of IoU against the true
/// silhouette keeps every frame above 0.85 (the worst 0.886; mean IoU 0.9132 → 0.9151, joint
/// error 1.432 → 1.345 %, error jitter 3.01 → 1.39 px; since the refined track is repaired
/// too, 0.858 / 0.9150 / 1.366 % / 3.22 px).
#[test]
fn settling_counts_the_steps_it_takes() {
    let mean = mean_iou_with_no_frame_below_085(Motion::Jog, 8);
    assert!(mean > 0.914, "mean IoU vs truth {mean:.4}");
}

/// A walk (seed 24, 48 frames) whose refined, settled track has the bent knee on the wrong
/// leg over frames 36–44 (a joint up to 51 px off, the worst frame 0.838 of IoU against the
/// true silhouette): the refined track is repaired too, each bad stretch widened over the
/// frames around it that still fit worse than usual, and settled again, and every frame
/// keeps above 0.85 (the worst 0.908; mean IoU 0.9410 → 0.9564, joint error 1.040 →
/// 0.678 %). Without the widening the backward run started at frame 44, itself 21 px off,
/// and kept the knees wrong (jog seed 20, which the repair mended without it, goes 0.874 →
/// 0.891 at its worst with it).
#[test]
fn the_refined_track_is_repaired() {
    let mean = mean_iou_with_no_frame_below_085(Motion::Walk, 24);
    assert!(mean > 0.95, "mean IoU vs truth {mean:.4}");
}

/// A turn whose stretch through facing away the turns test takes from its mirror's run (the
/// features fit it better), a run that crossed the legs over in frames 17–19 (IoU against
/// the true silhouette down to 0.71): the repair after the turns test mends them, and no
/// frame falls below 0.85 (mean IoU 0.929 → 0.943, the worst frame 0.713 → 0.915).
#[test]
fn a_stretch_taken_from_its_mirror_is_repaired() {
    mean_iou_with_no_frame_below_085(Motion::Turn, 1);
}

/// A 48-frame synthetic clip (1.5 px matte noise) tracked with the default options: the
/// track, the true track and the mattes.
fn default_track(motion: Motion, seed: u64) -> (Track, Track, Vec<Mask>) {
    let (truth, frames, mattes) = noisy_clip(motion, 48, seed);
    let t = track_monocular(
        &frames,
        &mattes,
        truth.first_frame,
        &TrackOptions::default(),
    );
    (t, truth, mattes)
}

/// [`default_track`]'s mean IoU against the true silhouette, asserting that no frame's is
/// below 0.85.
fn mean_iou_with_no_frame_below_085(motion: Motion, seed: u64) -> f64 {
    let (t, truth, mattes) = default_track(motion, seed);
    let e = evaluation(&t, &truth, &mattes);
    let (mean, worst) = (e.mean_iou_truth.unwrap(), e.min_iou_truth.unwrap());
    println!("mean IoU vs truth {mean:.4}, worst frame {worst:.3}");
    let below: Vec<i64> = e
        .frames
        .iter()
        .filter(|f| f.iou_truth.unwrap() < 0.85)
        .map(|f| f.frame)
        .collect();
    assert!(
        worst >= 0.85,
        "frames {below:?} below 0.85, the worst at {worst:.3} (mean IoU vs truth {mean:.4})"
    );
    mean
}

/// A walk whose right forearm is hidden behind the body in the first frame, which the first
/// fit folds (1.8 rad against the truth's 0.25–0.5) and every later frame keeps: tried
/// straightened and settled, the clip's XOR is 9 % lower, and the straight elbow is kept
/// (its mean error 1.64 → 0.10 rad, mean IoU against the true silhouette 0.9385 → 0.955).
#[test]
fn a_folded_hidden_elbow_is_straightened() {
    let (elbow, iou) = dof_error_and_iou(Motion::Walk, 1, "r_elbow");
    assert!(elbow < 0.3, "right elbow {elbow:.3} rad off");
    assert!(iou >= 0.95, "mean IoU vs truth {iou:.4}");
}

/// A jog whose right elbow the track held straight (0.29 rad) while the left swung bent as
/// the truth's both do (1.55): tried at the left's flexion and settled, it is kept (its mean
/// error 1.24 → 0.15 rad, mean IoU against the true silhouette 0.9416 → 0.9496).
#[test]
fn a_straight_elbow_whose_twin_is_bent_is_bent() {
    let (elbow, iou) = dof_error_and_iou(Motion::Jog, 6, "r_elbow");
    assert!(elbow < 0.4, "right elbow {elbow:.3} rad off");
    assert!(iou >= 0.945, "mean IoU vs truth {iou:.4}");
}

/// A jog whose head the track held turned at the neck's limit (1.2 rad; the truth's faces
/// forward) through the whole clip: tried facing forward and settled, it is kept (the turn's
/// mean error 1.20 → 0.44 rad, mean IoU against the true silhouette 0.907 → 0.929).
#[test]
fn a_head_held_turned_is_turned_forward() {
    let (turn, iou) = dof_error_and_iou(Motion::Jog, 9, "neck.y");
    assert!(turn < 0.6, "head turn {turn:.3} rad off");
    assert!(iou >= 0.925, "mean IoU vs truth {iou:.4}");
}

/// Tracks a 48-frame noisy clip: the mean error (radians) of DOF `name` and the mean IoU
/// against the true silhouette.
fn dof_error_and_iou(motion: Motion, seed: u64, name: &str) -> (f64, f64) {
    let (t, truth, mattes) = default_track(motion, seed);
    let d = Pose::dof(name).unwrap();
    let error = t
        .frames
        .iter()
        .zip(&truth.frames)
        .map(|(f, g)| (f.pose.0[d] - g.pose.0[d]).abs())
        .sum::<f64>()
        / t.frames.len() as f64;
    let iou = evaluation(&t, &truth, &mattes).mean_iou_truth.unwrap();
    println!("{name} mean error {error:.3} rad, mean IoU vs truth {iou:.4}");
    (error, iou)
}

/// Mean joint error, IoU against the true silhouette and error jitter ([`accuracy`]) of a
/// synthetic clip (its true track, frames and mattes) tracked with an option `set` off, then
/// on.
fn off_and_on(
    (truth, frames, mattes): (Track, Vec<Gray>, Vec<Mask>),
    set: fn(&mut TrackOptions, bool),
) -> [(f64, f64, f64); 2] {
    [false, true].map(|on| {
        let mut o = TrackOptions::default();
        set(&mut o, on);
        let t = track_monocular(&frames, &mattes, truth.first_frame, &o);
        accuracy(&t, &truth, &mattes)
    })
}

/// A 24-frame synthetic jog with 1.5 px matte noise: its true track, frames and mattes.
fn noisy_jog(seed: u64) -> (Track, Vec<Gray>, Vec<Mask>) {
    noisy_clip(Motion::Jog, 24, seed)
}

/// A synthetic 640×360 clip of `motion`, `frames` frames, with 1.5 px matte noise: its true
/// track, frames and mattes.
fn noisy_clip(motion: Motion, frames: usize, seed: u64) -> (Track, Vec<Gray>, Vec<Mask>) {
    let opts = SynthOptions {
        motion,
        frames,
        mask_noise: 1.5,
        seed,
        ..Default::default()
    };
    let scene = Scene::new(model(), &opts).unwrap();
    let (frames, mattes) = scene.tracker_inputs(0);
    (scene.track(), frames, mattes)
}

/// Mean joint error (% of the body height), mean IoU against the true silhouette and error
/// jitter (px) of a track of a synthetic clip.
fn accuracy(t: &Track, truth: &Track, mattes: &[Mask]) -> (f64, f64, f64) {
    let e = evaluation(t, truth, mattes);
    let j = bodyreshape_core::eval::jitter(model(), t, Some(truth), 0)
        .error_px
        .unwrap();
    (
        e.joint_mean_pct_height.unwrap(),
        e.mean_iou_truth.unwrap(),
        j,
    )
}

/// `eval::evaluate` of a track of a synthetic clip against its truth and mattes.
fn evaluation(t: &Track, truth: &Track, mattes: &[Mask]) -> bodyreshape_core::eval::TrackEval {
    let matte = |f: i64| {
        let i = (f - truth.first_frame) as usize;
        Some(mattes[i].inside.iter().map(|&b| 255 * b as u8).collect())
    };
    bodyreshape_core::eval::evaluate(model(), t, Some(truth), &matte, 0)
}
