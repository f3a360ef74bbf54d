//! Silhouette XOR for the particle search, split by sub-chain. A particle moves only its
//! chain's DOFs, so the triangles whose vertices no moved joint influences keep their pixels:
//! they are rasterised once per search, and each particle rasterises only the moving part.
//! The XOR is exactly that of the whole model (coverage is a union over triangles).

use super::global::{xor_of_counts, CHAINS};
use super::mask::Mask;
use crate::camera::Camera;
use crate::model::skeleton::{DofKind, DOFS, JOINT_COUNT, PARENTS};
use crate::model::{BodyModel, Pose, RestShape, POSE_DOFS};
use crate::render::{self, Coverage};

/// A subset of the mesh, with its own vertex numbering.
struct Part {
    vertices: Vec<u32>,
    triangles: Vec<[u32; 3]>,
}

impl Part {
    fn new(model: &BodyModel, keep: impl Fn(&[u32; 3]) -> bool) -> Part {
        let mut index = vec![u32::MAX; model.vertex_count];
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for t in model.fit_mesh().corners.iter().filter(|t| keep(t)) {
            triangles.push(t.map(|v| {
                let slot = &mut index[v as usize];
                if *slot == u32::MAX {
                    *slot = vertices.len() as u32;
                    vertices.push(v);
                }
                *slot
            }));
        }
        Part {
            vertices,
            triangles,
        }
    }

    /// A part of the closed mesh: its front faces cover what the part adds to the whole
    /// model's silhouette.
    fn coverage(&self, posed: &[[f32; 3]], cam: &Camera) -> Coverage {
        render::submesh_coverage(cam, posed, &self.vertices, &self.triangles)
    }
}

/// What one chain's DOFs move and what they leave fixed.
pub struct ChainSplit {
    dofs: [bool; POSE_DOFS],
    /// Vertices a moved joint influences; every other vertex keeps its posed position.
    moved_vertices: Vec<u32>,
    moving: Part,
    fixed: Part,
}

impl ChainSplit {
    /// Whether the chain's joints move vertex `v`.
    pub fn moves(&self, v: u32) -> bool {
        self.moved_vertices.binary_search(&v).is_ok()
    }
}

/// The split of every chain of [`CHAINS`] (once per model).
pub fn splits(model: &BodyModel) -> Vec<ChainSplit> {
    CHAINS
        .iter()
        .map(|c| {
            let mut dofs = [false; POSE_DOFS];
            let mut moved = [false; JOINT_COUNT];
            for name in c.dofs {
                let d = Pose::dof(name).expect("known DOF");
                dofs[d] = true;
                match DOFS[d].kind {
                    DofKind::RootTranslation(_) | DofKind::RootRotation(_) => {
                        moved = [true; JOINT_COUNT]
                    }
                    DofKind::Ball { joint, .. } | DofKind::Hinge { joint } => moved[joint] = true,
                }
            }
            // Descendants follow (parents come before children).
            for j in 0..JOINT_COUNT {
                if PARENTS[j].is_some_and(|p| moved[p]) {
                    moved[j] = true;
                }
            }
            // Conservative: any listed influence counts, whatever its weight.
            let moved_vertex = |v: u32| {
                model.skin.joints[v as usize]
                    .iter()
                    .any(|&j| moved[j as usize])
            };
            let moves = |t: &[u32; 3]| t.iter().any(|&v| moved_vertex(v));
            ChainSplit {
                dofs,
                moved_vertices: (0..model.vertex_count as u32)
                    .filter(|&v| moved_vertex(v))
                    .collect(),
                moving: Part::new(model, moves),
                fixed: Part::new(model, |t| !moves(t)),
            }
        })
        .collect()
}

/// One chain search: the base pose and its posed vertices, and per view the pixels the fixed
/// triangles cover and how many of them lie in the matte.
pub struct ChainSearch<'a> {
    split: &'a ChainSplit,
    /// The moved vertices the score reads.
    moved: Vec<u32>,
    base: Pose,
    base_posed: Vec<[f32; 3]>,
    views: Vec<FixedView>,
}

struct FixedView {
    covered: Vec<bool>,
    count: usize,
    in_matte: usize,
}

