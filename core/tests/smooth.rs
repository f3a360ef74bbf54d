//! Temporal smoothing of a pose track: zero phase (linear motion and a steady full turn come
//! through unchanged), and on a walk with per-frame fitting noise it removes most of the jitter
//! of the warp's constraint points without raising the joint error.

mod common;

use bodyreshape_core::eval::jitter;
use bodyreshape_core::model::{Pose, DOFS, JOINT_COUNT};
use bodyreshape_core::synth::{Scene, SynthOptions};
use bodyreshape_core::track::smooth::{smooth_run, smooth_track, DEFAULT_SMOOTHING};
use bodyreshape_core::trackfile::{FrameTrack, Pin, Track};
use common::model;
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn root_quat(p: &Pose) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::new(p.0[3], p.0[4], p.0[5]))
}

#[test]
fn constant_acceleration_and_a_full_turn_pass_unchanged() {
    let k = Pose::dof("l_knee").unwrap();
    let poses: Vec<Pose> = (0..30)
        .map(|t| {
            let mut p = Pose::standing();
            let t = t as f64;
            p.0[0] = 0.05 * t + 0.002 * t * t; // walking along x, speeding up
            p.0[4] = -3.0 + 0.25 * t; // a steady turn about y, through ±π
            p.0[k] = 0.2 + 0.01 * t + 0.0005 * t * t;
            p
        })
        .collect();
    let out = smooth_run(&poses, DEFAULT_SMOOTHING, &[]);
    for (a, b) in poses.iter().zip(&out) {
        assert!((a.0[0] - b.0[0]).abs() < 1e-9, "{} vs {}", a.0[0], b.0[0]);
        assert!((a.0[k] - b.0[k]).abs() < 1e-9, "{} vs {}", a.0[k], b.0[k]);
        let angle = root_quat(a).angle_to(&root_quat(b));
        assert!(angle < 1e-3, "root rotation off by {angle} rad");
        // The track keeps its own unwrapped angle.
        assert!((a.0[4] - b.0[4]).abs() < 1e-3, "{} vs {}", a.0[4], b.0[4]);
    }
    // A σ far below a frame leaves every frame as it is.
    for (a, b) in poses.iter().zip(&smooth_run(&poses, 0.05, &[])) {
        assert!((a.0[k] - b.0[k]).abs() < 1e-9, "{} vs {}", a.0[k], b.0[k]);
    }
}

#[test]
fn a_gait_swing_keeps_its_amplitude_and_loses_its_noise() {
    // A hip swinging ±0.35 rad with a 16-frame period (a brisk walk at 25 fps) under
    // alternating ±0.03 rad fitting noise. The local quadratic keeps the swing (a local line
    // at σ = 1, the filter before, kept 92.6 % of it) and removes the noise, at the ends too.
    let h = Pose::dof("l_hip.x").unwrap();
    let swing = |t: usize| 0.35 * (std::f64::consts::TAU * t as f64 / 16.0).sin();
    let poses: Vec<Pose> = (0..48)
        .map(|t| {
            let mut p = Pose::standing();
            p.0[h] = swing(t) + if t % 2 == 0 { 0.03 } else { -0.03 };
            p
        })
        .collect();
    let out = smooth_run(&poses, DEFAULT_SMOOTHING, &[]);
    let inside = (6..42).map(|t| (out[t].0[h] - swing(t)).abs());
    let worst_inside = inside.fold(0.0, f64::max);
    let worst_end = [0, 1, 2, 45, 46, 47]
        .map(|t| (out[t].0[h] - swing(t)).abs())
        .into_iter()
        .fold(0.0, f64::max);
    println!("worst error inside {worst_inside:.4} rad, at the ends {worst_end:.4} rad");
    // Measured 0.0079 rad inside (2.25 % of the swing lost at its peaks, the noise all but
    // gone) and 0.0197 rad at the ends.
    assert!(worst_inside < 0.01, "inside: off by {worst_inside} rad");
    assert!(worst_end < 0.025, "at the ends: off by {worst_end} rad");
}

#[test]
fn pinned_frames_are_held_and_the_filter_passes_through_them() {
    // A still hip with alternating ±0.03 rad noise, and frame 10 pinned 0.4 rad out (a limb
    // the user moved to where it belongs). The pinned frame keeps its pose exactly; the filter
    // around it passes through it (unheld, it would keep about a third of the pin's move
    // there: the pin undone), and the frames far from it are smoothed as before.
    let h = Pose::dof("l_hip.x").unwrap();
    let poses: Vec<Pose> = (0..24)
        .map(|t| {
            let mut p = Pose::standing();
            p.0[h] = if t == 10 {
                -0.4
            } else if t % 2 == 0 {
                0.03
            } else {
                -0.03
            };
            p
        })
        .collect();
    let mut track = Track::new("test", vec![], vec![], 25.0);
    track.first_frame = 1;
    track.last_frame = 24;
    track.frames = poses
        .iter()
        .enumerate()
        .map(|(t, &pose)| FrameTrack {
            frame: t as i64 + 1,
            pose,
            views: vec![],
        })
        .collect();
    track.pins.push(Pin {
        frame: 11,
        view: 0,
        vertex: 0,
        image: [0.0, 0.0],
    });
    let mut unheld = track.clone();
    unheld.pins.clear();
    smooth_track(&mut track, DEFAULT_SMOOTHING);
    smooth_track(&mut unheld, DEFAULT_SMOOTHING);
    let at = |t: &Track, k: usize| t.frames[k].pose.0[h];
    assert_eq!(track.frames[10].pose, poses[10]);
    assert!(at(&unheld, 10) > -0.2, "unheld: {}", at(&unheld, 10));
    // Beside it the filtered curve bends towards the pin, through it.
    for k in [9, 11] {
        assert!(
            at(&track, k) < at(&unheld, k) - 0.05,
            "frame {k}: {} vs {}",
            at(&track, k),
            at(&unheld, k)
        );
    }
    // Far from it, as unheld: the noise smoothed.
    for k in [0, 1, 22, 23] {
        assert!((at(&track, k) - at(&unheld, k)).abs() < 1e-12, "frame {k}");
    }
    assert!(at(&track, 20).abs() < 0.01, "frame 21: {}", at(&track, 20));
}

