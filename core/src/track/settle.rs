//! Settling (issue 6): the whole track solved at once against the images with a smoothness
//! term, Levenberg-Marquardt on
//!
//!   E = Σ_t E_t(p_t) + Σ_t Σ_d (w_td a_td)²,   a_t = p_{t−1} − 2 p_t + p_{t+1},
//!
//! every frame's data energy E_t (Eq. 1 with its priors, without the frame-to-frame one)
//! plus the track's second differences, weighted per DOF as the motion they make in the image
//! (root translation in pixels, a joint angle at [`LEVER`] of lever arm). Each frame's
//! linearisation gives its normal equations; the second differences couple frames two apart,
//! so the joint system is banded (three frames' DOFs wide) and is solved by a banded Cholesky
//! factorisation. Unlike a filter, the solve smooths a DOF by how weakly the images hold it.
//! Its weight can be lowered frame by frame where it rounds off fast motion
//! ([`Clip::adapt_settling`]).
//! It replaced red-black Gauss-Seidel sweeps of per-frame refits anchored at their
//! neighbours' midpoint (the same energy, a DOF's second difference at the frame-to-frame
//! prior's unit weight): on 42 synthetic clips (walk / jog / turn, seeds 1–14, 1.5 px matte
//! noise, the tracker's smoothing after both) mean joint error 1.091 → 1.027 % of the height,
//! IoU against the true silhouette 0.925 → 0.928, error jitter 1.336 → 1.167 px; unsmoothed
//! 1.081 → 1.007 %, 0.933 → 0.933, 3.39 → 1.42 px; on 21 others (seeds 15–21, smoothed)
//! 1.224 → 1.181 %, 0.933 → 0.934, 1.333 → 1.191 px.

