//! Automatic initialisation from the first matte: a scaled orthographic camera whose scale makes
//! the mean body as tall as the matte, the root placed on the matte's centroid, and the facing
//! direction chosen among candidates by silhouette XOR (ties go to facing the camera, since an
//! orthographic silhouette cannot tell a body from its depth mirror). Calibrated views place
//! the root on the triangulated matte centroids instead.

use super::fit::coverage;
use super::global::{self, xor};
use super::mask::Mask;
use crate::camera::Camera;
use crate::model::skeleton::{joint::PELVIS, joint_transforms};
use crate::model::{BodyModel, Pose, RestShape};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Bounding rows and columns and the centroid of a matte (pixels), or None when it is empty.
pub fn matte_extent(m: &Mask) -> Option<([f64; 4], [f64; 2])> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for (i, _) in m.inside.iter().enumerate().filter(|(_, b)| **b) {
        let (x, y) = (i % m.width, i / m.width);
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
        sx += x as f64 + 0.5;
        sy += y as f64 + 0.5;
        n += 1;
    }
    (n > 0).then(|| {
        (
            [x0 as f64, y0 as f64, x1 as f64 + 1.0, y1 as f64 + 1.0],
            [sx / n as f64, sy / n as f64],
        )
    })
}

/// How squarely a pose faces the camera: the cosine of its root rotation's vertical component
/// (the yaw of an upright body; 1 facing the camera, below 0 facing away).
pub fn facing(pose: &Pose) -> f64 {
    pose.0[4].cos()
}

/// Facing the camera wins ties with its depth mirror: the bonus (in XOR pixels) of a pose.
pub fn facing_bonus(pose: &Pose, matte: &Mask) -> f64 {
    0.02 * matte.area() as f64 * facing(pose).max(0.0)
}

/// The depth mirror of a pose: the body reflected through the image plane (z → −z), which an
/// orthographic camera sees with the same silhouette, facing the other way. The reflection is
/// a half turn about the vertical after a left–right mirror, so the limbs swap sides, every
/// rotation off the sagittal plane (y and z Euler angles, root rotation vector y and z) changes
/// sign, and the root turns by π about y; the translation keeps the pelvis at its mirrored point.
pub fn depth_mirror(rest: &RestShape, pose: &Pose) -> Pose {
    let mut p = *pose;
    for pair in global::pairs() {
        p = global::swapped(&p, pair).expect("a limb pair");
    }
    for name in ["spine.y", "spine.z", "neck.y", "neck.z"] {
        let d = Pose::dof(name).expect("known DOF");
        p.0[d] = -p.0[d];
    }
    let mirrored = Vector3::new(pose.0[3], -pose.0[4], -pose.0[5]);
    let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    let root =
        UnitQuaternion::from_rotation_matrix(&turn) * UnitQuaternion::from_scaled_axis(mirrored);
    let r = root.scaled_axis();
    p.0[3..6].copy_from_slice(r.as_slice());
    let pelvis = |p: &Pose| joint_transforms(&rest.joints, p)[PELVIS] * rest.joints[PELVIS];
    let (before, after) = (pelvis(pose), pelvis(&p));
    let target = [before.x, before.y, -before.z];
    (0..3).for_each(|a| p.0[a] += target[a] - after[a]);
    p
}

/// The standing pose, the mean body in it, and that body's height (metres).
fn standing(model: &BodyModel) -> (Pose, crate::model::Posed, f64) {
    let base = Pose::standing();
    let posed = model.pose(&base, &[]);
    let (lo, hi) = posed
        .vertices
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(v[1]), h.max(v[1])));
    (base, posed, (hi - lo) as f64)
}

/// Camera and candidate initial poses for a matte, best first.
pub fn initialise(
    model: &BodyModel,
    rest: &RestShape,
    matte: &Mask,
) -> Option<(Camera, Vec<Pose>)> {
    let (bb, centroid) = matte_extent(matte)?;
    let (base, posed, tall) = standing(model);
    let scale = (bb[3] - bb[1]) / tall;
    let size = [matte.width as u32, matte.height as u32];
    let principal = [matte.width as f64 / 2.0, matte.height as f64 / 2.0];
    let cam = Camera::ScaledOrthographic {
        scale,
        principal,
        image_size: size,
    };
    let (cx, cy) = (
        posed.vertices.iter().map(|v| v[0] as f64).sum::<f64>() / posed.vertices.len() as f64,
        posed.vertices.iter().map(|v| v[1] as f64).sum::<f64>() / posed.vertices.len() as f64,
    );
    let mut scored: Vec<(f64, Pose)> = Vec::new();
    for k in 0..16 {
        let yaw = -std::f64::consts::PI + k as f64 * std::f64::consts::PI / 8.0;
        let mut p = base;
        p.0[0] = (centroid[0] - principal[0]) / scale - cx;
        p.0[1] = (principal[1] - centroid[1]) / scale - cy;
        p.0[4] = yaw;
        let mut posed = Vec::new();
        model.pose_rest(&p, rest, &mut posed);
        let x = xor(coverage(model, &posed, &cam).covered(), matte) as f64;
        scored.push((x - facing_bonus(&p, matte), p));
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    Some((cam, scored.into_iter().map(|s| s.1).collect()))
}

/// Camera centre and the unit world direction of the ray through pixel (u, v) of a
/// perspective camera (None for an orthographic one).
fn pixel_ray(cam: &Camera, uv: [f64; 2]) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let Camera::Perspective { k, r, t, .. } = cam else {
        return None;
    };
    let rm = Matrix3::from_fn(|i, j| r[i][j]);
    let centre = -(rm.transpose() * Vector3::from(*t));
    let y = (uv[1] - k[1][2]) / k[1][1];
    let x = (uv[0] - k[0][2] - k[0][1] * y) / k[0][0];
    Some((
        centre,
        (rm.transpose() * Vector3::new(x, y, 1.0)).normalize(),
    ))
}

