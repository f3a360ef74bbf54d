//! Reshaping one frame (paper §5.2): the warp constraints that carry the tracked body to the
//! edited one.
//!
//! **Constraint vertices.** A fixed sparse subset of the mesh, [`PER_PART`] vertices for each
//! of the 15 body parts (a part is the set of vertices whose dominant skinning joint is that
//! joint). Within a part the vertices are chosen by farthest-point sampling on the mean rest
//! shape, starting from the vertex farthest from the part's centroid, so they spread over the
//! part's surface and the choice depends only on the model (deterministic, ties to the lower
//! index). See [`constraint_vertices`].
//!
//! **Per frame.** The subset is posed with the track's pose and shape Λ (source points s_i)
//! and with the edited shape Λ + ΔΛ in the same pose (target points t_i), and both are
//! projected with the view's camera. Vertices hidden behind other parts of the body in that
//! view are dropped: their image position would pull the visible surface in front of them.
//!
//! **Coordinates.** Constraints are in OFX canonical pixels at render scale 1: origin at the
//! bottom-left of the full-resolution frame, y up (`x = u`, `y = H − v`, where the camera gives
//! top-down pixels). The warp applies the render scale.

pub mod overlay;

use crate::camera::Camera;
use crate::model::{BodyModel, Edit, Pose};
use crate::render::{self, NO_TRIANGLE};
use crate::trackfile::Track;
use crate::warp::protect::{self, Protection};
use crate::warp::{Constraints, Rect};
use std::fmt;

/// Constraint vertices per body part.
pub const PER_PART: usize = 10;

/// Depth slack (model units, metres) within which a vertex counts as visible.
const VISIBILITY_SLACK: f64 = 0.04;

/// Every n-th vertex outlines the body for the protection ring.
const OUTLINE_STRIDE: usize = 7;

/// The fixed sparse constraint subset (see the module docs), sorted by part then pick order.
pub fn constraint_vertices(model: &BodyModel) -> Vec<u32> {
    let rest = model.rest_shape(&vec![0.0; model.shape_count()]).vertices;
    let parts = crate::model::skeleton::JOINT_COUNT;
    let mut out = Vec::with_capacity(parts * PER_PART);
    for part in 0..parts {
        let members: Vec<usize> = (0..model.vertex_count)
            .filter(|&v| model.skin.dominant_joint(v) == part)
            .collect();
        if members.is_empty() {
            continue;
        }
        let p = |v: usize| rest[v].map(|c| c as f64);
        let n = members.len() as f64;
        let centroid = members.iter().fold([0.0; 3], |a, &v| {
            let q = p(v);
            [a[0] + q[0] / n, a[1] + q[1] / n, a[2] + q[2] / n]
        });
        // Distance of every member to the chosen set so far (the centroid at first).
        let mut dist: Vec<f64> = members.iter().map(|&v| dist2(p(v), centroid)).collect();
        for _ in 0..PER_PART.min(members.len()) {
            let (k, _) = dist
                .iter()
                .enumerate()
                .fold((0, f64::NEG_INFINITY), |best, (i, &d)| {
                    if d > best.1 {
                        (i, d)
                    } else {
                        best
                    }
                });
            let chosen = p(members[k]);
            out.push(members[k] as u32);
            for (d, &v) in dist.iter_mut().zip(&members) {
                *d = d.min(dist2(p(v), chosen));
            }
        }
    }
    out
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Why no constraints could be built.
#[derive(Clone, Debug, PartialEq)]
pub enum EditError {
    /// The requested view is not in the track.
    NoSuchView {
        /// Requested view (0-based).
        view: usize,
        /// Views in the track.
        views: usize,
    },
    /// The track's shape vector does not fit the model.
    ShapeLength {
        /// Track's length.
        track: usize,
        /// Model's shape count.
        model: usize,
    },
}

impl fmt::Display for EditError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EditError::NoSuchView { view, views } => write!(
                f,
                "view {} requested but the track has {views} view(s)",
                view + 1
            ),
            EditError::ShapeLength { track, model } => {
                write!(f, "track shape has {track} coefficients, the model {model}")
            }
        }
    }
}

impl std::error::Error for EditError {}

