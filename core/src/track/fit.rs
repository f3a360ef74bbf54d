//! One frame's fit (paper Eq. 1–2): Levenberg-Marquardt over the pose (and optionally the
//! shape) on the silhouette term — model contour → matte edge through the matte's signed
//! distance, and matte contour → nearest model contour point (its offset along the matte's
//! normal, and at a lower weight along its tangent) — plus the feature term (a surface
//! point seen under a feature at t−1 must project onto the feature at t) and priors (temporal
//! smoothness, shape Mahalanobis prior; joint limits by projection). Correspondences are
//! re-established after every accepted step (ICP style).

use super::kinematics::{apply_step, Kinematics};
use super::mask::Mask;
use super::nearest::NearestContour;
use crate::camera::Camera;
use crate::model::{BodyModel, Pose, RestShape, POSE_DOFS};
use crate::render::{self, Visibility};
use nalgebra::{DMatrix, DVector, Vector3};
use std::sync::atomic::{AtomicBool, Ordering};

/// A surface point (barycentric in a triangle, given by its model vertices) that should
/// project to `target`.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceObs {
    pub corners: [u32; 3],
    pub bary: [f64; 3],
    pub target: [f64; 2],
}

#[derive(Clone, Debug)]
pub struct FitSettings {
    pub iterations: usize,
    /// Use every n-th contour pixel.
    pub stride: usize,
    pub w_silhouette: f64,
    /// Weight, relative to the normal part, of the tangential part of a matte contour pixel's
    /// offset to its nearest model contour point. Which model point is nearest shifts along
    /// the contour from step to step, so at full weight that part holds the contour from
    /// sliding along itself, as point-to-point ICP does, and the shape and pose converged
    /// slowly; with none, the ends of the limbs lost their pull along the limb. On 42
    /// synthetic monocular clips (walk, jog and turn, seeds 1–14) mean joint error and IoU
    /// against the true silhouette at 1 / 0.7 / 0.5 / 0.3 / 0: 1.259 % 0.927, 1.161 % 0.929,
    /// 1.081 % 0.933, 1.109 % 0.932, 2.016 % 0.925; on 21 clips not used to choose it (seeds
    /// 15–21) at 1 / 0.6 / 0.5 / 0.4: 1.830 % 0.932, 1.503 % 0.934, 1.221 % 0.939,
    /// 1.134 % 0.935.
    pub w_tangent: f64,
    pub w_feature: f64,
    /// Weight of a user pin's image residual (not robust: the user is right).
    pub w_pin: f64,
    /// Residual per radian (or per pixel of root motion) of departure from the predicted pose,
    /// per square root of the number of silhouette residuals (so it keeps its weight relative
    /// to the data whatever the image size). With one view.
    pub w_smooth: f64,
    /// The same with several calibrated views. One view needs the prior to hold the pose in
    /// depth; several see the depth, and there the prior mostly lags fast motion (a jog's limbs).
    pub w_smooth_views: f64,
    pub w_shape_prior: f64,
    /// Residual per radian of the [`TWISTS`] away from none, per square root of the number of
    /// silhouette residuals.
    pub w_twist: f64,
    /// Residual per radian of the shoulders' swing and spread ([`ARM_HANG`]) away from the
    /// standing pose's, per square root of the number of silhouette residuals.
    pub w_arm: f64,
    /// Correspondences farther than this (pixels) are ignored.
    pub max_distance: f64,
}

impl FitSettings {
    /// The frame-to-frame smoothness weight for a frame seen in `views` views.
    pub fn w_frame(&self, views: usize) -> f64 {
        if views > 1 {
            self.w_smooth_views
        } else {
            self.w_smooth
        }
    }
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            iterations: 12,
            stride: 2,
            w_silhouette: 1.0,
            w_tangent: 0.5,
            w_feature: 0.5,
            w_pin: 5.0,
            w_smooth: 1.0,
            w_smooth_views: 0.3,
            w_shape_prior: 3.0,
            w_twist: 2.0,
            w_arm: 0.5,
            max_distance: 80.0,
        }
    }
}

/// What a frame's fit is judged against in one view.
pub struct FrameTarget<'a> {
    pub cam: &'a Camera,
    pub matte: &'a Mask,
    pub contour: &'a [usize],
    pub features: &'a [SurfaceObs],
    /// The user's pins at this frame: the surface point must project onto its target.
    pub pins: &'a [SurfaceObs],
    /// The pose predicted from the previous frames (smoothness anchor).
    pub previous: Option<&'a Pose>,
}

