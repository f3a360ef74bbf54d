//! Global optimisation (paper §4.2, Fig. 4c): for each kinematic sub-chain whose own silhouette
//! error stays high after the local step, a particle search over that chain's DOFs scored by
//! the silhouette XOR (pixels where exactly one of model and matte is set), then local
//! refinement by the caller. Left/right swaps of a limb pair are always among the particles.

use super::fit::{model_view, ModelView};
use super::mask::Mask;
use crate::camera::Camera;
use crate::model::skeleton::joint;
use crate::model::{BodyModel, Pose, RestShape};
use crate::render::NO_TRIANGLE;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A sub-chain: its DOFs (by name), the joints whose skin counts as the limb, and the chain
/// it swaps with.
pub struct Chain {
    pub name: &'static str,
    pub dofs: &'static [&'static str],
    pub joints: &'static [usize],
    pub mirror: Option<usize>,
}

pub const CHAINS: [Chain; 5] = [
    Chain {
        name: "left arm",
        dofs: &["l_shoulder.x", "l_shoulder.y", "l_shoulder.z", "l_elbow"],
        joints: &[joint::L_SHOULDER, joint::L_ELBOW],
        mirror: Some(1),
    },
    Chain {
        name: "right arm",
        dofs: &["r_shoulder.x", "r_shoulder.y", "r_shoulder.z", "r_elbow"],
        joints: &[joint::R_SHOULDER, joint::R_ELBOW],
        mirror: Some(0),
    },
    Chain {
        name: "left leg",
        dofs: &["l_hip.x", "l_hip.y", "l_hip.z", "l_knee"],
        joints: &[joint::L_HIP, joint::L_KNEE, joint::L_ANKLE],
        mirror: Some(3),
    },
    Chain {
        name: "right leg",
        dofs: &["r_hip.x", "r_hip.y", "r_hip.z", "r_knee"],
        joints: &[joint::R_HIP, joint::R_KNEE, joint::R_ANKLE],
        mirror: Some(2),
    },
    Chain {
        name: "torso",
        dofs: &[
            "root.rx", "root.ry", "root.rz", "spine.x", "spine.y", "spine.z",
        ],
        joints: &[joint::PELVIS, joint::SPINE, joint::CHEST],
        mirror: None,
    },
];

/// Silhouette XOR between a model view and a matte.
pub fn xor(view: &ModelView, matte: &Mask) -> usize {
    view.vis
        .triangle
        .iter()
        .zip(&matte.inside)
        .filter(|(t, m)| (**t != NO_TRIANGLE) != **m)
        .count()
}

/// Mean |signed distance to the matte| of the model contour pixels that belong to each chain.
pub fn chain_errors(model: &BodyModel, view: &ModelView, matte: &Mask) -> [f64; 5] {
    let mut sum = [0.0; 5];
    let mut n = [0usize; 5];
    for &i in &view.contour {
        let t = model.triangles[view.vis.triangle[i] as usize];
        let j = model.skin.dominant_joint(t[0] as usize);
        if let Some(c) = CHAINS.iter().position(|c| c.joints.contains(&j)) {
            sum[c] += matte.sdf[i].abs() as f64;
            n[c] += 1;
        }
    }
    std::array::from_fn(|c| if n[c] > 0 { sum[c] / n[c] as f64 } else { 0.0 })
}

fn dof_indices(chain: &Chain) -> Vec<usize> {
    chain
        .dofs
        .iter()
        .map(|d| Pose::dof(d).expect("known DOF"))
        .collect()
}

/// Particle search over one chain; returns the best pose found and its XOR (the input pose is
/// one of the particles, so the result never gets worse).
#[allow(clippy::too_many_arguments)]
pub fn search_chain(
    model: &BodyModel,
    rest: &RestShape,
    pose: &Pose,
    cam: &Camera,
    matte: &Mask,
    chain: usize,
    particles: usize,
    seed: u64,
) -> (Pose, usize) {
    let c = &CHAINS[chain];
    let idx = dof_indices(c);
    let mut best = (*pose, xor(&model_view(model, rest, pose, cam), matte));
    if let Some(m) = c.mirror {
        // Swap this chain's angles with its mirror chain (legs or arms crossed over); sideways
        // angles change sign under the mirror.
        let other = dof_indices(&CHAINS[m]);
        let mut p = *pose;
        for (k, (a, b)) in idx.iter().zip(&other).enumerate() {
            let sign = if DOF_SIGN_FLIPS.contains(&k) {
                -1.0
            } else {
                1.0
            };
            p.0[*a] = sign * pose.0[*b];
            p.0[*b] = sign * pose.0[*a];
        }
        let p = p.clamped();
        let x = xor(&model_view(model, rest, &p, cam), matte);
        if x < best.1 {
            best = (p, x);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (chain as u64) << 32);
    for (round, sigma) in [0.6f64, 0.3, 0.12].into_iter().enumerate() {
        let normal = Normal::new(0.0, sigma).expect("valid normal");
        let centre = best.0;
        for _ in 0..particles / (round + 1) {
            let mut p = centre;
            for &d in &idx {
                p.0[d] += normal.sample(&mut rng);
            }
            let p = p.clamped();
            let x = xor(&model_view(model, rest, &p, cam), matte);
            if x < best.1 {
                best = (p, x);
            }
        }
    }
    best
}

/// Offsets (within a chain's DOF list) of the sideways and twist angles, which change sign when
/// a limb's angles are copied to its mirror limb.
const DOF_SIGN_FLIPS: [usize; 2] = [1, 2];
