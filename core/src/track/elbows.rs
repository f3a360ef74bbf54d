//! Folded elbows. A forearm hidden behind the body when the track starts keeps whatever angle
//! the first fit gave it, often folded, and when it swings out of the body's silhouette later
//! the fit only pulls it to the nearest minimum, still folded. So an elbow folded through most
//! of a monocular track is tried straightened in every frame, judged on the whole clip
//! ([`super::whole_clip`]).
//! The other way round, an elbow left straight while its twin is bent (a jog's far forearm
//! fitted hanging) is tried at the twin's median flexion, and so is one folded further than
//! its bent twin (a jog's far forearm folded shut).

use super::whole_clip::WholeClip;
use super::{FrameFit, Progress, Timings, TrackerError};
use crate::model::Pose;

/// An elbow whose median flexion over the clip is above this (radians) is tried straightened.
const FOLDED: f64 = 1.2;
/// The flexion it is tried at (radians): a hanging arm's.
const STRAIGHT: f64 = 0.4;
/// An elbow whose median flexion is below its twin's by more than this (radians) is tried at
/// the twin's: both arms swing alike in a gait.
const ASYMMETRY: f64 = 0.8;
/// An elbow folded further than its bent twin by more than this (radians) is tried at the
/// twin's flexion.
const OVERFOLDED: f64 = 0.4;

impl WholeClip<'_, '_> {
    /// `fits` (settled at the shape) with each folded elbow straightened, then an elbow held
    /// straight while its twin is bent, and last one folded further than its bent twin, tried
    /// at the twin's flexion; each kept where the clip's silhouettes prefer it (settled again).
    pub(super) fn unfold_elbows(
        &mut self,
        mut fits: Vec<FrameFit>,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        if !self.clip.settles(fits.len()) {
            return Ok(fits);
        }
        let elbows = ["l_elbow", "r_elbow"].map(|n| Pose::dof(n).expect("known DOF"));
        let pairs = [(elbows[0], elbows[1]), (elbows[1], elbows[0])];
        let flexion = WholeClip::median;
        for d in elbows {
            if flexion(&fits, d) > FOLDED {
                self.attempt(&mut fits, &[(d, STRAIGHT)], progress, timings)?;
            }
        }
        for (d, twin) in pairs {
            let bent = flexion(&fits, twin);
            if bent - flexion(&fits, d) > ASYMMETRY {
                self.attempt(&mut fits, &[(d, bent)], progress, timings)?;
            }
        }
        for (d, twin) in pairs {
            let bent = flexion(&fits, twin);
            if bent > FOLDED && flexion(&fits, d) - bent > OVERFOLDED {
                self.attempt(&mut fits, &[(d, bent)], progress, timings)?;
            }
        }
        Ok(fits)
    }
}