/// Model silhouette at a pose, rendered from the fitting mesh ([`BodyModel::fit_mesh`]):
/// visibility (its triangles) and the contour pixels.
#[derive(Clone)]
pub struct ModelView {
    pub vis: Visibility,
    pub contour: Vec<usize>,
}

impl ModelView {
    /// The model vertices of the fitting-mesh triangle seen at pixel i, with the barycentric
    /// weights of its centre, if any.
    pub fn surface_at(&self, model: &BodyModel, i: usize) -> Option<([u32; 3], [f64; 3])> {
        let t = self.vis.triangle(i);
        (t != render::NO_TRIANGLE)
            .then(|| (model.fit_mesh().corners[t as usize], bary_at(&self.vis, i)))
    }
}

pub fn model_view(model: &BodyModel, rest: &RestShape, pose: &Pose, cam: &Camera) -> ModelView {
    let mesh = model.fit_mesh();
    let posed = model.pose_rest_list(pose, rest, &mesh.vertices);
    let uvz = render::project(cam, &posed);
    let vis = render::rasterize_view(cam, &uvz, &mesh.triangles);
    let contour = vis.contour();
    ModelView { vis, contour }
}

/// The model's silhouette at a pose, as the pixels the fitting mesh covers (`posed`: model
/// vertices posed, at least the fitting mesh's).
pub fn coverage(model: &BodyModel, posed: &[[f32; 3]], cam: &Camera) -> render::Coverage {
    let mesh = model.fit_mesh();
    render::submesh_coverage(cam, posed, &mesh.vertices, &mesh.triangles)
}

/// d(u, v)/d(X) of a camera at a world point: 2 × 3.
fn projection_jacobian(cam: &Camera, p: Vector3<f64>) -> [[f64; 3]; 2] {
    match cam {
        Camera::ScaledOrthographic { scale, .. } => [[*scale, 0.0, 0.0], [0.0, -*scale, 0.0]],
        Camera::Perspective { k, r, t, .. } => {
            let c: [f64; 3] =
                std::array::from_fn(|i| r[i][0] * p.x + r[i][1] * p.y + r[i][2] * p.z + t[i]);
            let iz = 1.0 / c[2];
            // d(x/z, y/z)/dc, then K's 2 × 2 part, then R.
            let dn = [[iz, 0.0, -c[0] * iz * iz], [0.0, iz, -c[1] * iz * iz]];
            let du = [
                [
                    k[0][0] * dn[0][0] + k[0][1] * dn[1][0],
                    k[0][0] * dn[0][1] + k[0][1] * dn[1][1],
                    k[0][0] * dn[0][2] + k[0][1] * dn[1][2],
                ],
                [k[1][1] * dn[1][0], k[1][1] * dn[1][1], k[1][1] * dn[1][2]],
            ];
            std::array::from_fn(|a| {
                std::array::from_fn(|b| (0..3).map(|i| du[a][i] * r[i][b]).sum())
            })
        }
    }
}

/// Accumulates the normal equations of weighted residuals, or (without `jacobian`) only
/// their cost, to judge a trial step.
struct Normal {
    jacobian: bool,
    h: DMatrix<f64>,
    g: DVector<f64>,
    cost: f64,
    sil_sq: f64,
    sil_n: usize,
}

impl Normal {
    fn new(p: usize, jacobian: bool) -> Normal {
        let q = if jacobian { p } else { 0 };
        Normal {
            jacobian,
            h: DMatrix::zeros(q, q),
            g: DVector::zeros(q),
            cost: 0.0,
            sil_sq: 0.0,
            sil_n: 0,
        }
    }
    fn merge(&mut self, o: &Normal) {
        self.h += &o.h;
        self.g += &o.g;
        self.cost += o.cost;
        self.sil_sq += o.sil_sq;
        self.sil_n += o.sil_n;
    }

    /// √ of the count of silhouette residuals: the priors' scale against the data.
    fn data_scale(&self) -> f64 {
        (self.sil_n.max(1) as f64).sqrt()
    }

    /// RMS silhouette residual (pixels).
    fn silhouette_rms(&self) -> f64 {
        (self.sil_sq / self.sil_n.max(1) as f64).sqrt()
    }

