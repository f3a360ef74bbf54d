//! The body tracker (paper §4.2): feature trajectories for the whole clip, automatic
//! initialisation from the matte, shape and pose solved together on keyframes, then the pose of
//! every frame with the shape fixed — each frame by local Levenberg-Marquardt from the previous
//! one and, for sub-chains that stay wrong, a particle search scored by silhouette XOR.

mod elbows;
pub mod fit;
pub mod global;
mod head;
pub mod image;
pub mod init;
pub mod kinematics;
pub mod klt;
pub mod mask;
mod nearest;
mod relabel;
mod repair;
pub mod retrack;
mod settle;
pub mod silhouette;
pub mod smooth;
mod smooth_fit;
mod turns;
mod whole_clip;

use crate::camera::Camera;
use crate::model::{BodyModel, Pose};
use crate::render;
use crate::trackfile::{FrameTrack, Pin, Track, ViewFit};
use fit::{FitSettings, FrameTarget, ModelView, SurfaceObs};
use image::Gray;
use mask::Mask;
use repair::Stretches;
use std::ops::RangeInclusive;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;
use whole_clip::WholeClip;

#[derive(Clone, Debug)]
pub struct TrackOptions {
    /// Frames the shape is solved on (about 20 in the paper).
    pub keyframes: usize,
    pub fit: FitSettings,
    /// Particles per sub-chain search.
    pub particles: usize,
    /// Weight of the second differences of the motion in the image (pixels) in
    /// [`Clip::settle`], scaled against a frame's data as the frame-to-frame smoothness prior
    /// is (0: the track is not settled).
    pub settle: f64,
    /// Mean contour error (pixels) of a sub-chain above which it is searched globally.
    pub chain_threshold: f64,
    /// How much better (share of the matte area, in score units) a left/right swap must be.
    pub swap_margin: f64,
    /// Refit limb pairs from their swap in every frame of a monocular pass, to undo a pair
    /// crossed over with its labels exchanged (see `relabel`).
    pub relabel: bool,
    /// Track the bad stretches of a monocular track again backward, from the good frame after
    /// each (see `repair`).
    pub repair: bool,
    /// Track the stretches between side views of a monocular track again from their depth
    /// mirror, and keep the mirror where the features fit it better (see `turns`).
    pub turns: bool,
    /// Try each elbow folded through most of a monocular track straightened, and keep it
    /// where the clip's silhouettes fit it better (see `elbows`).
    pub unfold_elbows: bool,
    /// Try a head held turned through most of a monocular track facing forward, and keep it
    /// where the clip's silhouettes fit it better (see `head`).
    pub face_forward: bool,
    pub solve_shape: bool,
    /// Rounds of shape refinement after settling: the shape solved again on the keyframes
    /// from the settled poses, and the track settled again with it. The keyframe solve is a
    /// block coordinate descent on poses and shape, which converges slowly with a scaled
    /// orthographic view; its first round starts from a track of the mean body (0: the
    /// shape of that round is kept). Needs settling ([`TrackOptions::settle`] > 0, 3 frames
    /// or more); not done where every view is calibrated, whose solve runs to convergence.
    pub shape_refinements: usize,
    /// σ (frames) of the temporal smoothing of the pose (`smooth_fit`; 0: none). A re-track
    /// ([`retrack::retrack`]) smooths the frames it re-tracks, from themselves only.
    pub smoothing: f64,
    /// Lower σ frame by frame where the filter would round off fast motion, which the
    /// mattes show as a larger silhouette misfit than fitting noise gives (`smooth_fit`);
    /// off, σ is [`TrackOptions::smoothing`] everywhere.
    pub adaptive_smoothing: bool,
    /// Lower the settling's weight frame by frame where it rounds off fast motion, which
    /// the mattes show as a clearly larger silhouette misfit than a weaker settling's (see
    /// `settle`; decided in the first round of shape refinement, monocular); off, the weight
    /// is [`TrackOptions::settle`] everywhere.
    pub adaptive_settling: bool,
    /// The user's pins (a model vertex ↔ an image point of a view at a frame); they are kept
    /// in the track file.
    pub pins: Vec<Pin>,
}

impl Default for TrackOptions {
    fn default() -> Self {
        TrackOptions {
            keyframes: 20,
            fit: FitSettings::default(),
            particles: 40,
            settle: 0.1,
            chain_threshold: 2.0,
            swap_margin: 0.01,
            relabel: true,
            repair: true,
            turns: true,
            unfold_elbows: true,
            face_forward: true,
            solve_shape: true,
            shape_refinements: 8,
            smoothing: smooth::DEFAULT_SMOOTHING,
            adaptive_smoothing: true,
            adaptive_settling: true,
            pins: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum TrackerError {
    NoFrames,
    SizeMismatch {
        index: usize,
    },
    EmptyMatte {
        index: usize,
    },
    Aborted,
    /// Pin `index` of [`TrackOptions::pins`] cannot be used.
    BadPin {
        index: usize,
        why: String,
    },
    /// View `view` of a multi-view clip cannot be used.
    BadView {
        view: usize,
        why: String,
    },
    /// A single-view error (an empty matte, a size mismatch) of view `view` of a multi-view
    /// clip.
    InView {
        view: usize,
        error: Box<TrackerError>,
    },
    /// A re-track ([`retrack::retrack`]) cannot start.
    Retrack {
        why: String,
    },
}

impl TrackerError {
    /// The error of a single-view check, as view `view` of a multi-view clip.
    fn in_view(self, view: usize) -> TrackerError {
        match self {
            TrackerError::BadView { .. }
            | TrackerError::InView { .. }
            | TrackerError::BadPin { .. }
            | TrackerError::Retrack { .. } => self,
            other => TrackerError::InView {
                view,
                error: Box::new(other),
            },
        }
    }
}

impl std::fmt::Display for TrackerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrackerError::NoFrames => write!(f, "no frames to track"),
            TrackerError::SizeMismatch { index } => {
                write!(
                    f,
                    "frame {index}: image and matte sizes differ from the first frame"
                )
            }
            TrackerError::EmptyMatte { index } => {
                write!(f, "frame {index}: the matte is empty (no person to track)")
            }
            TrackerError::Aborted => write!(f, "tracking was aborted"),
            TrackerError::BadPin { index, why } => write!(f, "pin {index}: {why}"),
            TrackerError::BadView { view, why } => write!(f, "view {view}: {why}"),
            TrackerError::InView { view, error } => write!(f, "view {view}: {error}"),
            TrackerError::Retrack { why } => write!(f, "cannot re-track: {why}"),
        }
    }
}

impl std::error::Error for TrackerError {}

/// Seconds spent per stage.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Timings {
    pub features: f64,
    pub keyframes: f64,
    pub local: f64,
    pub global: f64,
    /// Tracking bad stretches again backward (`repair`), its features and fits included.
    pub repair: f64,
    /// Tracking the stretches between side views again from their mirror (`turns`).
    pub turns: f64,
    /// Refitting the frames between the smoothing's two filters (`smooth_fit`).
    pub smoothing: f64,
}

impl Timings {
    /// Every stage's seconds.
    fn stages_mut(&mut self) -> [&mut f64; 7] {
        [
            &mut self.features,
            &mut self.keyframes,
            &mut self.local,
            &mut self.global,
            &mut self.repair,
            &mut self.turns,
            &mut self.smoothing,
        ]
    }

