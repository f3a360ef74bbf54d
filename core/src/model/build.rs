//! The model builder: MakeHuman assets → [`BodyModel`]. Seeded and deterministic (same assets
//! and options → byte-identical file).

use super::assets::{read_rig, read_weights, AssetDir, BaseMesh};
use super::attributes::AttributeModel;
use super::measure::{self, Landmarks, ATTRIBUTE_COUNT};
use super::pca::pca;
use super::population::{sample_subject, Population, Subject, LOCAL_SIGMA};
use super::skeleton::{joint, joint_of_rig_bone, Skin, JOINT_COUNT, JOINT_CUBES};
use super::{BodyModel, BuildInfo, ModelError};
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// MakeHuman units are decimetres.
const TO_METRES: f32 = 0.1;

#[derive(Clone, Debug)]
pub struct BuildOptions {
    pub seed: u64,
    pub subjects: usize,
    pub heldout: usize,
    pub components: usize,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            seed: 2010,
            subjects: 2000,
            heldout: 200,
            components: 20,
        }
    }
}

/// The fixed parts of the model read from the assets: skin triangles, joint cubes, skinning,
/// landmarks.
struct Template {
    base: BaseMesh,
    body_vertices: usize,
    triangles: Vec<[u32; 3]>,
    cubes: Vec<Vec<u32>>,
    skin: Skin,
    landmarks: Landmarks,
}

fn template(assets: &AssetDir, pop: &Population) -> Result<Template, ModelError> {
    let base = BaseMesh::read(&assets.path("3dobjs/base.obj"))?;
    let body = base.group("body")?;
    let body_vertices = body
        .iter()
        .flatten()
        .map(|&i| i as usize + 1)
        .max()
        .unwrap_or(0);
    // Quads (a, b, c, d) → triangles (a, b, c), (a, c, d).
    let triangles: Vec<[u32; 3]> = body
        .iter()
        .flat_map(|f| (1..f.len() - 1).map(move |k| [f[0], f[k], f[k + 1]]))
        .collect();
    let cubes = JOINT_CUBES
        .iter()
        .map(|c| base.group_vertices(c))
        .collect::<Result<Vec<_>, _>>()?;

    let rig = read_rig(&assets.path("rigs/standard/rig.cmu_mb.json"))?;
    let weights = read_weights(&assets.path("rigs/standard/weights.cmu_mb.json"))?;
    let mut per_vertex: Vec<Vec<(usize, f32)>> = vec![Vec::new(); body_vertices];
    for bone in &rig {
        let j = joint_of_rig_bone(&bone.name).ok_or_else(|| {
            ModelError::Asset(format!("rig bone `{}` has no joint mapping", bone.name))
        })?;
        for &(v, w) in weights.get(&bone.name).map(|v| v.as_slice()).unwrap_or(&[]) {
            if let Some(p) = per_vertex.get_mut(v as usize) {
                p.push((j, w));
            }
        }
    }
    let skin = Skin::from_joint_weights(&per_vertex);
    let landmarks = landmarks(&base, body_vertices, &triangles, &skin, pop)?;
    Ok(Template {
        base,
        body_vertices,
        triangles,
        cubes,
        skin,
        landmarks,
    })
}

