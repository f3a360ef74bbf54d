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
//! [`TrackOptions::smoothing`]: super::TrackOptions::smoothing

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
        let anchors = filtered(fits, sigma, &kept, &held);
        let s = FitSettings {
            w_smooth: self.opts.fit.w_smooth * PULL,
            w_smooth_views: self.opts.fit.w_smooth_views * PULL,
            iterations: REFIT_ITERATIONS,
            ..self.opts.fit.clone()
        };
        let t0 = Instant::now();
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
        let poses = filtered(fits, AFTER * sigma, &kept, &held);
        for (f, p) in fits.iter_mut().zip(poses) {
            f.pose = p;
        }
        timings.smoothing += t0.elapsed().as_secs_f64();
        progress("smoothing", n, n);
        Ok(())
    }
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

/// The poses of `fits` filtered at `sigma`, the DOFs `kept` (indices) kept and the frames
/// `held` held ([`smooth::smooth_run`]). In each frame's own
/// limb labels: where a monocular pass relabelled a limb pair (`relabel`) the two labellings'
/// poses blend over a few frames. Filtered in the first frame's labels instead (the
/// relabelled pairs swapped back), the 42 clips' error jitter rose to 2.029 px: a relabel
/// there mostly exchanged a pair seen side by side (hip abduction on a turn) while the knees
/// kept their labels.
fn filtered(fits: &[FrameFit], sigma: f64, kept: &[usize], held: &[bool]) -> Vec<Pose> {
    let poses: Vec<Pose> = fits.iter().map(|f| f.pose).collect();
    let mut out = smooth::smooth_run(&poses, sigma, held);
    for (o, p) in out.iter_mut().zip(&poses) {
        for &d in kept {
            o.0[d] = p.0[d];
        }
    }
    out
}
