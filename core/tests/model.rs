//! The body model: rest pose, skinning, joint limits, shape, attributes and edits, on the
//! committed default model.

mod common;

use bodyreshape_core::model::report::{self, tolerance};
use bodyreshape_core::model::skeleton::joint;
use bodyreshape_core::model::{Attribute, Edit, Pose, DOFS, JOINT_COUNT, POSE_DOFS};
use common::model;

fn max_dist(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f32::max)
}

#[test]
fn model_has_the_specified_structure() {
    let m = model();
    assert_eq!(m.vertex_count, 13380);
    assert_eq!(m.triangles.len(), 2 * 13378);
    assert_eq!(m.shape_count(), 20);
    assert_eq!(JOINT_COUNT, 15);
    assert_eq!(POSE_DOFS, 28);
    assert_eq!(m.hash().len(), 64);
    for (js, ws) in m.skin.joints.iter().zip(&m.skin.weights) {
        let sum: f32 = ws.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5, "weights sum to {sum}");
        assert!(ws.iter().all(|w| *w >= 0.0));
        assert!(js.iter().all(|&j| (j as usize) < JOINT_COUNT));
    }
}

#[test]
fn zero_pose_reproduces_the_rest_mesh() {
    let m = model();
    for shape in [
        vec![0.0; 20],
        (0..20).map(|k| (k as f64 * 0.37).sin()).collect(),
    ] {
        let rest = m.rest_shape(&shape);
        let posed = m.pose(&Pose::default(), &shape);
        assert!(max_dist(&rest.vertices, &posed.vertices) < 1e-6);
        for j in 0..JOINT_COUNT {
            let r = rest.joints[j];
            let p = posed.joints[j];
            assert!((r.x - p[0]).abs() + (r.y - p[1]).abs() + (r.z - p[2]).abs() < 1e-9);
        }
    }
}

#[test]
fn mean_body_is_in_metres_and_y_up() {
    let m = model();
    let rest = m.rest_shape(&[]);
    let (lo, hi) = rest
        .vertices
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(v[1]), h.max(v[1])));
    assert!((1.5..1.9).contains(&(hi - lo)), "height {} m", hi - lo);
    let j = &rest.joints;
    assert!(j[joint::HEAD].y > j[joint::NECK].y && j[joint::NECK].y > j[joint::PELVIS].y);
    assert!(j[joint::L_KNEE].y < j[joint::L_HIP].y && j[joint::L_ANKLE].y < j[joint::L_KNEE].y);
    assert!(
        j[joint::L_SHOULDER].x > 0.0 && j[joint::R_SHOULDER].x < 0.0,
        "+x is the left"
    );
}

#[test]
fn bending_the_left_elbow_moves_only_the_forearm_and_hand() {
    let m = model();
    let shape = vec![0.0; 20];
    let rest = m.rest_shape(&shape);
    let mut pose = Pose::default();
    pose.0[Pose::dof("l_elbow").unwrap()] = 1.2;
    let posed = m.pose(&pose, &shape);
    let elbow = rest.joints[joint::L_ELBOW];
    let shoulder = rest.joints[joint::L_SHOULDER];
    let axis = (elbow - shoulder).normalize();
    let mut moved_far = 0;
    for (i, (r, p)) in rest.vertices.iter().zip(&posed.vertices).enumerate() {
        let d = ((r[0] - p[0]).powi(2) + (r[1] - p[1]).powi(2) + (r[2] - p[2]).powi(2)).sqrt();
        let w_elbow: f32 = m.skin.joints[i]
            .iter()
            .zip(&m.skin.weights[i])
            .filter(|(j, _)| **j as usize == joint::L_ELBOW)
            .map(|(_, w)| *w)
            .sum();
        if w_elbow == 0.0 {
            assert!(d < 1e-6, "vertex {i} without forearm weight moved {d} m");
        } else {
            // Everything that moves lies in the distal 60 % of the upper arm or beyond.
            let along = (nalgebra::Point3::new(r[0] as f64, r[1] as f64, r[2] as f64) - shoulder)
                .dot(&axis);
            assert!(
                along > 0.4 * (elbow - shoulder).norm(),
                "vertex {i} moved near the shoulder"
            );
            if d > 0.05 {
                moved_far += 1;
            }
        }
    }
    assert!(
        moved_far > 500,
        "the hand and forearm swing ({moved_far} vertices > 5 cm)"
    );
    // The wrist joint is merged into the forearm: the forearm flexes forward (+z).
    let hand_z = |v: &[[f32; 3]]| {
        v.iter()
            .zip(&m.skin.weights)
            .zip(&m.skin.joints)
            .filter(|((_, w), j)| j[0] as usize == joint::L_ELBOW && w[0] > 0.99)
            .map(|((p, _), _)| p[2])
            .sum::<f32>()
    };
    assert!(hand_z(&posed.vertices) > hand_z(&rest.vertices));
}

