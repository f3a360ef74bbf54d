//! The tracker's parts: exact Jacobians (against finite differences) and a short synthetic clip.

mod common;

use bodyreshape_core::model::{Pose, DOFS, POSE_DOFS};
use bodyreshape_core::track::kinematics::{apply_step, Kinematics};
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
    use bodyreshape_core::synth::{Scene, SynthOptions};
    use bodyreshape_core::track::{
        image::Gray, mask::Mask, track_views, CalibratedView, TrackOptions,
    };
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
    let clip = |v: usize| -> (Vec<Gray>, Vec<Mask>) {
        (0..2)
            .map(|i| {
                let r = scene.render(i, v);
                (
                    Gray::from_rgb8(w, h, &r.rgb),
                    Mask::from_alpha(w, h, &r.mask),
                )
            })
            .unzip()
    };
    let (c0, c1) = (clip(0), clip(1));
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
