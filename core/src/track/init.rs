//! Automatic initialisation from the first matte: a scaled orthographic camera whose scale makes
//! the mean body as tall as the matte, the root placed on the matte's centroid, and the facing
//! direction chosen among candidates by silhouette XOR (ties go to facing the camera, since an
//! orthographic silhouette cannot tell a body from its depth mirror).

use super::fit::coverage;
use super::global::xor;
use super::mask::Mask;
use crate::camera::Camera;
use crate::model::{BodyModel, Pose, RestShape};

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

/// Facing the camera wins ties with its depth mirror: the bonus (in XOR pixels) of a pose.
pub fn facing_bonus(pose: &Pose, matte: &Mask) -> f64 {
    0.02 * matte.area() as f64 * pose.0[4].cos().max(0.0)
}

/// Camera and candidate initial poses for a matte, best first.
pub fn initialise(
    model: &BodyModel,
    rest: &RestShape,
    matte: &Mask,
) -> Option<(Camera, Vec<Pose>)> {
    let (bb, centroid) = matte_extent(matte)?;
    let base = Pose::standing();
    let posed = model.pose(&base, &[]);
    let (lo, hi) = posed
        .vertices
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(v[1]), h.max(v[1])));
    let scale = (bb[3] - bb[1]) / (hi - lo) as f64;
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
