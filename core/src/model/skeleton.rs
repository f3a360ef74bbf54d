//! The 15-joint skeleton, its 28 pose degrees of freedom with anatomical limits, forward
//! kinematics and linear-blend skinning (paper §4.1: "a kinematic skeleton with 15 joints and
//! 28 degrees of freedom").
//!
//! Frames: metres, y up, +x is the body's left, +z its front (MakeHuman's convention). A joint
//! rotates about its rest position in the current shape; ball joints use R = Rx(a)·Ry(b)·Rz(c)
//! with angles about the rest axes. Wrists are merged into the elbows' children (the hand moves
//! rigidly with the forearm): monocular silhouettes cannot resolve hand orientation, and the
//! paper's 28 DOF have no wrist either. Chest, head and ankles carry skinning weights but no DOF.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

pub const JOINT_COUNT: usize = 15;
pub const POSE_DOFS: usize = 28;

/// Joint names in index order.
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "pelvis",
    "spine",
    "chest",
    "neck",
    "head",
    "l_shoulder",
    "r_shoulder",
    "l_elbow",
    "r_elbow",
    "l_hip",
    "r_hip",
    "l_knee",
    "r_knee",
    "l_ankle",
    "r_ankle",
];

pub mod joint {
    pub const PELVIS: usize = 0;
    pub const SPINE: usize = 1;
    pub const CHEST: usize = 2;
    pub const NECK: usize = 3;
    pub const HEAD: usize = 4;
    pub const L_SHOULDER: usize = 5;
    pub const R_SHOULDER: usize = 6;
    pub const L_ELBOW: usize = 7;
    pub const R_ELBOW: usize = 8;
    pub const L_HIP: usize = 9;
    pub const R_HIP: usize = 10;
    pub const L_KNEE: usize = 11;
    pub const R_KNEE: usize = 12;
    pub const L_ANKLE: usize = 13;
    pub const R_ANKLE: usize = 14;
    /// The joints a user would pin first: head, elbows, knees, ankles.
    pub const PIN_SET: [usize; 7] = [HEAD, L_ELBOW, R_ELBOW, L_KNEE, R_KNEE, L_ANKLE, R_ANKLE];
}

/// Parent of each joint; the pelvis is the root. Parents precede children.
pub const PARENTS: [Option<usize>; JOINT_COUNT] = [
    None,
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(2),
    Some(2),
    Some(5),
    Some(6),
    Some(0),
    Some(0),
    Some(9),
    Some(10),
    Some(11),
    Some(12),
];

/// The cmu_mb joint cube whose centre is each joint's rest position.
pub const JOINT_CUBES: [&str; JOINT_COUNT] = [
    "joint-pelvis",
    "joint-spine-2",
    "joint-spine-1",
    "joint-neck",
    "joint-head",
    "joint-l-shoulder",
    "joint-r-shoulder",
    "joint-l-elbow",
    "joint-r-elbow",
    "joint-l-upper-leg",
    "joint-r-upper-leg",
    "joint-l-knee",
    "joint-r-knee",
    "joint-l-ankle",
    "joint-r-ankle",
];

/// Which of our joints each cmu_mb bone's skinning weights are merged onto (a bone rotates
/// about its head, so its weights go to the joint at or above that head).
pub fn joint_of_rig_bone(bone: &str) -> Option<usize> {
    use joint::*;
    Some(match bone {
        "Hips" | "LHipJoint" | "RHipJoint" | "LowerBack" => PELVIS,
        "Spine" => SPINE,
        "Spine1" | "LeftShoulder" | "RightShoulder" => CHEST,
        "Neck" | "Neck1" => NECK,
        "Head" => HEAD,
        "LeftArm" => L_SHOULDER,
        "RightArm" => R_SHOULDER,
        "LeftForeArm" | "LeftHand" | "LeftFingerBase" | "LeftHandFinger1" | "LThumb" => L_ELBOW,
        "RightForeArm" | "RightHand" | "RightFingerBase" | "RightHandFinger1" | "RThumb" => R_ELBOW,
        "LeftUpLeg" => L_HIP,
        "RightUpLeg" => R_HIP,
        "LeftLeg" => L_KNEE,
        "RightLeg" => R_KNEE,
        "LeftFoot" | "LeftToeBase" => L_ANKLE,
        "RightFoot" | "RightToeBase" => R_ANKLE,
        _ => return None,
    })
}

