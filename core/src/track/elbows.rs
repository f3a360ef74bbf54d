//! Folded elbows. A forearm hidden behind the body when the track starts keeps whatever angle
//! the first fit gave it, often folded, and when it swings out of the body's silhouette later
//! the fit only pulls it to the nearest minimum, still folded. So an elbow folded through most
//! of a monocular track is tried straightened in every frame and settled with the track; the
//! clip's silhouette XOR (summed over its frames, which a single frame's cannot judge: a
//! jog's bent forearm is seen in some frames, a walk's straight one in others) decides.

use super::{Clip, FrameFit, Progress, Timings, TrackerError};
use crate::model::Pose;

/// An elbow whose median flexion over the clip is above this (radians) is tried straightened.
const FOLDED: f64 = 1.2;
/// The flexion it is tried at (radians): a hanging arm's.
const STRAIGHT: f64 = 0.4;
/// The straightened track is kept where its summed XOR is lower by this share. On the 42
/// synthetic clips of seeds 1–14 a straightened walk's fell by 3–9 %, a jog's rose by 6–57 %.
const MARGIN: f64 = 0.01;

impl Clip<'_> {
    /// `fits` (settled at `shape`) with each folded elbow straightened where the clip's
    /// silhouettes prefer it (settled again).
    pub(super) fn unfold_elbows(
        &self,
        shape: &[f64],
        mut fits: Vec<FrameFit>,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        if !self.settles(fits.len()) {
            return Ok(fits);
        }
        let rest = self.model.rest_shape(shape);
        let xor = |fits: &[FrameFit]| -> f64 {
            fits.iter()
                .enumerate()
                .map(|(t, f)| self.xor_score(&rest, &f.pose, t))
                .sum()
        };
        let mut best = xor(&fits);
        for name in ["l_elbow", "r_elbow"] {
            let d = Pose::dof(name).expect("known DOF");
            let mut flexion: Vec<f64> = fits.iter().map(|f| f.pose.0[d]).collect();
            flexion.sort_by(f64::total_cmp);
            if flexion[flexion.len() / 2] <= FOLDED {
                continue;
            }
            // Settled from the straightened poses; the features are matched to the track's
            // silhouettes as they were (the copy's, until it is settled).
            let mut tried = fits.clone();
            for f in &mut tried {
                f.pose.0[d] = STRAIGHT;
            }
            self.settle(shape, &mut tried, false, progress, timings)?;
            let x = xor(&tried);
            if x < (1.0 - MARGIN) * best {
                (fits, best) = (tried, x);
            }
        }
        Ok(fits)
    }
}