    /// Adds the timings of work run side by side in `parts`, which took `wall` seconds in
    /// all: each stage's share of their summed times, of the wall time.
    fn add_side_by_side(&mut self, parts: impl IntoIterator<Item = Timings>, wall: f64) {
        let mut sum = Timings::default();
        for mut part in parts {
            for (a, b) in sum.stages_mut().into_iter().zip(part.stages_mut()) {
                *a += *b;
            }
        }
        let total: f64 = sum.stages_mut().into_iter().map(|t| *t).sum();
        if total <= 0.0 {
            return;
        }
        let k = wall / total;
        for (a, b) in self.stages_mut().into_iter().zip(sum.stages_mut()) {
            *a += k * *b;
        }
    }
}

/// Progress callback: (stage, done, total) → keep going?
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) -> bool + Sync);

/// One view of a clip: its camera, its mattes and what the fit derives from them.
struct View<'a> {
    cam: Camera,
    mattes: &'a [Mask],
    contours: Vec<Vec<usize>>,
    /// Matte centroids (pixels).
    centroids: Vec<[f64; 2]>,
    /// Pins per frame, as surface points.
    pins: Vec<Vec<SurfaceObs>>,
    features: Vec<klt::FrameFeatures>,
}

struct Clip<'a> {
    model: &'a BodyModel,
    views: Vec<View<'a>>,
    splits: Vec<silhouette::ChainSplit>,
    opts: &'a TrackOptions,
    /// The first frame of a pass is held near its start pose by the smoothness prior, as
    /// later frames are near their prediction: a re-track starts from a tracked pose.
    anchor_first: bool,
}

/// What the tracker's unit tests share.
#[cfg(test)]
mod testing {
    use super::{image::Gray, mask::Mask, silhouette, Clip, TrackOptions, View};
    use crate::camera::Camera;
    use crate::model::{BodyModel, Pose, JOINT_COUNT};
    use crate::synth::{motion::Motion, Scene, SynthOptions};

    /// A synthetic scene's first view as the tracker takes it, with the default options.
    pub struct Inputs {
        pub frames: Vec<Gray>,
        pub mattes: Vec<Mask>,
        pub opts: TrackOptions,
        pub cam: Camera,
    }

    impl Inputs {
        pub fn new(scene: &Scene) -> Inputs {
            let (frames, mattes) = scene.tracker_inputs(0);
            Inputs {
                frames,
                mattes,
                opts: TrackOptions::default(),
                cam: scene.cameras[0].clone(),
            }
        }

        /// The one-view clip of these inputs, with no pins.
        pub fn clip<'a>(&'a self, model: &'a BodyModel) -> Clip<'a> {
            let pins = vec![Vec::new(); self.frames.len()];
            Clip {
                model,
                views: vec![View::new(
                    self.cam.clone(),
                    &self.frames,
                    &self.mattes,
                    pins,
                )],
                splits: silhouette::splits(model),
                opts: &self.opts,
                anchor_first: false,
            }
        }
    }

    /// A synthetic 640×360 walk of `frames` frames with 1.5 px of matte noise.
    pub fn walk(model: &BodyModel, frames: usize) -> Scene<'_> {
        let synth = SynthOptions {
            motion: Motion::Walk,
            frames,
            width: 640,
            height: 360,
            mask_noise: 1.5,
            ..Default::default()
        };
        Scene::new(model, &synth).unwrap()
    }

    /// 2D error (pixels) of each joint of pose `p` against pose `truth` of body `shape` in
    /// `cam`.
    pub fn joint_errors(
        model: &BodyModel,
        cam: &Camera,
        shape: &[f64],
        p: &Pose,
        truth: &Pose,
    ) -> [f64; JOINT_COUNT] {
        let got = model.pose(p, shape).joints;
        let want = model.pose(truth, shape).joints;
        std::array::from_fn(|j| {
            let (a, b) = (cam.project(got[j]), cam.project(want[j]));
            (a[0] - b[0]).hypot(a[1] - b[1])
        })
    }

    /// Mean 2D joint error (pixels) of pose `p` against pose `truth` of body `shape` in `cam`.
    pub fn joint_error(
        model: &BodyModel,
        cam: &Camera,
        shape: &[f64],
        p: &Pose,
        truth: &Pose,
    ) -> f64 {
        let e = joint_errors(model, cam, shape, p, truth);
        e.iter().sum::<f64>() / JOINT_COUNT as f64
    }
}

#[derive(Clone)]
struct FrameFit {
    pose: Pose,
    error: f64,
    /// The model's silhouette in each view.
    views: Vec<ModelView>,
    /// Limb pairs (a chain of each) relabelled at this frame: swapped against the labels of
    /// the frame before.
    relabelled: Vec<usize>,
}

impl FrameFit {
    /// The fit `r` of a frame, with limb pairs `relabelled` against the frame before.
    fn new(r: fit::FitResult, relabelled: Vec<usize>) -> FrameFit {
        FrameFit {
            pose: r.pose,
            error: r.error,
            views: r.views,
            relabelled,
        }
    }
}

impl<'a> View<'a> {
    fn new(
        cam: Camera,
        frames: &[Gray],
        mattes: &'a [Mask],
        pins: Vec<Vec<SurfaceObs>>,
    ) -> View<'a> {
        View {
            cam,
            mattes,
            contours: mattes.iter().map(|m| m.contour()).collect(),
            centroids: mattes
                .iter()
                .map(|m| init::matte_extent(m).map_or([0.0; 2], |e| e.1))
                .collect(),
            pins,
            features: klt::trajectories(frames, mattes),
        }
    }

    /// This view's `frames` in reverse order, over `mattes` (its own of those frames,
    /// reversed): the feature trajectories run backward.
    fn reversed<'b>(&self, frames: RangeInclusive<usize>, mattes: &'b [Mask]) -> View<'b> {
        fn rev<T: Clone>(v: &[T], frames: &RangeInclusive<usize>) -> Vec<T> {
            v[frames.clone()].iter().rev().cloned().collect()
        }
        View {
            cam: self.cam.clone(),
            mattes,
            contours: rev(&self.contours, &frames),
            centroids: rev(&self.centroids, &frames),
            pins: rev(&self.pins, &frames),
            features: rev(&self.features, &frames),
        }
    }

    /// Surface points under the features of frame t−1 that were tracked into frame t.
    fn observations(&self, model: &BodyModel, t: usize, prev: &ModelView) -> Vec<SurfaceObs> {
        let w = prev.vis.width;
        let before: std::collections::HashMap<u32, [f32; 2]> =
            self.features[t - 1].iter().copied().collect();
        self.features[t]
            .iter()
            .filter_map(|(id, q)| {
                let p = before.get(id)?;
                let (x, y) = (p[0].round() as usize, p[1].round() as usize);
                if x >= w || y >= prev.vis.height {
                    return None;
                }
                let (corners, bary) = prev.surface_at(model, y * w + x)?;
                Some(SurfaceObs {
                    corners,
                    bary,
                    target: [q[0] as f64 + 0.5, q[1] as f64 + 0.5],
                })
            })
            .collect()
    }

    fn target<'b>(
        &'b self,
        t: usize,
        features: &'b [SurfaceObs],
        previous: Option<&'b Pose>,
    ) -> FrameTarget<'b> {
        FrameTarget {
            cam: &self.cam,
            matte: &self.mattes[t],
            contour: &self.contours[t],
            features,
            pins: &self.pins[t],
            previous,
        }
    }

    /// This view's share of the global score: silhouette XOR (pixels) plus the robust feature
    /// residuals (pixels², each capped at 25) plus the pins' residuals (pixels²,
    /// ×[`PIN_SCORE`]). `search`: a chain search whose chain alone the pose moves, and this
    /// view's index in it.
    fn score(
        &self,
        model: &BodyModel,
        posed: &[[f32; 3]],
        t: usize,
        obs: &[SurfaceObs],
        search: Option<(&silhouette::ChainSearch, usize)>,
    ) -> f64 {
        let matte = &self.mattes[t];
        let xor = match search {
            Some((s, v)) => s.xor(v, posed, &self.cam, matte),
            None => global::xor(fit::coverage(model, posed, &self.cam).covered(), matte),
        };
        xor as f64 + self.feature_cost(posed, obs) + PIN_SCORE * self.pin_cost(posed, t)
    }

    /// The pins' squared residuals at frame t (pixels²).
    fn pin_cost(&self, posed: &[[f32; 3]], t: usize) -> f64 {
        self.pins[t].iter().map(|o| self.residual(posed, o)).sum()
    }

    /// Squared image residual (pixels²) of surface observation `o`.
    fn residual(&self, posed: &[[f32; 3]], o: &SurfaceObs) -> f64 {
        let uv = self.cam.project(surface_point(posed, o));
        (uv[0] - o.target[0]).powi(2) + (uv[1] - o.target[1]).powi(2)
    }

    /// The features' robust residuals: squared pixels, each capped at 25.
    fn feature_cost(&self, posed: &[[f32; 3]], obs: &[SurfaceObs]) -> f64 {
        obs.iter().map(|o| self.residual(posed, o).min(25.0)).sum()
    }
}