    /// Adds residual r with Jacobian row j: g += j r and the lower triangle of H += j jᵀ
    /// (stored column by column, so each column's part is one contiguous run; mirrored once
    /// the sums are complete).
    fn add(&mut self, r: f64, j: &[f64]) {
        self.cost += r * r;
        if !self.jacobian {
            return;
        }
        let n = j.len();
        let h = self.h.as_mut_slice();
        for a in 0..n {
            let ja = j[a];
            if ja == 0.0 {
                continue;
            }
            self.g[a] += ja * r;
            for (hb, jb) in h[a * n + a..(a + 1) * n].iter_mut().zip(&j[a..]) {
                *hb += ja * jb;
            }
        }
    }

    /// A residual `w · value` of parameter `i` alone (its Jacobian row is `w` at `i`), as
    /// [`Normal::add`] takes it without the row.
    fn add_one(&mut self, i: usize, w: f64, value: f64) {
        let r = w * value;
        self.cost += r * r;
        if self.jacobian && w != 0.0 {
            self.g[i] += w * r;
            self.h[(i, i)] += w * w;
        }
    }
}

/// Posed surface points with their Jacobians (pose columns, then shape columns), each
/// vertex's computed once per linearisation.
struct Points<'a> {
    model: &'a BodyModel,
    rest: &'a RestShape,
    kin: Kinematics,
    with_shape: bool,
    /// Per vertex: where its point is in `points` ([`u32::MAX`]: not computed yet).
    slot: Vec<u32>,
    points: Vec<Vector3<f64>>,
    /// The Jacobian columns of the computed vertices, `columns` per vertex, in slot order.
    cols: Vec<[f64; 3]>,
    columns: usize,
}

impl<'a> Points<'a> {
    /// Points with their Jacobians' columns, or (without `jacobian`) their positions only.
    fn new(
        model: &'a BodyModel,
        rest: &'a RestShape,
        kin: Kinematics,
        with_shape: bool,
        jacobian: bool,
    ) -> Self {
        let columns = match (jacobian, with_shape) {
            (false, _) => 0,
            (true, false) => POSE_DOFS,
            (true, true) => POSE_DOFS + model.shape_count(),
        };
        Points {
            model,
            rest,
            kin,
            with_shape,
            slot: vec![u32::MAX; model.vertex_count],
            points: Vec::new(),
            cols: Vec::new(),
            columns,
        }
    }

    /// Vertex v's slot, computing its point and columns the first time.
    fn vertex(&mut self, v: u32) -> usize {
        let s = self.slot[v as usize];
        if s != u32::MAX {
            return s as usize;
        }
        let s = self.points.len();
        self.slot[v as usize] = s as u32;
        if self.columns == 0 {
            let p = self.kin.position(self.model, self.rest, v as usize);
            self.points.push(p);
            return s;
        }
        let mut jac = [[0.0; 3]; POSE_DOFS];
        let mut sj = Vec::new();
        let p = self.kin.vertex(
            self.model,
            self.rest,
            v as usize,
            &mut jac,
            self.with_shape.then_some(&mut sj),
        );
        self.points.push(p);
        self.cols.extend_from_slice(&jac);
        self.cols.extend(sj);
        s
    }

    /// The surface point at barycentric `bary` in the triangle of model vertices `t`, its
    /// columns into `cols`.
    fn surface(&mut self, t: [u32; 3], bary: [f64; 3], cols: &mut Vec<[f64; 3]>) -> Vector3<f64> {
        let mut p = Vector3::zeros();
        cols.clear();
        cols.resize(self.columns, [0.0; 3]);
        for k in 0..3 {
            let s = self.vertex(t[k]);
            p += bary[k] * self.points[s];
            let ck = &self.cols[s * self.columns..(s + 1) * self.columns];
            for (c, d) in cols.iter_mut().zip(ck) {
                (0..3).for_each(|i| c[i] += bary[k] * d[i]);
            }
        }
        p
    }
}

fn bary_at(vis: &Visibility, i: usize) -> [f64; 3] {
    let [b1, b2] = vis.bary(i).map(|b| b as f64);
    [1.0 - b1 - b2, b1, b2]
}

