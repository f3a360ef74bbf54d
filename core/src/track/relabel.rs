//! Relabelling crossed-over limb pairs in a monocular pass. One view barely tells a leg in
//! front of the other from one behind it, and where a pair crosses the local fit can carry it
//! on with its labels exchanged: the left leg then follows the right one's path until the next
//! crossing (on the synthetic clips the largest joint errors: walk seed 7, frames 10–18, both
//! ankles 50–70 px off, 5 px with the legs' labels exchanged). So each frame refits each limb
//! pair from its swap. A swap whose silhouette XOR is lower by [`MARGIN`] of the matte area is
//! confirmed by tracking [`LOOKAHEAD`] frames on from it and from the fit without it: the run
//! whose scores are lower (XOR, the features against the run's own previous frames, pins) is
//! kept. The features are left out of the first test because they are matched to the previous
//! frame's model and so follow its labels.

use super::fit::{self, FitResult, FitSettings, FrameTarget};
use super::{global, Clip, FrameFit, Timings};
use crate::model::{Pose, RestShape};
use std::time::Instant;

/// XOR gain (share of the matte area) a refitted swap needs to be tried (on the 21 synthetic
/// clips 1 %, 2 % and 3 % gave 1.91 %, 2.01 % and 2.06 % of mean joint error).
const MARGIN: f64 = 0.01;
/// A swap whose XOR before refitting exceeds the fit's by more than this share of the matte
/// area is not refitted (a pair seen side by side, which the swap moves across the body).
const SCREEN: f64 = 0.35;
/// Iterations of a first, short refit of a swap; the full refit follows only where it gains
/// half of [`MARGIN`].
const SCREEN_ITERATIONS: usize = 4;
/// Frames each run is tracked on beyond the swapped frame to confirm a swap.
const LOOKAHEAD: usize = 4;

/// Pose `p` of a frame in the labels of a later frame, given the fits in between (up to and
/// including the later frame's), whose relabelled pairs are swapped in turn.
pub(super) fn in_labels_of<'f>(p: &Pose, fits: impl IntoIterator<Item = &'f FrameFit>) -> Pose {
    let mut p = *p;
    for f in fits {
        for &c in &f.relabelled {
            p = global::swapped(&p, c).expect("a limb pair");
        }
    }
    p
}

/// The limb pairs (a chain of each) to swap in pose `p` for its labels to follow pose `prev`
/// of the frame before: those whose swap brings `p`'s angles nearer `prev`'s.
pub(super) fn nearest_labels(prev: &Pose, p: &Pose) -> Vec<usize> {
    let distance =
        |q: &Pose| -> f64 { q.0.iter().zip(&prev.0).map(|(a, b)| (a - b).powi(2)).sum() };
    let mut p = *p;
    let mut pairs = Vec::new();
    for c in global::pairs() {
        let q = global::swapped(&p, c).expect("a limb pair");
        if distance(&q) < distance(&p) {
            p = q;
            pairs.push(c);
        }
    }
    pairs
}

