//! Folded elbows. A forearm hidden behind the body when the track starts keeps whatever angle
//! the first fit gave it, often folded, and when it swings out of the body's silhouette later
//! the fit only pulls it to the nearest minimum, still folded. So an elbow folded through most
//! of a monocular track is tried straightened in every frame and settled with the track; the
//! clip's silhouette XOR (summed over its frames, which a single frame's cannot judge: a
//! jog's bent forearm is seen in some frames, a walk's straight one in others) decides.
//! The other way round, an elbow left straight while its twin is bent (a jog's far forearm
//! fitted hanging) is tried at the twin's median flexion, and so is one folded further than
//! its bent twin (a jog's far forearm folded shut).

use super::{median, Clip, FrameFit, Progress, Timings, TrackerError};
use crate::model::Pose;

/// An elbow whose median flexion over the clip is above this (radians) is tried straightened.
const FOLDED: f64 = 1.2;
/// The flexion it is tried at (radians): a hanging arm's.
const STRAIGHT: f64 = 0.4;
/// The straightened track is kept where its summed XOR is lower by this share. On the 42
/// synthetic clips of seeds 1–14 a straightened walk's fell by 3–9 %, a jog's rose by 6–57 %.
const MARGIN: f64 = 0.01;
/// An elbow whose median flexion is below its twin's by more than this (radians) is tried at
/// the twin's: both arms swing alike in a gait.
const ASYMMETRY: f64 = 0.8;
/// An elbow folded further than its bent twin by more than this (radians) is tried at the
/// twin's flexion.
const OVERFOLDED: f64 = 0.4;

impl Clip<'_> {
    /// `fits` (settled at `shape`) with each folded elbow straightened, then an elbow held
    /// straight while its twin is bent, and last one folded further than its bent twin, tried
    /// at the twin's flexion; each kept where the clip's silhouettes prefer it (settled again).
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
        // The clip's XOR as it stands, summed only once a candidate is tried.
        let mut best: Option<f64> = None;
        let elbows = ["l_elbow", "r_elbow"].map(|n| Pose::dof(n).expect("known DOF"));
        let pairs = [(elbows[0], elbows[1]), (elbows[1], elbows[0])];
        let flexion =
            |fits: &[FrameFit], d: usize| median(fits.iter().map(|f| f.pose.0[d]).collect());
        // A candidate: elbow d at flexion `at` in every frame, settled; kept where clearly better.
        let mut attempt = |fits: &mut Vec<FrameFit>, d: usize, at: f64| {
            let before = *best.get_or_insert_with(|| xor(fits));
            // The features are matched to the track's silhouettes as they were (the copy's,
            // until it is settled).
            let mut tried = fits.clone();
            for f in &mut tried {
                f.pose.0[d] = at;
            }
            self.settle(shape, &mut tried, false, progress, timings)?;
            let x = xor(&tried);
            if x < (1.0 - MARGIN) * before {
                (*fits, best) = (tried, Some(x));
            }
            Ok::<(), TrackerError>(())
        };
        for d in elbows {
            if flexion(&fits, d) > FOLDED {
                attempt(&mut fits, d, STRAIGHT)?;
            }
        }
        for (d, twin) in pairs {
            let bent = flexion(&fits, twin);
            if bent - flexion(&fits, d) > ASYMMETRY {
                attempt(&mut fits, d, bent)?;
            }
        }
        for (d, twin) in pairs {
            let bent = flexion(&fits, twin);
            if bent > FOLDED && flexion(&fits, d) - bent > OVERFOLDED {
                attempt(&mut fits, d, bent)?;
            }
        }
        Ok(fits)
    }
}