/// The point nearest (least squares) to the rays through the mattes' centroids:
/// Σ (I − d dᵀ)(X − c) = 0. With one view, or rays too close to parallel, the depth comes
/// from the matte's height against the mean body's height `tall` (metres).
fn triangulate(cams: &[&Camera], mattes: &[&Mask], tall: f64) -> Option<Vector3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    let mut rays = Vec::new();
    for (cam, m) in cams.iter().zip(mattes) {
        let (bb, centroid) = matte_extent(m)?;
        let (c, d) = pixel_ray(cam, centroid)?;
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * c;
        rays.push((c, d, bb[3] - bb[1], cam));
    }
    if rays.len() > 1 && a.determinant().abs() > 1e-6 {
        return a.try_inverse().map(|ai| ai * b);
    }
    let (c, d, rows, cam) = rays.first()?;
    let Camera::Perspective { k, .. } = cam else {
        return None;
    };
    Some(c + d * (k[1][1] * tall / rows.max(1.0)))
}

/// Candidate initial poses for calibrated views, best first: the root on the triangulated
/// matte centroid, facing directions ranked by the silhouette XOR summed over the views.
pub fn initialise_calibrated(
    model: &BodyModel,
    rest: &RestShape,
    cams: &[&Camera],
    mattes: &[&Mask],
) -> Option<Vec<Pose>> {
    let (base, posed, tall) = standing(model);
    let centre = triangulate(cams, mattes, tall)?;
    let n = posed.vertices.len() as f64;
    let mean: [f64; 3] =
        std::array::from_fn(|a| posed.vertices.iter().map(|v| v[a] as f64).sum::<f64>() / n);
    let mut scored: Vec<(f64, Pose)> = (0..16)
        .map(|k| {
            let mut p = base;
            (0..3).for_each(|a| p.0[a] = centre[a] - mean[a]);
            p.0[4] = -std::f64::consts::PI + k as f64 * std::f64::consts::PI / 8.0;
            let mut posed = Vec::new();
            model.pose_rest(&p, rest, &mut posed);
            let x: usize = cams
                .iter()
                .zip(mattes)
                .map(|(cam, m)| xor(coverage(model, &posed, cam).covered(), m))
                .sum();
            (x as f64, p)
        })
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    Some(scored.into_iter().map(|s| s.1).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::skeleton::{DOFS, JOINT_COUNT};
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_depth_mirror_reflects_every_joint_and_keeps_the_silhouette() {
        let model = crate::model::committed();
        let rest = model.rest_shape(&[0.8, -0.5, 0.3]);
        let cam = Camera::ScaledOrthographic {
            scale: 120.0,
            principal: [160.0, 120.0],
            image_size: [320, 240],
        };
        // Left and right joints come in pairs from the shoulders on.
        let mirror = |j: usize| match j {
            0..5 => j,
            _ if j % 2 == 1 => j + 1,
            _ => j - 1,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..8 {
            let mut pose = Pose::standing();
            for (d, dof) in DOFS.iter().enumerate().skip(3) {
                let (lo, hi) = if d < 6 {
                    (-1.5, 1.5)
                } else {
                    (dof.min, dof.max)
                };
                pose.0[d] = rng.gen_range(lo..hi) * 0.8;
            }
            pose.0[0] = rng.gen_range(-0.3..0.3);
            let m = depth_mirror(&rest, &pose);
            let (mut a, mut b) = (Vec::new(), Vec::new());
            let ja = model.pose_rest(&pose, &rest, &mut a);
            let jb = model.pose_rest(&m, &rest, &mut b);
            for j in 0..JOINT_COUNT {
                let (p, q) = (ja[mirror(j)], jb[j]);
                let err = [p[0] - q[0], p[1] - q[1], -p[2] - q[2]];
                let e = err.iter().map(|x| x * x).sum::<f64>().sqrt();
                assert!(e < 2e-3, "joint {j}: {e} m off its reflection");
            }
            let mut alpha = vec![0u8; 320 * 240];
            coverage(model, &a, &cam)
                .covered()
                .for_each(|i| alpha[i] = 255);
            let matte = Mask::from_alpha(320, 240, &alpha);
            let x = xor(coverage(model, &b, &cam).covered(), &matte) as f64;
            assert!(
                x < 0.02 * matte.area() as f64,
                "XOR {x} of {}",
                matte.area()
            );
        }
    }
}