/// Landmark heights come from MakeHuman's own measurement targets: the girth plane sits at the
/// displacement-weighted mean height of the vertices `measure-{bust,waist,hips}-circ-incr`
/// moves, and is carried by the front-midline vertex nearest that height so it follows every
/// shape. The crotch is the lowest midline vertex.
fn landmarks(
    base: &BaseMesh,
    nv: usize,
    triangles: &[[u32; 3]],
    skin: &Skin,
    pop: &Population,
) -> Result<Landmarks, ModelError> {
    let v = &base.vertices[..nv];
    let midline: Vec<u32> = (0..nv as u32)
        .filter(|&i| v[i as usize][0].abs() < 1e-3)
        .collect();
    let plane = |target: &str| -> Result<u32, ModelError> {
        let t = pop
            .target(target)
            .ok_or_else(|| ModelError::Asset(format!("missing target {target}")))?;
        let (mut sw, mut sy) = (0f64, 0f64);
        for &(i, d) in t.offsets.iter().filter(|(i, _)| (*i as usize) < nv) {
            let w = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt();
            sw += w;
            sy += w * v[i as usize][1] as f64;
        }
        let h = sy / sw.max(1e-12);
        midline
            .iter()
            .copied()
            .filter(|&i| v[i as usize][2] > 0.0)
            .min_by(|&a, &b| {
                let da = (v[a as usize][1] as f64 - h).abs();
                let db = (v[b as usize][1] as f64 - h).abs();
                da.total_cmp(&db).then(a.cmp(&b))
            })
            .ok_or_else(|| ModelError::Asset("base mesh has no front midline".into()))
    };
    let crotch = midline
        .iter()
        .copied()
        .min_by(|&a, &b| {
            v[a as usize][1]
                .total_cmp(&v[b as usize][1])
                .then(a.cmp(&b))
        })
        .ok_or_else(|| ModelError::Asset("base mesh has no midline".into()))?;
    let arm = |i: u32| {
        matches!(
            skin.dominant_joint(i as usize),
            joint::L_SHOULDER | joint::R_SHOULDER | joint::L_ELBOW | joint::R_ELBOW
        )
    };
    let torso_triangles = (0..triangles.len() as u32)
        .filter(|&t| !triangles[t as usize].iter().any(|&i| arm(i)))
        .collect();
    Ok(Landmarks {
        bust_vertex: plane("torso/measure-bust-circ-incr")?,
        waist_vertex: plane("torso/measure-waist-circ-incr")?,
        hip_vertex: plane("torso/measure-hips-circ-incr")?,
        crotch_vertex: crotch,
        torso_triangles,
        hole_loops: measure::boundary_loops(triangles),
    })
}

/// One subject's shape vector (skin vertices then joint centres, metres) and its attributes.
type Row = (Vec<f32>, [f64; ATTRIBUTE_COUNT]);

fn subject_row(tpl: &Template, pop: &Population, s: &Subject) -> Result<Row, ModelError> {
    let off = pop.offsets(s, tpl.base.vertices.len())?;
    let pos = |i: usize| -> [f32; 3] {
        let (b, d) = (tpl.base.vertices[i], off[i]);
        [0, 1, 2].map(|c| (b[c] + d[c]) * TO_METRES)
    };
    let mut row = Vec::with_capacity(3 * (tpl.body_vertices + JOINT_COUNT));
    let verts: Vec<[f32; 3]> = (0..tpl.body_vertices).map(pos).collect();
    row.extend(verts.iter().flatten());
    for cube in &tpl.cubes {
        let n = cube.len() as f32;
        let mut c = [0f32; 3];
        for &i in cube {
            let p = pos(i as usize);
            (0..3).for_each(|k| c[k] += p[k] / n);
        }
        row.extend(c);
    }
    let mut f = measure::measure_geometry(&verts, &tpl.triangles, &tpl.landmarks);
    f[measure::Attribute::Muscularity.index()] = 100.0 * s.macros.muscle;
    Ok((row, f))
}

/// Trace of the sample covariance of shape rows.
fn total_variance(rows: &[Row]) -> f64 {
    let n = rows.len() as f64;
    let d = rows[0].0.len();
    (0..d)
        .map(|j| {
            let mean = rows.iter().map(|r| r.0[j] as f64).sum::<f64>() / n;
            rows.iter()
                .map(|r| (r.0[j] as f64 - mean).powi(2))
                .sum::<f64>()
                / (n - 1.0)
        })
        .sum()
}

fn subjects(seed: u64, stream: u64, count: usize, locals: usize) -> Vec<Subject> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    (0..count)
        .map(|_| sample_subject(&mut rng, locals))
        .collect()
}