#[test]
fn joint_limits_are_enforced() {
    let m = model();
    let knee = Pose::dof("l_knee").unwrap();
    let mut wild = Pose::default();
    wild.0[knee] = 5.0;
    wild.0[Pose::dof("r_elbow").unwrap()] = -1.0;
    wild.0[Pose::dof("neck.y").unwrap()] = 3.0;
    assert!(!wild.within_limits());
    let c = wild.clamped();
    assert!(c.within_limits());
    assert_eq!(c.0[knee], DOFS[knee].max);
    assert_eq!(c.0[Pose::dof("r_elbow").unwrap()], 0.0);
    // Evaluation clamps: the out-of-range pose looks exactly like the clamped one.
    let a = m.pose(&wild, &[]);
    let b = m.pose(&c, &[]);
    assert_eq!(max_dist(&a.vertices, &b.vertices), 0.0);
    // Every limited DOF has a proper range; the root is free.
    for d in &DOFS[6..] {
        assert!(
            d.min < d.max && d.min.is_finite() && d.max.is_finite(),
            "{}",
            d.name
        );
    }
    assert!(DOFS[..6]
        .iter()
        .all(|d| d.min.is_infinite() && d.max.is_infinite()));
}

#[test]
fn root_translation_and_rotation_are_rigid() {
    let m = model();
    let mut pose = Pose::default();
    pose.0[0] = 0.3;
    pose.0[4] = std::f64::consts::FRAC_PI_2; // quarter turn about y
    let rest = m.rest_shape(&[]);
    let posed = m.pose(&pose, &[]);
    let pelvis = rest.joints[joint::PELVIS];
    for (r, p) in rest.vertices.iter().zip(&posed.vertices).step_by(97) {
        // Rotation about y through the pelvis: (x, z) → (z, −x), then +0.3 m in x.
        let (dx, dz) = (r[0] as f64 - pelvis.x, r[2] as f64 - pelvis.z);
        let ex = pelvis.x + dz + 0.3;
        let ez = pelvis.z - dx;
        assert!((p[0] as f64 - ex).abs() < 1e-4 && (p[2] as f64 - ez).abs() < 1e-4);
        assert!((p[1] - r[1]).abs() < 1e-4);
    }
}

#[test]
fn joints_follow_the_shape() {
    let m = model();
    let tall = m.edit(&[], &Edit::single(Attribute::Height, 15.0));
    let a = m.rest_shape(&[]);
    let b = m.rest_shape(&tall);
    let dy = b.joints[joint::HEAD].y - a.joints[joint::HEAD].y;
    let dfoot = b.joints[joint::L_ANKLE].y - a.joints[joint::L_ANKLE].y;
    // 15 cm taller: the head joint rises relative to the ankle by most of it.
    assert!(
        (0.08..0.16).contains(&(dy - dfoot)),
        "head − ankle rose {} m",
        dy - dfoot
    );
}

#[test]
fn attributes_of_the_mean_body_are_adult() {
    let f = model().attributes_of(&[]);
    let within = |a: Attribute, lo: f64, hi: f64| {
        let v = f[a.index()];
        assert!((lo..hi).contains(&v), "{} = {v}", a.name());
    };
    within(Attribute::Height, 155.0, 185.0);
    within(Attribute::Weight, 50.0, 90.0);
    within(Attribute::BreastGirth, 80.0, 110.0);
    within(Attribute::WaistGirth, 60.0, 95.0);
    within(Attribute::HipGirth, 85.0, 110.0);
    within(Attribute::LegLength, 70.0, 90.0);
    within(Attribute::Muscularity, 30.0, 70.0);
    // Girths are ordered as on people: waist below bust and hips.
    assert!(f[3] < f[2] && f[3] < f[4]);
}

#[test]
fn shape_from_attributes_inverts_measure_on_the_mean() {
    let m = model();
    let f = m.attributes.mean_f.clone();
    let shape = m.shape_from_attributes(&std::array::from_fn(|i| f[i]));
    assert!(
        shape.iter().all(|l| l.abs() < 1e-6),
        "the mean attributes map to the mean shape"
    );
}

#[test]
fn every_edit_check_lands_on_its_request() {
    let r = report::report(model(), 2);
    assert!(
        r.variance_explained >= 0.97,
        "variance {}",
        r.variance_explained
    );
    assert!(r.heldout_vertex_rmse_mm <= 5.0);
    for c in &r.edit_checks {
        let a = Attribute::from_name(c.attribute).unwrap();
        assert!(
            c.worst_error <= tolerance(a),
            "{}: measured {} (worst error {})",
            c.edit,
            c.measured,
            c.worst_error
        );
        assert!(
            c.worst_fixed_drift_cm <= 0.5,
            "{}: fixed drift {}",
            c.edit,
            c.worst_fixed_drift_cm
        );
        assert!(c.pass);
    }
}

#[test]
fn a_free_attribute_follows_its_correlation() {
    // Weight +10 kg with height fixed: the girths grow, the height does not.
    let m = model();
    let delta = m.edit(&[], &Edit::single(Attribute::Weight, 10.0));
    let before = m.attributes_of(&[]);
    let after = m.attributes_of(&delta);
    assert!((after[0] - before[0]).abs() < 0.5);
    assert!(after[Attribute::WaistGirth.index()] > before[Attribute::WaistGirth.index()] + 3.0);
}
