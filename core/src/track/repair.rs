//! Repairing the bad stretches of a monocular track from their far side. A pass tracks each
//! frame from the one before, so a frame fitted wrong (a first frame fitted facing 90° off, a
//! limb left behind) leads the frames after it astray until the fit finds its way back. Those
//! stretches show as frames whose silhouette XOR is well above the clip's usual: each is
//! tracked again backward, from the good frame after it, and the frames from where the
//! backward run is better to the stretch's end take its fits, if that lowers their XOR (and
//! pins' cost) clearly. The backward run is a pass over the reversed clip (the feature
//! trajectories run backward), with relabelling. A pass that jumps between two frames (a limb
//! pair relabelled, a limb angle changed by more than [`LIMB_JUMP`]) was wrong on one side of
//! the jump, often the side before it, where the fit had not yet found its way back, and its
//! XOR there need not stand out: the [`BEFORE_JUMP`] frames before a jump are a stretch too.
//! The repair runs on the pass, again where the turns test took a stretch from its mirror,
//! and once more on the refined, settled track, at its final shape ([`Stretches::Settled`]:
//! its bad frames with the frames around them still above the usual; settled again where it
//! changes).

use super::{median, relabel, silhouette, Clip, FrameFit, Progress, Timings, TrackerError};
use crate::model::{Pose, POSE_DOFS};
use crate::track::mask::Mask;
use std::time::Instant;

/// A frame is bad when its XOR exceeds the clip's median by this share of its matte area.
const BAD: f64 = 0.04;
/// Bad frames at most this many frames apart are one stretch.
const GAP: usize = 2;
/// Frames a backward run goes on past its stretch's first frame (the bad frames' XOR can
/// undercount the stretch where the fit strays slowly).
const BEYOND: usize = 4;
/// XOR gain (share of the matte area, per frame replaced) the backward run needs.
const GAIN: f64 = 0.01;
/// A root turn between neighbouring frames that no motion makes (radians): a jump.
const JUMP: f64 = std::f64::consts::FRAC_PI_4;
/// A limb angle's change between neighbouring frames (radians) that marks the pass's jump.
const LIMB_JUMP: f64 = 0.8;
/// Frames before a jump tracked again backward from it. On 42 synthetic clips (walk / jog /
/// turn, seeds 1–14, 1.5 px matte noise) mean joint error 1.014 → 0.978 % of the height, IoU
/// against the true silhouette 0.930 → 0.932, error jitter 1.089 → 1.032 px, frames with IoU
/// below 0.85 19 → 8 (jog 2 1.311 → 0.732 %: its knees were on the wrong legs up to the
/// frame a relabelling put them right); on 21 others (seeds 15–21) 1.171 → 1.140 %, 0.936 →
/// 0.937, 1.159 → 1.086 px, 7 → 4 frames. The tennis clip fell, 0.727 → 0.697 (the mean of 5
/// orderings of it 0.729 → 0.725, within what small changes move it by).
const BEFORE_JUMP: usize = 6;

/// The frames a repair tracks again.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Stretches {
    /// A pass's: its bad frames, and the [`BEFORE_JUMP`] frames before each of its jumps.
    Pass,
    /// A settled track's: its bad frames, each stretch widened over the frames on either side
    /// whose XOR still exceeds the clip's median by [`GAIN`]. Settling's smoothness spreads a
    /// wrong stretch into the frames around it, so the frame after the bad ones need not be
    /// good, and a backward run from it stays wrong; nor need the run reach back far enough
    /// (synthetic walk seed 24: the bent knee on the wrong leg over frames 36–44, a joint up
    /// to 51 px off, and frame 44, after the bad ones, still 21 px off but under the bad
    /// threshold; walk seed 9: frames 20–25, before the bad ones, 14–46 px off and under
    /// it).
    Settled,
}

