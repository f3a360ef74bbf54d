//! Principal component analysis of the population's shape vectors by randomised subspace
//! iteration (Halko, Martinsson & Tropp 2011, Alg. 4.4): the top components of a 2000 × 40k
//! data matrix without forming its 40k × 40k covariance. Deterministic for a given seed.

use nalgebra::{DMatrix, SymmetricEigen};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

pub struct Pca {
    pub mean: Vec<f64>,
    /// `count` orthonormal components, each of the data's dimension.
    pub components: Vec<Vec<f64>>,
    /// Variance along each component (sample variance, n − 1).
    pub variances: Vec<f64>,
    /// Total variance of the data (trace of its covariance).
    pub total_variance: f64,
}

const CHUNK: usize = 2048;

/// Xᵀ·Q for X (n × d), computed in column chunks in parallel.
fn xt_q(x: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let d = x.ncols();
    let parts: Vec<DMatrix<f64>> = (0..d.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let s = c * CHUNK;
            x.columns(s, CHUNK.min(d - s)).tr_mul(q)
        })
        .collect();
    let mut z = DMatrix::zeros(d, q.ncols());
    for (c, p) in parts.into_iter().enumerate() {
        z.rows_mut(c * CHUNK, p.nrows()).copy_from(&p);
    }
    z
}

/// X·Z for X (n × d), Z (d × l): chunk products summed in a fixed order.
fn x_z(x: &DMatrix<f64>, z: &DMatrix<f64>) -> DMatrix<f64> {
    let d = x.ncols();
    let parts: Vec<DMatrix<f64>> = (0..d.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let s = c * CHUNK;
            let w = CHUNK.min(d - s);
            x.columns(s, w) * z.rows(s, w)
        })
        .collect();
    parts
        .into_iter()
        .fold(DMatrix::zeros(x.nrows(), z.ncols()), |a, p| a + p)
}

fn orthonormal(y: DMatrix<f64>) -> DMatrix<f64> {
    y.qr().q()
}

/// Top `count` components of the rows of `x` (n samples × d dims); `x` is centred in place.
pub fn pca(x: &mut DMatrix<f64>, count: usize, seed: u64) -> Pca {
    let (n, d) = x.shape();
    let mean: Vec<f64> = (0..d).map(|j| x.column(j).mean()).collect();
    for (j, m) in mean.iter().enumerate() {
        x.column_mut(j).add_scalar_mut(-m);
    }
    let total_variance = x.iter().map(|v| v * v).sum::<f64>() / (n - 1) as f64;

    let l = (count + 20).min(n);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let g = DMatrix::from_fn(d, l, |_, _| StandardNormal.sample(&mut rng));
    let mut q = orthonormal(x_z(x, &g));
    for _ in 0..6 {
        q = orthonormal(x_z(x, &xt_q(x, &q)));
    }
    // B = Qᵀ X (l × d); its right singular vectors are the components: B Bᵀ = Ũ Σ² Ũᵀ.
    let bt = xt_q(x, &q); // d × l
    let eig = SymmetricEigen::new(bt.tr_mul(&bt));
    let mut order: Vec<usize> = (0..l).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let mut components = Vec::with_capacity(count);
    let mut variances = Vec::with_capacity(count);
    for &k in order.iter().take(count) {
        let s2 = eig.eigenvalues[k].max(0.0);
        let v = &bt * eig.eigenvectors.column(k) / s2.sqrt().max(1e-300);
        let mut v: Vec<f64> = v.iter().copied().collect();
        // Canonical sign: the largest entry is positive.
        let big = v
            .iter()
            .copied()
            .max_by(|a, b| a.abs().total_cmp(&b.abs()))
            .unwrap_or(0.0);
        if big < 0.0 {
            v.iter_mut().for_each(|e| *e = -*e);
        }
        components.push(v);
        variances.push(s2 / (n - 1) as f64);
    }
    Pca {
        mean,
        components,
        variances,
        total_variance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_dense_eigendecomposition() {
        // 300 samples in 400 dims with a decaying spectrum; the randomised top 10 must equal
        // the exact eigenpairs of the sample covariance.
        let (n, d) = (300, 400);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mix = DMatrix::from_fn(d, d, |_, _| {
            let z: f64 = StandardNormal.sample(&mut rng);
            z
        });
        let mut x = DMatrix::from_fn(n, d, |_, j| {
            let z: f64 = StandardNormal.sample(&mut rng);
            z * 0.8f64.powi(j as i32)
        }) * mix.transpose();
        x.add_scalar_mut(3.0);
        let mut centred = x.clone();
        for j in 0..d {
            let m = centred.column(j).mean();
            centred.column_mut(j).add_scalar_mut(-m);
        }
        let cov = centred.tr_mul(&centred) / (n - 1) as f64;
        let dense = SymmetricEigen::new(cov.clone());
        let mut order: Vec<usize> = (0..d).collect();
        order.sort_by(|&a, &b| dense.eigenvalues[b].total_cmp(&dense.eigenvalues[a]));

        let mean0 = x.column(0).mean();
        let p = pca(&mut x, 10, 7);
        assert!((p.total_variance - cov.trace()).abs() < 1e-9 * cov.trace());
        assert!((p.mean[0] - mean0).abs() < 1e-12);
        for (k, &o) in order.iter().take(10).enumerate() {
            let ev = dense.eigenvalues[o];
            assert!((p.variances[k] - ev).abs() < 1e-8 * ev, "eigenvalue {k}");
            let dot: f64 = p.components[k]
                .iter()
                .zip(dense.eigenvectors.column(o).iter())
                .map(|(a, b)| a * b)
                .sum();
            assert!(dot.abs() > 1.0 - 1e-8, "component {k} direction {dot}");
        }
    }
}
