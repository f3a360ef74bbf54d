//! Global optimisation (paper §4.2, Fig. 4c): for each kinematic sub-chain whose own silhouette
//! error stays high after the local step, a particle search over that chain's DOFs scored by
//! the silhouette XOR (pixels where exactly one of model and matte is set) plus the feature
//! residuals (which tell a limb crossing in front from one behind, where the silhouettes are
//! alike), then local refinement by the caller. Left/right swaps of a limb pair are always
//! among the particles.

use super::fit::ModelView;
use super::mask::Mask;
use crate::model::skeleton::joint;
use crate::model::{BodyModel, Pose};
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

/// Silhouette XOR between the model's covered pixels (image indices) and a matte.
pub fn xor(covered: impl Iterator<Item = usize>, matte: &Mask) -> usize {
    let (mut count, mut in_matte) = (0, 0);
    for i in covered {
        count += 1;
        in_matte += matte.inside[i] as usize;
    }
    xor_of_counts(count, in_matte, matte)
}

/// The XOR of a model silhouette of `count` pixels, `in_matte` of them inside the matte: model
/// pixels outside the matte plus matte pixels the model misses.
pub fn xor_of_counts(count: usize, in_matte: usize, matte: &Mask) -> usize {
    (count - in_matte) + (matte.area() - in_matte)
}

/// Mean |signed distance to the matte| of the model contour pixels that belong to each chain.
pub fn chain_errors(model: &BodyModel, view: &ModelView, matte: &Mask) -> [f64; 5] {
    let mut sum = [0.0; 5];
    let mut n = [0usize; 5];
    for &i in &view.contour {
        let t = model.fit_mesh().corners[view.vis.triangle(i) as usize];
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

/// One chain of each left/right pair (arms, legs), whose [`swapped`] exchanges the pair.
pub fn pairs() -> impl Iterator<Item = usize> {
    (0..CHAINS.len()).filter(|&c| CHAINS[c].mirror > Some(c))
}

/// The pose with a chain's angles exchanged with its mirror chain's (legs or arms crossed
/// over); sideways and twist angles change sign under the mirror. None for the torso.
pub fn swapped(pose: &Pose, chain: usize) -> Option<Pose> {
    let c = &CHAINS[chain];
    let m = c.mirror?;
    let (idx, other) = (dof_indices(c), dof_indices(&CHAINS[m]));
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
    Some(p.clamped())
}

/// Particle search over one chain, lower `score` is better; returns the best pose and score
/// (the input pose and its mirror swap are particles, so the result never gets worse). The swap
/// is charged `swap_margin`.
pub fn search_chain(
    pose: &Pose,
    chain: usize,
    particles: usize,
    seed: u64,
    swap_margin: f64,
    score: &(dyn Fn(&Pose) -> f64 + Sync),
) -> (Pose, f64) {
    use rayon::prelude::*;
    let idx = dof_indices(&CHAINS[chain]);
    let mut best = (*pose, score(pose));
    if let Some(p) = swapped(pose, chain) {
        let x = score(&p) + swap_margin;
        if x < best.1 {
            best = (p, x);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (chain as u64) << 32);
    for (round, sigma) in [0.6f64, 0.3, 0.12].into_iter().enumerate() {
        let normal = Normal::new(0.0, sigma).expect("valid normal");
        let centre = best.0;
        let drawn: Vec<Pose> = (0..particles / (round + 1))
            .map(|_| {
                let mut p = centre;
                for &d in &idx {
                    p.0[d] += normal.sample(&mut rng);
                }
                p.clamped()
            })
            .collect();
        // Scored in parallel; the first of equal scores wins, as in a serial scan.
        let scores: Vec<f64> = drawn.par_iter().map(score).collect();
        for (p, x) in drawn.into_iter().zip(scores) {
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