/// Linearised energy at a pose/shape, summed over the views (Eq. 1): cost, normal equations
/// and RMS silhouette error (px), with each view's model silhouette. `seen`: the model's
/// silhouettes at this pose and shape already rendered, one per target. Without `jacobian`,
/// the cost alone (the same bits as with it).
#[allow(clippy::too_many_arguments)]
fn linearise(
    model: &BodyModel,
    rest: &RestShape,
    shape: &[f64],
    pose: &Pose,
    seen: Option<Vec<ModelView>>,
    targets: &[FrameTarget],
    s: &FitSettings,
    with_shape: bool,
    jacobian: bool,
) -> (Normal, Vec<ModelView>) {
    use rayon::prelude::*;
    let m = if with_shape { model.shape_count() } else { 0 };
    let np = POSE_DOFS + m;
    // The views in parallel, each into its own sums, added up in view order.
    let view_terms = |(target, seen): (&FrameTarget, Option<ModelView>)| {
        let mut ne = Normal::new(np, jacobian);
        let kin = Kinematics::new(model, rest, pose, with_shape && jacobian);
        let mut pts = Points::new(model, rest, kin, with_shape, jacobian);
        let view = seen.unwrap_or_else(|| model_view(model, rest, pose, target.cam));
        add_view(&mut ne, &mut pts, &view, target, s);
        (ne, view)
    };
    let seen: Vec<Option<ModelView>> = match seen {
        Some(views) => {
            assert_eq!(views.len(), targets.len(), "one rendered view per target");
            views.into_iter().map(Some).collect()
        }
        None => targets.iter().map(|_| None).collect(),
    };
    let (mut ne, mut views) = (Normal::new(np, jacobian), Vec::with_capacity(targets.len()));
    for (i, (n, v)) in targets
        .par_iter()
        .zip(seen)
        .map(view_terms)
        .collect::<Vec<_>>()
        .into_iter()
        .enumerate()
    {
        if i == 0 {
            ne = n;
        } else {
            ne.merge(&n);
        }
        views.push(v);
    }
    add_priors(&mut ne, pose, &shape[..m.min(shape.len())], targets, s);
    // Mirror the lower triangle.
    for a in 0..ne.g.len() {
        for b in 0..a {
            ne.h[(b, a)] = ne.h[(a, b)];
        }
    }
    (ne, views)
}