impl<'a> ChainSearch<'a> {
    /// `posed`: the vertices at `base`, of which the score reads those in `scored`
    /// (ascending; the fitting mesh's among them); `views`: each view's camera and matte at
    /// the searched frame.
    pub fn new<'v>(
        split: &'a ChainSplit,
        base: &Pose,
        posed: Vec<[f32; 3]>,
        scored: &[u32],
        views: impl Iterator<Item = (&'v Camera, &'v Mask)>,
    ) -> Self {
        let views = views
            .map(|(cam, matte)| {
                let mut covered = vec![false; matte.inside.len()];
                let (mut count, mut in_matte) = (0, 0);
                for i in split.fixed.coverage(&posed, cam).covered() {
                    covered[i] = true;
                    count += 1;
                    in_matte += matte.inside[i] as usize;
                }
                FixedView {
                    covered,
                    count,
                    in_matte,
                }
            })
            .collect();
        let moved = split
            .moved_vertices
            .iter()
            .copied()
            .filter(|v| scored.binary_search(v).is_ok())
            .collect();
        ChainSearch {
            split,
            moved,
            base: *base,
            base_posed: posed,
            views,
        }
    }

    /// Whether `pose` differs from the base only in the chain's DOFs.
    pub fn applies(&self, pose: &Pose) -> bool {
        (0..POSE_DOFS).all(|d| self.split.dofs[d] || pose.0[d] == self.base.0[d])
    }

    /// The posed vertices at `pose` (which [`ChainSearch::applies`] to): the base's, with the
    /// moved vertices the score reads posed again (bit-identical to posing them all, there).
    pub fn pose(&self, model: &BodyModel, rest: &RestShape, pose: &Pose) -> Vec<[f32; 3]> {
        let mut posed = self.base_posed.clone();
        model.pose_rest_some(pose, rest, &self.moved, &mut posed);
        posed
    }

    /// Silhouette XOR of the whole model in view `view` at a pose that
    /// [`ChainSearch::applies`], given its posed vertices.
    pub fn xor(&self, view: usize, posed: &[[f32; 3]], cam: &Camera, matte: &Mask) -> usize {
        let f = &self.views[view];
        let (mut count, mut in_matte) = (f.count, f.in_matte);
        for i in self.split.moving.coverage(posed, cam).covered() {
            if !f.covered[i] {
                count += 1;
                in_matte += matte.inside[i] as usize;
            }
        }
        xor_of_counts(count, in_matte, matte)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::committed as model;
    use crate::synth::{Scene, SynthOptions};

    #[test]
    fn limbs_move_a_small_part_and_the_split_xor_is_exact() {
        let model = model();
        let splits = splits(model);
        let n = model.fit_mesh().corners.len();
        for s in &splits {
            assert_eq!(s.moving.triangles.len() + s.fixed.triangles.len(), n);
        }
        let torso = CHAINS.iter().position(|c| c.name == "torso").unwrap();
        assert_eq!(splits[torso].moving.triangles.len(), n);
        for c in 0..4 {
            assert!(
                splits[c].moving.triangles.len() < n / 4,
                "{}",
                CHAINS[c].name
            );
        }
        // Against the whole model's XOR, at poses that move one limb.
        let opts = SynthOptions {
            frames: 1,
            width: 320,
            height: 240,
            ..Default::default()
        };
        let scene = Scene::new(model, &opts).unwrap();
        let cam = &scene.cameras[0];
        let rest = model.rest_shape(&scene.shape);
        let base = scene.pose(0);
        let mut posed = Vec::new();
        model.pose_rest(&base, &rest, &mut posed);
        let matte = Mask::from_alpha(320, 240, &scene.render(0, 0).mask);
        for (c, split) in splits.iter().enumerate() {
            let scored = &model.fit_mesh().vertices;
            let views = [(cam, &matte)].into_iter();
            let fixed = ChainSearch::new(split, &base, posed.clone(), scored, views);
            for k in 0..3 {
                let mut p = base;
                let d = Pose::dof(CHAINS[c].dofs[k % CHAINS[c].dofs.len()]).unwrap();
                p.0[d] += 0.3 * (k as f64 - 1.0);
                assert!(fixed.applies(&p));
                let mut moved = Vec::new();
                model.pose_rest(&p, &rest, &mut moved);
                let posed = fixed.pose(model, &rest, &p);
                assert!(scored
                    .iter()
                    .all(|&v| posed[v as usize] == moved[v as usize]));
                let whole = super::super::fit::coverage(model, &moved, cam);
                let want = super::super::global::xor(whole.covered(), &matte);
                assert_eq!(
                    fixed.xor(0, &moved, cam, &matte),
                    want,
                    "{}",
                    CHAINS[c].name
                );
            }
            let mut other = base;
            other.0[0] += 0.01;
            assert!(!fixed.applies(&other));
        }
    }
}