impl Clip<'_> {
    fn frame_count(&self) -> usize {
        self.views[0].mattes.len()
    }

    /// Global score of a pose: the sum of the views' scores ([`View::score`]). `search`: a
    /// chain search, used when the pose moves only its chain.
    fn global_score(
        &self,
        rest: &crate::model::RestShape,
        pose: &Pose,
        t: usize,
        obs: &[Vec<SurfaceObs>],
        search: Option<&silhouette::ChainSearch>,
    ) -> f64 {
        let search = search.filter(|s| s.applies(pose));
        let posed = match search {
            Some(s) => s.pose(self.model, rest, pose),
            None => self.pose_scored(rest, pose, &self.scored_vertices(t)),
        };
        self.views
            .iter()
            .enumerate()
            .map(|(v, view)| view.score(self.model, &posed, t, &obs[v], search.map(|s| (s, v))))
            .sum()
    }

    /// The model vertices the global score at frame t reads: the fitting mesh's (silhouette
    /// and features) and the pinned ones, ascending.
    fn scored_vertices(&self, t: usize) -> std::borrow::Cow<'_, [u32]> {
        let mesh = &self.model.fit_mesh().vertices;
        let pinned: Vec<u32> = self
            .views
            .iter()
            .flat_map(|v| &v.pins[t])
            .flat_map(|o| o.corners)
            .filter(|v| mesh.binary_search(v).is_err())
            .collect();
        if pinned.is_empty() {
            return mesh.into();
        }
        let mut all = [mesh.as_slice(), &pinned].concat();
        all.sort_unstable();
        all.dedup();
        all.into()
    }

    /// The model's vertices posed where the score reads them (`scored`, as
    /// [`Clip::scored_vertices`] gives them); the others are left at the origin.
    fn pose_scored(
        &self,
        rest: &crate::model::RestShape,
        pose: &Pose,
        scored: &[u32],
    ) -> Vec<[f32; 3]> {
        let mut posed = vec![[0.0; 3]; self.model.vertex_count];
        self.model.pose_rest_some(pose, rest, scored, &mut posed);
        posed
    }

    /// The global score of a pose without its features: the silhouette XOR at frame t plus
    /// the pins' cost. The features are matched to the previous frame's model and so follow
    /// its labels; this is the score that judges limb labels and runs fairly.
    fn xor_score(&self, rest: &crate::model::RestShape, pose: &Pose, t: usize) -> f64 {
        let no_features = vec![Vec::new(); self.views.len()];
        self.global_score(rest, pose, t, &no_features, None)
    }

    /// Each frame's [`Clip::xor_score`] at `poses[t]`, as a share of its mattes' area.
    fn xor_shares(&self, rest: &crate::model::RestShape, poses: &[Pose]) -> Vec<f64> {
        use rayon::prelude::*;
        (0..poses.len())
            .into_par_iter()
            .map(|t| {
                let area: usize = self.views.iter().map(|v| v.mattes[t].area()).sum();
                self.xor_score(rest, &poses[t], t) / area.max(1) as f64
            })
            .collect()
    }

    /// Every view's target at frame t; `anchor` holds the pose near it (smoothness prior).
    fn targets<'b>(
        &'b self,
        t: usize,
        obs: &'b [Vec<SurfaceObs>],
        anchor: Option<&'b Pose>,
    ) -> Vec<FrameTarget<'b>> {
        self.views
            .iter()
            .zip(obs)
            .map(|(view, o)| view.target(t, o, anchor))
            .collect()
    }

    /// The better of fit `r` and local fits from the swaps of limb pairs `pairs` (a chain of
    /// each), by the score: each swap is of `base`, or of the best fit so far without it.
    fn refit_swaps(
        &self,
        at: &Refit,
        mut r: fit::FitResult,
        pairs: &[usize],
        base: Option<&Pose>,
    ) -> fit::FitResult {
        let mut best = (at.score)(&r.pose);
        for &c in pairs {
            let Some(p) = global::swapped(base.unwrap_or(&r.pose), c) else {
                continue;
            };
            let targets = self.targets(at.t, at.obs, at.anchored.then_some(&p));
            let alt = fit::fit(self.model, at.shape, &p, &targets, &self.opts.fit, false);
            let x = (at.score)(&alt.pose);
            if x < best {
                (r, best) = (alt, x);
            }
        }
        r
    }

    /// Each view's features at frame `t` as surface observations, from the previous frame's
    /// model views `prev` (none without them).
    fn frame_observations(&self, t: usize, prev: Option<&[ModelView]>) -> Vec<Vec<SurfaceObs>> {
        self.views
            .iter()
            .enumerate()
            .map(|(v, view)| {
                prev.map(|p| view.observations(self.model, t, &p[v]))
                    .unwrap_or_default()
            })
            .collect()
    }

    /// Local fit, then a particle search on sub-chains that stay wrong, then a local refit.
    /// `prev`: the previous frame's model views, when there are some; `start` is then the pose
    /// predicted for this frame and anchors the smoothness prior.
    fn fit_frame(
        &self,
        t: usize,
        shape: &[f64],
        start: &Pose,
        prev: Option<&[ModelView]>,
        timings: &mut Timings,
    ) -> FrameFit {
        let obs = self.frame_observations(t, prev);
        let anchored = prev.is_some() || (t == 0 && self.anchor_first);
        let targets = self.targets(t, &obs, anchored.then_some(start));
        let rest = self.model.rest_shape(shape);
        let score = |p: &Pose| self.global_score(&rest, p, t, &obs, None);
        let refit = Refit {
            t,
            shape,
            obs: &obs,
            anchored,
            score: &score,
        };
        let t0 = Instant::now();
        let mut r = fit::fit(self.model, shape, start, &targets, &self.opts.fit, false);
        // The user pins a frame typically where the track had a limb pair crossed over: pins
        // pulling one limb of a crossed pair drag the body rather than swap the pair, so a
        // pinned pair's swap is fitted from the start too, and the pins (in the score) choose.
        let pinned = |c: usize| {
            let pair = [Some(c), global::CHAINS[c].mirror];
            self.views.iter().flat_map(|v| &v.pins[t]).any(|o| {
                pair.iter()
                    .flatten()
                    .any(|&k| o.corners.iter().any(|&v| self.splits[k].moves(v)))
            })
        };
        let pinned_pairs: Vec<usize> = global::pairs().filter(|&c| pinned(c)).collect();
        if !pinned_pairs.is_empty() {
            r = self.refit_swaps(&refit, r, &pinned_pairs, Some(start));
        }
        timings.local += t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        // Each chain's contour error, averaged over the views.
        let mut errors = [0.0; global::CHAINS.len()];
        for (view, mv) in self.views.iter().zip(&r.views) {
            let e = global::chain_errors(self.model, mv, &view.mattes[t]);
            errors.iter_mut().zip(e).for_each(|(a, b)| *a += b);
        }
        errors
            .iter_mut()
            .for_each(|e| *e /= self.views.len() as f64);
        // Limbs do not swap between frames: a swap must win clearly.
        let area: usize = self.views.iter().map(|v| v.mattes[t].area()).sum();
        let margin = self.opts.swap_margin * area as f64;
        // A swap is told apart by the features, the silhouettes of several views (a leg
        // crossing in front of the other looks the same as behind it only from one side), or
        // pins on the pair.
        let can_tell_swaps = self.views.len() > 1 || obs.iter().any(|o| !o.is_empty());
        let mut pose = r.pose;
        let mut best = score(&pose);
        let start_score = best;
        for (c, e) in errors.iter().enumerate() {
            // Limbs that stay wrong get a particle search; a limb pair is always tested for
            // a crossing-over swap.
            let (p, x) = if *e > self.opts.chain_threshold {
                let scored = self.scored_vertices(t);
                let posed = self.pose_scored(&rest, &pose, &scored);
                let views = self.views.iter().map(|v| (&v.cam, &v.mattes[t]));
                let search =
                    silhouette::ChainSearch::new(&self.splits[c], &pose, posed, &scored, views);
                let score = |p: &Pose| self.global_score(&rest, p, t, &obs, Some(&search));
                global::search_chain(&pose, c, self.opts.particles, t as u64, margin, &score)
            } else {
                match global::swapped(&pose, c) {
                    Some(p) if can_tell_swaps || pinned(c) => {
                        let x = score(&p) + margin;
                        (p, x)
                    }
                    _ => continue,
                }
            };
            if x < best {
                pose = p;
                best = x;
            }
        }
        let improved = best < start_score;
        timings.global += t1.elapsed().as_secs_f64();
        if improved {
            let t2 = Instant::now();
            r = fit::fit(self.model, shape, &pose, &targets, &self.opts.fit, false);
            timings.local += t2.elapsed().as_secs_f64();
        }
        if prev.is_none() && self.views.len() > 1 {
            // The first frame starts from a standing pose with the limbs together, and the
            // local fit may cross a pair over (the left leg taking the right's place). Several
            // views tell the crossing apart once the pair is refitted from its swap; a single
            // view cannot without features, so monocular clips skip this.
            let t3 = Instant::now();
            let pairs: Vec<usize> = global::pairs().collect();
            r = self.refit_swaps(&refit, r, &pairs, None);
            timings.local += t3.elapsed().as_secs_f64();
        }
        FrameFit::new(r, Vec::new())
    }

    /// The predicted pose with its image-plane root motion taken from the matte's centroid
    /// shift since the previous frame (robust to a panning camera and sudden moves, which a
    /// constant-velocity guess is not); monocular orthographic clips only.
    fn follow_matte(&self, t: usize, predicted: &Pose, previous: &Pose) -> Pose {
        let [view] = self.views.as_slice() else {
            return *predicted;
        };
        let Camera::ScaledOrthographic { scale, .. } = view.cam else {
            return *predicted;
        };
        let (a, b) = (view.centroids[t - 1], view.centroids[t]);
        let mut p = *predicted;
        p.0[0] = previous.0[0] + (b[0] - a[0]) / scale;
        p.0[1] = previous.0[1] - (b[1] - a[1]) / scale;
        p
    }

    /// Track every frame in order from `first` (pose of frame 0).
    fn pass(
        &self,
        shape: &[f64],
        first: &Pose,
        progress: Progress,
        stage: &str,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        let n = self.frame_count();
        let relabel = self.opts.relabel && self.views.len() == 1;
        self.pass_from(
            shape,
            Vec::with_capacity(n),
            first,
            n,
            relabel,
            progress,
            stage,
            timings,
        )
    }

    /// [`Clip::pass`] continued from fits `out` of its first frames, up to frame `end`; with
    /// `relabel`, limb pairs are relabelled where that is confirmed ([`Clip::confirm`]).
    #[allow(clippy::too_many_arguments)]
    fn pass_from(
        &self,
        shape: &[f64],
        mut out: Vec<FrameFit>,
        first: &Pose,
        end: usize,
        relabel: bool,
        progress: Progress,
        stage: &str,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        let n = self.frame_count();
        let rest = relabel.then(|| self.model.rest_shape(shape));
        while out.len() < end {
            let t = out.len();
            if !progress(stage, t, n) {
                return Err(TrackerError::Aborted);
            }
            let start = self.predicted(first, &out, &[]);
            let prev = out.last().map(|f| f.views.as_slice());
            let f = self.fit_frame(t, shape, &start, prev, timings);
            let swapped = match (&rest, out.last()) {
                (Some(rest), Some(prev)) => self.relabel(t, shape, rest, &start, prev, &f, timings),
                _ => None,
            };
            match swapped {
                None => out.push(f),
                Some(s) if t + 1 == end => out.push(s),
                Some(s) => {
                    let rest = rest.as_ref().expect("relabelling");
                    let run = self.confirm(shape, rest, first, &out, s, f, end, timings);
                    out.extend(run);
                }
            }
        }
        progress(stage, end, n);
        Ok(out)
    }

    /// The pose predicted for the frame after fits `done` and then `tail` (frame 0: pose
    /// `first`) from the two before it, in its labels.
    fn predicted(&self, first: &Pose, done: &[FrameFit], tail: &[FrameFit]) -> Pose {
        let t = done.len() + tail.len();
        let at = |k: usize| done.get(k).unwrap_or_else(|| &tail[k - done.len()]);
        match t {
            0 => *first,
            1 => self.follow_matte(t, &at(0).pose, &at(0).pose),
            _ => {
                let (a, b) = (at(t - 2), at(t - 1));
                let p = kinematics::predict(&relabel::in_labels_of(&a.pose, [b]), &b.pose, 0.5);
                self.follow_matte(t, &p, &b.pose)
            }
        }
    }

    /// One scaled orthographic view whose first-frame pose faces away from the camera: the
    /// first frames tracked from that pose and from its depth mirror (the same silhouette,
    /// facing the camera), and the mirror's run kept unless the first run's
    /// [`Clip::depth_cost`] is [`clearly_lower`]. The silhouettes cannot tell the two apart;
    /// the features can, where the body hides part of itself (a leg crossing in front of the
    /// other) or turns (its front and back surfaces move apart in the image). Otherwise no
    /// frames are returned: on real footage the features turned a player who faces the camera
    /// away.
    fn resolve_depth(
        &self,
        shape: &[f64],
        pose: &Pose,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<FrameFit>, TrackerError> {
        let k = self.frame_count().min(DEPTH_PROBE_FRAMES);
        if !self.mirror_ambiguous() || k < 2 || init::facing(pose) >= 0.0 {
            return Ok(Vec::new());
        }
        let rest = self.model.rest_shape(shape);
        let mirror = init::depth_mirror(&rest, pose);
        // Each run's frames done, reported as their sum (the runs go side by side).
        let done = [AtomicUsize::new(0), AtomicUsize::new(0)];
        let run = |i: usize, start: &Pose, timings: &mut Timings| {
            let report = |_: &str, d: usize, _: usize| {
                done[i].store(d, Ordering::Relaxed);
                let both = done.iter().map(|d| d.load(Ordering::Relaxed)).sum();
                progress("facing", both, 2 * k)
            };
            self.pass_from(
                shape,
                Vec::new(),
                start,
                k,
                false,
                &report,
                "facing",
                timings,
            )
        };
        // The two runs are independent: tracked side by side.
        let t0 = Instant::now();
        let (mut ta, mut tb) = (Timings::default(), Timings::default());
        let (first, second) = rayon::join(|| run(0, pose, &mut ta), || run(1, &mirror, &mut tb));
        timings.add_side_by_side([ta, tb], t0.elapsed().as_secs_f64());
        let (first, second) = (first?, second?);
        let (a, b) = (
            self.depth_cost(&rest, &first, 0..k),
            self.depth_cost(&rest, &second, 0..k),
        );
        Ok(if clearly_lower(a, b) { first } else { second })
    }

    /// One scaled orthographic view, which sees a body and its depth mirror alike.
    fn mirror_ambiguous(&self) -> bool {
        matches!(
            self.views.as_slice(),
            [View {
                cam: Camera::ScaledOrthographic { .. },
                ..
            }]
        )
    }

    /// How well `run` (one view's fits from frame 0) fits its features over `frames`, for
    /// [`Clip::resolve_depth`] and [`Clip::resolve_turns`]: their mean robust residual
    /// (pixels², as in the global score), plus the pins' squared residuals summed over the
    /// frames and weighted as in the global score, so that pins, where there are any, decide.
    fn depth_cost(
        &self,
        rest: &crate::model::RestShape,
        run: &[FrameFit],
        frames: std::ops::Range<usize>,
    ) -> f64 {
        let view = &self.views[0];
        let (mut features, mut count, mut pins) = (0.0, 0, 0.0);
        let mut posed = Vec::new();
        for t in frames {
            let f = &run[t];
            self.model.pose_rest(&f.pose, rest, &mut posed);
            if t > 0 {
                let obs = view.observations(self.model, t, &run[t - 1].views[0]);
                features += view.feature_cost(&posed, &obs);
                count += obs.len();
            }
            pins += view.pin_cost(&posed, t);
        }
        features / count.max(1) as f64 + PIN_SCORE * pins
    }

    /// The track file's record of fit `f` of frame `t`, numbered `frame`.
    fn frame_track(&self, t: usize, f: &FrameFit, frame: i64) -> FrameTrack {
        FrameTrack {
            frame,
            pose: f.pose,
            views: self
                .views
                .iter()
                .zip(&f.views)
                .map(|(v, mv)| {
                    let matte: Vec<u8> = v.mattes[t].inside.iter().map(|&b| b as u8).collect();
                    let iou = render::iou(&mv.vis.mask(), &matte);
                    ViewFit {
                        fit_error: f.error,
                        confident: f.error < 3.0 && iou > 0.85,
                    }
                })
                .collect(),
        }
    }

    /// Shape and pose together on keyframes from shape `start` (block coordinate descent:
    /// poses, each refitted, then a Gauss-Newton step on the shape over all keyframes and
    /// views, with the Mahalanobis prior). `settled`: whether `poses` are a settled track's;
    /// those start near their fit and are refitted in [`KEYFRAME_REFIT_ITERATIONS`], the
    /// first pass's in a full fit's iterations.
    fn solve_shape(
        &self,
        poses: &mut [Pose],
        keys: &[usize],
        start: &[f64],
        settled: bool,
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<f64>, TrackerError> {
        let m = self.model.shape_count();
        let mut shape = start.to_vec();
        let s = &FitSettings {
            iterations: if settled {
                KEYFRAME_REFIT_ITERATIONS
            } else {
                self.opts.fit.iterations
            },
            ..self.opts.fit.clone()
        };
        // Calibrated views measure the body in metres: the pose is eliminated from each shape
        // step and the rounds run to convergence. A scaled orthographic camera's scale comes
        // from the matte, so the size is not observed; there the shape takes three steps. The
        // first pass's poses are held fixed in them (eliminating the pose there let
        // depth-ambiguous poses drive the shape: walk joint error 2.2 → 5.1 %; damped, see
        // [`SETTLED_POSE_DAMPING`]), a settled track's are eliminated, damped.
        let metric = self.metric();
        let rounds = if metric { SHAPE_ROUNDS } else { 3 };
        let pose_damping = if metric {
            Some(0.0)
        } else {
            settled.then_some(SETTLED_POSE_DAMPING * s.w_smooth)
        };
        for round in 0..rounds {
            if !progress("keyframes", round, rounds) {
                return Err(TrackerError::Aborted);
            }
            let t0 = Instant::now();
            let mut h =
                nalgebra::DMatrix::<f64>::identity(m, m) * (s.w_shape_prior * s.w_shape_prior);
            let mut g = nalgebra::DVector::from_iterator(
                m,
                shape.iter().map(|l| l * s.w_shape_prior * s.w_shape_prior),
            );
            // Keyframes are independent given the shape: fitted in parallel, summed in order.
            use rayon::prelude::*;
            let fitted: Vec<_> = keys
                .par_iter()
                .map(|&k| {
                    let targets: Vec<FrameTarget> =
                        self.views.iter().map(|v| v.target(k, &[], None)).collect();
                    let r = fit::fit(self.model, &shape, &poses[k], &targets, s, false);
                    let (hk, gk, _) = fit::shape_normal(
                        self.model,
                        &shape,
                        &r.pose,
                        r.views,
                        &targets,
                        s,
                        pose_damping,
                    );
                    (r.pose, hk, gk)
                })
                .collect();
            for (&k, (pose, hk, gk)) in keys.iter().zip(fitted) {
                poses[k] = pose;
                h += hk;
                g += gk;
            }
            for d in 0..m {
                h[(d, d)] *= 1.0 + 1e-3;
            }
            let step = h.cholesky().map(|c| c.solve(&(-g)));
            if let Some(step) = &step {
                for (l, d) in shape.iter_mut().zip(step.iter()) {
                    *l = (*l + d).clamp(-3.0, 3.0);
                }
            }
            timings.keyframes += t0.elapsed().as_secs_f64();
            if metric && step.is_none_or(|d| d.amax() < SHAPE_CONVERGED) {
                break;
            }
        }
        progress("keyframes", rounds, rounds);
        Ok(shape)
    }

    /// Every view calibrated (perspective): the body is measured in metres.
    fn metric(&self) -> bool {
        self.views
            .iter()
            .all(|v| matches!(v.cam, Camera::Perspective { .. }))
    }

    /// [`TrackOptions::shape_refinements`] rounds of the keyframe shape solve from the settled
    /// track `fits` of shape `shape`, each followed by settling the track with the new shape.
    /// The keyframes start from settled poses, so each is refitted in few iterations
    /// ([`KEYFRAME_REFIT_ITERATIONS`]). Returns the shape, and the shares of the settling's
    /// weight the rounds took per frame ([`Clip::adapt_settling`]; None: the full weight).
    /// On 21 synthetic monocular clips (seeds 8–14) four rounds took the mean joint error
    /// from 1.54 to 1.31 % of the height, lower in 20 clips and level in one. The shape keeps
    /// moving towards the truth for many rounds. With the poses moved by the shape step, on
    /// 84 clips (seeds 1–28) 4 → 8 rounds took the joint error 1.003 → 0.976 % and the IoU
    /// against the true silhouette 0.9349 → 0.9371 with 4 refits per keyframe, 0.978 % and
    /// 0.9374 with 2; the time per frame of `bench track` rose ×1.24 with 4, ×1.1–1.15 with 2.
    fn refine_shape(
        &self,
        mut shape: Vec<f64>,
        fits: &mut [FrameFit],
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<(Vec<f64>, Option<Vec<f64>>), TrackerError> {
        // Without settling the frames would keep poses fitted to the old shape. Calibrated
        // views solve the shape to convergence already; refined, a 4-view jog's 3D joint
        // error went 2.0 → 2.6 cm.
        if !self.opts.solve_shape || !self.settles(fits.len()) || self.metric() {
            return Ok((shape, None));
        }
        let keys = keyframes(fits.len(), self.opts.keyframes);
        // The settling's weight per frame is adapted to the motion in the first round and
        // kept for the others.
        let mut shares = None;
        for round in 0..self.opts.shape_refinements {
            let mut poses: Vec<Pose> = fits.iter().map(|f| f.pose).collect();
            shape = self.solve_shape(&mut poses, &keys, &shape, true, progress, timings)?;
            if round == 0 {
                shares = self.adapt_settling(&shape, fits, progress, timings)?;
            } else {
                let shares = shares.as_deref();
                self.settle_weighted(&shape, fits, false, shares, progress, timings)?;
            }
        }
        Ok((shape, shares))
    }

    /// Initial candidates refitted locally at the first frame, best first by
    /// [`Clip::initial_score`]. A standing pose's XOR ranks a walking body's facing poorly: with
    /// the best 4 unrefitted, a facing 60° off was kept on one clip in four (walk, seed 2:
    /// 20.7 cm mean 3D joint error on its first 6 frames, 1.8 cm with all 16 tried).
    fn refit_candidates(
        &self,
        shape: &[f64],
        candidates: Vec<Pose>,
        timings: &mut Timings,
    ) -> Vec<Pose> {
        let t0 = Instant::now();
        let targets: Vec<FrameTarget> = self.views.iter().map(|v| v.target(0, &[], None)).collect();
        let mut fitted: Vec<(f64, Pose)> = candidates
            .iter()
            .map(|c| {
                let r = fit::fit(self.model, shape, c, &targets, &self.opts.fit, false);
                (self.initial_score(&r.pose, &r.views), r.pose)
            })
            .collect();
        timings.local += t0.elapsed().as_secs_f64();
        fitted.sort_by(|a, b| a.0.total_cmp(&b.0));
        fitted.into_iter().map(|f| f.1).collect()
    }

    /// Silhouette XOR summed over the views, less (monocular) the facing bonus: how the
    /// initial candidates are ranked.
    fn initial_score(&self, pose: &Pose, views: &[ModelView]) -> f64 {
        let xor: usize = self
            .views
            .iter()
            .zip(views)
            .map(|(v, mv)| global::xor(mv.vis.covered().map(|(i, _)| i), &v.mattes[0]))
            .sum();
        let bonus = match self.views.as_slice() {
            [v] => init::facing_bonus(pose, &v.mattes[0]),
            _ => 0.0,
        };
        xor as f64 - bonus
    }
}

/// What a frame's refits are judged with: the frame, the shape, the features, whether the
/// smoothness prior holds a fit near its start, and the global score.
struct Refit<'a> {
    t: usize,
    shape: &'a [f64],
    obs: &'a [Vec<SurfaceObs>],
    anchored: bool,
    score: &'a dyn Fn(&Pose) -> f64,
}

/// Damping of a settled track's keyframe poses in the monocular shape step
/// ([`fit::shape_normal`]), in units of the frame-to-frame prior's weight: each pose moves
/// with the shape about as far as that prior lets a frame move from the one before. Held
/// fixed instead, the poses let the shape take only the changes they already fit, and the
/// body's proportions stayed near the mean's (walk 1: shins 4.6 px shorter than the truth's,
/// the knees straightened in stance to reach the ground). On 84 synthetic clips (walk / jog /
/// turn, seeds 1–28, 1.5 px matte noise) against the poses held: mean joint error 1.095 →
/// 1.003 % of the height (lower on 71), IoU against the true silhouette 0.9313 → 0.9349
/// (higher on 68), error jitter 1.123 → 1.111 px, but frames with IoU below 0.85 47 → 57; at
/// 0.5 / 2: 1.017 / 1.013 %, 0.9346 / 0.9346, 55 / 56 frames. Damped so in the first solve
/// too, from the first pass's poses: 1.005 %, 64 frames; at 2 there (or with 5 steps) walk
/// 10 was tracked as its depth mirror (8.8 %).
const SETTLED_POSE_DAMPING: f64 = 1.0;

/// Most rounds of the keyframe shape solve with calibrated views, and the largest step
/// (standard deviations) of any shape coefficient below which it has converged.
const SHAPE_ROUNDS: usize = 6;
const SHAPE_CONVERGED: f64 = 0.02;

/// Weight of a pin's squared residual in the global score, against XOR pixels.
const PIN_SCORE: f64 = 10.0;

/// The posed 3D point of surface point `o`.
fn surface_point(posed: &[[f32; 3]], o: &SurfaceObs) -> [f64; 3] {
    let mut p = [0.0; 3];
    for k in 0..3 {
        let v = posed[o.corners[k] as usize];
        (0..3).for_each(|c| p[c] += o.bary[k] * v[c] as f64);
    }
    p
}

/// The pins per view and frame index of a clip of `n` frames from `first_frame`, as surface
/// points (a triangle holding the vertex, with that corner's weight 1).
fn pins_by_frame(
    model: &BodyModel,
    pins: &[Pin],
    first_frame: i64,
    n: usize,
    views: usize,
) -> Result<Vec<Vec<Vec<SurfaceObs>>>, TrackerError> {
    let mut out = vec![vec![Vec::new(); n]; views];
    for (index, p) in pins.iter().enumerate() {
        let bad = |why: String| TrackerError::BadPin { index, why };
        let t = p.frame - first_frame;
        if t < 0 || t >= n as i64 {
            return Err(bad(format!("frame {} is outside the clip", p.frame)));
        }
        if p.view as usize >= views {
            return Err(bad(format!(
                "view {} (the clip has views 0 to {})",
                p.view,
                views - 1
            )));
        }
        if !p.image.iter().all(|v| v.is_finite()) {
            return Err(bad("the image point is not finite".into()));
        }
        if !model.triangles.iter().flatten().any(|&v| v == p.vertex) {
            return Err(bad(format!(
                "vertex {} is not on the model's surface",
                p.vertex
            )));
        }
        out[p.view as usize][t as usize].push(SurfaceObs {
            corners: [p.vertex; 3],
            bary: [1.0, 0.0, 0.0],
            target: p.image,
        });
    }
    Ok(out)
}

/// Facing directions tried in full at the first frame.
const INIT_CANDIDATES: usize = 4;

/// Levenberg-Marquardt iterations of a frame's refit from a fitted pose in the smoothing.
const REFIT_ITERATIONS: usize = 4;

/// Levenberg-Marquardt iterations of a keyframe's refit in each shape step of the shape
/// refinement. Its pose starts settled, or refitted at a shape one step away, and the step
/// moves it with the shape (the damped elimination); at 8 rounds, 2 in place of 4 gave the
/// same accuracy (42 clips, seeds 1–14: 0.874 % / 0.9372 against 0.871 % / 0.9367) with the
/// keyframe stage ⅔ the time.
const KEYFRAME_REFIT_ITERATIONS: usize = 2;

/// Frames a monocular clip whose first fit faces away is tracked both ways (as it faces and as
/// its depth mirror) before the better is kept, and the share by which the features must fit
/// the run facing away better for it to be kept: the evidence is weak (on synthetic jogs, walks
/// and turns, right turns-round won by 13–39 %, 9.6 % on the unit test's clip, and a wrong one
/// by 2.7 %), and ties go to facing the camera, as at the first frame. Over 12 frames a jog
/// (seed 1, 0.75 px matte noise) fitted its wrong run 6.4 % better, over 24 frames 21 % worse
/// (frames 6–12 favour the wrong run, 12–24 the right one by half).
const DEPTH_PROBE_FRAMES: usize = 24;
const DEPTH_SWITCH_MARGIN: f64 = 0.05;

/// Whether a run's [`Clip::depth_cost`] `a` beats its depth mirror's `b` by
/// [`DEPTH_SWITCH_MARGIN`]: the facing probe's and the turns test's rule.
fn clearly_lower(a: f64, b: f64) -> bool {
    a < (1.0 - DEPTH_SWITCH_MARGIN) * b
}

/// The upper median of some values (the middle one, or the upper of the two middle ones).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Keyframes spread evenly over the clip.
pub fn keyframes(n: usize, count: usize) -> Vec<usize> {
    let k = count.clamp(1, n.max(1));
    let mut v: Vec<usize> = (0..k).map(|i| (i * (n - 1)) / (k - 1).max(1)).collect();
    v.dedup();
    v
}

/// One calibrated view of a multi-view clip: frames, their mattes (the camera's image size)
/// and the camera.
pub struct CalibratedView<'a> {
    pub camera: Camera,
    pub frames: &'a [Gray],
    pub mattes: &'a [Mask],
}