impl Clip<'_> {
    /// Fit `f` of frame `t` (predicted as `start`, after fit `prev`) with the limb pairs whose
    /// refitted swap has a clearly lower XOR (and pins' cost) swapped; none when no pair is.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn relabel(
        &self,
        t: usize,
        shape: &[f64],
        rest: &RestShape,
        start: &Pose,
        prev: &FrameFit,
        f: &FrameFit,
        timings: &mut Timings,
    ) -> Option<FrameFit> {
        let t0 = Instant::now();
        let obs = self.frame_observations(t, Some(&prev.views));
        let targets = self.targets(t, &obs, Some(start));
        let swapped = self.swap_pairs(t, shape, rest, &targets, &f.pose);
        timings.local += t0.elapsed().as_secs_f64();
        swapped.map(|(r, pairs)| FrameFit::new(r, pairs))
    }

    /// Local fits from the swaps of limb pairs of `pose` (frame `t`), each kept when its XOR
    /// is clearly lower: the last kept and the pairs swapped (one chain of each).
    fn swap_pairs(
        &self,
        t: usize,
        shape: &[f64],
        rest: &RestShape,
        targets: &[FrameTarget],
        pose: &Pose,
    ) -> Option<(FitResult, Vec<usize>)> {
        let area: usize = self.views.iter().map(|v| v.mattes[t].area()).sum();
        let area = area as f64;
        let xor = |p: &Pose| self.xor_score(rest, p, t);
        let screen = FitSettings {
            iterations: SCREEN_ITERATIONS,
            ..self.opts.fit.clone()
        };
        let mut best = xor(pose);
        let mut fit: Option<FitResult> = None;
        let mut pairs = Vec::new();
        for c in global::pairs() {
            let pose = fit.as_ref().map_or(pose, |r| &r.pose);
            let Some(p) = global::swapped(pose, c) else {
                continue;
            };
            if xor(&p) > best + SCREEN * area {
                continue;
            }
            let quick = fit::fit(self.model, shape, &p, targets, &screen, false);
            if xor(&quick.pose) + 0.5 * MARGIN * area >= best {
                continue;
            }
            let alt = fit::fit(
                self.model,
                shape,
                &quick.pose,
                targets,
                &self.opts.fit,
                false,
            );
            let x = xor(&alt.pose) + MARGIN * area;
            if x < best {
                (fit, best) = (Some(alt), x);
                pairs.push(c);
            }
        }
        fit.map(|r| (r, pairs))
    }

    /// Frames `t` up to `end` (exclusive, at most [`LOOKAHEAD`] beyond t) tracked on from the
    /// relabelled fit `swapped` of t and from its fit `kept` without relabelling, after the
    /// fits `done` of the frames before t: the run with the lower [`Clip::run_cost`].
    #[allow(clippy::too_many_arguments)]
    pub(super) fn confirm(
        &self,
        shape: &[f64],
        rest: &RestShape,
        first: &Pose,
        done: &[FrameFit],
        swapped: FrameFit,
        kept: FrameFit,
        end: usize,
        timings: &mut Timings,
    ) -> Vec<FrameFit> {
        let t = done.len();
        let end = end.min(t + 1 + LOOKAHEAD);
        // The two runs are independent: tracked side by side.
        let track_on = |f: FrameFit| {
            let mut times = Timings::default();
            let mut run = vec![f];
            while t + run.len() < end {
                let start = self.predicted(first, done, &run);
                let prev = run.last().map(|f| f.views.as_slice());
                let next = self.fit_frame(t + run.len(), shape, &start, prev, &mut times);
                run.push(next);
            }
            (run, times)
        };
        let t0 = Instant::now();
        let ((a, ta), (b, tb)) = rayon::join(|| track_on(swapped), || track_on(kept));
        timings.add_side_by_side([ta, tb], t0.elapsed().as_secs_f64());
        if self.run_cost(rest, t, &a) < self.run_cost(rest, t, &b) {
            a
        } else {
            b
        }
    }

    /// Sum of the global scores of a run's frames after its first (frame `t`), each with the
    /// features matched to the run's frame before it.
    fn run_cost(&self, rest: &RestShape, t: usize, run: &[FrameFit]) -> f64 {
        run.windows(2)
            .enumerate()
            .map(|(i, w)| {
                let obs = self.frame_observations(t + i + 1, Some(&w[0].views));
                self.global_score(rest, &w[1].pose, t + i + 1, &obs, None)
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing;
    use super::*;
    use crate::model::skeleton::joint::{L_ANKLE, R_ANKLE};

    /// A walk frame (1.5 px matte noise) fitted locally from its true pose with the legs'
    /// labels exchanged stays crossed over; relabelling swaps the legs back, near the truth:
    /// the ankles each within 6 px of it (measured 0.5 and 4.8 px, from 82 and 86 px crossed
    /// over) and the mean joint error cut fivefold (18.7 → 3.4 px). The swap's one local fit
    /// is not converged (a second takes it to 1.2 px; taken in the tracker, 42 synthetic
    /// clips came out worse: 1.08 → 1.18 % of the height of joint error).
    #[test]
    fn relabelling_undoes_a_leg_pair_crossed_over() {
        let model = crate::model::committed();
        let scene = testing::walk(model, 16);
        let inputs = testing::Inputs::new(&scene);
        let (clip, cam, opts) = (inputs.clip(model), &inputs.cam, &inputs.opts);
        let n = inputs.frames.len();
        // The frame with the legs furthest apart.
        let [l, r] = ["l_hip.x", "r_hip.x"].map(|d| Pose::dof(d).unwrap());
        let apart = |t: usize| (scene.pose(t).0[l] - scene.pose(t).0[r]).abs();
        let t = (0..n)
            .max_by(|&a, &b| apart(a).total_cmp(&apart(b)))
            .unwrap();
        let truth = scene.pose(t);
        let error = |p: &Pose| testing::joint_error(model, cam, &scene.shape, p, &truth);
        let legs = 2;
        let crossed = global::swapped(&truth, legs).unwrap();
        let no_features = vec![Vec::new()];
        let targets = clip.targets(t, &no_features, None);
        let fitted = fit::fit(model, &scene.shape, &crossed, &targets, &opts.fit, false);
        let before = error(&fitted.pose);
        let rest = model.rest_shape(&scene.shape);
        let (relabelled, pairs) = clip
            .swap_pairs(t, &scene.shape, &rest, &targets, &fitted.pose)
            .expect("a pair relabelled");
        let after = error(&relabelled.pose);
        println!(
            "frame {t}: crossed over {before:.2} px, relabelled {after:.2} px, pairs {pairs:?}"
        );
        assert_eq!(pairs, vec![legs]);
        assert!(
            before > 8.0,
            "the local fit undid the crossing itself: {before:.2} px"
        );
        assert!(
            after < 0.2 * before,
            "relabelled: {after:.2} px of mean joint error"
        );
        let e = testing::joint_errors(model, cam, &scene.shape, &relabelled.pose, &truth);
        for j in [L_ANKLE, R_ANKLE] {
            assert!(e[j] < 6.0, "relabelled: joint {j} {:.2} px off", e[j]);
        }
    }
}
