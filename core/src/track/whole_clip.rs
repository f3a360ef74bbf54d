//! A candidate judged on the whole clip: some DOFs set to values in every frame of a copy of
//! the track, the copy settled with the track, and kept where the clip's silhouette XOR
//! (summed over its frames) is clearly lower. A single frame cannot judge what these
//! candidates change (a jog's bent forearm is seen in some frames, a walk's straight one in
//! others; a head's turn shows only in its profile); the whole clip can. Used by
//! [`WholeClip::unfold_elbows`] and [`WholeClip::face_forward`].

use super::{median, Clip, FrameFit, Progress, Timings, TrackerError};
use crate::model::RestShape;

/// A candidate is kept where the clip's summed XOR is lower by this share. On the 42
/// synthetic clips of seeds 1–14 a straightened walk elbow's fell by 3–9 %, a jog's rose by
/// 6–57 %.
const MARGIN: f64 = 0.01;

/// The candidates tried on one track, and its clip XOR as it stands (shared by the stages
/// that try them).
pub(super) struct WholeClip<'c, 'm> {
    pub(super) clip: &'c Clip<'m>,
    shape: &'c [f64],
    rest: RestShape,
    /// The clip's XOR, summed only once a candidate is tried.
    best: Option<f64>,
}

impl<'c, 'm> WholeClip<'c, 'm> {
    pub(super) fn new(clip: &'c Clip<'m>, shape: &'c [f64]) -> Self {
        let rest = clip.model.rest_shape(shape);
        WholeClip {
            clip,
            shape,
            rest,
            best: None,
        }
    }

    fn xor(&self, fits: &[FrameFit]) -> f64 {
        fits.iter()
            .enumerate()
            .map(|(t, f)| self.clip.xor_score(&self.rest, &f.pose, t))
            .sum()
    }

    /// The median over the clip of DOF `d`.
    pub(super) fn median(fits: &[FrameFit], d: usize) -> f64 {
        median(fits.iter().map(|f| f.pose.0[d]).collect())
    }

    /// `fits` with each DOF of `set` at its value in every frame, settled, where the clip's
    /// XOR is clearly lower so.
    pub(super) fn attempt(
        &mut self,
        fits: &mut Vec<FrameFit>,
        set: &[(usize, f64)],
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<(), TrackerError> {
        let before = match self.best {
            Some(x) => x,
            None => *self.best.insert(self.xor(fits)),
        };
        // The features are matched to the track's silhouettes as they were (the copy's,
        // until it is settled).
        let mut tried = fits.clone();
        for f in &mut tried {
            for &(d, at) in set {
                f.pose.0[d] = at;
            }
        }
        self.clip
            .settle(self.shape, &mut tried, false, progress, timings)?;
        let x = self.xor(&tried);
        if x < (1.0 - MARGIN) * before {
            (*fits, self.best) = (tried, Some(x));
        }
        Ok(())
    }
}
