//! The morphable body model (paper §4.1, §5.1): a SCAPE-like model without per-triangle
//! deformations — PCA shape space (M = 20) over the hm08 skin and the joint centres, a 15-joint
//! skeleton with linear-blend skinning, and a Gaussian linking 7 semantic attributes to shape.
//!
//! Shape coefficients Λ are standardised: the population has Λ ~ N(0, I), so |Λ|² is the
//! Mahalanobis shape prior. A rest shape is mean + Σ_k λ_k·σ_k·u_k over the 13380 skin vertices
//! followed by the 15 joint centres (means of the cmu_mb rig's joint cubes), so joints are a fixed
//! linear function of the generating vertices and follow every shape.

pub mod assets;
pub mod attributes;
pub mod build;
pub mod file;
pub mod fit_mesh;
pub mod measure;
pub mod pca;
pub mod population;
pub mod report;
pub mod skeleton;

pub use attributes::{default_fixed, AttributeModel, Edit};
pub use measure::{Attribute, Landmarks, ATTRIBUTE_COUNT};
pub use skeleton::{Pose, Skin, DOFS, JOINT_COUNT, JOINT_NAMES, POSE_DOFS};

use nalgebra::{DMatrix, DVector, Point3};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
pub enum ModelError {
    Io(String),
    Asset(String),
    NotAModel,
    Version { found: u32, expected: u32 },
    Truncated { expected: u64, found: u64 },
    Checksum,
    Decode(String),
    Invalid(String),
}

impl std::fmt::Display for ModelError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ModelError::Io(m) => write!(f, "body model: {m}"),
            ModelError::Asset(m) => write!(f, "MakeHuman assets: {m}"),
            ModelError::NotAModel => write!(f, "not a Body Reshape body model file (bad magic)"),
            ModelError::Version { found, expected } => write!(
                f,
                "body model format version {found} is not supported (this build reads version {expected})"
            ),
            ModelError::Truncated { expected, found } => write!(
                f,
                "body model file is truncated: {found} of {expected} bytes"
            ),
            ModelError::Checksum => {
                write!(f, "body model file is corrupt: checksum mismatch")
            }
            ModelError::Decode(m) => write!(f, "body model file is corrupt: {m}"),
            ModelError::Invalid(m) => write!(f, "body model file is inconsistent: {m}"),
        }
    }
}

impl std::error::Error for ModelError {}

/// How the model was built and what the builder measured on its population.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BuildInfo {
    pub seed: u64,
    pub subjects: usize,
    pub heldout_subjects: usize,
    pub local_modifiers: usize,
    pub local_sigma: f64,
    /// Share of the held-out population's shape variance due to the local modifiers.
    pub local_variance_share: f64,
    pub variance_explained: f64,
    pub heldout_vertex_rmse_mm: f64,
    pub attribute_rmse: [f64; ATTRIBUTE_COUNT],
    /// Standard deviation of each attribute over the training population.
    pub attribute_std: [f64; ATTRIBUTE_COUNT],
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BodyModel {
    pub vertex_count: usize,
    pub triangles: Vec<[u32; 3]>,
    /// Mean rest shape, 3·(vertices + joints) floats, metres.
    pub mean: Vec<f32>,
    /// Σ-scaled components σ_k·u_k, one row of the mean's length each.
    pub basis: Vec<f32>,
    /// σ_k (metres).
    pub sigma: Vec<f64>,
    pub skin: Skin,
    pub landmarks: Landmarks,
    pub attributes: AttributeModel,
    pub build: BuildInfo,
    #[serde(skip)]
    hash: String,
    /// (B_bodyᵀ B_body)⁻¹ for projecting a mesh onto the shape space.
    #[serde(skip)]
    body_gram_inv: Vec<f64>,
    /// The decimated skin the tracker renders, made on first use.
    #[serde(skip)]
    fit_mesh: std::sync::OnceLock<fit_mesh::FitMesh>,
}

/// A rest-pose body: skin vertices and joint centres.
#[derive(Clone, Debug)]
pub struct RestShape {
    pub vertices: Vec<[f32; 3]>,
    pub joints: [Point3<f64>; JOINT_COUNT],
}