/// Track a monocular clip: frames and their mattes (same size), numbered from `first_frame`.
/// The scaled orthographic camera is estimated from the first matte.
pub fn track(
    model: &BodyModel,
    frames: &[Gray],
    mattes: &[Mask],
    first_frame: i64,
    frame_rate: f64,
    opts: &TrackOptions,
    progress: Progress,
) -> Result<(Track, Timings), TrackerError> {
    check_view(frames, mattes)?;
    let mean_rest = model.rest_shape(&[]);
    let (cam, candidates) = init::initialise(model, &mean_rest, &mattes[0])
        .ok_or(TrackerError::EmptyMatte { index: 0 })?;
    let view = CalibratedView {
        camera: cam,
        frames,
        mattes,
    };
    run(
        model,
        &[view],
        candidates,
        first_frame,
        frame_rate,
        opts,
        progress,
    )
}

/// Track a calibrated multi-view clip (C ≥ 1 frame-synchronised views, one pose per frame in
/// world coordinates); frames are numbered from `first_frame`.
pub fn track_views(
    model: &BodyModel,
    views: &[CalibratedView],
    first_frame: i64,
    frame_rate: f64,
    opts: &TrackOptions,
    progress: Progress,
) -> Result<(Track, Timings), TrackerError> {
    if views.is_empty() {
        return Err(TrackerError::NoFrames);
    }
    for (v, view) in views.iter().enumerate() {
        let bad = |why: String| TrackerError::BadView { view: v, why };
        if let Some(why) = view.camera.problem() {
            return Err(bad(why));
        }
        if view.frames.len() != views[0].frames.len() {
            return Err(bad(format!(
                "{} frames, view 0 has {}",
                view.frames.len(),
                views[0].frames.len()
            )));
        }
        check_view(view.frames, view.mattes).map_err(|e| e.in_view(v))?;
        let [w, h] = view.camera.image_size();
        let f = &view.frames[0];
        if [f.width, f.height] != [w as usize, h as usize] {
            return Err(bad(format!(
                "frames are {}×{}, the camera expects {w}×{h}",
                f.width, f.height
            )));
        }
    }
    let mean_rest = model.rest_shape(&[]);
    let cams: Vec<&Camera> = views.iter().map(|v| &v.camera).collect();
    let first: Vec<&Mask> = views.iter().map(|v| &v.mattes[0]).collect();
    let candidates = init::initialise_calibrated(model, &mean_rest, &cams, &first)
        .ok_or(TrackerError::EmptyMatte { index: 0 })?;
    run(
        model,
        views,
        candidates,
        first_frame,
        frame_rate,
        opts,
        progress,
    )
}