/// One view's data terms against the model's silhouette `view`: silhouette both ways,
/// features and pins.
fn add_view(
    ne: &mut Normal,
    pts: &mut Points,
    view: &ModelView,
    target: &FrameTarget,
    s: &FitSettings,
) {
    let cam = target.cam;
    let np = ne.g.len();
    let w = target.matte.width;
    let mut row = vec![0.0; np];
    let mut cols = Vec::new();
    let project_row =
        |row: &mut Vec<f64>, p: Vector3<f64>, cols: &[[f64; 3]], grad: [f64; 2], weight: f64| {
            // Judging a trial step by its cost: no columns, no row.
            if cols.is_empty() {
                return;
            }
            let jp = projection_jacobian(cam, p);
            let a: [f64; 3] = std::array::from_fn(|i| grad[0] * jp[0][i] + grad[1] * jp[1][i]);
            for (r, c) in row.iter_mut().zip(cols) {
                *r = weight * (a[0] * c[0] + a[1] * c[1] + a[2] * c[2]);
            }
        };
    // Model contour → matte contour: r = SDF_matte(π(P)) − contour_sdf.
    let seen = |i: usize| {
        view.surface_at(pts.model, i)
            .expect("a contour pixel is covered")
    };
    let matched = contour_sdf(cam);
    for &i in view.contour.iter().step_by(s.stride) {
        let (tri, bary) = seen(i);
        let p = pts.surface(tri, bary, &mut cols);
        let uv = cam.project([p.x, p.y, p.z]);
        let (d, grad) = target.matte.sdf_at(uv[0], uv[1]);
        let d = d - matched;
        if d.abs() > s.max_distance {
            continue;
        }
        project_row(&mut row, p, &cols, grad, s.w_silhouette);
        ne.add(s.w_silhouette * d, &row);
        ne.sil_sq += d * d;
        ne.sil_n += 1;
    }
    // Matte contour → nearest model contour point: r = π(P) − pixel, along the matte's
    // normal at the pixel, and along its tangent at `w_tangent` of the weight (both image
    // axes at full weight where the normal vanishes).
    let nearest = NearestContour::new(&view.contour, w);
    for &i in target.contour.iter().step_by(s.stride) {
        let Some(j) = nearest.get(i, s.max_distance) else {
            continue;
        };
        let (tri, bary) = seen(j);
        let p = pts.surface(tri, bary, &mut cols);
        let uv = cam.project([p.x, p.y, p.z]);
        let px = [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5];
        let r = [uv[0] - px[0], uv[1] - px[1]];
        let (n, tangent) = match target.matte.normal(i) {
            Some(n) => (n, s.w_tangent),
            None => ([1.0, 0.0], 1.0),
        };
        for (axis, weight) in [(n, 1.0), ([-n[1], n[0]], tangent)] {
            let weight = weight * s.w_silhouette;
            project_row(&mut row, p, &cols, axis, weight);
            ne.add(weight * (axis[0] * r[0] + axis[1] * r[1]), &row);
        }
        ne.sil_sq += r[0] * r[0] + r[1] * r[1];
        ne.sil_n += 2;
    }
    // Features: the surface point under a feature at t−1 follows it (Cauchy-weighted).
    for f in target.features {
        let p = pts.surface(f.corners, f.bary, &mut cols);
        let uv = cam.project([p.x, p.y, p.z]);
        let r = [uv[0] - f.target[0], uv[1] - f.target[1]];
        let n = (r[0] * r[0] + r[1] * r[1]).sqrt();
        let robust = s.w_feature / (1.0 + (n / 4.0).powi(2)).sqrt();
        for (grad, ra) in [([1.0, 0.0], r[0]), ([0.0, 1.0], r[1])] {
            project_row(&mut row, p, &cols, grad, robust);
            ne.add(robust * ra, &row);
        }
    }
    // Pins: r = π(P) − target, at full weight.
    for f in target.pins {
        let p = pts.surface(f.corners, f.bary, &mut cols);
        let uv = cam.project([p.x, p.y, p.z]);
        for (grad, axis) in [([1.0, 0.0], 0), ([0.0, 1.0], 1)] {
            project_row(&mut row, p, &cols, grad, s.w_pin);
            ne.add(s.w_pin * (uv[axis] - f.target[axis]), &row);
        }
    }
}

/// The matte's signed distance that a model contour point is matched to. The point is the
/// centre of one of the model's contour pixels, and the matte's own contour pixel centres lie
/// at −½ (its distance is 0 on the boundary between pixel centres): matched to 0, the fit
/// came out about ¼ px too wide all round (monocular walk seed 1: per frame 496 px only the
/// tracked model covered against 226 only the true one; matched to −½, 392 against 295).
/// Taken for one view only: with calibrated views the silhouettes fitted better too, but the
/// 3D joint error rose (4-view walk and jog seed 1: 1.04 → 1.16 cm and 1.44 → 1.53 cm; the
/// tests' 12-frame 4-view jog at the weaker smoothness prior 2.65 cm, against 2.98 cm at the
/// monocular one, where it had been under 0.8× that).
fn contour_sdf(cam: &Camera) -> f64 {
    match cam {
        Camera::ScaledOrthographic { .. } => -0.5,
        Camera::Perspective { .. } => 0.0,
    }
}

/// The rotations about the vertical axis the twist prior holds near none.
pub const TWISTS: [&str; 5] = [
    "spine.y",
    "l_shoulder.y",
    "r_shoulder.y",
    "l_hip.y",
    "r_hip.y",
];

/// The shoulder angles the arm prior holds near the standing pose's (arms hanging): the
/// forward swing and the sideways spread of each upper arm.
pub const ARM_HANG: [&str; 4] = [
    "l_shoulder.x",
    "r_shoulder.x",
    "l_shoulder.z",
    "r_shoulder.z",
];