/// What one pose parameter does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DofKind {
    /// Root translation along x, y or z (metres).
    RootTranslation(usize),
    /// Component of the root's rotation vector (axis × angle, radians).
    RootRotation(usize),
    /// Euler angle about rest axis x, y or z of a ball joint (radians).
    Ball { joint: usize, axis: usize },
    /// Flexion of a hinge joint (knee or elbow), radians; 0 is straight.
    Hinge { joint: usize },
}

#[derive(Clone, Copy, Debug)]
pub struct Dof {
    pub name: &'static str,
    pub kind: DofKind,
    pub min: f64,
    pub max: f64,
}

const INF: f64 = f64::INFINITY;
const fn d(name: &'static str, kind: DofKind, min: f64, max: f64) -> Dof {
    Dof {
        name,
        kind,
        min,
        max,
    }
}
const fn ball(name: &'static str, joint: usize, axis: usize, min: f64, max: f64) -> Dof {
    d(name, DofKind::Ball { joint, axis }, min, max)
}

/// The 28 pose parameters and their limits. Signs: Rx(+) tips a downward limb backward and an
/// upward one forward; Rz(+) swings a downward limb towards +x (the body's left).
pub const DOFS: [Dof; POSE_DOFS] = {
    use joint::*;
    use DofKind::*;
    [
        d("root.tx", RootTranslation(0), -INF, INF),
        d("root.ty", RootTranslation(1), -INF, INF),
        d("root.tz", RootTranslation(2), -INF, INF),
        d("root.rx", RootRotation(0), -INF, INF),
        d("root.ry", RootRotation(1), -INF, INF),
        d("root.rz", RootRotation(2), -INF, INF),
        ball("spine.x", SPINE, 0, -0.5, 1.0),
        ball("spine.y", SPINE, 1, -0.6, 0.6),
        ball("spine.z", SPINE, 2, -0.5, 0.5),
        ball("neck.x", NECK, 0, -0.8, 0.9),
        ball("neck.y", NECK, 1, -1.2, 1.2),
        ball("neck.z", NECK, 2, -0.6, 0.6),
        ball("l_shoulder.x", L_SHOULDER, 0, -3.0, 1.0),
        ball("l_shoulder.y", L_SHOULDER, 1, -1.5, 1.5),
        ball("l_shoulder.z", L_SHOULDER, 2, -0.8, 2.4),
        ball("r_shoulder.x", R_SHOULDER, 0, -3.0, 1.0),
        ball("r_shoulder.y", R_SHOULDER, 1, -1.5, 1.5),
        ball("r_shoulder.z", R_SHOULDER, 2, -2.4, 0.8),
        d("l_elbow", Hinge { joint: L_ELBOW }, 0.0, 2.6),
        d("r_elbow", Hinge { joint: R_ELBOW }, 0.0, 2.6),
        ball("l_hip.x", L_HIP, 0, -2.2, 0.5),
        ball("l_hip.y", L_HIP, 1, -0.7, 0.7),
        ball("l_hip.z", L_HIP, 2, -0.5, 0.8),
        ball("r_hip.x", R_HIP, 0, -2.2, 0.5),
        ball("r_hip.y", R_HIP, 1, -0.7, 0.7),
        ball("r_hip.z", R_HIP, 2, -0.8, 0.5),
        d("l_knee", Hinge { joint: L_KNEE }, 0.0, 2.6),
        d("r_knee", Hinge { joint: R_KNEE }, 0.0, 2.6),
    ]
};

/// A pose Φ: the 28 parameters in [`DOFS`] order. Values outside the limits are clamped when
/// the pose is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose(pub [f64; POSE_DOFS]);

impl Default for Pose {
    fn default() -> Self {
        Pose([0.0; POSE_DOFS])
    }
}

impl Pose {
    /// Index of a DOF by name.
    pub fn dof(name: &str) -> Option<usize> {
        DOFS.iter().position(|d| d.name == name)
    }

    /// Standing with the arms hanging (the rest mesh is an A-pose) and the legs closed a little.
    pub fn standing() -> Pose {
        let mut p = Pose::default();
        for (d, v) in [
            ("l_shoulder.z", -0.6),
            ("r_shoulder.z", 0.6),
            ("l_hip.z", -0.06),
            ("r_hip.z", 0.06),
            ("l_elbow", 0.15),
            ("r_elbow", 0.15),
        ] {
            p.0[Pose::dof(d).expect("known DOF")] = v;
        }
        p
    }