/// Build the model; `progress` receives short status lines.
pub fn build(
    assets: &AssetDir,
    opts: &BuildOptions,
    progress: &dyn Fn(&str),
) -> Result<BodyModel, ModelError> {
    progress("loading MakeHuman targets");
    let pop = Population::load(assets)?;
    let tpl = template(assets, &pop)?;
    let nl = pop.locals.len();
    let train = subjects(opts.seed, 1, opts.subjects, nl);
    let held = subjects(opts.seed, 2, opts.heldout, nl);

    progress(&format!(
        "generating {} + {} subjects ({} local modifiers)",
        train.len(),
        held.len(),
        nl
    ));
    let gen = |list: &[Subject]| -> Result<Vec<Row>, ModelError> {
        list.par_iter()
            .map(|s| subject_row(&tpl, &pop, s))
            .collect()
    };
    let train_rows = gen(&train)?;
    let held_rows = gen(&held)?;
    // The same held-out macros without local modifiers: how much of the population's variance
    // the local modifiers add.
    let macro_only: Vec<Subject> = held
        .iter()
        .map(|s| Subject {
            macros: s.macros.clone(),
            locals: vec![0.0; nl],
        })
        .collect();
    let local_variance_share =
        1.0 - total_variance(&gen(&macro_only)?) / total_variance(&held_rows).max(1e-300);
    let d = train_rows[0].0.len();

    progress("principal components");
    let mut x = DMatrix::from_fn(train_rows.len(), d, |i, j| train_rows[i].0[j] as f64);
    let p = pca(&mut x, opts.components, opts.seed);
    drop(x);
    let sigma: Vec<f64> = p.variances.iter().map(|v| v.sqrt()).collect();
    let project = |row: &[f32]| -> Vec<f64> {
        p.components
            .iter()
            .zip(&sigma)
            .map(|(u, s)| {
                u.iter()
                    .zip(row)
                    .zip(&p.mean)
                    .map(|((u, x), m)| u * (*x as f64 - m))
                    .sum::<f64>()
                    / s
            })
            .collect()
    };

    progress("attribute model");
    let train_shape: Vec<Vec<f64>> = train_rows.par_iter().map(|r| project(&r.0)).collect();
    let train_f: Vec<[f64; ATTRIBUTE_COUNT]> = train_rows.iter().map(|r| r.1).collect();
    let attributes = AttributeModel::fit(&train_f, &train_shape);

    progress("held-out evaluation");
    let nv = tpl.body_vertices;
    let held_eval: Vec<(f64, [f64; ATTRIBUTE_COUNT])> = held_rows
        .par_iter()
        .map(|(row, f)| {
            let lam = project(row);
            let mut sq = 0.0;
            for v in 0..nv {
                let mut e2 = 0.0;
                for c in 0..3 {
                    let i = 3 * v + c;
                    let rec = p.mean[i]
                        + p.components
                            .iter()
                            .zip(&lam)
                            .zip(&sigma)
                            .map(|((u, l), s)| u[i] * l * s)
                            .sum::<f64>();
                    e2 += (rec - row[i] as f64).powi(2);
                }
                sq += e2;
            }
            let pred = attributes.predict(&lam);
            (
                sq / nv as f64,
                std::array::from_fn(|a| (pred[a] - f[a]).powi(2)),
            )
        })
        .collect();
    let nh = held_eval.len().max(1) as f64;
    let heldout_vertex_rmse_mm = 1000.0 * (held_eval.iter().map(|e| e.0).sum::<f64>() / nh).sqrt();
    let attribute_rmse =
        std::array::from_fn(|a| (held_eval.iter().map(|e| e.1[a]).sum::<f64>() / nh).sqrt());

    let basis: Vec<f32> = p
        .components
        .iter()
        .zip(&sigma)
        .flat_map(|(u, s)| u.iter().map(move |x| (x * s) as f32))
        .collect();
    let build = BuildInfo {
        seed: opts.seed,
        subjects: opts.subjects,
        heldout_subjects: opts.heldout,
        local_modifiers: nl,
        local_sigma: LOCAL_SIGMA,
        local_variance_share,
        variance_explained: p.variances.iter().sum::<f64>() / p.total_variance,
        heldout_vertex_rmse_mm,
        attribute_rmse,
        attribute_std: attributes.std_f(),
    };
    let model = BodyModel {
        vertex_count: nv,
        triangles: tpl.triangles,
        mean: p.mean.iter().map(|&m| m as f32).collect(),
        basis,
        sigma,
        skin: tpl.skin,
        landmarks: tpl.landmarks,
        attributes,
        build,
        hash: String::new(),
        body_gram_inv: Vec::new(),
        fit_mesh: Default::default(),
    };
    // Round-trip through the file format so the result carries its hash and derived tables.
    BodyModel::from_bytes(&model.to_bytes()?)
}