/// Priors: smoothness to the previous frame, twists, arms, shape Mahalanobis.
/// `shape`: the coefficients solved for (none when only the pose is).
fn add_priors(
    ne: &mut Normal,
    pose: &Pose,
    shape: &[f64],
    targets: &[FrameTarget],
    s: &FitSettings,
) {
    let Some(first) = targets.first() else {
        return;
    };
    let scale = pixel_scale(first.cam);
    let data = ne.data_scale();
    if let Some(prev) = first.previous {
        let w_smooth = s.w_frame(targets.len());
        let root = root_turn(pose, prev);
        for d in 0..POSE_DOFS {
            let unit = frame_prior_unit(d, scale);
            let diff = if (3..6).contains(&d) {
                root[d - 3]
            } else {
                pose.0[d] - prev.0[d]
            };
            ne.add_one(d, w_smooth * data * unit, diff);
        }
    }
    // Twists: silhouettes hardly see a rotation about the vertical through the spine, a
    // shoulder or a hip, and trade it between the root and the limbs (a pelvis turned one way,
    // both legs twisted back); held near none unless the data say otherwise.
    for name in TWISTS {
        let d = Pose::dof(name).expect("known DOF");
        ne.add_one(d, s.w_twist * data, pose.0[d]);
    }
    // Arms: an arm in front of or behind the torso is hardly seen by the silhouette, and the
    // fit folded it out of sight (jog seed 6: the far upper arm raised 125° forward with the
    // elbow fully bent, its elbow 46 px off the truth over the whole clip); held near hanging
    // unless the data say otherwise.
    let standing = Pose::standing();
    for name in ARM_HANG {
        let d = Pose::dof(name).expect("known DOF");
        ne.add_one(d, s.w_arm * data, pose.0[d] - standing.0[d]);
    }
    for (k, &c) in shape.iter().enumerate() {
        ne.add_one(POSE_DOFS + k, s.w_shape_prior, c);
    }
}

/// The frame-to-frame prior's weight on DOF `d` against its weight per radian: root
/// translation counts in pixels (`scale` per unit, [`pixel_scale`]), at a third of that weight.
fn frame_prior_unit(d: usize, scale: f64) -> f64 {
    if d < 3 {
        scale / 3.0
    } else {
        1.0
    }
}

/// Pixels per unit of root translation that the priors count (a perspective view's at 4 m).
pub fn pixel_scale(cam: &Camera) -> f64 {
    match cam {
        Camera::ScaledOrthographic { scale, .. } => *scale,
        Camera::Perspective { k, .. } => k[0][0] / 4.0,
    }
}

/// A frame's energy at `pose` (shape fixed), linearised over the pose DOFs: the solve over
/// many frames at once of settling (`super::settle`) adds them up.
pub struct Linearised {
    /// Gauss-Newton normal matrix and gradient (empty without the Jacobians), and cost.
    pub h: DMatrix<f64>,
    pub g: DVector<f64>,
    pub cost: f64,
    /// √ of the count of silhouette residuals: the scale of the priors against the data.
    pub data: f64,
    /// RMS silhouette residual (pixels) over all views.
    pub error: f64,
    /// The model's silhouette in each view.
    pub views: Vec<ModelView>,
}

/// The energy of `pose` against `targets` linearised ([`Linearised`]; its cost alone
/// without `jacobian`); `seen` as in [`fit_seen`].
pub fn linearised(
    model: &BodyModel,
    rest: &RestShape,
    pose: &Pose,
    seen: Option<Vec<ModelView>>,
    targets: &[FrameTarget],
    s: &FitSettings,
    jacobian: bool,
) -> Linearised {
    let (ne, views) = linearise(model, rest, &[], pose, seen, targets, s, false, jacobian);
    Linearised {
        data: ne.data_scale(),
        error: ne.silhouette_rms(),
        h: ne.h,
        g: ne.g,
        cost: ne.cost,
        views,
    }
}

/// The root rotation's departure from `prev`: the difference of the rotation vectors, with
/// `prev`'s taken on the same turn as `pose`'s. A fit's rotation vectors wrap at a half turn
/// ([`apply_step`]), so two of nearly the same rotation on either side of it are 2π apart,
/// and a body turning through facing away would be held back by a full turn.
fn root_turn(pose: &Pose, prev: &Pose) -> Vector3<f64> {
    let v = |p: &Pose| Vector3::new(p.0[3], p.0[4], p.0[5]);
    v(pose) - super::smooth::nearest_turn(v(prev), v(pose))
}

/// A trial step of [`fit_seen`], judged by its cost.
struct Trial {
    pose: Pose,
    shape: Vec<f64>,
    /// The rest shape of `shape` where the shape is solved (else it is the fit's own).
    rest: Option<RestShape>,
    /// Its energy, the cost alone (no Jacobians).
    ne: Normal,
    /// The model's silhouettes there.
    seen: Vec<ModelView>,
}

