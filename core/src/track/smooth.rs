//! Temporal smoothing of a pose track, so the warp does not jitter with per-frame fitting noise:
//! a zero-phase Gaussian filter over each run of consecutive tracked frames.
//!
//! The kernel stays symmetric at the ends of a run (its radius shrinks to the distance to the
//! end, so the end frames are kept): the filter has no phase lag and reproduces linear motion
//! exactly. The root rotation is filtered as unit quaternions — made sign-consistent along the
//! run, averaged and renormalised — so a full turn does not wrap; every other DOF (translations,
//! Euler and hinge angles, within their convex joint ranges) is filtered component-wise. The
//! shape Λ is constant over a track and untouched.

use crate::model::skeleton::DofKind;
use crate::model::{Pose, DOFS};
use crate::trackfile::Track;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Default σ (frames) of the CLI and the Body Track node.
pub const DEFAULT_SMOOTHING: f64 = 1.0;

/// Smooth the poses of `track` with a Gaussian of `sigma` frames (0 leaves them as they are).
pub fn smooth_track(track: &mut Track, sigma: f64) {
    if sigma.is_nan() || sigma <= 0.0 {
        return;
    }
    let mut start = 0;
    while start < track.frames.len() {
        let mut end = start + 1;
        while end < track.frames.len() && track.frames[end].frame == track.frames[end - 1].frame + 1
        {
            end += 1;
        }
        let poses: Vec<Pose> = track.frames[start..end].iter().map(|f| f.pose).collect();
        for (f, p) in track.frames[start..end]
            .iter_mut()
            .zip(smooth_run(&poses, sigma))
        {
            f.pose = p;
        }
        start = end;
    }
}

/// Root rotation-vector DOF indices (x, y, z).
fn root_rotation() -> [usize; 3] {
    let mut r = [0; 3];
    for (i, d) in DOFS.iter().enumerate() {
        if let DofKind::RootRotation(axis) = d.kind {
            r[axis] = i;
        }
    }
    r
}

/// One run of consecutive poses, smoothed.
pub fn smooth_run(poses: &[Pose], sigma: f64) -> Vec<Pose> {
    let n = poses.len();
    let radius = (3.0 * sigma).ceil() as usize;
    let weight = |k: usize| (-0.5 * (k as f64 / sigma).powi(2)).exp();
    let rot = root_rotation();
    // Sign-consistent quaternions of the root rotation.
    let mut quats: Vec<Quaternion<f64>> = Vec::with_capacity(n);
    for p in poses {
        let v = Vector3::new(p.0[rot[0]], p.0[rot[1]], p.0[rot[2]]);
        let mut q = *UnitQuaternion::from_scaled_axis(v).quaternion();
        if quats.last().is_some_and(|prev| prev.dot(&q) < 0.0) {
            q = -q;
        }
        quats.push(q);
    }
    (0..n)
        .map(|t| {
            let r = radius.min(t).min(n - 1 - t);
            let mut sum = [0.0; crate::model::POSE_DOFS];
            let mut q = Quaternion::new(0.0, 0.0, 0.0, 0.0);
            let mut total = 0.0;
            for s in t - r..=t + r {
                let w = weight(s.abs_diff(t));
                for (a, v) in sum.iter_mut().zip(poses[s].0) {
                    *a += w * v;
                }
                q += quats[s] * w;
                total += w;
            }
            let mut p = Pose(sum.map(|a| a / total));
            let v = nearest_turn(
                UnitQuaternion::from_quaternion(q).scaled_axis(),
                Vector3::new(poses[t].0[rot[0]], poses[t].0[rot[1]], poses[t].0[rot[2]]),
            );
            for (c, &i) in rot.iter().enumerate() {
                p.0[i] = v[c];
            }
            p
        })
        .collect()
}

/// The rotation vector of the same rotation as `v` (angle ± 2π about its axis) nearest to `near`:
/// the track keeps its own unwrapped angles through full turns.
fn nearest_turn(v: Vector3<f64>, near: Vector3<f64>) -> Vector3<f64> {
    let angle = v.norm();
    if angle < 1e-12 {
        return v;
    }
    let axis = v / angle;
    [-1.0, 0.0, 1.0]
        .map(|k| axis * (angle + k * std::f64::consts::TAU))
        .into_iter()
        .min_by(|a, b| (a - near).norm().total_cmp(&(b - near).norm()))
        .expect("three candidates")
}
