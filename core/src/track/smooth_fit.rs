//! The tracker's temporal smoothing (issue 6): the filter of [`smooth`], with the frames
//! refitted against their images in between. The settled track is filtered at σ
//! ([`TrackOptions::smoothing`]); each frame is refitted from its filtered pose, with the
//! smoothness prior anchored there at [`PULL`] times the frame-to-frame weight, so the fit
//! takes back what the filter got wrong and the images support (a limb's swing the filter
//! rounded off) but not the frame-to-frame noise the filter removed; the refitted track is
//! filtered again, at [`AFTER`] σ. Both filters leave a settled track's knees as they are
//! ([`UNFILTERED`]). Filtering alone rounds off a gait's fast turns, which the refit restores:
//! on 42 synthetic clips (walk / jog / turn, seeds 1–14, 1.5 px matte noise) against the
//! filter alone at σ = 1.75, mean joint error 1.106 → 1.091 % of the height, IoU
//! against the true silhouette 0.918 → 0.925, error jitter 1.466 → 1.336 px, frames with
//! IoU below 0.85: 111 → 40 (joint error lower on 41 clips, IoU higher on all 42); on 21
//! others (seeds 15–21) 1.234 → 1.224 %, 0.928 → 0.933, 1.418 → 1.333 px, 23 → 8 frames.
//!
//! The refit cannot restore all of a fast motion (a jog's strides, a quick turn), so σ is
//! lowered frame by frame where the filter alone fits the mattes clearly worse than removing
//! fitting noise does ([`adapted`]; [`TrackOptions::adaptive_smoothing`]).
//!
//! [`TrackOptions::smoothing`]: super::TrackOptions::smoothing
//! [`TrackOptions::adaptive_smoothing`]: super::TrackOptions::adaptive_smoothing

use super::fit::{self, FitSettings};
use super::{smooth, Clip, FrameFit, Progress, Timings, TrackerError, REFIT_ITERATIONS};
use crate::model::Pose;
use rayon::prelude::*;
use std::time::Instant;

/// Weight of a refit's pull to its filtered pose, in units of the frame-to-frame smoothness
/// prior. On 4 walks and 4 jogs, refitted at 10 / 20 / 50 (unfiltered after): error jitter
/// 1.622 / 1.431 / 1.441 px, joint error 0.954 / 0.960 / 0.972 %.
const PULL: f64 = 20.0;

/// σ of the filter after the refit, as a share of the first. On the 42 clips after the refit
/// (from σ = 1.75) at 1 / 1.25 / 1.5 / 1.75 frames: joint error 1.091 / 1.099 / 1.111 /
/// 1.128 %, error jitter 1.336 / 1.359 / 1.387 / 1.419 px (a wider filter rounds off the
/// true motion's kinks, which the error jitter counts).
const AFTER: f64 = 4.0 / 7.0;