impl RestShape {
    /// Split a flattened shape vector (vertices then joints) as `rest_shape_into` writes it.
    pub fn from_flat(flat: &[f32], vertex_count: usize) -> RestShape {
        let nv = vertex_count;
        let vertices = flat[..3 * nv]
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let joints = std::array::from_fn(|j| {
            let c = &flat[3 * (nv + j)..3 * (nv + j) + 3];
            Point3::new(c[0] as f64, c[1] as f64, c[2] as f64)
        });
        RestShape { vertices, joints }
    }
}

/// A posed body.
#[derive(Clone, Debug)]
pub struct Posed {
    pub vertices: Vec<[f32; 3]>,
    pub joints: [[f64; 3]; JOINT_COUNT],
}

impl BodyModel {
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path)
            .map_err(|e| ModelError::Io(format!("cannot read {}: {e}", path.display())))?;
        Self::from_bytes(&bytes)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelError> {
        file::decode(bytes)
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelError> {
        file::encode(self)
    }

    /// Write atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let bytes = self.to_bytes()?;
        let tmp = path.with_extension("tmp");
        let io =
            |e: std::io::Error| ModelError::Io(format!("cannot write {}: {e}", path.display()));
        std::fs::write(&tmp, &bytes).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// SHA-256 of the model payload (hex): the identity track files record.
    pub fn hash(&self) -> &str {
        &self.hash
    }

    pub fn shape_count(&self) -> usize {
        self.sigma.len()
    }

    fn row_len(&self) -> usize {
        3 * (self.vertex_count + JOINT_COUNT)
    }

    /// mean + Σ λ_k B_k (flattened vertices then joints). Missing coefficients count as zero.
    pub fn rest_shape_into(&self, shape: &[f64], out: &mut Vec<f32>) {
        let n = self.row_len();
        out.clear();
        out.extend_from_slice(&self.mean);
        for (row, &l) in self.basis.chunks_exact(n).zip(shape) {
            let l = l as f32;
            if l != 0.0 {
                for (o, b) in out.iter_mut().zip(row) {
                    *o += l * b;
                }
            }
        }
    }

    pub fn rest_shape(&self, shape: &[f64]) -> RestShape {
        let mut flat = Vec::new();
        self.rest_shape_into(shape, &mut flat);
        RestShape::from_flat(&flat, self.vertex_count)
    }

    /// Pose a rest shape: skinned vertices into `out`, posed joint positions returned.
    pub fn pose_rest(
        &self,
        pose: &Pose,
        rest: &RestShape,
        out: &mut Vec<[f32; 3]>,
    ) -> [[f64; 3]; JOINT_COUNT] {
        let g = skeleton::joint_transforms(&rest.joints, pose);
        self.skin.apply(&g, &rest.vertices, out);
        std::array::from_fn(|j| {
            let p = g[j] * rest.joints[j];
            [p.x, p.y, p.z]
        })
    }

    /// [`BodyModel::pose_rest`] for the listed vertices only, in place: the others keep
    /// what `out` holds.
    pub fn pose_rest_some(
        &self,
        pose: &Pose,
        rest: &RestShape,
        which: &[u32],
        out: &mut [[f32; 3]],
    ) {
        let g = skeleton::joint_transforms(&rest.joints, pose);
        self.skin.apply_some(&g, &rest.vertices, which, out);
    }

    /// The fitting mesh: the skin decimated at the mean shape (see [`fit_mesh`]).
    pub fn fit_mesh(&self) -> &fit_mesh::FitMesh {
        self.fit_mesh.get_or_init(|| {
            let rest = RestShape::from_flat(&self.mean, self.vertex_count);
            fit_mesh::FitMesh::new(&rest.vertices, &self.triangles, &self.skin)
        })
    }

    /// The listed vertices of a rest shape posed, in the list's order.
    pub fn pose_rest_list(&self, pose: &Pose, rest: &RestShape, which: &[u32]) -> Vec<[f32; 3]> {
        let g = skeleton::joint_transforms(&rest.joints, pose);
        self.skin.apply_list(&g, &rest.vertices, which)
    }

    /// pose(Φ, Λ): posed vertices and joints.
    pub fn pose(&self, pose: &Pose, shape: &[f64]) -> Posed {
        let rest = self.rest_shape(shape);
        let mut vertices = Vec::with_capacity(self.vertex_count);
        let joints = self.pose_rest(pose, &rest, &mut vertices);
        Posed { vertices, joints }
    }

    /// Shape coefficients that best reproduce a rest-pose mesh (least squares).
    pub fn project(&self, vertices: &[[f32; 3]]) -> Vec<f64> {
        let m = self.shape_count();
        let n = self.row_len();
        let nb = 3 * self.vertex_count;
        let bt_d: Vec<f64> = self
            .basis
            .chunks_exact(n)
            .map(|row| {
                vertices
                    .iter()
                    .flatten()
                    .zip(&self.mean[..nb])
                    .zip(&row[..nb])
                    .map(|((v, mu), b)| ((v - mu) * b) as f64)
                    .sum()
            })
            .collect();
        let g = DMatrix::from_row_slice(m, m, &self.body_gram_inv);
        (g * DVector::from_vec(bt_d)).iter().copied().collect()
    }

    /// measure(vertices): the 7 attributes of a rest-pose mesh. The six geometric ones are
    /// measured; muscularity is the population's linear estimate from the mesh's shape
    /// coefficients.
    pub fn measure(&self, vertices: &[[f32; 3]]) -> [f64; ATTRIBUTE_COUNT] {
        let mut f = measure::measure_geometry(vertices, &self.triangles, &self.landmarks);
        let m = Attribute::Muscularity.index();
        f[m] = self.attributes.predict(&self.project(vertices))[m];
        f
    }

    /// The attributes of the rest body with shape Λ.
    pub fn attributes_of(&self, shape: &[f64]) -> [f64; ATTRIBUTE_COUNT] {
        self.measure(&self.rest_shape(shape).vertices)
    }

    /// Eq. 3: the shape expected for given attribute values.
    pub fn shape_from_attributes(&self, f: &[f64; ATTRIBUTE_COUNT]) -> Vec<f64> {
        self.attributes.shape_for(f)
    }

    /// The linear edit ΔΛ (conditional expectation, no re-measuring).
    pub fn edit_linear(&self, edit: &Edit) -> Vec<f64> {
        self.attributes.conditional_delta(&edit.constraints())
    }

    /// ΔΛ for an edit of the body with shape Λ. The edit moves along the conditional directions
    /// ΔΛ = D·u (D = Σ_Λc Σ_cc⁻¹, so free attributes follow their correlations); u starts at the
    /// requested changes (the linear edit) and Newton steps on the re-measured mesh make the
    /// constrained attributes land on the request, since tape-measure girths and the muscularity
    /// estimate are not exactly what the regression predicts.
    pub fn edit(&self, shape: &[f64], edit: &Edit) -> Vec<f64> {
        let cons = edit.constraints();
        let c = cons.len();
        if c == 0 {
            return vec![0.0; self.shape_count()];
        }
        let dirs: Vec<Vec<f64>> = (0..c)
            .map(|a| {
                let unit: Vec<(usize, f64)> = cons
                    .iter()
                    .enumerate()
                    .map(|(b, &(i, _))| (i, if a == b { 1.0 } else { 0.0 }))
                    .collect();
                self.attributes.conditional_delta(&unit)
            })
            .collect();
        let delta_of = |u: &DVector<f64>| -> Vec<f64> {
            (0..self.shape_count())
                .map(|k| (0..c).map(|a| dirs[a][k] * u[a]).sum())
                .collect()
        };
        let measured = |u: &DVector<f64>| -> DVector<f64> {
            let d = delta_of(u);
            let edited: Vec<f64> = shape.iter().zip(&d).map(|(a, b)| a + b).collect();
            let f = self.attributes_of(&edited);
            DVector::from_iterator(c, cons.iter().map(|&(i, _)| f[i]))
        };
        let base = self.attributes_of(shape);
        let target = DVector::from_iterator(c, cons.iter().map(|&(i, d)| base[i] + d));
        let mut u = DVector::from_iterator(c, cons.iter().map(|x| x.1));
        let mut f = measured(&u);
        // Jacobian ∂f_c/∂u by forward differences of one unit (1 cm, 1 kg, 1 %).
        let mut jac = DMatrix::zeros(c, c);
        for b in 0..c {
            let mut ub = u.clone();
            ub[b] += 1.0;
            jac.set_column(b, &(measured(&ub) - &f));
        }
        if let Some(inv) = jac.try_inverse() {
            for _ in 0..8 {
                let r = &target - &f;
                if r.amax() < 0.01 {
                    break;
                }
                u += &inv * r;
                f = measured(&u);
            }
        }
        delta_of(&u)
    }

    fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: String| Err(ModelError::Invalid(m));
        let (nv, m, n) = (self.vertex_count, self.shape_count(), self.row_len());
        if self.mean.len() != n {
            return bad(format!("mean has {} values, expected {n}", self.mean.len()));
        }
        if self.basis.len() != m * n {
            return bad(format!(
                "basis has {} values, expected {}",
                self.basis.len(),
                m * n
            ));
        }
        if self.skin.joints.len() != nv || self.skin.weights.len() != nv {
            return bad("skinning table does not cover every vertex".into());
        }
        if self
            .skin
            .joints
            .iter()
            .flatten()
            .any(|&j| j as usize >= JOINT_COUNT)
        {
            return bad("skinning refers to a joint that does not exist".into());
        }
        if self.triangles.iter().flatten().any(|&i| i as usize >= nv) {
            return bad("a triangle refers to a vertex that does not exist".into());
        }
        let lm = &self.landmarks;
        let in_range = [
            lm.bust_vertex,
            lm.waist_vertex,
            lm.hip_vertex,
            lm.crotch_vertex,
        ]
        .iter()
        .chain(lm.hole_loops.iter().flatten())
        .all(|&i| (i as usize) < nv)
            && lm
                .torso_triangles
                .iter()
                .all(|&t| (t as usize) < self.triangles.len());
        if !in_range {
            return bad("a landmark is out of range".into());
        }
        let a = &self.attributes;
        if a.mean_shape.len() != m
            || a.mean_f.len() != ATTRIBUTE_COUNT
            || a.cov_ff.len() != ATTRIBUTE_COUNT * ATTRIBUTE_COUNT
            || a.cov_sf.len() != m * ATTRIBUTE_COUNT
            || a.cov_ss.len() != m * m
        {
            return bad("attribute model has the wrong dimensions".into());
        }
        let finite = self.mean.iter().chain(&self.basis).all(|v| v.is_finite())
            && self.sigma.iter().all(|v| v.is_finite())
            && [&a.mean_f, &a.mean_shape, &a.cov_ff, &a.cov_sf, &a.cov_ss]
                .iter()
                .all(|v| v.iter().all(|x| x.is_finite()));
        if !finite {
            return bad("non-finite numbers".into());
        }
        Ok(())
    }

    /// Derived tables not stored in the file.
    fn prepare(&mut self) {
        let (m, n, nb) = (self.shape_count(), self.row_len(), 3 * self.vertex_count);
        let rows: Vec<&[f32]> = self.basis.chunks_exact(n).map(|r| &r[..nb]).collect();
        let g = DMatrix::from_fn(m, m, |a, b| {
            rows[a]
                .iter()
                .zip(rows[b])
                .map(|(x, y)| (*x as f64) * (*y as f64))
                .sum::<f64>()
        });
        let inv = g.try_inverse().unwrap_or_else(|| DMatrix::identity(m, m));
        self.body_gram_inv = inv.transpose().iter().copied().collect();
    }
}

/// Where the committed default model lives, relative to the repository root.
pub const DEFAULT_MODEL_FILE: &str = "resources/body-model.brm";

/// The committed default model, loaded once per test binary (for unit tests).
#[cfg(test)]
pub fn committed() -> &'static BodyModel {
    static MODEL: std::sync::OnceLock<BodyModel> = std::sync::OnceLock::new();
    MODEL.get_or_init(|| {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(DEFAULT_MODEL_FILE);
        BodyModel::load(&p).expect("committed model")
    })
}
