//! Posed surface points with exact derivatives for the local optimisation (Eq. 2).
//!
//! A rotation DOF about world axis a through pivot p moves every point x skinned to a joint in
//! its subtree by ∂x/∂θ = a × (x − p); a root translation moves everything by the unit vector.
//! The root rotation is optimised as a left increment exp(δ)·R (axes = world axes), so its
//! derivative has the same form. Shape: with G_j(x) = R_j x + t_j and
//! t_j = R_parent (I − R_local) c_j + t_parent (root: t + (I − R_0) c_0), a rest change
//! (δv, δc) moves a skinned vertex by Σ_j w_j (R_j δv + δt_j), δt_j = R_parent (I − R_local) δc_j
//! + δt_parent. (Hinge axes are held at their current direction when the shape changes.)

use crate::model::skeleton::{hinge_axis, joint_transforms, DofKind, DOFS, JOINT_COUNT, PARENTS};
use crate::model::{BodyModel, Pose, RestShape, POSE_DOFS};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

type V3 = Vector3<f64>;

/// Per-DOF motion in world coordinates.
#[derive(Clone, Copy)]
enum Motion {
    Translate(V3),
    Rotate { axis: V3, pivot: V3 },
}

pub struct Kinematics {
    rot: [Matrix3<f64>; JOINT_COUNT],
    trans: [V3; JOINT_COUNT],
    /// Posed joint positions.
    pub joints: [V3; JOINT_COUNT],
    motions: [(usize, Motion); POSE_DOFS],
    /// `affects[d][j]`: DOF d moves joint j's transform.
    affects: [[bool; JOINT_COUNT]; POSE_DOFS],
    /// Shape derivative of each joint's translation, per component: δt_j for unit λ_k.
    dt_shape: Vec<[V3; JOINT_COUNT]>,
}

fn ancestor_or_self(k: usize, mut j: usize) -> bool {
    loop {
        if j == k {
            return true;
        }
        match PARENTS[j] {
            Some(p) => j = p,
            None => return false,
        }
    }
}