impl Clip<'_> {
    /// Smooth the track `fits` of shape `shape` in place (nothing at σ = 0); `settled`:
    /// whether [`Clip::settle`] solved it (a re-track's frames are not settled, and the
    /// filters smooth their knees too).
    pub(super) fn smooth(
        &self,
        shape: &[f64],
        fits: &mut [FrameFit],
        settled: bool,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<(), TrackerError> {
        let sigma = self.opts.smoothing;
        if !smooth::smooths(sigma) {
            return Ok(());
        }
        let n = fits.len();
        let kept: Vec<usize> = if settled {
            UNFILTERED
                .map(|name| Pose::dof(name).expect("known DOF"))
                .to_vec()
        } else {
            Vec::new()
        };
        // Pinned frames are held by both filters (the refit fits their pins).
        let held: Vec<bool> = (0..n)
            .map(|t| self.views.iter().any(|v| !v.pins[t].is_empty()))
            .collect();
        let t0 = Instant::now();
        let sig = self.sigmas(shape, fits, sigma, &kept, &held);
        let anchors = filtered(fits, |t| sig[t], &kept, &held);
        let s = FitSettings {
            w_smooth: self.opts.fit.w_smooth * PULL,
            w_smooth_views: self.opts.fit.w_smooth_views * PULL,
            iterations: REFIT_ITERATIONS,
            ..self.opts.fit.clone()
        };
        // Each refit reads the previous frame's fit (its features' surface points), not the
        // previous refit, so every frame is refitted side by side, in batches between
        // progress reports (and abort checks).
        let before: &[FrameFit] = fits;
        let refit = |t: usize| {
            let prev = (t > 0).then(|| before[t - 1].views.as_slice());
            let obs = self.frame_observations(t, prev);
            let targets = self.targets(t, &obs, Some(&anchors[t]));
            fit::fit_seen(self.model, shape, &anchors[t], None, &targets, &s, false)
        };
        let batch = 8 * rayon::current_num_threads();
        let mut refitted = Vec::with_capacity(n);
        while refitted.len() < n {
            if !progress("smoothing", refitted.len(), n) {
                return Err(TrackerError::Aborted);
            }
            let run = refitted.len()..(refitted.len() + batch).min(n);
            refitted.par_extend(run.into_par_iter().map(refit));
        }
        for (f, r) in fits.iter_mut().zip(refitted) {
            *f = FrameFit::new(r, std::mem::take(&mut f.relabelled));
        }
        // The fit error and silhouettes stay the refit's (the track file's fit error and
        // confidence): the last filter moves the joints by 0.05–0.22 px on average (walk 1,
        // jogs 1 and 2, turn 1; at most 0.75–5.8 px, one joint of one frame).
        let poses = filtered(fits, |t| AFTER * sig[t], &kept, &held);
        for (f, p) in fits.iter_mut().zip(poses) {
            f.pose = p;
        }
        timings.smoothing += t0.elapsed().as_secs_f64();
        progress("smoothing", n, n);
        Ok(())
    }

    /// σ per frame: `sigma` where [`TrackOptions::adaptive_smoothing`] is off, else as
    /// [`adapted`] chooses it from what the filter alone at the steps of [`LADDER`] costs
    /// the silhouette fit: each frame's XOR against its mattes (all views), as a share of
    /// their area, over the settled poses' own.
    fn sigmas(
        &self,
        shape: &[f64],
        fits: &[FrameFit],
        sigma: f64,
        kept: &[usize],
        held: &[bool],
    ) -> Vec<f64> {
        let n = fits.len();
        if !self.opts.adaptive_smoothing {
            return vec![sigma; n];
        }
        let rest = self.model.rest_shape(shape);
        let settled: Vec<Pose> = fits.iter().map(|f| f.pose).collect();
        let own = self.xor_shares(&rest, &settled);
        let costs: Vec<Vec<f64>> = LADDER[..LADDER.len() - 1]
            .iter()
            .map(|&k| {
                let x = self.xor_shares(&rest, &filtered(fits, |_| k * sigma, kept, held));
                x.iter().zip(&own).map(|(a, b)| a - b).collect()
            })
            .collect();
        adapted(&costs, &LADDER, TOLERANCE)
            .iter()
            .map(|k| k * sigma)
            .collect()
    }
}

/// Steps of σ (shares of the user's) at which [`adapted`] weighs the filter's cost, down to
/// none.
const LADDER: [f64; 5] = [1.0, 0.75, 0.5, 0.25, 0.0];

/// The share of the mattes' area by which the filter alone may raise a frame's XOR
/// (averaged over [`WINDOW`]) before [`adapted`] lowers its σ. A filter that removes only
/// fitting noise costs a little (walks at the default σ: 0.2–0.4 % of the matte), one that
/// rounds off fast motion much more (jogs 1.5–2 %, a turn's fast part 2–5 %). On 42
/// synthetic clips (walk / jog / turn, seeds 1–14, 1.5 px matte noise), against σ everywhere:
/// at 0.4 % / 0.8 %, mean joint error 0.874 → 0.859 / 0.863 %, IoU against the true
/// silhouette 0.9372 → 0.9405 / 0.9395, error jitter 0.993 → 0.997 / 0.970 px, frames below
/// 0.85 9 → 9 / 6. At 0.8 % on all 84 (seeds 1–28): 0.978 → 0.968 %, 0.9374 → 0.9399,
/// 1.091 → 1.139 px (clips that jump between wrong and right poses, where the filter had
/// blended the jump), 48 → 29 frames; the walks are unchanged.
const TOLERANCE: f64 = 0.008;

/// σ (frames) of the Gaussian over which [`adapted`] averages the filter's cost.
const WINDOW: f64 = 2.0;

