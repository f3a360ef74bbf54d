//! Turns through a side view. One scaled orthographic view sees a body and its depth mirror
//! (`init::depth_mirror`) with the same silhouette, and at a side view the two meet: the mirror
//! of a body seen from the side is the same body with its limbs swapped. So a track that comes
//! to a side view can go on into the mirror, turning back where the body turns on (a turn
//! through facing away tracked as one that turns back through facing the camera). Each stretch
//! of a monocular track from a side view to the next is tracked again from the mirrors of its
//! first two frames, and the run whose features fit clearly better is kept: only they see the
//! difference, where the body's front and back surfaces move apart in the image or a limb
//! hides another. The first stretch is tested the same way where it faces away: the facing
//! probe (`Clip::resolve_depth`) chose it on the first frames only.

use super::{clearly_lower, init, relabel, Clip, FrameFit, Progress, Timings, TrackerError};
use std::time::Instant;

/// A fit whose facing (`init::facing`) is within this of 0 sees the body from the side.
const SIDE: f64 = 0.26;
/// Stretches between side views shorter than this are left as they are.
const MIN_FRAMES: usize = 6;

impl Clip<'_> {
    /// Track `fits` with each stretch between side views tracked again from its mirror where
    /// the features prefer that.
    pub(super) fn resolve_turns(
        &self,
        shape: &[f64],
        mut fits: Vec<FrameFit>,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        if !self.mirror_ambiguous() {
            return Ok(fits);
        }
        let t0 = Instant::now();
        let n = fits.len();
        let facing: Vec<f64> = fits.iter().map(|f| init::facing(&f.pose)).collect();
        let sides = side_views(&facing);
        let rest = self.model.rest_shape(shape);
        // Each stretch runs from a side view (or the first frame) to the frame before the next
        // (or the last frame). The first is tested only where it faces away, as the first
        // frame's facing is chosen facing the camera on a tie.
        let starts: Vec<usize> = std::iter::once(0)
            .chain(sides.into_iter().filter(|&s| s > 0))
            .collect();
        let stretches: Vec<(usize, usize)> = starts
            .iter()
            .enumerate()
            .map(|(i, &s)| (s, starts.get(i + 1).map_or(n - 1, |&e| e - 1)))
            .filter(|&(a, b)| b + 1 >= a + MIN_FRAMES && (a > 0 || facing[0] < 0.0))
            .collect();
        let total: usize = stretches.iter().map(|&(a, b)| b + 1 - a).sum();
        let mut tracked = 0;
        // The runs' stages are counted as this step's.
        let mut scratch = Timings::default();
        for &(a, b) in &stretches {
            // The stretch's first two frames fitted from their mirrors, so that the pass goes
            // on with the mirror's turn.
            let mut done = fits[..a].to_vec();
            for (t, fit) in fits.iter().enumerate().skip(a).take(2) {
                let mirror = init::depth_mirror(&rest, &fit.pose);
                let prev = t.checked_sub(1).map(|k| &done[k]);
                let views = prev.map(|p| p.views.as_slice());
                let mut f = self.fit_frame(t, shape, &mirror, views, &mut scratch);
                if let Some(prev) = prev {
                    f.relabelled = relabel::nearest_labels(&prev.pose, &f.pose);
                }
                done.push(f);
            }
            let report = |_: &str, k: usize, _: usize| {
                progress("turning", tracked + k.saturating_sub(a), total)
            };
            let run = self.pass_from(
                shape,
                done,
                &fits[0].pose,
                b + 1,
                self.opts.relabel,
                &report,
                "turning",
                &mut scratch,
            )?;
            tracked += b + 1 - a;
            let (kept, other) = (
                self.depth_cost(&rest, &fits, a + 1..b + 1),
                self.depth_cost(&rest, &run, a + 1..b + 1),
            );
            // The first stretch, facing away, is kept only if it fits clearly better, as in the
            // facing probe (`Clip::resolve_depth`, which saw only its first frames); a later
            // one is mirrored only if the mirror does.
            let mirrored = match a {
                0 => !clearly_lower(kept, other),
                _ => clearly_lower(other, kept),
            };
            if mirrored {
                fits[a..=b].clone_from_slice(&run[a..=b]);
                if b + 1 < n {
                    fits[b + 1].relabelled =
                        relabel::nearest_labels(&fits[b].pose, &fits[b + 1].pose);
                }
            }
        }
        progress("turning", total, total);
        timings.turns += t0.elapsed().as_secs_f64();
        Ok(fits)
    }
}

/// The frames where a track's `facing` comes nearest a side view: each run of frames within
/// [`SIDE`] of 0 gives its frame nearest 0, and a frame whose facing has the other sign than
/// the frame before's, with neither within [`SIDE`] (the track turned through the side view
/// in one step), is one.
fn side_views(facing: &[f64]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut run: Option<usize> = None;
    for (t, f) in facing.iter().enumerate() {
        if f.abs() < SIDE {
            run = Some(match run {
                Some(r) if facing[r].abs() <= f.abs() => r,
                _ => t,
            });
            continue;
        }
        if let Some(r) = run.take() {
            out.push(r);
        } else if t > 0 && facing[t - 1] * f < 0.0 {
            out.push(t);
        }
    }
    out.extend(run);
    out
}