/// Warp input for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEdit {
    /// Visible constraint vertices: tracked (src) → edited (dst) positions.
    pub constraints: Constraints,
    /// Mesh vertex of each constraint.
    pub vertices: Vec<u32>,
    /// Background protection anchors (zero displacement): a ring outside the dilated union of
    /// the tracked and edited body, a coarse background lattice and the frame border.
    pub anchors: Vec<[f32; 2]>,
    /// Full-resolution frame in OFX pixels.
    pub frame: Rect,
    /// Protection falloff `[x0, y0, x1, y1, feather]`: the bounding box of the tracked and
    /// edited body grown by half the protection margin, and the margin. The warp is kept inside
    /// the box and faded out over `feather` px beyond it, where the source is kept exactly:
    /// MLS displacements decay only as 1/d², so anchors alone leave sub-pixel drift far away.
    pub falloff: [f32; 5],
}

impl FrameEdit {
    /// The constraints the warp gets: with the protection anchors when `protect` is on.
    pub fn warp_constraints(&self, protect: bool) -> Constraints {
        if protect {
            self.constraints.with_anchors(&self.anchors)
        } else {
            self.constraints.clone()
        }
    }
}

/// Constraints for `frame` of `track` seen from `view` under `edit`, or `None` when the
/// track has no such frame. `vertices` is [`constraint_vertices`] of the same model.
pub fn constraints_for_frame(
    model: &BodyModel,
    vertices: &[u32],
    track: &Track,
    frame: i64,
    view: usize,
    edit: &Edit,
) -> Result<Option<FrameEdit>, EditError> {
    let camera = track.views.get(view).ok_or(EditError::NoSuchView {
        view,
        views: track.views.len(),
    })?;
    if track.shape.len() != model.shape_count() {
        return Err(EditError::ShapeLength {
            track: track.shape.len(),
            model: model.shape_count(),
        });
    }
    let Some(ft) = track.frame(frame) else {
        return Ok(None);
    };
    let (src_posed, dst_posed) = posed_pair(model, &track.shape, &ft.pose, edit);
    let src_uvz = render::project(camera, &src_posed);
    let dst_uvz = render::project(camera, &dst_posed);
    let [w, h] = camera.image_size();
    let vis = render::rasterize_view(camera, &src_uvz, &model.triangles);
    let to_ofx = |p: [f64; 3]| [p[0] as f32, (h as f64 - p[1]) as f32];
    let mut constraints = Constraints::default();
    let mut kept = Vec::new();
    for &v in vertices {
        let i = v as usize;
        if visible(&vis, src_uvz[i]) {
            constraints.src.push(to_ofx(src_uvz[i]));
            constraints.dst.push(to_ofx(dst_uvz[i]));
            kept.push(v);
        }
    }
    let frame_rect = Rect::new(0, 0, w as i32, h as i32);
    let outline: Vec<[f32; 2]> = src_uvz
        .iter()
        .chain(&dst_uvz)
        .step_by(OUTLINE_STRIDE)
        .map(|&p| to_ofx(p))
        .collect();
    let prot = protection(camera, &constraints, frame_rect);
    let anchors = protect::anchors(&outline, &prot);
    let grow = 0.5 * prot.margin;
    let falloff = outline.iter().fold(
        [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            prot.margin,
        ],
        |b, p| {
            [
                b[0].min(p[0] - grow),
                b[1].min(p[1] - grow),
                b[2].max(p[0] + grow),
                b[3].max(p[1] + grow),
                b[4],
            ]
        },
    );
    Ok(Some(FrameEdit {
        constraints,
        vertices: kept,
        anchors,
        frame: frame_rect,
        falloff,
    }))
}

/// The body with `shape` in `pose`, and the edited body (shape Λ + ΔΛ, same pose) standing on
/// the same ground: shape changes move the skeleton's joints, so the edited body is shifted
/// vertically until its lowest vertex is at the height of the tracked body's lowest vertex
/// (feet stay on the floor; a taller actor grows upwards).
pub fn posed_pair(
    model: &BodyModel,
    shape: &[f64],
    pose: &Pose,
    edit: &Edit,
) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let delta = model.edit(shape, edit);
    let edited: Vec<f64> = shape.iter().zip(&delta).map(|(a, b)| a + b).collect();
    let src = model.pose(pose, shape).vertices;
    let mut dst = model.pose(pose, &edited).vertices;
    let low = |v: &[[f32; 3]]| v.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
    let lift = low(&src) - low(&dst);
    for p in &mut dst {
        p[1] += lift;
    }
    (src, dst)
}