impl Kinematics {
    /// Evaluate the skeleton for a pose; `with_shape` also prepares the shape derivatives.
    pub fn new(model: &BodyModel, rest: &RestShape, pose: &Pose, with_shape: bool) -> Kinematics {
        let pose = pose.clamped();
        let g = joint_transforms(&rest.joints, &pose);
        let rot: [Matrix3<f64>; JOINT_COUNT] =
            std::array::from_fn(|j| *g[j].rotation.to_rotation_matrix().matrix());
        let trans: [V3; JOINT_COUNT] = std::array::from_fn(|j| g[j].translation.vector);
        let joints: [V3; JOINT_COUNT] = std::array::from_fn(|j| (g[j] * rest.joints[j]).coords);
        let parent_rot = |j: usize| PARENTS[j].map(|p| rot[p]).unwrap_or_else(Matrix3::identity);
        let mut motions = [(0usize, Motion::Translate(V3::zeros())); POSE_DOFS];
        let mut affects = [[false; JOINT_COUNT]; POSE_DOFS];
        let euler = |j: usize| -> [f64; 3] {
            let mut e = [0.0; 3];
            for (d, dof) in DOFS.iter().enumerate() {
                if let DofKind::Ball { joint, axis } = dof.kind {
                    if joint == j {
                        e[axis] = pose.0[d];
                    }
                }
            }
            e
        };
        for (d, dof) in DOFS.iter().enumerate() {
            let (j, m) = match dof.kind {
                DofKind::RootTranslation(a) => (0, Motion::Translate(V3::ith(a, 1.0))),
                DofKind::RootRotation(a) => (
                    0,
                    Motion::Rotate {
                        axis: V3::ith(a, 1.0),
                        pivot: joints[0],
                    },
                ),
                DofKind::Ball { joint, axis } => {
                    let e = euler(joint);
                    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), e[0]);
                    let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), e[1]);
                    let local_axis = match axis {
                        0 => V3::x(),
                        1 => rx * V3::y(),
                        _ => rx * ry * V3::z(),
                    };
                    (
                        joint,
                        Motion::Rotate {
                            axis: parent_rot(joint) * local_axis,
                            pivot: joints[joint],
                        },
                    )
                }
                DofKind::Hinge { joint } => (
                    joint,
                    Motion::Rotate {
                        axis: parent_rot(joint) * hinge_axis(&rest.joints, joint),
                        pivot: joints[joint],
                    },
                ),
            };
            motions[d] = (j, m);
            for (t, a) in affects[d].iter_mut().enumerate() {
                *a = ancestor_or_self(j, t);
            }
        }
        let dt_shape = if with_shape {
            let n = model.vertex_count;
            let row = 3 * (n + JOINT_COUNT);
            model
                .basis
                .chunks_exact(row)
                .map(|b| {
                    let mut dt = [V3::zeros(); JOINT_COUNT];
                    for j in 0..JOINT_COUNT {
                        let o = 3 * (n + j);
                        let dc = V3::new(b[o] as f64, b[o + 1] as f64, b[o + 2] as f64);
                        let pr = parent_rot(j);
                        let local = pr.transpose() * rot[j];
                        let base = PARENTS[j].map(|p| dt[p]).unwrap_or_else(V3::zeros);
                        dt[j] = pr * (Matrix3::identity() - local) * dc + base;
                    }
                    dt
                })
                .collect()
        } else {
            Vec::new()
        };
        Kinematics {
            rot,
            trans,
            joints,
            motions,
            affects,
            dt_shape,
        }
    }

    /// Posed position of rest vertex v (the same bits as [`Kinematics::vertex`]'s).
    pub fn position(&self, model: &BodyModel, rest: &RestShape, v: usize) -> V3 {
        self.skinned(model, rest, v).0
    }

    /// Rest vertex v skinned: its posed position, and per influence the joint, the weight and
    /// the vertex moved by that joint alone.
    #[inline]
    fn skinned(
        &self,
        model: &BodyModel,
        rest: &RestShape,
        v: usize,
    ) -> (V3, [(usize, f64, V3); 4]) {
        let r = &rest.vertices[v];
        let x = V3::new(r[0] as f64, r[1] as f64, r[2] as f64);
        let js = model.skin.joints[v];
        let ws = model.skin.weights[v];
        let mut p = V3::zeros();
        let mut parts = [(0usize, 0.0f64, V3::zeros()); 4];
        for k in 0..4 {
            let j = js[k] as usize;
            let gx = self.rot[j] * x + self.trans[j];
            parts[k] = (j, ws[k] as f64, gx);
            p += ws[k] as f64 * gx;
        }
        (p, parts)
    }

    /// Posed position of rest vertex v and its pose Jacobian (3 × 28, column per DOF), plus the
    /// shape Jacobian (3 × M) when the kinematics were built with shape.
    pub fn vertex(
        &self,
        model: &BodyModel,
        rest: &RestShape,
        v: usize,
        jac: &mut [[f64; 3]; POSE_DOFS],
        shape_jac: Option<&mut Vec<[f64; 3]>>,
    ) -> V3 {
        let (p, parts) = self.skinned(model, rest, v);
        for (d, col) in jac.iter_mut().enumerate() {
            let mut c = V3::zeros();
            match self.motions[d].1 {
                Motion::Translate(t) => c = t,
                Motion::Rotate { axis, pivot } => {
                    for &(j, w, gx) in &parts {
                        if w != 0.0 && self.affects[d][j] {
                            c += w * axis.cross(&(gx - pivot));
                        }
                    }
                }
            }
            *col = [c.x, c.y, c.z];
        }
        if let Some(sj) = shape_jac {
            let row = 3 * (model.vertex_count + JOINT_COUNT);
            sj.clear();
            for (k, b) in model.basis.chunks_exact(row).enumerate() {
                let dv = V3::new(b[3 * v] as f64, b[3 * v + 1] as f64, b[3 * v + 2] as f64);
                let mut c = V3::zeros();
                for &(j, w, _) in &parts {
                    if w != 0.0 {
                        c += w * (self.rot[j] * dv + self.dt_shape[k][j]);
                    }
                }
                sj.push([c.x, c.y, c.z]);
            }
        }
        p
    }
}

/// Apply an LM step to a pose: additive for every DOF except the root rotation, which is
/// composed as exp(δ)·R.
pub fn apply_step(pose: &Pose, step: &[f64]) -> Pose {
    let mut p = *pose;
    for (v, s) in p.0.iter_mut().zip(step) {
        *v += s;
    }
    let d = UnitQuaternion::from_scaled_axis(V3::new(step[3], step[4], step[5]));
    let c = (d * pose.root_rotation()).scaled_axis();
    p.0[3] = c.x;
    p.0[4] = c.y;
    p.0[5] = c.z;
    p.clamped()
}

/// Constant-velocity prediction of the next pose from the last two: the root moves on at its
/// velocity (rotation composed, R_b·R_a⁻¹·R_b), joint angles at `damping` of theirs (limbs swing
/// back and forth, so a full step overshoots at the turning points).
pub fn predict(a: &Pose, b: &Pose, damping: f64) -> Pose {
    let mut p = *b;
    for d in 0..POSE_DOFS {
        let k = if d < 3 { 1.0 } else { damping };
        p.0[d] += k * (b.0[d] - a.0[d]);
    }
    let (ra, rb) = (a.root_rotation(), b.root_rotation());
    let c = (rb * ra.inverse() * rb).scaled_axis();
    p.0[3] = c.x;
    p.0[4] = c.y;
    p.0[5] = c.z;
    p.clamped()
}