#[cfg(test)]
mod tests {
    use super::super::{fit, testing};
    use super::*;
    use crate::model::Pose;
    use crate::synth::{motion::Motion, Scene, SynthOptions};

    /// The frames of `scene` whose true pose is `mirrored`: their mean joint error (pixels)
    /// with every frame fitted locally from its true pose, those from its depth mirror (the
    /// same silhouette), then after [`Clip::resolve_turns`]; and whether the frames before
    /// the first of them but one were left as they were.
    fn resolved(scene: &Scene, mirrored: impl Fn(&Pose) -> bool) -> (Vec<usize>, f64, f64, bool) {
        let model = crate::model::committed();
        let inputs = testing::Inputs::new(scene);
        let (clip, cam, opts) = (inputs.clip(model), &inputs.cam, &inputs.opts);
        let n = inputs.frames.len();
        let rest = model.rest_shape(&scene.shape);
        let error =
            |t: usize, p: &Pose| testing::joint_error(model, cam, &scene.shape, p, &scene.pose(t));
        let marked: Vec<usize> = (0..n).filter(|&t| mirrored(&scene.pose(t))).collect();
        let no_features = vec![Vec::new()];
        let fits: Vec<FrameFit> = (0..n)
            .map(|t| {
                let truth = scene.pose(t);
                let start = match marked.contains(&t) {
                    true => init::depth_mirror(&rest, &truth),
                    false => truth,
                };
                let targets = clip.targets(t, &no_features, None);
                let r = fit::fit(model, &scene.shape, &start, &targets, &opts.fit, false);
                FrameFit::new(r, Vec::new())
            })
            .collect();
        let mean = |f: &[FrameFit]| {
            marked.iter().map(|&t| error(t, &f[t].pose)).sum::<f64>() / marked.len() as f64
        };
        let before = mean(&fits);
        let ahead = marked[0].saturating_sub(1);
        let kept: Vec<Pose> = fits[..ahead].iter().map(|f| f.pose).collect();
        let fits = clip
            .resolve_turns(&scene.shape, fits, &|_, _, _| true, &mut Timings::default())
            .unwrap();
        let same = fits[..ahead].iter().zip(&kept).all(|(f, p)| f.pose == *p);
        let after = mean(&fits);
        (marked, before, after, same)
    }

    /// A turn (a full turn in 24 frames, 1.5 px of matte noise) whose frames facing away were
    /// fitted from their depth mirrors, facing the camera: the same silhouettes, the track
    /// turning back at each side view. Tracked again from the mirror, those frames turn on
    /// with the truth, and the frames before them are left as they were.
    #[test]
    fn a_turn_fitted_into_its_mirror_turns_on() {
        let model = crate::model::committed();
        let synth = SynthOptions {
            motion: Motion::Turn,
            frames: 24,
            mask_noise: 1.5,
            ..Default::default()
        };
        let scene = Scene::new(model, &synth).unwrap();
        let (away, before, after, same) = resolved(&scene, |p| init::facing(p) < 0.0);
        println!("frames facing away {away:?}: {before:.2} px → {after:.2} px");
        assert!(before > 10.0, "the mirrored stretch: {before:.2} px");
        assert!(after < 4.0, "turned on: {after:.2} px");
        assert!(same, "the frames before the turn changed");
    }

    /// A walk facing the camera (54° off), tracked from the depth mirror of its first frame
    /// (facing away): the first stretch, tested over the whole clip (24 frames: over 14 the
    /// two runs' features fitted within 2 % of each other), comes out facing the true way.
    #[test]
    fn a_walk_tracked_facing_away_turns_round() {
        let model = crate::model::committed();
        let scene = testing::walk(model, 24);
        let inputs = testing::Inputs::new(&scene);
        let (clip, cam) = (inputs.clip(model), &inputs.cam);
        let n = inputs.frames.len();
        let rest = model.rest_shape(&scene.shape);
        let mirror = init::depth_mirror(&rest, &scene.pose(0));
        let go = |_: &str, _: usize, _: usize| true;
        let mut timings = Timings::default();
        let error = |f: &[FrameFit]| {
            let e = |t: usize| {
                testing::joint_error(model, cam, &scene.shape, &f[t].pose, &scene.pose(t))
            };
            (0..n).map(e).sum::<f64>() / n as f64
        };
        let fits = clip
            .pass(&scene.shape, &mirror, &go, "frames", &mut timings)
            .unwrap();
        let before = error(&fits);
        let fits = clip
            .resolve_turns(&scene.shape, fits, &go, &mut timings)
            .unwrap();
        let after = error(&fits);
        println!("walk tracked facing away: {before:.2} px → {after:.2} px");
        assert!(before > 10.0, "the mirrored walk: {before:.2} px");
        assert!(after < 4.0, "turned round: {after:.2} px");
    }
}
