//! Projection and rasterisation of the posed body: the visibility buffer (which triangle is
//! seen at each pixel centre, with barycentrics) that the synthetic renderer shades and the
//! silhouette that tracking and the ground-truth checks compare with mattes.

mod raster;

pub use raster::{coverage, rasterize, Coverage, Faces, Visibility, Window, NO_TRIANGLE};

use crate::camera::Camera;
use crate::model::{BodyModel, Pose};

/// Nearest depth a perspective camera renders (metres).
pub const NEAR: f64 = 0.01;

/// Project vertices to (u, v, depth) pixels.
pub fn project(camera: &Camera, vertices: &[[f32; 3]]) -> Vec<[f64; 3]> {
    vertices
        .iter()
        .map(|v| camera.project([v[0] as f64, v[1] as f64, v[2] as f64]))
        .collect()
}

/// Depth below which a triangle is not drawn: behind a perspective camera's near plane; an
/// orthographic camera sees everything.
pub fn min_depth(camera: &Camera) -> f64 {
    match camera {
        Camera::ScaledOrthographic { .. } => f64::NEG_INFINITY,
        Camera::Perspective { .. } => NEAR,
    }
}

/// Rasterise the model's triangles (a closed mesh: its front faces only, [`Faces::Front`])
/// from vertices already projected by `camera`, over the camera's whole image.
pub fn rasterize_view(camera: &Camera, uvz: &[[f64; 3]], triangles: &[[u32; 3]]) -> Visibility {
    let [w, h] = camera.image_size();
    rasterize(
        uvz,
        triangles,
        w as usize,
        h as usize,
        min_depth(camera),
        Faces::Front,
    )
}

/// The pixels a closed mesh's front faces cover through `camera`, for a mesh over some of the
/// posed vertices (`vertices` lists them; `triangles` index that list).
pub fn submesh_coverage(
    camera: &Camera,
    posed: &[[f32; 3]],
    vertices: &[u32],
    triangles: &[[u32; 3]],
) -> Coverage {
    let [w, h] = camera.image_size();
    let uvz: Vec<[f64; 3]> = vertices
        .iter()
        .map(|&v| {
            let p = posed[v as usize];
            camera.project([p[0] as f64, p[1] as f64, p[2] as f64])
        })
        .collect();
    coverage(
        &uvz,
        triangles,
        w as usize,
        h as usize,
        min_depth(camera),
        Faces::Front,
    )
}

/// Visibility of the body with pose Φ and shape Λ through a camera.
pub fn visibility(model: &BodyModel, pose: &Pose, shape: &[f64], camera: &Camera) -> Visibility {
    let posed = model.pose(pose, shape);
    rasterize_view(camera, &project(camera, &posed.vertices), &model.triangles)
}

/// The model vertex a user points at image point `at` (pixels): of the triangles seen at the
/// pixels within `radius` of it, the corner whose projection is nearest `at`, if within
/// `radius`. Only the visible surface counts, so a point on the far side is never picked.
pub fn pick_vertex(
    model: &BodyModel,
    pose: &Pose,
    shape: &[f64],
    camera: &Camera,
    at: [f64; 2],
    radius: f64,
) -> Option<u32> {
    let posed = model.pose(pose, shape);
    let uvz = project(camera, &posed.vertices);
    let vis = rasterize_view(camera, &uvz, &model.triangles);
    let [w, h] = camera.image_size().map(|v| v as i64);
    let r = radius.max(0.0).ceil() as i64;
    let (cx, cy) = (at[0].floor() as i64, at[1].floor() as i64);
    let mut best: Option<(f64, u32)> = None;
    for y in (cy - r).max(0)..=(cy + r).min(h - 1) {
        for x in (cx - r).max(0)..=(cx + r).min(w - 1) {
            let t = vis.triangle((y * w + x) as usize);
            if t == NO_TRIANGLE {
                continue;
            }
            for &v in &model.triangles[t as usize] {
                let p = uvz[v as usize];
                let d = (p[0] - at[0]).hypot(p[1] - at[1]);
                if d <= radius && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, v));
                }
            }
        }
    }
    best.map(|(_, v)| v)
}

/// Binary silhouette (0 / 255 per pixel, rows top to bottom).
pub fn silhouette(model: &BodyModel, pose: &Pose, shape: &[f64], camera: &Camera) -> Vec<u8> {
    visibility(model, pose, shape, camera).mask()
}

/// Intersection over union of two binary masks (non-zero = inside); 1 when both are empty.
pub fn iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (*x != 0, *y != 0);
        inter += (x && y) as usize;
        union += (x || y) as usize;
    }
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::skeleton::DOFS;
    use crate::synth::{Scene, SynthOptions};
    use rand::{Rng, SeedableRng};

    /// The model's mesh is closed and wound as [`Faces::Front`] expects: its front faces alone
    /// give the same coverage as all its triangles and the same visibility (the triangle and
    /// barycentrics seen), orthographic and perspective, at random full-range poses with limbs
    /// crossing the body. Only where skinning folds the surface over itself may a pixel or
    /// two see another triangle; drawn with the opposite winding, every pixel would.
    #[test]
    fn the_front_faces_alone_draw_the_model() {
        let model = crate::model::committed();
        let opts = SynthOptions {
            views: 2,
            frames: 1,
            width: 320,
            height: 240,
            ..Default::default()
        };
        let mut cams = Scene::new(model, &opts).unwrap().cameras;
        cams.push(Camera::ScaledOrthographic {
            scale: 120.0,
            principal: [160.0, 120.0],
            image_size: [320, 240],
        });
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..8 {
            let mut pose = Pose::standing();
            for (d, dof) in DOFS.iter().enumerate().skip(3) {
                pose.0[d] = if d < 6 {
                    rng.gen_range(-1.5..1.5)
                } else {
                    rng.gen_range(dof.min..dof.max)
                };
            }
            let posed = model.pose(&pose, &[0.5, -0.3]);
            for cam in &cams {
                let uvz = project(cam, &posed.vertices);
                let [w, h] = cam.image_size().map(|v| v as usize);
                let d = min_depth(cam);
                let all = rasterize(&uvz, &model.triangles, w, h, d, Faces::All);
                let front = rasterize(&uvz, &model.triangles, w, h, d, Faces::Front);
                assert!(
                    front.mask().iter().filter(|&&m| m != 0).count() > 1000,
                    "in view"
                );
                let differ = (0..w * h)
                    .filter(|&i| {
                        front.triangle(i) != all.triangle(i) || front.bary(i) != all.bary(i)
                    })
                    .count();
                assert!(differ <= 2, "{differ} pixels see another triangle");
                let cover = |f| coverage(&uvz, &model.triangles, w, h, d, f);
                let a: Vec<usize> = cover(Faces::All).covered().collect();
                assert_eq!(cover(Faces::Front).covered().collect::<Vec<_>>(), a);
            }
        }
    }
}