/// Why one view's frames and mattes cannot be tracked.
fn check_view(frames: &[Gray], mattes: &[Mask]) -> Result<(), TrackerError> {
    let n = frames.len();
    if n == 0 || mattes.len() != n {
        return Err(TrackerError::NoFrames);
    }
    let (w, h) = (frames[0].width, frames[0].height);
    for (i, (f, m)) in frames.iter().zip(mattes).enumerate() {
        if f.width != w || f.height != h || m.width != w || m.height != h {
            return Err(TrackerError::SizeMismatch { index: i });
        }
        if m.area() == 0 {
            return Err(TrackerError::EmptyMatte { index: i });
        }
    }
    Ok(())
}

/// The tracker proper, from candidate poses of the first frame (best first).
fn run(
    model: &BodyModel,
    inputs: &[CalibratedView],
    candidates: Vec<Pose>,
    first_frame: i64,
    frame_rate: f64,
    opts: &TrackOptions,
    progress: Progress,
) -> Result<(Track, Timings), TrackerError> {
    let n = inputs[0].frames.len();
    let mut timings = Timings::default();
    if !progress("features", 0, 1) {
        return Err(TrackerError::Aborted);
    }
    let pins = pins_by_frame(model, &opts.pins, first_frame, n, inputs.len())?;
    let t0 = Instant::now();
    let views: Vec<View> = inputs
        .iter()
        .zip(pins)
        .map(|(v, p)| View::new(v.camera.clone(), v.frames, v.mattes, p))
        .collect();
    timings.features = t0.elapsed().as_secs_f64();
    let clip = Clip {
        model,
        views,
        splits: silhouette::splits(model),
        opts,
        anchor_first: false,
    };
    // The best few facing directions, each fitted locally and globally; the lowest XOR wins.
    // Calibrated views first refit every candidate locally and keep the best few of those.
    let mean = vec![0.0; model.shape_count()];
    let candidates = if inputs.len() > 1 {
        clip.refit_candidates(&mean, candidates, &mut timings)
    } else {
        candidates
    };
    // The candidates are independent: fitted side by side.
    use rayon::prelude::*;
    let t0 = Instant::now();
    let (scored, times): (Vec<(f64, Pose)>, Vec<Timings>) = candidates
        [..candidates.len().min(INIT_CANDIDATES)]
        .par_iter()
        .map(|c| {
            let mut times = Timings::default();
            let f = clip.fit_frame(0, &mean, c, None, &mut times);
            ((clip.initial_score(&f.pose, &f.views), f.pose), times)
        })
        .unzip();
    timings.add_side_by_side(times, t0.elapsed().as_secs_f64());
    let pose0 = scored
        .into_iter()
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|b| b.1)
        .ok_or(TrackerError::EmptyMatte { index: 0 })?;
    let start = clip.resolve_depth(&mean, &pose0, progress, &mut timings)?;
    let first = clip.pass_from(
        &mean,
        start,
        &pose0,
        n,
        false,
        progress,
        "initial pass",
        &mut timings,
    )?;
    let shape = if opts.solve_shape {
        let mut poses: Vec<Pose> = first.iter().map(|f| f.pose).collect();
        let keys = keyframes(n, opts.keyframes);
        clip.solve_shape(&mut poses, &keys, &mean, false, progress, &mut timings)?
    } else {
        mean
    };
    let mut fits = clip.pass(&shape, &first[0].pose, progress, "frames", &mut timings)?;
    let repairs = opts.repair && inputs.len() == 1;
    if repairs {
        fits = clip.repair(&shape, fits, Stretches::Pass, progress, &mut timings)?;
    }
    if opts.turns {
        let passed: Vec<Pose> = fits.iter().map(|f| f.pose).collect();
        fits = clip.resolve_turns(&shape, fits, progress, &mut timings)?;
        // A stretch taken from its mirror's run is repaired as the pass was.
        if repairs && fits.iter().zip(&passed).any(|(f, p)| f.pose != *p) {
            fits = clip.repair(&shape, fits, Stretches::Pass, progress, &mut timings)?;
        }
    }
    clip.settle(&shape, &mut fits, true, progress, &mut timings)?;
    if inputs.len() == 1 {
        let mut whole = WholeClip::new(&clip, &shape);
        if opts.unfold_elbows {
            fits = whole.unfold_elbows(fits, progress, &mut timings)?;
        }
        if opts.face_forward {
            fits = whole.face_forward(fits, progress, &mut timings)?;
        }
    }
    let (shape, shares) = clip.refine_shape(shape, &mut fits, progress, &mut timings)?;
    // The refined track's bad stretches are repaired as the pass's were, at its final shape,
    // and the track settled again (at the refinement's shares) where that changed it:
    // settling and the refinement can leave frames well off their mattes, which a backward
    // run from the good frame after them mends. The pass's jumps are not stretches here:
    // their frames have been settled and refined since (with them, re-tracked on a 24-frame
    // walk of `bench track`: +0.04 s per frame). On 84 synthetic clips (walk / jog / turn,
    // seeds 1–28, 48 frames, 1.5 px matte noise): mean joint error 0.893 → 0.877 % of the
    // height, IoU against the true silhouette 0.9464 → 0.9470, error jitter 1.180 → 1.071
    // px, frames below 0.85 5 → 4 (with the jumps 0.875 %, 0.9471, 1.068 px, 4; settled at
    // the full weight 0.878 %, 0.9462, 1.019 px, 7). Its stretches are widened over the
    // frames around them that still fit worse than usual (`Stretches::Settled`): 0.877 →
    // 0.849 %, 0.9470 → 0.9478, 1.071 → 1.064 px, 4 → 0 frames (the stretch's end only:
    // 0.855 %, 0.9477, 1.114 px, 0).
    if repairs {
        let refined: Vec<Pose> = fits.iter().map(|f| f.pose).collect();
        fits = clip.repair(&shape, fits, Stretches::Settled, progress, &mut timings)?;
        if fits.iter().zip(&refined).any(|(f, p)| f.pose != *p) {
            let shares = shares.as_deref();
            clip.settle_weighted(&shape, &mut fits, true, shares, progress, &mut timings)?;
        }
    }
    let settled = clip.settles(fits.len());
    clip.smooth(&shape, &mut fits, settled, progress, &mut timings)?;
    let cams = clip.views.iter().map(|v| v.cam.clone()).collect();
    let mut track = Track::new(model.hash(), cams, shape, frame_rate);
    track.first_frame = first_frame;
    track.pins = opts.pins.clone();
    track.last_frame = first_frame + n as i64 - 1;
    track.frames = fits
        .iter()
        .enumerate()
        .map(|(t, f)| clip.frame_track(t, f, first_frame + t as i64))
        .collect();
    Ok((track, timings))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::skeleton::JOINT_COUNT;
    use crate::synth::{motion::Motion, Scene, SynthOptions};

    /// Work run side by side shares its wall time out by each stage's share of the summed times.
    #[test]
    fn side_by_side_timings_share_out_the_wall_time() {
        let a = Timings {
            local: 3.0,
            global: 1.0,
            ..Timings::default()
        };
        let b = Timings {
            local: 1.0,
            repair: 1.0,
            ..Timings::default()
        };
        let mut t = Timings {
            local: 0.5,
            ..Timings::default()
        };
        t.add_side_by_side([a, b], 3.0);
        assert_eq!((t.local, t.global, t.repair), (0.5 + 2.0, 0.5, 0.5));
        t.add_side_by_side([Timings::default()], 1.0);
        assert_eq!(t.local, 2.5);
    }

    /// A monocular jog (seed 1, 640×360, 54° from facing the camera) started from the depth
    /// mirror of its true first pose (the same silhouette, facing away) comes out of the probe
    /// facing the true way, told by the features alone: without it, the mirror's start is kept
    /// at about 10 % of the height of mean joint error. At 1.5 and 0.75 px of matte noise, with
    /// the mean shape the tracker probes with. (From this exact mirror a 12-frame probe turns
    /// it round too; from the first frame's fit at 0.75 px, in `bodyreshape track`, it did
    /// not.) Started from the truth, which faces the camera, there is nothing to probe.
    #[test]
    fn the_features_turn_a_clip_started_facing_away_round() {
        let model = crate::model::committed();
        let (w, h, n) = (640, 360, 2 * DEPTH_PROBE_FRAMES);
        // The tracker probes with the mean shape, before the shape is solved.
        let mean = vec![0.0; model.shape_count()];
        let fitted = model.rest_shape(&mean);
        for mask_noise in [1.5, 0.75] {
            let synth = SynthOptions {
                motion: Motion::Jog,
                frames: n,
                width: w,
                height: h,
                mask_noise,
                ..Default::default()
            };
            let scene = Scene::new(model, &synth).unwrap();
            let inputs = testing::Inputs::new(&scene);
            let (clip, cam) = (inputs.clip(model), &inputs.cam);
            let rest = model.rest_shape(&scene.shape);
            let height = init::matte_extent(&inputs.mattes[0])
                .map(|(b, _)| b[3] - b[1])
                .unwrap();
            // Mean 2D joint error of a run against the truth, % of the body's height.
            let error = |run: &[FrameFit]| {
                let mut sum = 0.0;
                for (t, f) in run.iter().enumerate() {
                    let mut scratch = Vec::new();
                    let got = model.pose_rest(&f.pose, &fitted, &mut scratch);
                    let want = model.pose_rest(&scene.pose(t), &rest, &mut scratch);
                    for (a, b) in got.iter().zip(&want) {
                        let (a, b) = (cam.project(*a), cam.project(*b));
                        sum += (a[0] - b[0]).hypot(a[1] - b[1]);
                    }
                }
                100.0 * sum / (run.len() * JOINT_COUNT) as f64 / height
            };
            let truth = scene.pose(0);
            let mut timings = Timings::default();
            let go = |_: &str, _: usize, _: usize| true;
            let kept = clip.resolve_depth(&mean, &truth, &go, &mut timings);
            assert!(kept.unwrap().is_empty());
            let mirror = init::depth_mirror(&rest, &truth);
            let run = clip
                .resolve_depth(&mean, &mirror, &go, &mut timings)
                .unwrap();
            assert_eq!(run.len(), DEPTH_PROBE_FRAMES);
            let e = error(&run);
            println!("{mask_noise} px matte noise, started from the depth mirror: mean joint error {e:.2} % of height");
            assert!(
                e < 5.0,
                "{mask_noise} px matte noise, started from the depth mirror: {e:.2} % of height"
            );
        }
    }
}
