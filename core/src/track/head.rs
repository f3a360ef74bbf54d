//! A head held turned. A head's silhouette hardly shows its turn about the neck (only its
//! profile does), so a monocular fit can leave it turned far from the torso, or at the neck's
//! limit, for a whole clip, trading the turn against the shape of the skull. A head turned
//! through most of a track is tried facing forward in every frame, judged on the whole clip
//! ([`super::whole_clip`]).

use super::whole_clip::WholeClip;
use super::{FrameFit, Progress, Timings, TrackerError};
use crate::model::Pose;

/// A head whose median turn over the clip is further than this from the torso's (radians) is
/// tried facing forward.
const TURNED: f64 = 0.3;

impl WholeClip<'_, '_> {
    /// `fits` (settled at the shape) with a head held turned tried facing forward, kept where
    /// the clip's silhouettes prefer it (settled again).
    pub(super) fn face_forward(
        &mut self,
        mut fits: Vec<FrameFit>,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        let turn = Pose::dof("neck.y").expect("known DOF");
        if self.clip.settles(fits.len()) && WholeClip::median(&fits, turn).abs() > TURNED {
            self.attempt(&mut fits, &[(turn, 0.0)], progress, timings)?;
        }
        Ok(fits)
    }
}