impl Clip<'_> {
    /// Track `fits` (a pass over this one-view clip, or its settled track) with its bad
    /// stretches, chosen as `which` says, repaired by backward runs.
    pub(super) fn repair(
        &self,
        shape: &[f64],
        mut fits: Vec<FrameFit>,
        which: Stretches,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        let t0 = Instant::now();
        let n = fits.len();
        let rest = self.model.rest_shape(shape);
        let mut xor: Vec<f64> = (0..n)
            .map(|t| self.xor_score(&rest, &fits[t].pose, t))
            .collect();
        let areas: Vec<f64> = (0..n)
            .map(|t| self.views[0].mattes[t].area().max(1) as f64)
            .collect();
        let mut stretches = bad_stretches(&xor, &areas, which == Stretches::Settled);
        if which == Stretches::Pass {
            stretches.extend(before_jumps(&fits));
        }
        let stretches = joined(stretches);
        if stretches.is_empty() {
            timings.repair += t0.elapsed().as_secs_f64();
            return Ok(fits);
        }
        let view = &self.views[0];
        // The frames each backward run tracks (for the progress bar).
        let span = |(a, b): (usize, usize)| (b + 1).min(n - 1) - a.saturating_sub(BEYOND);
        let total: usize = stretches.iter().copied().map(span).sum();
        let mut tracked = 0;
        for &(a, b) in stretches.iter().rev() {
            // The run starts at the frame after the stretch (the last frame at the clip's end),
            // predicted from the frame after that, and goes down to frame `low`.
            let start = (b + 1).min(n - 1);
            let top = (start + 1).min(n - 1);
            let low = a.saturating_sub(BEYOND);
            // Frames low..=top reversed: index k is clip frame top − k.
            let mattes: Vec<Mask> = view.mattes[low..=top].iter().rev().cloned().collect();
            let back = Clip {
                model: self.model,
                views: vec![view.reversed(low..=top, &mattes)],
                splits: silhouette::splits(self.model),
                opts: self.opts,
                anchor_first: true,
            };
            let r = |t: usize| top - t;
            // The run's first frames, each relabelling recorded against the frame after it.
            let done: Vec<FrameFit> = (start..=top)
                .rev()
                .map(|t| FrameFit {
                    relabelled: if t < top {
                        fits[t + 1].relabelled.clone()
                    } else {
                        Vec::new()
                    },
                    ..fits[t].clone()
                })
                .collect();
            let skip = done.len();
            let report = |_: &str, k: usize, _: usize| {
                progress("repairing", tracked + k.saturating_sub(skip), total)
            };
            let run = back.pass_from(
                shape,
                done,
                &fits[top].pose,
                r(low) + 1,
                self.opts.relabel,
                &report,
                "repairing",
                &mut Timings::default(),
            )?;
            tracked += start - low;
            // The backward run's XOR at frames low..start, and the first frame j of the
            // replaced frames j..start: the largest gain over the need.
            let run_xor: Vec<f64> = (low..start)
                .map(|t| back.xor_score(&rest, &run[r(t)].pose, r(t)))
                .collect();
            let (mut best, mut j, mut sum) = (0.0, start, 0.0);
            for t in (low..start).rev() {
                sum += xor[t] - run_xor[t - low] - GAIN * areas[t];
                if sum > best {
                    (best, j) = (sum, t);
                }
            }
            if j == start {
                continue;
            }
            // Continuity: a kept frame whose root is turned far from the first replaced
            // frame's is replaced too where the backward run fits it no worse than by the gain
            // (a walk's first frame fitted facing 90° off, its XOR a little below the
            // backward run's).
            while j > low
                && fits[j - 1]
                    .pose
                    .root_rotation()
                    .angle_to(&run[r(j)].pose.root_rotation())
                    > JUMP
                && run_xor[j - 1 - low] <= xor[j - 1] + GAIN * areas[j - 1]
            {
                j -= 1;
            }
            for t in j..start {
                fits[t] = run[r(t)].clone();
                xor[t] = run_xor[t - low];
            }
            // Relabelling in clip order: frame t against frame t − 1.
            for t in j + 1..=start {
                fits[t].relabelled = run[r(t - 1)].relabelled.clone();
            }
            fits[j].relabelled = match j {
                0 => Vec::new(),
                _ => relabel::nearest_labels(&fits[j - 1].pose, &fits[j].pose),
            };
        }
        progress("repairing", total, total);
        timings.repair += t0.elapsed().as_secs_f64();
        Ok(fits)
    }
}

/// The stretches (first and last frame) of frames whose score `xor` exceeds the median share
/// of the matte `area` by [`BAD`], joined across gaps of up to [`GAP`] frames; `widened`:
/// each takes in the frames on either side that exceed the median by [`GAIN`].
fn bad_stretches(xor: &[f64], area: &[f64], widened: bool) -> Vec<(usize, usize)> {
    let shares: Vec<f64> = xor.iter().zip(area).map(|(x, a)| x / a).collect();
    let usual = median(shares.clone());
    let mut stretches = joined(
        (0..shares.len())
            .filter(|&t| shares[t] > usual + BAD)
            .map(|t| (t, t))
            .collect(),
    );
    if widened {
        for s in &mut stretches {
            while s.0 > 0 && shares[s.0 - 1] > usual + GAIN {
                s.0 -= 1;
            }
            while shares.get(s.1 + 1).is_some_and(|&x| x > usual + GAIN) {
                s.1 += 1;
            }
        }
    }
    joined(stretches)
}

/// The stretches of [`BEFORE_JUMP`] frames before each frame where the pass `fits` jumps: a
/// limb pair relabelled there, or a limb angle (shoulders to knees) changed by more than
/// [`LIMB_JUMP`].
fn before_jumps(fits: &[FrameFit]) -> Vec<(usize, usize)> {
    let limbs = Pose::dof("l_shoulder.x").expect("known DOF")..POSE_DOFS;
    (1..fits.len())
        .filter(|&t| {
            let (a, b) = (&fits[t - 1].pose, &fits[t].pose);
            !fits[t].relabelled.is_empty()
                || limbs.clone().any(|d| (b.0[d] - a.0[d]).abs() > LIMB_JUMP)
        })
        .map(|t| (t.saturating_sub(BEFORE_JUMP), t - 1))
        .collect()
}