#[test]
fn the_end_frames_are_smoothed_too() {
    // A still knee with alternating ±0.05 rad fitting noise: the one-sided fits at the ends
    // (their slope and curvature terms keep them unbiased) remove a third of it at the last
    // frame, nearly all from the one before inwards (a filter before kept the end frames as
    // they were). Measured: 0.0325 rad at the last frame, 0.0062 at the one before.
    let k = Pose::dof("l_knee").unwrap();
    let poses: Vec<Pose> = (0..20)
        .map(|t| {
            let mut p = Pose::standing();
            p.0[k] = 0.3 + if t % 2 == 0 { 0.05 } else { -0.05 };
            p
        })
        .collect();
    let out = smooth_run(&poses, 2.0, &[]);
    for (t, max) in [(0, 0.035), (1, 0.01), (10, 0.001), (18, 0.01), (19, 0.035)] {
        let e = (out[t].0[k] - 0.3).abs();
        assert!(e < max, "frame {t}: off by {e} rad (noise 0.05)");
    }
}

#[test]
fn smoothing_removes_fitting_jitter_without_raising_the_joint_error() {
    let m = model();
    // The default clip: a 48-frame 640×360 walk, seed 1, exact mattes.
    let opts = SynthOptions::default();
    let scene = Scene::new(m, &opts).unwrap();
    let truth = scene.track();
    // Per-frame fitting noise: 1.5° on every angle, 4 mm on the root position.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (angle, shift) = (
        Normal::new(0.0, 0.026).unwrap(),
        Normal::new(0.0, 0.004).unwrap(),
    );
    let mut noisy = truth.clone();
    for f in &mut noisy.frames {
        for (i, v) in f.pose.0.iter_mut().enumerate() {
            *v += if i < 3 {
                shift.sample(&mut rng)
            } else {
                angle.sample(&mut rng)
            };
            *v = v.clamp(DOFS[i].min, DOFS[i].max);
        }
    }
    let mut smoothed = noisy.clone();
    smooth_track(&mut smoothed, DEFAULT_SMOOTHING);
    let joint = |t: &Track| {
        let cam = &t.views[0];
        let mut sum = 0.0;
        for (f, g) in t.frames.iter().zip(&truth.frames) {
            let a = m.pose(&f.pose, &t.shape).joints;
            let b = m.pose(&g.pose, &truth.shape).joints;
            for (p, q) in a.iter().zip(&b) {
                let (p, q) = (cam.project(*p), cam.project(*q));
                sum += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            }
        }
        sum / (t.frames.len() * JOINT_COUNT) as f64
    };
    let (j_noisy, j_smooth) = (
        jitter(m, &noisy, Some(&truth), 0),
        jitter(m, &smoothed, Some(&truth), 0),
    );
    let (e_noisy, e_smooth) = (j_noisy.error_px.unwrap(), j_smooth.error_px.unwrap());
    let truth_jitter = jitter(m, &truth, Some(&truth), 0);
    println!(
        "jitter of the error: noisy {e_noisy:.3} px → smoothed {e_smooth:.3} px; raw: truth {:.3}, \
         noisy {:.3}, smoothed {:.3}",
        truth_jitter.raw_px, j_noisy.raw_px, j_smooth.raw_px
    );
    assert_eq!(truth_jitter.error_px, Some(0.0));
    assert!(e_smooth < 0.3 * e_noisy, "{e_noisy} → {e_smooth}");
    let (a, b) = (joint(&noisy), joint(&smoothed));
    println!("mean 2D joint error: noisy {a:.2} px → smoothed {b:.2} px");
    assert!(b <= a, "smoothing raised the joint error {a} → {b}");
}

#[test]
fn a_blend_takes_the_short_arc_of_the_root_rotation() {
    use bodyreshape_core::track::smooth::blend;
    let (mut a, mut b) = (Pose::standing(), Pose::standing());
    let knee = Pose::dof("l_knee").unwrap();
    (a.0[0], b.0[0], a.0[knee], b.0[knee]) = (0.0, 1.0, 0.2, 0.6);
    // Facing 170° and −170° about y: 20° apart across ±π, not 340°.
    let deg = std::f64::consts::PI / 180.0;
    (a.0[4], b.0[4]) = (170.0 * deg, -170.0 * deg);
    assert_eq!(blend(&a, &b, 0.0).0, a.0);
    let half = blend(&a, &b, 0.5);
    assert!((half.0[0] - 0.5).abs() < 1e-12 && (half.0[knee] - 0.4).abs() < 1e-12);
    let facing = root_quat(&half).angle_to(&UnitQuaternion::from_scaled_axis(Vector3::new(
        0.0,
        180.0 * deg,
        0.0,
    )));
    assert!(facing < 1e-9, "{facing}");
    let end = blend(&a, &b, 1.0);
    assert!(root_quat(&end).angle_to(&root_quat(&b)) < 1e-9);
}