/// Protection layout: a margin of 6 % of the frame diagonal, and at least twice the largest
/// constraint displacement so the ring never sits inside the moving band.
fn protection(camera: &Camera, c: &Constraints, frame: Rect) -> Protection {
    let [w, h] = camera.image_size();
    let diag = ((w as f32).powi(2) + (h as f32).powi(2)).sqrt();
    let moved = c
        .src
        .iter()
        .zip(&c.dst)
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        .fold(0.0f32, f32::max);
    let margin = (0.06 * diag).max(2.0 * moved).max(4.0);
    Protection {
        margin,
        spacing: 0.6 * margin,
        lattice: 1.2 * margin,
        frame,
    }
}

/// A vertex is visible when some pixel around it shows a surface within the slack of its
/// depth, or shows background (it lies on the silhouette).
fn visible(vis: &render::Visibility, p: [f64; 3]) -> bool {
    let (cx, cy) = (p[0].floor() as i64, p[1].floor() as i64);
    for y in cy - 1..=cy + 1 {
        for x in cx - 1..=cx + 1 {
            if x < 0 || y < 0 || x >= vis.width as i64 || y >= vis.height as i64 {
                return true;
            }
            let i = y as usize * vis.width + x as usize;
            if vis.triangle(i) == NO_TRIANGLE || vis.depth(i) >= p[2] - VISIBILITY_SLACK {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::committed as model;
    use crate::model::skeleton::joint;
    use crate::model::Attribute;
    use crate::synth::{Scene, SynthOptions};

    fn track() -> Track {
        let opts = SynthOptions {
            frames: 2,
            width: 256,
            height: 144,
            ..SynthOptions::default()
        };
        Scene::new(model(), &opts).expect("scene").track()
    }

    #[test]
    fn subset_has_per_part_vertices_and_is_deterministic() {
        let m = model();
        let v = constraint_vertices(m);
        assert_eq!(v, constraint_vertices(m));
        for part in 0..crate::model::skeleton::JOINT_COUNT {
            let n = v
                .iter()
                .filter(|&&x| m.skin.dominant_joint(x as usize) == part)
                .count();
            assert!((5..=10).contains(&n), "part {part}: {n} vertices");
        }
        let mut u = v.clone();
        u.sort_unstable();
        u.dedup();
        assert_eq!(u.len(), v.len(), "no vertex twice");
    }

    #[test]
    fn zero_edit_keeps_points() {
        let m = model();
        let t = track();
        let e = Edit {
            delta: [0.0; 7],
            fixed: [false; 7],
        };
        let fe = constraints_for_frame(m, &constraint_vertices(m), &t, 1, 0, &e)
            .unwrap()
            .unwrap();
        assert!(fe.constraints.src.len() >= 40);
        assert_eq!(fe.constraints.src, fe.constraints.dst);
    }

    #[test]
    fn waist_edit_moves_waist_points_outwards() {
        let m = model();
        let t = track();
        let verts = constraint_vertices(m);
        let e = Edit::single(Attribute::WaistGirth, 20.0);
        let fe = constraints_for_frame(m, &verts, &t, 1, 0, &e)
            .unwrap()
            .unwrap();
        let c = &fe.constraints;
        let cx = c.src.iter().map(|p| p[0]).sum::<f32>() / c.src.len() as f32;
        // Spine-part points: horizontal distance to the body axis grows on average.
        let spine: Vec<usize> = (0..c.src.len())
            .filter(|&i| m.skin.dominant_joint(fe.vertices[i] as usize) == joint::SPINE)
            .collect();
        assert!(spine.len() >= 3);
        let grow: f32 = spine
            .iter()
            .map(|&i| (c.dst[i][0] - cx).abs() - (c.src[i][0] - cx).abs())
            .sum::<f32>();
        assert!(grow > 0.5, "net outward motion {grow} px");
        let moved = c
            .src
            .iter()
            .zip(&c.dst)
            .filter(|(a, b)| (a[0] - b[0]).abs() > 0.2)
            .count();
        assert!(moved > 0);
        // Anchors keep clear of the body: none coincides with a constraint.
        for a in &fe.anchors {
            for s in c.src.iter().chain(&c.dst) {
                assert!((a[0] - s[0]).abs() + (a[1] - s[1]).abs() > 1.0);
            }
        }
    }

    #[test]
    fn missing_frame_and_bad_view() {
        let m = model();
        let t = track();
        let verts = constraint_vertices(m);
        let e = Edit::single(Attribute::WaistGirth, 5.0);
        assert_eq!(
            constraints_for_frame(m, &verts, &t, 999, 0, &e).unwrap(),
            None
        );
        let err = constraints_for_frame(m, &verts, &t, 1, 3, &e).unwrap_err();
        assert!(err.to_string().contains("view 4"), "{err}");
    }
}