use super::fit::{self, Linearised, ModelView};
use super::kinematics::apply_step;
use super::{Clip, FrameFit, Progress, Timings, TrackerError};
use crate::model::{Pose, POSE_DOFS};
use nalgebra::{UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::time::Instant;

const P: usize = POSE_DOFS;

/// Levenberg-Marquardt iterations of a settling solve: steps taken. A trial step the cost
/// rejects (the damping then raised 10×) does not count, up to [`TRIALS`] trials per
/// iteration.
const ITERATIONS: usize = 4;

/// Trial steps a settling solve may make per iteration. A solve's first steps are near
/// Gauss-Newton, and after them the damping has to rise 10–10⁵× before a step lowers the
/// cost (most of a synthetic walk's settlings ended after 2 or 3 steps taken of 4). Counted
/// as trials, as they were, the iterations stopped short; counted as steps taken, with twice
/// as many trials allowed, on 84 synthetic clips (walk / jog / turn, seeds 1–28, 48 frames,
/// 1.5 px matte noise) mean joint error 0.903 → 0.893 % of the height, IoU against the true
/// silhouette 0.9457 → 0.9464 (higher on 53 clips, lower on 31), error jitter 1.186 →
/// 1.173 px, frames below 0.85 8 → 5; 1.5 trials per iteration gave 0.900 % / 0.9460 /
/// 1.168 px / 5. (Measured with the last settling at 12 steps; at 4, as the others now, the
/// 42 clips of seeds 1–14 gave the same, 0.769 % / 0.9466 / 0.921 → 0.925 px / 1.) The
/// last settling at 12 trials in place of 4 had gained 0.0005 of IoU on the 84 clips.
const TRIALS: usize = 2;

/// The share of the settling's weight that [`Clip::adapt_settling`] tries, and gives the
/// frames whose motion the full weight rounds off.
const WEAK: f64 = 0.3;

/// The share of a frame's matte area by which settling at the full weight may raise its XOR
/// over settling at [`WEAK`] (averaged over a few frames) before its weight is lowered. In
/// the first round of shape refinement of synthetic clips (1.5 px matte noise) the cost
/// averaged 0.0015 and −0.0001 over the frames of walks 1 and 5, 0.0054 on jog 1 and 0.0034
/// on turn 1. On 84 synthetic clips (walk / jog / turn, seeds 1–28), against the full weight
/// everywhere: mean joint error 0.912 → 0.907 %, IoU against the true silhouette 0.9434 →
/// 0.9452 (the jogs 0.9356 → 0.9401), frames below 0.85 17 → 8, error jitter 1.102 →
/// 1.193 px (the walks 0.645 → 0.662).
const ROUNDING: f64 = 0.0025;

/// Lever arm (metres) at which a joint angle's second difference counts as image motion, about
/// a limb segment's.
const LEVER: f64 = 0.3;

impl Clip<'_> {
    /// Settle the track `fits` of shape `shape` in place; `rendered`: whether the fits'
    /// silhouettes are of this shape (not after it changed).
    pub(super) fn settle(
        &self,
        shape: &[f64],
        fits: &mut [FrameFit],
        rendered: bool,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<(), TrackerError> {
        self.settle_weighted(shape, fits, rendered, None, progress, timings)
    }

    /// [`Clip::settle`] with the weight of frame t's second difference at `shares[t]` of the
    /// full weight (all of it without `shares`).
    pub(super) fn settle_weighted(
        &self,
        shape: &[f64],
        fits: &mut [FrameFit],
        rendered: bool,
        shares: Option<&[f64]>,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<(), TrackerError> {
        let n = fits.len();
        if !self.settles(n) {
            return Ok(());
        }
        let t0 = Instant::now();
        let rest = self.model.rest_shape(shape);
        let s = &self.opts.fit;
        let w_frame = s.w_frame(self.views.len());
        let scale = fit::pixel_scale(&self.views[0].cam);
        let unit: [f64; P] = std::array::from_fn(|d| if d < 3 { scale } else { scale * LEVER });
        // Each frame's features pull the surface under them in the frame before as fitted now;
        // kept through the solve.
        let obs: Vec<_> = (0..n)
            .into_par_iter()
            .map(|t| self.frame_observations(t, (t > 0).then(|| fits[t - 1].views.as_slice())))
            .collect();
        let energy = |t: usize, pose: &Pose, seen: Option<Vec<ModelView>>, jacobian: bool| {
            let targets = self.targets(t, &obs[t], None);
            fit::linearised(self.model, &rest, pose, seen, &targets, s, jacobian)
        };
        let mut poses: Vec<Pose> = fits.iter().map(|f| f.pose).collect();
        // The fits' silhouettes are taken, not copied (they are written back at the end; an
        // aborted track is dropped).
        let seen: Vec<Option<Vec<ModelView>>> = fits
            .iter_mut()
            .map(|f| rendered.then(|| std::mem::take(&mut f.views)))
            .collect();
        let mut lin: Vec<Linearised> = seen
            .into_par_iter()
            .enumerate()
            .map(|(t, seen)| energy(t, &poses[t], seen, true))
            .collect();
        // The second differences' weights, scaled against each frame's data as the
        // frame-to-frame prior is (fit::add_priors).
        let weights = |lin: &[Linearised]| -> Vec<[f64; P]> {
            let k = self.opts.settle * w_frame;
            lin.iter()
                .enumerate()
                .map(|(t, l)| {
                    let k = k * shares.map_or(1.0, |s| s[t]);
                    unit.map(|u| k * l.data * u)
                })
                .collect()
        };
        let total = |lin: &[Linearised], poses: &[Pose], w: &[[f64; P]]| {
            lin.iter().map(|l| l.cost).sum::<f64>() + smooth_cost(poses, w)
        };
        let mut w = weights(&lin);
        let mut cost = total(&lin, &poses, &w);
        let mut mu = 1e-3;
        let (mut done, mut trials) = (0, 0);
        while done < ITERATIONS && trials < TRIALS * ITERATIONS && mu <= 1e4 {
            if !progress("settling", done, ITERATIONS) {
                return Err(TrackerError::Aborted);
            }
            let Some(step) = solve_step(&lin, &poses, &w, mu) else {
                mu *= 10.0;
                continue;
            };
            let trial: Vec<Pose> = (0..n)
                .map(|t| apply_step(&poses[t], &step[t * P..(t + 1) * P]))
                .collect();
            let tried: Vec<Linearised> = (0..n)
                .into_par_iter()
                .map(|t| energy(t, &trial[t], None, false))
                .collect();
            trials += 1;
            if total(&tried, &trial, &w) < cost {
                done += 1;
                poses = trial;
                // The last step's Jacobians would not be used: its error and silhouettes are
                // the trial's.
                let last = done == ITERATIONS || trials == TRIALS * ITERATIONS;
                lin = if last {
                    tried
                } else {
                    tried
                        .into_par_iter()
                        .enumerate()
                        .map(|(t, l)| energy(t, &poses[t], Some(l.views), true))
                        .collect()
                };
                w = weights(&lin);
                cost = total(&lin, &poses, &w);
                mu = (mu * 0.3).max(1e-7);
            } else {
                mu *= 10.0;
            }
        }
        for ((f, p), l) in fits.iter_mut().zip(poses).zip(lin) {
            (f.pose, f.error, f.views) = (p, l.error, l.views);
        }
        timings.local += t0.elapsed().as_secs_f64();
        progress("settling", ITERATIONS, ITERATIONS);
        Ok(())
    }

    /// Settle `fits` (of a new shape) with the weight adapted per frame to the motion, and
    /// the shares of the weight taken (None: the full weight everywhere). The track is
    /// settled at the full weight and at [`WEAK`] of it; a frame whose XOR against its mattes
    /// the full weight raises by more than [`ROUNDING`] of their area over the weak one's
    /// (averaged over a few frames, `smooth_fit::adapted`) has its motion rounded off, and
    /// takes a lower share, down to [`WEAK`]. Where one does, the track is settled again
    /// from `fits` as given with the shares.
    pub(super) fn adapt_settling(
        &self,
        shape: &[f64],
        fits: &mut [FrameFit],
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Option<Vec<f64>>, TrackerError> {
        let n = fits.len();
        if !self.opts.adaptive_settling || !self.settles(n) {
            self.settle(shape, fits, false, progress, timings)?;
            return Ok(None);
        }
        let start = fits.to_vec();
        let mut weak = fits.to_vec();
        self.settle(shape, fits, false, progress, timings)?;
        let all_weak = vec![WEAK; n];
        self.settle_weighted(shape, &mut weak, false, Some(&all_weak), progress, timings)?;
        let rest = self.model.rest_shape(shape);
        let poses = |fits: &[FrameFit]| -> Vec<Pose> { fits.iter().map(|f| f.pose).collect() };
        let at_full = self.xor_shares(&rest, &poses(fits));
        let at_weak = self.xor_shares(&rest, &poses(&weak));
        let cost: Vec<f64> = at_full.iter().zip(&at_weak).map(|(f, w)| f - w).collect();
        let shares = super::smooth_fit::adapted(&[cost], &[1.0, WEAK], ROUNDING);
        if shares.iter().all(|&s| s >= 1.0) {
            return Ok(None);
        }
        fits.clone_from_slice(&start);
        self.settle_weighted(shape, fits, false, Some(&shares), progress, timings)?;
        Ok(Some(shares))
    }

    /// Whether [`Clip::settle`] solves a track of `n` frames: settling is on, and there is a
    /// second difference to take.
    pub(super) fn settles(&self, n: usize) -> bool {
        n >= 3 && self.opts.settle > 0.0
    }
}

/// The second difference of `poses` at interior frame t, per DOF; the root rotation's as the
/// change of its frame-to-frame rotation vector (log R_{t+1} R_tᵀ − log R_t R_{t−1}ᵀ), in
/// which a left-multiplied step δ ([`apply_step`]) enters linearly (to first order, for the
/// small rotation between frames).
fn second_difference(poses: &[Pose], t: usize) -> [f64; P] {
    let mut a: [f64; P] =
        std::array::from_fn(|d| poses[t - 1].0[d] - 2.0 * poses[t].0[d] + poses[t + 1].0[d]);
    let q = |k: usize| poses[k].root_rotation();
    let turn = |from: UnitQuaternion<f64>, to: UnitQuaternion<f64>| -> Vector3<f64> {
        (to * from.inverse()).scaled_axis()
    };
    let acc = turn(q(t), q(t + 1)) - turn(q(t - 1), q(t));
    a[3..6].copy_from_slice(acc.as_slice());
    a
}

/// Σ over interior frames and DOFs of (w a)².
fn smooth_cost(poses: &[Pose], w: &[[f64; P]]) -> f64 {
    (1..poses.len() - 1)
        .map(|t| {
            let a = second_difference(poses, t);
            (0..P).map(|d| (w[t][d] * a[d]).powi(2)).sum::<f64>()
        })
        .sum()
}

/// The Gauss-Newton step of the whole track (frame t's DOFs at t·P..) at Marquardt damping
/// `mu`: None where the system is not positive definite.
fn solve_step(lin: &[Linearised], poses: &[Pose], w: &[[f64; P]], mu: f64) -> Option<Vec<f64>> {
    let n = lin.len();
    let mut band = Band::new(n * P, 3 * P - 1);
    let mut rhs = vec![0.0; n * P];
    for (t, l) in lin.iter().enumerate() {
        for i in 0..P {
            for j in 0..=i {
                band.add(t * P + i, t * P + j, l.h[(i, j)]);
            }
            rhs[t * P + i] -= l.g[i];
        }
    }
    // Residual w a of frame t: its row is w (δ_{t−1} − 2 δ_t + δ_{t+1}) in each DOF.
    const C: [f64; 3] = [1.0, -2.0, 1.0];
    for (t, wt) in w.iter().enumerate().take(n - 1).skip(1) {
        let a = second_difference(poses, t);
        for (d, (&wd, &ad)) in wt.iter().zip(&a).enumerate() {
            let w2 = wd * wd;
            for (i, &ci) in C.iter().enumerate() {
                let r = (t + i - 1) * P + d;
                rhs[r] -= w2 * ci * ad;
                for (j, &cj) in C[..=i].iter().enumerate() {
                    band.add(r, (t + j - 1) * P + d, w2 * ci * cj);
                }
            }
        }
    }
    // Damping of the whole diagonal: the data's alone would leave the DOFs the images hardly
    // see nearly singular against the second differences.
    for i in 0..n * P {
        let d = band.at(i, i);
        band.add(i, i, mu * d + 1e-6);
    }
    band.solve(rhs)
}

/// A symmetric matrix of half-bandwidth `bw` (entries (i, j) with |i − j| ≤ bw), its lower
/// band stored row by row.
struct Band {
    bw: usize,
    a: Vec<f64>,
}

impl Band {
    fn new(n: usize, bw: usize) -> Band {
        Band {
            bw,
            a: vec![0.0; n * (bw + 1)],
        }
    }

    fn index(&self, i: usize, j: usize) -> usize {
        debug_assert!(j <= i && i - j <= self.bw);
        i * (self.bw + 1) + i - j
    }

    fn at(&self, i: usize, j: usize) -> f64 {
        self.a[self.index(i, j)]
    }

    /// Adds `v` at (i, j), j ≤ i ≤ j + bw.
    fn add(&mut self, i: usize, j: usize, v: f64) {
        let k = self.index(i, j);
        self.a[k] += v;
    }

    /// x with A x = b, by the Cholesky factorisation A = L Lᵀ in place (L has A's band): None
    /// where A is not positive definite.
    fn solve(mut self, mut b: Vec<f64>) -> Option<Vec<f64>> {
        let (n, bw) = (b.len(), self.bw);
        for i in 0..n {
            let k0 = i.saturating_sub(bw);
            for j in k0..=i {
                let dot: f64 = (k0..j).map(|k| self.at(i, k) * self.at(j, k)).sum();
                let v = self.at(i, j) - dot;
                let ij = self.index(i, j);
                if i == j {
                    if !(v > 0.0 && v.is_finite()) {
                        return None;
                    }
                    self.a[ij] = v.sqrt();
                } else {
                    self.a[ij] = v / self.at(j, j);
                }
            }
        }
        for i in 0..n {
            let dot: f64 = (i.saturating_sub(bw)..i)
                .map(|k| self.at(i, k) * b[k])
                .sum();
            b[i] = (b[i] - dot) / self.at(i, i);
        }
        for i in (0..n).rev() {
            let dot: f64 = (i + 1..(i + bw + 1).min(n))
                .map(|k| self.at(k, i) * b[k])
                .sum();
            b[i] = (b[i] - dot) / self.at(i, i);
        }
        Some(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn banded_cholesky_solves_a_banded_system() {
        let (n, bw) = (40, 5);
        let dense = nalgebra::DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => 6.0 + (i % 3) as f64,
            d if d <= bw => 1.0 / (1.0 + d as f64) + 0.05 * (i + j) as f64 / n as f64,
            _ => 0.0,
        });
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut band = Band::new(n, bw);
        for i in 0..n {
            for j in i.saturating_sub(bw)..=i {
                band.add(i, j, dense[(i, j)]);
            }
        }
        let x = band.solve(b.clone()).expect("positive definite");
        let r = &dense * nalgebra::DVector::from_vec(x) - nalgebra::DVector::from_vec(b);
        assert!(r.norm() < 1e-10, "residual {}", r.norm());
    }

    #[test]
    fn banded_cholesky_refuses_an_indefinite_matrix() {
        let mut band = Band::new(3, 1);
        for (i, v) in [1.0, -1.0, 1.0].into_iter().enumerate() {
            band.add(i, i, v);
        }
        assert!(band.solve(vec![1.0; 3]).is_none());
    }

    #[test]
    fn second_difference_of_a_steady_turn_is_none() {
        let poses: Vec<Pose> = (0..3)
            .map(|k| {
                let mut p = Pose::standing();
                p.0[0] = 0.1 * k as f64;
                let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3 * k as f64, 0.0))
                    * UnitQuaternion::from_scaled_axis(Vector3::new(0.2, 0.0, 0.0));
                p.0[3..6].copy_from_slice(r.scaled_axis().as_slice());
                p
            })
            .collect();
        let a = second_difference(&poses, 1);
        assert!(a.iter().all(|v| v.abs() < 1e-12), "{a:?}");
    }
}
