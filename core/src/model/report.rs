//! `bodyreshape model report`: what the model is and how well it does, as one JSON object.
//! Build-time figures (variance explained, held-out errors) come from the builder's own
//! measurements stored in the file; edit checks are run afresh on the re-measured meshes.

use super::measure::{Attribute, ATTRIBUTE_COUNT};
use super::{BodyModel, Edit, JOINT_COUNT, POSE_DOFS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Serialize)]
pub struct FixedDrift {
    pub attribute: &'static str,
    pub drift: f64,
}

#[derive(Serialize)]
pub struct EditCheck {
    pub edit: String,
    pub attribute: &'static str,
    pub unit: &'static str,
    pub requested: f64,
    /// Measured change on the mean body.
    pub measured: f64,
    pub fixed: Vec<FixedDrift>,
    pub max_fixed_drift_cm: f64,
    /// Worst |measured − requested| and fixed drift over the mean body and the sampled bodies.
    pub worst_error: f64,
    pub worst_fixed_drift_cm: f64,
    pub tolerance: f64,
    pub pass: bool,
}

#[derive(Serialize)]
pub struct Report {
    pub model_hash: String,
    pub vertices: usize,
    pub triangles: usize,
    pub joints: usize,
    pub pose_dofs: usize,
    pub pca_components: usize,
    pub population: usize,
    pub heldout_subjects: usize,
    pub local_modifiers: usize,
    pub local_variance_share: f64,
    pub variance_explained: f64,
    pub heldout_vertex_rmse_mm: f64,
    pub attribute_rmse: BTreeMap<&'static str, f64>,
    pub attribute_mean: BTreeMap<&'static str, f64>,
    pub attribute_std: BTreeMap<&'static str, f64>,
    pub mean_body: BTreeMap<&'static str, f64>,
    pub edit_bodies: usize,
    pub edit_checks: Vec<EditCheck>,
}

/// The edits every report checks (attribute, change in its unit).
pub const EDIT_CHECKS: [(Attribute, f64); 7] = [
    (Attribute::Height, 10.0),
    (Attribute::WaistGirth, 20.0),
    (Attribute::Weight, 10.0),
    (Attribute::Muscularity, 20.0),
    (Attribute::LegLength, 5.0),
    (Attribute::BreastGirth, 8.0),
    (Attribute::HipGirth, 10.0),
];

/// Acceptance tolerance of an edit in the attribute's unit: 0.5 cm, 1 kg, 2 %.
pub fn tolerance(a: Attribute) -> f64 {
    match a {
        Attribute::Weight => 1.0,
        Attribute::Muscularity => 2.0,
        _ => 0.5,
    }
}

fn by_name(v: &[f64; ATTRIBUTE_COUNT]) -> BTreeMap<&'static str, f64> {
    Attribute::ALL
        .iter()
        .map(|a| (a.name(), v[a.index()]))
        .collect()
}

/// Run the report; edit checks use the mean body plus `extra_bodies` drawn from the shape prior
/// (seeded, within ±1.5σ per component).
pub fn report(model: &BodyModel, extra_bodies: usize) -> Report {
    let m = model.shape_count();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut bodies = vec![vec![0.0; m]];
    for _ in 0..extra_bodies {
        bodies.push(
            (0..m)
                .map(|_| {
                    let x: f64 = StandardNormal.sample(&mut rng);
                    x.clamp(-1.5, 1.5)
                })
                .collect(),
        );
    }
    let edit_checks = EDIT_CHECKS
        .iter()
        .map(|&(attr, amount)| edit_check(model, &bodies, attr, amount))
        .collect();
    let b = &model.build;
    Report {
        model_hash: model.hash().to_string(),
        vertices: model.vertex_count,
        triangles: model.triangles.len(),
        joints: JOINT_COUNT,
        pose_dofs: POSE_DOFS,
        pca_components: m,
        population: b.subjects,
        heldout_subjects: b.heldout_subjects,
        local_modifiers: b.local_modifiers,
        local_variance_share: b.local_variance_share,
        variance_explained: b.variance_explained,
        heldout_vertex_rmse_mm: b.heldout_vertex_rmse_mm,
        attribute_rmse: by_name(&b.attribute_rmse),
        attribute_mean: by_name(&std::array::from_fn(|i| model.attributes.mean_f[i])),
        attribute_std: by_name(&b.attribute_std),
        mean_body: by_name(&model.attributes_of(&vec![0.0; m])),
        edit_bodies: bodies.len(),
        edit_checks,
    }
}

fn edit_check(model: &BodyModel, bodies: &[Vec<f64>], attr: Attribute, amount: f64) -> EditCheck {
    let edit = Edit::single(attr, amount);
    let fixed: Vec<Attribute> = Attribute::ALL
        .into_iter()
        .filter(|a| edit.fixed[a.index()])
        .collect();
    let results: Vec<(f64, Vec<f64>)> = bodies
        .iter()
        .map(|shape| {
            let before = model.attributes_of(shape);
            let delta = model.edit(shape, &edit);
            let edited: Vec<f64> = shape.iter().zip(&delta).map(|(a, b)| a + b).collect();
            let after = model.attributes_of(&edited);
            let change = after[attr.index()] - before[attr.index()];
            let drifts = fixed
                .iter()
                .map(|f| (after[f.index()] - before[f.index()]).abs())
                .collect();
            (change, drifts)
        })
        .collect();
    let (measured, mean_drifts) = &results[0];
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let worst_error = results
        .iter()
        .map(|r| (r.0 - amount).abs())
        .fold(0.0, f64::max);
    let worst_fixed = results.iter().map(|r| max(&r.1)).fold(0.0, f64::max);
    let tol = tolerance(attr);
    EditCheck {
        edit: format!("{} {:+} {}", attr.name(), amount, attr.unit()),
        attribute: attr.name(),
        unit: attr.unit(),
        requested: amount,
        measured: *measured,
        fixed: fixed
            .iter()
            .zip(mean_drifts)
            .map(|(a, d)| FixedDrift {
                attribute: a.name(),
                drift: *d,
            })
            .collect(),
        max_fixed_drift_cm: max(mean_drifts),
        worst_error,
        worst_fixed_drift_cm: worst_fixed,
        tolerance: tol,
        pass: worst_error <= tol && worst_fixed <= 0.5,
    }
}