pub struct FitResult {
    pub pose: Pose,
    pub shape: Vec<f64>,
    /// RMS silhouette residual (pixels) over all views.
    pub error: f64,
    /// The model's silhouette in each view.
    pub views: Vec<ModelView>,
}

/// Levenberg-Marquardt from `pose` (and `shape`, optimised only when `solve_shape`) against
/// one target per view.
pub fn fit(
    model: &BodyModel,
    shape: &[f64],
    pose: &Pose,
    targets: &[FrameTarget],
    s: &FitSettings,
    solve_shape: bool,
) -> FitResult {
    fit_seen(model, shape, pose, None, targets, s, solve_shape)
}

/// [`fit`] from a pose whose silhouettes in the targets' views, `seen` (one per target, with
/// this shape: a previous fit's [`FitResult::views`]), are already rendered.
pub fn fit_seen(
    model: &BodyModel,
    shape: &[f64],
    pose: &Pose,
    seen: Option<Vec<ModelView>>,
    targets: &[FrameTarget],
    s: &FitSettings,
    solve_shape: bool,
) -> FitResult {
    let mut shape = shape.to_vec();
    let mut rest = model.rest_shape(&shape);
    let mut pose = pose.clamped();
    let (mut ne, mut views) = linearise(
        model,
        &rest,
        &shape,
        &pose,
        seen,
        targets,
        s,
        solve_shape,
        true,
    );
    // A trial step at damping μ from the current linearisation: None where the damped
    // normal matrix is singular; else the pose, shape and rest it leads to, judged by its
    // cost alone (its Jacobians are computed only once it is taken).
    let attempt = |ne: &Normal, pose: &Pose, shape: &[f64], rest: &RestShape, mu: f64| {
        let mut a = ne.h.clone();
        for d in 0..ne.g.len() {
            a[(d, d)] += mu * a[(d, d)] + 1e-6;
        }
        let step = a.cholesky().map(|c| c.solve(&(-&ne.g)))?;
        let new_pose = apply_step(pose, &step.as_slice()[..POSE_DOFS]);
        let (new_shape, new_rest) = if solve_shape {
            let sh: Vec<f64> = shape
                .iter()
                .zip(&step.as_slice()[POSE_DOFS..])
                .map(|(a, b)| a + b)
                .collect();
            let r = model.rest_shape(&sh);
            (sh, Some(r))
        } else {
            (shape.to_vec(), None)
        };
        let (trial, seen) = linearise(
            model,
            new_rest.as_ref().unwrap_or(rest),
            &new_shape,
            &new_pose,
            None,
            targets,
            s,
            solve_shape,
            false,
        );
        Some(Trial {
            pose: new_pose,
            shape: new_shape,
            rest: new_rest,
            ne: trial,
            seen,
        })
    };
    let mut mu = 1e-3;
    // The trial a rejection leads to (at 10 μ from the same linearisation), tried side by
    // side with the one before it: the same steps as one after the other, sooner.
    let mut next: Option<Option<Trial>> = None;
    for i in 0..s.iterations {
        let tried = match next.take() {
            Some(t) => t,
            None if i + 1 < s.iterations && mu * 10.0 <= 1e4 => {
                let taken = AtomicBool::new(false);
                let (t, after) = rayon::join(
                    || {
                        let t = attempt(&ne, &pose, &shape, &rest, mu);
                        let better = t.as_ref().is_some_and(|t| t.ne.cost < ne.cost);
                        taken.store(better, Ordering::Relaxed);
                        t
                    },
                    // Not started once the first is taken (run after it on this thread).
                    || {
                        (!taken.load(Ordering::Relaxed))
                            .then(|| attempt(&ne, &pose, &shape, &rest, mu * 10.0))
                    },
                );
                next = after;
                t
            }
            None => attempt(&ne, &pose, &shape, &rest, mu),
        };
        let Some(t) = tried else {
            mu *= 10.0;
            continue;
        };
        if t.ne.cost < ne.cost {
            next = None;
            // The last step's Jacobians would not be used.
            let (ne2, views2) = if i + 1 == s.iterations {
                (t.ne, t.seen)
            } else {
                let taken = linearise(
                    model,
                    t.rest.as_ref().unwrap_or(&rest),
                    &t.shape,
                    &t.pose,
                    Some(t.seen),
                    targets,
                    s,
                    solve_shape,
                    true,
                );
                debug_assert_eq!(taken.0.cost, t.ne.cost);
                taken
            };
            let gain = (ne.cost - ne2.cost) / ne.cost.max(1e-12);
            (pose, shape) = (t.pose, t.shape);
            if let Some(r) = t.rest {
                rest = r;
            }
            ne = ne2;
            views = views2;
            mu = (mu * 0.3).max(1e-7);
            if gain < 1e-4 {
                break;
            }
        } else {
            mu *= 10.0;
            if mu > 1e4 {
                break;
            }
        }
    }
    let error = ne.silhouette_rms();
    FitResult {
        pose,
        shape,
        error,
        views,
    }
}