    /// The pose with every parameter inside its anatomical limits.
    pub fn clamped(&self) -> Pose {
        let mut p = *self;
        for (v, d) in p.0.iter_mut().zip(DOFS.iter()) {
            *v = v.clamp(d.min, d.max);
        }
        p
    }

    /// The root's rotation (its DOFs are a rotation vector).
    pub fn root_rotation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_scaled_axis(Vector3::new(self.0[3], self.0[4], self.0[5]))
    }

    pub fn within_limits(&self) -> bool {
        self.0
            .iter()
            .zip(DOFS.iter())
            .all(|(v, d)| (d.min..=d.max).contains(v))
    }
}

/// Hinge axis of a knee or elbow in the current rest shape: perpendicular to the parent bone and
/// the forward axis, signed so that positive flexion moves the knee's child backward and the
/// elbow's child forward.
pub(crate) fn hinge_axis(rest: &[Point3<f64>; JOINT_COUNT], j: usize) -> Vector3<f64> {
    let p = PARENTS[j].expect("hinges have parents");
    let bone = rest[j] - rest[p];
    let z = Vector3::z();
    let axis = if matches!(j, joint::L_KNEE | joint::R_KNEE) {
        z.cross(&bone)
    } else {
        bone.cross(&z)
    };
    axis.try_normalize(1e-12).unwrap_or_else(Vector3::x)
}

/// Local rotation of every joint for a (clamped) pose.
fn local_rotations(
    rest: &[Point3<f64>; JOINT_COUNT],
    pose: &Pose,
) -> [UnitQuaternion<f64>; JOINT_COUNT] {
    let mut euler = [[0.0f64; 3]; JOINT_COUNT];
    let mut rot = [UnitQuaternion::identity(); JOINT_COUNT];
    for (v, dof) in pose.0.iter().zip(DOFS.iter()) {
        match dof.kind {
            DofKind::Ball { joint, axis } => euler[joint][axis] = *v,
            DofKind::Hinge { joint } => {
                rot[joint] = UnitQuaternion::from_axis_angle(
                    &nalgebra::Unit::new_unchecked(hinge_axis(rest, joint)),
                    *v,
                )
            }
            DofKind::RootRotation(_) | DofKind::RootTranslation(_) => {}
        }
    }
    rot[joint::PELVIS] = pose.root_rotation();
    for (j, e) in euler.iter().enumerate() {
        if e.iter().any(|a| *a != 0.0) {
            rot[j] = UnitQuaternion::from_rotation_matrix(
                &(Rotation3::from_axis_angle(&Vector3::x_axis(), e[0])
                    * Rotation3::from_axis_angle(&Vector3::y_axis(), e[1])
                    * Rotation3::from_axis_angle(&Vector3::z_axis(), e[2])),
            );
        }
    }
    rot
}

/// World transform G_j of every joint: G_j = G_parent · T(c_j) · R_j · T(−c_j), with the root
/// translation applied on top. A rest-pose point x of joint j moves to G_j x.
pub fn joint_transforms(
    rest: &[Point3<f64>; JOINT_COUNT],
    pose: &Pose,
) -> [Isometry3<f64>; JOINT_COUNT] {
    let pose = pose.clamped();
    let rot = local_rotations(rest, &pose);
    let mut g = [Isometry3::identity(); JOINT_COUNT];
    for j in 0..JOINT_COUNT {
        let c = rest[j].coords;
        let local = Translation3::from(c) * rot[j] * Translation3::from(-c);
        g[j] = match PARENTS[j] {
            Some(p) => g[p] * local,
            None => Translation3::new(pose.0[0], pose.0[1], pose.0[2]) * local,
        };
    }
    g
}

/// Influences below this are noise in the rig's weights (e.g. a right-hand vertex weighted
/// 0.0006 to the left forearm) and are dropped.
pub const MIN_WEIGHT: f32 = 0.01;

/// Skinning: at most four (joint, weight) influences per vertex, weights summing to one.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Skin {
    pub joints: Vec<[u8; 4]>,
    pub weights: Vec<[f32; 4]>,
}

