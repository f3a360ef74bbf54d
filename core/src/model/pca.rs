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
    fn recovers_a_planted_low_rank_spectrum() {
        // 300 samples in 500 dims with variances 9, 4, 1 along three orthogonal directions
        // plus tiny isotropic noise: the first three components carry them.
        let (n, d) = (300, 500);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let dirs: Vec<Vec<f64>> = (0..3)
            .map(|k| (0..d).map(|j| if j % 3 == k { 1.0 } else { 0.0 }).collect())
            .map(|v: Vec<f64>| {
                let nrm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
                v.into_iter().map(|a| a / nrm).collect()
            })
            .collect();
        let sd = [3.0, 2.0, 1.0];
        let mut x = DMatrix::zeros(n, d);
        for i in 0..n {
            let a: Vec<f64> = sd
                .iter()
                .map(|s| s * StandardNormal.sample(&mut rng) as f64)
                .collect();
            for j in 0..d {
                let noise: f64 = StandardNormal.sample(&mut rng);
                x[(i, j)] = 5.0 + (0..3).map(|k| a[k] * dirs[k][j]).sum::<f64>() + 1e-3 * noise;
            }
        }
        let p = pca(&mut x, 3, 7);
        for k in 0..3 {
            let rel = p.variances[k] / (sd[k] * sd[k]);
            assert!((0.75..1.3).contains(&rel), "component {k}: {rel}");
            let dot: f64 = p.components[k]
                .iter()
                .zip(&dirs[k])
                .map(|(a, b)| a * b)
                .sum();
            assert!(dot.abs() > 0.999, "component {k} direction {dot}");
        }
        assert!((p.mean[0] - 5.0).abs() < 0.5);
        let explained: f64 = p.variances.iter().sum::<f64>() / p.total_variance;
        assert!(explained > 0.99);
    }
}