/// A keyframe's share of the shape step (no shape prior): the shape block of the normal
/// equations at the fixed pose or, with `pose_damping` Some(k), the Schur complement
/// H_ss − H_sp (H_pp + D)⁻¹ H_ps and g_s − H_sp (H_pp + D)⁻¹ g_p of the joint pose-and-shape
/// equations. Summed over keyframes the latter is the Gauss-Newton step of the joint problem
/// for the shape (as in bundle adjustment), so a shape change that the pose would absorb
/// (height against crouching) is not taken at face value, and one that the pose must follow
/// to fit (a longer shin, its knee bent further) is taken with it. D damps the pose's step as
/// a frame-to-frame prior of weight k would (per DOF, in that prior's units); k = 0 leaves a
/// trace for conditioning only. `seen`: the model's silhouettes at this pose and shape, one
/// per target (a fit's [`FitResult::views`]).
pub fn shape_normal(
    model: &BodyModel,
    shape: &[f64],
    pose: &Pose,
    seen: Vec<ModelView>,
    targets: &[FrameTarget],
    s: &FitSettings,
    pose_damping: Option<f64>,
) -> (DMatrix<f64>, DVector<f64>, f64) {
    let rest = model.rest_shape(shape);
    let s = FitSettings {
        w_shape_prior: 0.0,
        ..s.clone()
    };
    let (ne, _) = linearise(
        model,
        &rest,
        shape,
        pose,
        Some(seen),
        targets,
        &s,
        true,
        true,
    );
    let m = model.shape_count();
    let hss = ne.h.view((POSE_DOFS, POSE_DOFS), (m, m)).into_owned();
    let gs = ne.g.rows(POSE_DOFS, m).into_owned();
    let Some(damping) = pose_damping else {
        return (hss, gs, ne.cost);
    };
    let scale = targets.first().map_or(1.0, |t| pixel_scale(t.cam));
    let data = ne.data_scale();
    let mut hpp = ne.h.view((0, 0), (POSE_DOFS, POSE_DOFS)).into_owned();
    for d in 0..POSE_DOFS {
        let w = damping * data * frame_prior_unit(d, scale);
        hpp[(d, d)] += 1e-3 * hpp[(d, d)] + 1e-6 + w * w;
    }
    let hps = ne.h.view((0, POSE_DOFS), (POSE_DOFS, m)).into_owned();
    let gp = ne.g.rows(0, POSE_DOFS).into_owned();
    match hpp.cholesky() {
        Some(c) => {
            let (x, y) = (c.solve(&hps), c.solve(&gp));
            (
                &hss - hps.transpose() * x,
                &gs - hps.transpose() * y,
                ne.cost,
            )
        }
        None => (hss, gs, ne.cost),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A body turning through facing away, a tenth of a radian either side of the half turn
    /// where its rotation vectors wrap, has turned a tenth of a radian, not nearly a full turn.
    #[test]
    fn the_root_turn_crosses_the_half_turn_wrap() {
        let at = |yaw: f64| {
            let mut p = Pose::standing();
            p.0[3..6].copy_from_slice(&[0.0, yaw, 0.0]);
            p
        };
        let pi = std::f64::consts::PI;
        let (before, after) = (at(pi - 0.05), at(-pi + 0.05));
        let turn = root_turn(&after, &before);
        assert!((turn - Vector3::new(0.0, 0.1, 0.0)).norm() < 1e-9, "{turn}");
        let back = root_turn(&before, &after);
        assert!((back + turn).norm() < 1e-9, "{back}");
        // Away from the wrap it is the plain difference.
        assert!((root_turn(&at(0.3), &at(0.1)) - Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-12);
    }
}