/// `stretches` as one ascending list, those at most [`GAP`] frames apart (or overlapping)
/// joined.
fn joined(mut stretches: Vec<(usize, usize)>) -> Vec<(usize, usize)> {
    stretches.sort_unstable();
    let mut out: Vec<(usize, usize)> = Vec::new();
    for (a, b) in stretches {
        match out.last_mut() {
            Some(s) if a <= s.1 + GAP + 1 => s.1 = s.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::{fit, testing};
    use super::*;

    /// The frames before a jump (a limb angle past the limit, or a relabelled pair) become
    /// stretches, merged with the XOR's where they are at most GAP frames apart; a steady
    /// swing of just under the limit per frame is none.
    #[test]
    fn the_frames_before_a_jump_are_a_stretch() {
        let fit = |elbow: f64, relabelled: Vec<usize>| {
            let mut pose = Pose::standing();
            pose.0[Pose::dof("r_elbow").unwrap()] = elbow;
            FrameFit {
                pose,
                error: 0.0,
                views: Vec::new(),
                relabelled,
            }
        };
        let mut fits: Vec<FrameFit> = (0..30)
            .map(|t| fit(0.2 + 0.79 * (t % 2) as f64, vec![]))
            .collect();
        assert!(before_jumps(&fits).is_empty());
        fits[10] = fit(1.99, vec![]);
        fits[25].relabelled = vec![2];
        let jumps = before_jumps(&fits);
        assert_eq!(jumps, vec![(4, 9), (5, 10), (19, 24)]);
        assert_eq!(
            joined([vec![(12, 13), (28, 29)], jumps].concat()),
            vec![(4, 13), (19, 24), (28, 29)]
        );
    }

    /// A walk (1.5 px matte noise) whose first frames were fitted from a start turned 90° away
    /// (as a first fit can be): the repair tracks them again backward from the good frame
    /// after them, near the truth, and leaves the good frames as they were.
    #[test]
    fn repair_refits_a_bad_start_from_the_frames_after_it() {
        let model = crate::model::committed();
        let scene = testing::walk(model, 14);
        let inputs = testing::Inputs::new(&scene);
        let (clip, cam, opts) = (inputs.clip(model), &inputs.cam, &inputs.opts);
        let n = inputs.frames.len();
        let error =
            |t: usize, p: &Pose| testing::joint_error(model, cam, &scene.shape, p, &scene.pose(t));
        let bad = 5;
        let no_features = vec![Vec::new()];
        let fits: Vec<FrameFit> = (0..n)
            .map(|t| {
                let mut start = scene.pose(t);
                if t < bad {
                    start.0[4] += std::f64::consts::FRAC_PI_2;
                }
                let targets = clip.targets(t, &no_features, None);
                let r = fit::fit(model, &scene.shape, &start, &targets, &opts.fit, false);
                FrameFit::new(r, Vec::new())
            })
            .collect();
        let before: Vec<f64> = (0..n).map(|t| error(t, &fits[t].pose)).collect();
        let kept: Vec<Pose> = fits[bad + 1..].iter().map(|f| f.pose).collect();
        let mut timings = Timings::default();
        let fits = clip
            .repair(
                &scene.shape,
                fits,
                Stretches::Pass,
                &|_, _, _| true,
                &mut timings,
            )
            .unwrap();
        let after: Vec<f64> = (0..n).map(|t| error(t, &fits[t].pose)).collect();
        println!("before {before:.1?}\nafter {after:.1?}");
        let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
        assert!(mean(&before[..bad]) > 10.0, "the bad start: {before:.1?}");
        assert!(mean(&after[..bad]) < 3.0, "repaired: {after:.1?}");
        let same = fits[bad + 1..].iter().zip(&kept).all(|(f, p)| f.pose == *p);
        assert!(same, "the good frames after the stretch changed");
    }

    #[test]
    fn bad_frames_form_stretches_across_short_gaps() {
        let area = vec![100.0; 20];
        let mut xor = vec![10.0; 20];
        for t in [0, 1, 5, 8, 9] {
            xor[t] = 20.0;
        }
        // Frames 5 and 8 are 2 good frames apart: one stretch; 1 and 5 are 3 apart: two.
        assert_eq!(bad_stretches(&xor, &area, false), vec![(0, 1), (5, 9)]);
        xor[5] = 13.0;
        assert_eq!(bad_stretches(&xor, &area, false), vec![(0, 1), (8, 9)]);
        // Widened over the frames over 1 % above the median: frames 6 and 7 before the
        // second stretch and 10 after it; frames 2 and 11 (0.5 % above) stay out.
        xor[5] = 10.0;
        for (t, x) in [(2, 10.5), (6, 11.5), (7, 11.5), (10, 11.5), (11, 10.5)] {
            xor[t] = x;
        }
        assert_eq!(bad_stretches(&xor, &area, false), vec![(0, 1), (8, 9)]);
        assert_eq!(bad_stretches(&xor, &area, true), vec![(0, 1), (6, 10)]);
    }
}