/// A weight per frame, as a share of the full one, from what the steps of `ladder` cost:
/// `costs[k][t]` is what `ladder[k]` (decreasing from 1) raises frame t's XOR by over the
/// last step, as a share of its mattes' area (the last step costs nothing). Each frame takes
/// the largest step whose cost, averaged over [`WINDOW`], is within `tolerance`,
/// interpolated linearly between the steps. Here the steps are the filter's σ
/// ([`LADDER`] within [`TOLERANCE`]); settling's weight is adapted so too (`settle`).
pub(super) fn adapted(costs: &[Vec<f64>], ladder: &[f64], tolerance: f64) -> Vec<f64> {
    let n = costs.first().map_or(0, Vec::len);
    let r = (3.0 * WINDOW).ceil() as usize;
    let average = |cost: &[f64]| -> Vec<f64> {
        (0..n)
            .map(|t| {
                let (mut sum, mut weights) = (0.0, 0.0);
                let (lo, hi) = (t.saturating_sub(r), (t + r).min(n - 1));
                for (s, c) in cost.iter().enumerate().take(hi + 1).skip(lo) {
                    let w = (-0.5 * ((s as f64 - t as f64) / WINDOW).powi(2)).exp();
                    sum += w * c;
                    weights += w;
                }
                sum / weights
            })
            .collect()
    };
    // One row per step of the ladder; the last costs nothing.
    let mut averaged: Vec<Vec<f64>> = costs.iter().map(|c| average(c)).collect();
    averaged.push(vec![0.0; n]);
    let last = ladder.len() - 1;
    (0..n)
        .map(|t| {
            let k = (0..last)
                .find(|&k| averaged[k][t] <= tolerance)
                .unwrap_or(last);
            if k == 0 {
                return ladder[0];
            }
            // Between ladder[k] (within the tolerance) and ladder[k − 1] (beyond it).
            let (within, beyond) = (averaged[k][t], averaged[k - 1][t]);
            let f = ((tolerance - within) / (beyond - within)).clamp(0.0, 1.0);
            ladder[k] + f * (ladder[k - 1] - ladder[k])
        })
        .collect()
}

/// The DOFs the filters leave as settled: the knees. A knee's flexion turns sharply where the
/// leg leaves and meets the ground, which a filter rounds off, and the silhouette sees a bent
/// knee well, so the settling solve's image-weighted smoothness is enough for it. On 42
/// synthetic clips (walk / jog / turn, seeds 1–14, 1.5 px matte noise), against filtering them
/// too: mean joint error 1.027 → 1.014 % of the height, IoU against the true silhouette
/// 0.928 → 0.930, error jitter 1.167 → 1.089 px, frames with IoU below 0.85 33 → 19 (joint
/// error lower on 38 clips, IoU higher on 39, jitter lower on 29; the jogs gain most, 1.875 →
/// 1.664 px); on 21 others (seeds 15–21) 1.181 → 1.171 %, 0.934 → 0.936, 1.191 → 1.159 px.
/// Leaving the hips or the elbows unfiltered too was worse on walks (4 walks and 4 jogs).
const UNFILTERED: [&str; 2] = ["l_knee", "r_knee"];

/// The poses of `fits` filtered at σ `sigma(t)` in frame t, the DOFs `kept` (indices) kept
/// and the frames `held` held ([`smooth::smooth_run_at`]). In each frame's own
/// limb labels: where a monocular pass relabelled a limb pair (`relabel`) the two labellings'
/// poses blend over a few frames. Filtered in the first frame's labels instead (the
/// relabelled pairs swapped back), the 42 clips' error jitter rose to 2.029 px: a relabel
/// there mostly exchanged a pair seen side by side (hip abduction on a turn) while the knees
/// kept their labels.
fn filtered(
    fits: &[FrameFit],
    sigma: impl Fn(usize) -> f64,
    kept: &[usize],
    held: &[bool],
) -> Vec<Pose> {
    let poses: Vec<Pose> = fits.iter().map(|f| f.pose).collect();
    let mut out = smooth::smooth_run_at(&poses, sigma, held);
    for (o, p) in out.iter_mut().zip(&poses) {
        for &d in kept {
            o.0[d] = p.0[d];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_is_lowered_where_the_filter_costs_more_than_the_tolerance() {
        let n = 40;
        // Frames 20.. cost 4 × the tolerance at σ, 2 × at 0.75 σ, half of it at 0.5 σ.
        let cost = |level: f64| -> Vec<f64> {
            (0..n)
                .map(|t| {
                    if t < 20 {
                        0.1 * TOLERANCE
                    } else {
                        level * TOLERANCE
                    }
                })
                .collect()
        };
        let costs = vec![cost(4.0), cost(2.0), cost(0.5), cost(0.1)];
        let s: Vec<f64> = adapted(&costs, &LADDER, TOLERANCE)
            .iter()
            .map(|k| k * 2.0)
            .collect();
        assert_eq!(s.len(), n);
        // Far from the change, σ everywhere; where the cost is high, between 0.5 σ and
        // 0.75 σ, a third of the way (0.5 + (1 − 0.5) / (2 − 0.5) × 0.25).
        assert_eq!(s[0], 2.0);
        assert!(
            (s[n - 1] - 2.0 * (0.5 + 0.25 / 3.0)).abs() < 1e-9,
            "{}",
            s[n - 1]
        );
        // The window spreads the change over a few frames, monotonically.
        assert!(s.windows(2).all(|w| w[1] <= w[0] + 1e-12));
        assert!(s[19] < 2.0 && s[19] > s[n - 1]);
        // Costs far beyond the tolerance at every step: next to no smoothing.
        let all = vec![vec![1.0; 5]; 4];
        assert!(adapted(&all, &LADDER, TOLERANCE).iter().all(|&s| s < 0.005));
    }
}
