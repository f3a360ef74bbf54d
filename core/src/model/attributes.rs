//! Semantic attributes ↔ shape (paper §5.1). The population's attributes f (Q = 7) and shape
//! coefficients Λ (M = 20) are modelled as one Gaussian. Eq. 3's linear map is its regression
//! Λ = μ_Λ + Σ_Λf Σ_ff⁻¹ (f − μ_f); a fix/free edit conditions on the constrained attributes c
//! (the edited ones with their requested change, the fixed ones with zero change) and lets the
//! free ones follow their correlations: ΔΛ = Σ_Λc Σ_cc⁻¹ Δf_c (the conditional expectation).

use super::measure::{Attribute, ATTRIBUTE_COUNT};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

const Q: usize = ATTRIBUTE_COUNT;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AttributeModel {
    pub mean_f: Vec<f64>,
    pub mean_shape: Vec<f64>,
    /// Σ_ff (Q × Q), Σ_Λf (M × Q), Σ_ΛΛ (M × M), row-major.
    pub cov_ff: Vec<f64>,
    pub cov_sf: Vec<f64>,
    pub cov_ss: Vec<f64>,
}

/// An attribute edit: requested changes (in the attribute's unit) and which attributes are held.
/// An attribute with a non-zero change is edited; a fixed one keeps its value; the rest are free.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Edit {
    pub delta: [f64; Q],
    pub fixed: [bool; Q],
}

impl Edit {
    /// Change one attribute, holding the paper's suggested companions fixed.
    pub fn single(attr: Attribute, amount: f64) -> Edit {
        Edit::with_default_holds(&[(attr, amount)])
    }

    /// Change several attributes (amounts of a repeated attribute add up), holding each one's
    /// suggested companions ([`default_fixed`]) fixed unless they are edited themselves.
    pub fn with_default_holds(changes: &[(Attribute, f64)]) -> Edit {
        let mut e = Edit {
            delta: [0.0; Q],
            fixed: [false; Q],
        };
        for &(a, v) in changes {
            e.delta[a.index()] += v;
        }
        for &(a, _) in changes {
            for f in default_fixed(a) {
                e.fixed[f.index()] = e.delta[f.index()] == 0.0;
            }
        }
        e
    }

    /// Constrained attributes (edited or fixed) and their requested change.
    pub fn constraints(&self) -> Vec<(usize, f64)> {
        (0..Q)
            .filter(|&i| self.delta[i] != 0.0 || self.fixed[i])
            .map(|i| (i, self.delta[i]))
            .collect()
    }
}

/// The attributes held fixed by default when one attribute is edited (§5.1: e.g. growing taller
/// keeps the waist, so the body does not also get fatter; girth edits keep the height).
pub fn default_fixed(attr: Attribute) -> &'static [Attribute] {
    use Attribute::*;
    match attr {
        Height => &[WaistGirth],
        Weight => &[Height],
        BreastGirth => &[Height, WaistGirth],
        WaistGirth => &[Height],
        HipGirth => &[Height, WaistGirth],
        LegLength => &[WaistGirth],
        Muscularity => &[Height],
    }
}

impl AttributeModel {
    /// Fit the joint Gaussian to the population (rows: subjects).
    pub fn fit(f: &[[f64; Q]], shape: &[Vec<f64>]) -> AttributeModel {
        let n = f.len() as f64;
        let m = shape[0].len();
        let mean_f: Vec<f64> = (0..Q)
            .map(|i| f.iter().map(|r| r[i]).sum::<f64>() / n)
            .collect();
        let mean_shape: Vec<f64> = (0..m)
            .map(|k| shape.iter().map(|r| r[k]).sum::<f64>() / n)
            .collect();
        let cov = |a: &dyn Fn(usize) -> Vec<f64>, b: &dyn Fn(usize) -> Vec<f64>, ra, rb| {
            let mut c = vec![0.0; ra * rb];
            for s in 0..f.len() {
                let (x, y) = (a(s), b(s));
                for i in 0..ra {
                    for j in 0..rb {
                        c[i * rb + j] += x[i] * y[j] / (n - 1.0);
                    }
                }
            }
            c
        };
        let fc = |s: usize| (0..Q).map(|i| f[s][i] - mean_f[i]).collect::<Vec<_>>();
        let sc = |s: usize| {
            (0..m)
                .map(|k| shape[s][k] - mean_shape[k])
                .collect::<Vec<_>>()
        };
        AttributeModel {
            cov_ff: cov(&fc, &fc, Q, Q),
            cov_sf: cov(&sc, &fc, m, Q),
            cov_ss: cov(&sc, &sc, m, m),
            mean_f,
            mean_shape,
        }
    }

    pub fn shape_count(&self) -> usize {
        self.mean_shape.len()
    }

    fn ff(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(Q, Q, &self.cov_ff)
    }
    fn sf(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.shape_count(), Q, &self.cov_sf)
    }

    /// Population standard deviation of each attribute.
    pub fn std_f(&self) -> [f64; Q] {
        std::array::from_fn(|i| self.cov_ff[i * Q + i].sqrt())
    }

    /// Attributes expected for a shape: μ_f + Σ_fΛ Σ_ΛΛ⁻¹ (Λ − μ_Λ).
    pub fn predict(&self, shape: &[f64]) -> [f64; Q] {
        let m = self.shape_count();
        let ss = DMatrix::from_row_slice(m, m, &self.cov_ss);
        let d = DVector::from_iterator(m, (0..m).map(|k| shape[k] - self.mean_shape[k]));
        let w = ss.cholesky().map(|c| c.solve(&d)).unwrap_or(d);
        let p = self.sf().transpose() * w;
        std::array::from_fn(|i| self.mean_f[i] + p[i])
    }

    /// Eq. 3: the shape expected for given attributes.
    pub fn shape_for(&self, f: &[f64; Q]) -> Vec<f64> {
        let d = DVector::from_iterator(Q, (0..Q).map(|i| f[i] - self.mean_f[i]));
        let w = self.ff().cholesky().map(|c| c.solve(&d)).unwrap_or(d);
        let s = self.sf() * w;
        (0..self.shape_count())
            .map(|k| self.mean_shape[k] + s[k])
            .collect()
    }

    /// ΔΛ = Σ_Λc Σ_cc⁻¹ Δf_c for changes on a constrained subset of attributes.
    pub fn conditional_delta(&self, constraints: &[(usize, f64)]) -> Vec<f64> {
        let m = self.shape_count();
        if constraints.is_empty() {
            return vec![0.0; m];
        }
        let c = constraints.len();
        let cc = DMatrix::from_fn(c, c, |a, b| {
            self.cov_ff[constraints[a].0 * Q + constraints[b].0]
        });
        let df = DVector::from_iterator(c, constraints.iter().map(|x| x.1));
        // A tiny ridge keeps Σ_cc invertible when constraints are nearly collinear.
        let ridge = 1e-9 * cc.trace() / c as f64;
        let w = (cc + DMatrix::identity(c, c) * ridge)
            .cholesky()
            .map(|ch| ch.solve(&df))
            .unwrap_or_else(|| DVector::zeros(c));
        (0..m)
            .map(|k| {
                constraints
                    .iter()
                    .enumerate()
                    .map(|(a, &(i, _))| self.cov_sf[k * Q + i] * w[a])
                    .sum()
            })
            .collect()
    }
}