/// Each joint transform as a row-major 3 × 4 matrix in f32, the form the skin blends.
fn blend_matrices(g: &[Isometry3<f64>; JOINT_COUNT]) -> Vec<[f32; 12]> {
    g.iter()
        .map(|g| {
            let r = g.rotation.to_rotation_matrix();
            let (r, t) = (r.matrix(), g.translation.vector);
            let mut a = [0f32; 12];
            for i in 0..3 {
                for k in 0..3 {
                    a[i * 4 + k] = r[(i, k)] as f32;
                }
                a[i * 4 + 3] = t[i] as f32;
            }
            a
        })
        .collect()
}

impl Skin {
    /// Linear-blend skinning: v' = Σ_k w_k G_{j_k} v.
    pub fn apply(
        &self,
        g: &[Isometry3<f64>; JOINT_COUNT],
        rest: &[[f32; 3]],
        out: &mut Vec<[f32; 3]>,
    ) {
        let m = blend_matrices(g);
        out.clear();
        out.extend((0..rest.len()).map(|i| self.vertex(&m, i, rest[i])));
    }

    /// [`Skin::apply`] for the listed vertices only, written in place (the same arithmetic, so
    /// the same bits).
    pub fn apply_some(
        &self,
        g: &[Isometry3<f64>; JOINT_COUNT],
        rest: &[[f32; 3]],
        which: &[u32],
        out: &mut [[f32; 3]],
    ) {
        let m = blend_matrices(g);
        for &i in which {
            out[i as usize] = self.vertex(&m, i as usize, rest[i as usize]);
        }
    }

    /// The listed vertices skinned, in the list's order.
    pub fn apply_list(
        &self,
        g: &[Isometry3<f64>; JOINT_COUNT],
        rest: &[[f32; 3]],
        which: &[u32],
    ) -> Vec<[f32; 3]> {
        let m = blend_matrices(g);
        which
            .iter()
            .map(|&i| self.vertex(&m, i as usize, rest[i as usize]))
            .collect()
    }

    #[inline]
    fn vertex(&self, m: &[[f32; 12]], i: usize, v: [f32; 3]) -> [f32; 3] {
        let mut b = [0f32; 12];
        for (&j, &w) in self.joints[i].iter().zip(self.weights[i].iter()) {
            let mj = &m[j as usize];
            for (bi, mi) in b.iter_mut().zip(mj.iter()) {
                *bi += w * mi;
            }
        }
        [
            b[0] * v[0] + b[1] * v[1] + b[2] * v[2] + b[3],
            b[4] * v[0] + b[5] * v[1] + b[6] * v[2] + b[7],
            b[8] * v[0] + b[9] * v[1] + b[10] * v[2] + b[11],
        ]
    }

    /// Merge per-bone weights onto joints, drop stray influences below [`MIN_WEIGHT`], keep the
    /// four largest, normalise.
    pub fn from_joint_weights(per_vertex: &[Vec<(usize, f32)>]) -> Skin {
        let mut joints = Vec::with_capacity(per_vertex.len());
        let mut weights = Vec::with_capacity(per_vertex.len());
        for infl in per_vertex {
            let mut acc = [0f32; JOINT_COUNT];
            for &(j, w) in infl {
                acc[j] += w;
            }
            let top_weight = acc.iter().copied().fold(0.0, f32::max);
            for a in acc.iter_mut() {
                if *a < MIN_WEIGHT && *a < top_weight {
                    *a = 0.0;
                }
            }
            let mut order: Vec<usize> = (0..JOINT_COUNT).collect();
            order.sort_by(|&a, &b| acc[b].total_cmp(&acc[a]).then(a.cmp(&b)));
            let top = &order[..4];
            let sum: f32 = top.iter().map(|&j| acc[j]).sum();
            let mut js = [0u8; 4];
            let mut ws = [0f32; 4];
            for (k, &j) in top.iter().enumerate() {
                js[k] = j as u8;
                ws[k] = if sum > 0.0 { acc[j] / sum } else { 0.0 };
            }
            if sum <= 0.0 {
                // A vertex no bone claims follows the pelvis.
                js = [joint::PELVIS as u8, 0, 0, 0];
                ws = [1.0, 0.0, 0.0, 0.0];
            }
            joints.push(js);
            weights.push(ws);
        }
        Skin { joints, weights }
    }

    /// The joint with the largest weight on each vertex.
    pub fn dominant_joint(&self, v: usize) -> usize {
        self.joints[v][0] as usize
    }
}
