//! The body tracker (paper §4.2): feature trajectories for the whole clip, automatic
//! initialisation from the matte, shape and pose solved together on keyframes, then the pose of
//! every frame with the shape fixed — each frame by local Levenberg-Marquardt from the previous
//! one and, for sub-chains that stay wrong, a particle search scored by silhouette XOR.

pub mod fit;
pub mod global;
pub mod image;
pub mod init;
pub mod kinematics;
pub mod klt;
pub mod mask;
pub mod silhouette;
pub mod smooth;

use crate::camera::Camera;
use crate::model::{BodyModel, Pose};
use crate::render::{self, NO_TRIANGLE};
use crate::trackfile::{FrameTrack, Pin, Track, ViewFit};
use fit::{FitSettings, FrameTarget, ModelView, SurfaceObs};
use image::Gray;
use mask::Mask;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct TrackOptions {
    /// Frames the shape is solved on (about 20 in the paper).
    pub keyframes: usize,
    pub fit: FitSettings,
    /// Particles per sub-chain search.
    pub particles: usize,
    /// Mean contour error (pixels) of a sub-chain above which it is searched globally.
    pub chain_threshold: f64,
    /// How much better (share of the matte area, in score units) a left/right swap must be.
    pub swap_margin: f64,
    pub solve_shape: bool,
    /// The user's pins (a model vertex ↔ an image point at a frame; view 0); they are kept in
    /// the track file.
    pub pins: Vec<Pin>,
}

impl Default for TrackOptions {
    fn default() -> Self {
        TrackOptions {
            keyframes: 20,
            fit: FitSettings::default(),
            particles: 40,
            chain_threshold: 2.0,
            swap_margin: 0.01,
            solve_shape: true,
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
}

/// Progress callback: (stage, done, total) → keep going?
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) -> bool + Sync);

struct Clip<'a> {
    model: &'a BodyModel,
    mattes: &'a [Mask],
    contours: Vec<Vec<usize>>,
    /// Matte centroids (pixels).
    centroids: Vec<[f64; 2]>,
    /// Pins per frame, as surface points.
    pins: Vec<Vec<SurfaceObs>>,
    features: Vec<klt::FrameFeatures>,
    splits: Vec<silhouette::ChainSplit>,
    cam: Camera,
    opts: &'a TrackOptions,
}

struct FrameFit {
    pose: Pose,
    error: f64,
    view: ModelView,
}

impl Clip<'_> {
    /// Surface points under the features of frame t−1 that were tracked into frame t.
    fn observations(&self, t: usize, prev: &ModelView) -> Vec<SurfaceObs> {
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
                let i = y * w + x;
                let tri = prev.vis.triangle(i);
                (tri != NO_TRIANGLE).then(|| {
                    let [b1, b2] = prev.vis.bary(i).map(|b| b as f64);
                    SurfaceObs {
                        triangle: tri,
                        bary: [1.0 - b1 - b2, b1, b2],
                        target: [q[0] as f64 + 0.5, q[1] as f64 + 0.5],
                    }
                })
            })
            .collect()
    }

    /// Global score of a pose: silhouette XOR (pixels) plus the robust feature residuals
    /// (pixels², each capped at 25) plus the pins' residuals (pixels², ×[`PIN_SCORE`]).
    /// `fixed`: a chain search's fixed part, used when the pose moves only that chain.
    fn global_score(
        &self,
        rest: &crate::model::RestShape,
        pose: &Pose,
        t: usize,
        obs: &[SurfaceObs],
        fixed: Option<&silhouette::FixedPart>,
    ) -> f64 {
        let mut posed = Vec::new();
        self.model.pose_rest(pose, rest, &mut posed);
        let xor = match fixed {
            Some(f) if f.applies(pose) => f.xor(&posed, &self.cam, &self.mattes[t]),
            _ => {
                let silhouette = fit::coverage(self.model, &posed, &self.cam);
                global::xor(silhouette.covered(), &self.mattes[t])
            }
        };
        let features: f64 = obs
            .iter()
            .map(|o| {
                let uv = self.cam.project(surface_point(self.model, &posed, o));
                ((uv[0] - o.target[0]).powi(2) + (uv[1] - o.target[1]).powi(2)).min(25.0)
            })
            .sum();
        let pins: f64 = self.pins[t]
            .iter()
            .map(|o| {
                let uv = self.cam.project(surface_point(self.model, &posed, o));
                (uv[0] - o.target[0]).powi(2) + (uv[1] - o.target[1]).powi(2)
            })
            .sum();
        xor as f64 + features + PIN_SCORE * pins
    }

    /// Local fit, then a particle search on sub-chains that stay wrong, then a local refit.
    /// `prev`: the previous frame's model view, when there is one; `start` is then the pose
    /// predicted for this frame and anchors the smoothness prior.
    fn fit_frame(
        &self,
        t: usize,
        shape: &[f64],
        start: &Pose,
        prev: Option<&ModelView>,
        timings: &mut Timings,
    ) -> FrameFit {
        let obs = prev.map(|v| self.observations(t, v)).unwrap_or_default();
        let target = FrameTarget {
            matte: &self.mattes[t],
            contour: &self.contours[t],
            features: &obs,
            pins: &self.pins[t],
            previous: prev.map(|_| start),
        };
        let t0 = Instant::now();
        let mut r = fit::fit(
            self.model,
            shape,
            start,
            &self.cam,
            &target,
            &self.opts.fit,
            false,
        );
        timings.local += t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let errors = global::chain_errors(self.model, &r.view, &self.mattes[t]);
        let rest = self.model.rest_shape(shape);
        let score = |p: &Pose| self.global_score(&rest, p, t, &obs, None);
        // Limbs do not swap between frames: a swap must win clearly.
        let margin = self.opts.swap_margin * self.mattes[t].area() as f64;
        let mut pose = r.pose;
        let mut best = score(&pose);
        let start_score = best;
        for (c, e) in errors.iter().enumerate() {
            // Limbs that stay wrong get a particle search; a limb pair is always tested for
            // a crossing-over swap (alike in silhouette, told apart by the features).
            let (p, x) = if *e > self.opts.chain_threshold {
                let mut posed = Vec::new();
                self.model.pose_rest(&pose, &rest, &mut posed);
                let fixed = silhouette::FixedPart::new(
                    &self.splits[c],
                    &pose,
                    &posed,
                    &self.cam,
                    &self.mattes[t],
                );
                let score = |p: &Pose| self.global_score(&rest, p, t, &obs, Some(&fixed));
                global::search_chain(&pose, c, self.opts.particles, t as u64, margin, &score)
            } else {
                match global::swapped(&pose, c) {
                    Some(p) if !obs.is_empty() => {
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
            r = fit::fit(
                self.model,
                shape,
                &pose,
                &self.cam,
                &target,
                &self.opts.fit,
                false,
            );
            timings.local += t2.elapsed().as_secs_f64();
        }
        FrameFit {
            pose: r.pose,
            error: r.error,
            view: r.view,
        }
    }

    /// The predicted pose with its image-plane root motion taken from the matte's centroid
    /// shift since the previous frame (robust to a panning camera and sudden moves, which a
    /// constant-velocity guess is not); orthographic views only.
    fn follow_matte(&self, t: usize, predicted: &Pose, previous: &Pose) -> Pose {
        let Camera::ScaledOrthographic { scale, .. } = self.cam else {
            return *predicted;
        };
        let (a, b) = (self.centroids[t - 1], self.centroids[t]);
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
        let n = self.mattes.len();
        let mut out: Vec<FrameFit> = Vec::with_capacity(n);
        for t in 0..n {
            if !progress(stage, t, n) {
                return Err(TrackerError::Aborted);
            }
            let start = match t {
                0 => *first,
                1 => self.follow_matte(t, &out[0].pose, &out[0].pose),
                _ => {
                    let p = kinematics::predict(&out[t - 2].pose, &out[t - 1].pose, 0.5);
                    self.follow_matte(t, &p, &out[t - 1].pose)
                }
            };
            let prev = out.last().map(|f| &f.view);
            let f = self.fit_frame(t, shape, &start, prev, timings);
            out.push(f);
        }
        progress(stage, n, n);
        Ok(out)
    }

    /// Shape and pose together on keyframes (block coordinate descent: poses, then a
    /// Gauss-Newton step on the shape over all keyframes, with the Mahalanobis prior).
    fn solve_shape(
        &self,
        poses: &mut [Pose],
        keys: &[usize],
        progress: Progress,
        timings: &mut Timings,
    ) -> Result<Vec<f64>, TrackerError> {
        let m = self.model.shape_count();
        let mut shape = vec![0.0; m];
        let s = &self.opts.fit;
        for round in 0..3 {
            if !progress("keyframes", round, 3) {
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
                    let target = FrameTarget {
                        matte: &self.mattes[k],
                        contour: &self.contours[k],
                        features: &[],
                        pins: &self.pins[k],
                        previous: None,
                    };
                    let pose =
                        fit::fit(self.model, &shape, &poses[k], &self.cam, &target, s, false).pose;
                    let (hk, gk, _) =
                        fit::shape_normal(self.model, &shape, &pose, &self.cam, &target, s);
                    (pose, hk, gk)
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
            if let Some(step) = h.cholesky().map(|c| c.solve(&(-g))) {
                for (l, d) in shape.iter_mut().zip(step.iter()) {
                    *l = (*l + d).clamp(-3.0, 3.0);
                }
            }
            timings.keyframes += t0.elapsed().as_secs_f64();
        }
        progress("keyframes", 3, 3);
        Ok(shape)
    }
}

/// Weight of a pin's squared residual in the global score, against XOR pixels.
const PIN_SCORE: f64 = 10.0;

/// The posed 3D point of surface point `o`.
fn surface_point(model: &BodyModel, posed: &[[f32; 3]], o: &SurfaceObs) -> [f64; 3] {
    let tri = model.triangles[o.triangle as usize];
    let mut p = [0.0; 3];
    for k in 0..3 {
        let v = posed[tri[k] as usize];
        (0..3).for_each(|c| p[c] += o.bary[k] * v[c] as f64);
    }
    p
}

/// The pins per frame index of a clip of `n` frames from `first_frame`, as surface points (a
/// triangle holding the vertex, with that corner's weight 1).
fn pins_by_frame(
    model: &BodyModel,
    pins: &[Pin],
    first_frame: i64,
    n: usize,
) -> Result<Vec<Vec<SurfaceObs>>, TrackerError> {
    let mut out = vec![Vec::new(); n];
    for (index, p) in pins.iter().enumerate() {
        let bad = |why: String| TrackerError::BadPin { index, why };
        let t = p.frame - first_frame;
        if t < 0 || t >= n as i64 {
            return Err(bad(format!("frame {} is outside the clip", p.frame)));
        }
        if p.view != 0 {
            return Err(bad(format!(
                "view {} (monocular tracking has view 0)",
                p.view
            )));
        }
        if !p.image.iter().all(|v| v.is_finite()) {
            return Err(bad("the image point is not finite".into()));
        }
        let (triangle, corner) = model
            .triangles
            .iter()
            .enumerate()
            .find_map(|(i, tri)| tri.iter().position(|&v| v == p.vertex).map(|c| (i, c)))
            .ok_or_else(|| bad(format!("vertex {} is not on the model's surface", p.vertex)))?;
        let mut bary = [0.0; 3];
        bary[corner] = 1.0;
        out[t as usize].push(SurfaceObs {
            triangle: triangle as u32,
            bary,
            target: p.image,
        });
    }
    Ok(out)
}

/// Facing directions tried in full at the first frame.
const INIT_CANDIDATES: usize = 4;

/// Keyframes spread evenly over the clip.
pub fn keyframes(n: usize, count: usize) -> Vec<usize> {
    let k = count.clamp(1, n.max(1));
    let mut v: Vec<usize> = (0..k).map(|i| (i * (n - 1)) / (k - 1).max(1)).collect();
    v.dedup();
    v
}

/// Track a monocular clip: frames and their mattes (same size), numbered from `first_frame`.
pub fn track(
    model: &BodyModel,
    frames: &[Gray],
    mattes: &[Mask],
    first_frame: i64,
    frame_rate: f64,
    opts: &TrackOptions,
    progress: Progress,
) -> Result<(Track, Timings), TrackerError> {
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
    let mut timings = Timings::default();
    if !progress("features", 0, 1) {
        return Err(TrackerError::Aborted);
    }
    let t0 = Instant::now();
    let features = klt::trajectories(frames, mattes);
    timings.features = t0.elapsed().as_secs_f64();
    let mean_rest = model.rest_shape(&[]);
    let (cam, candidates) = init::initialise(model, &mean_rest, &mattes[0])
        .ok_or(TrackerError::EmptyMatte { index: 0 })?;
    let clip = Clip {
        model,
        mattes,
        contours: mattes.iter().map(|m| m.contour()).collect(),
        centroids: mattes
            .iter()
            .map(|m| init::matte_extent(m).map_or([0.0; 2], |e| e.1))
            .collect(),
        features,
        splits: silhouette::splits(model),
        pins: pins_by_frame(model, &opts.pins, first_frame, n)?,
        cam,
        opts,
    };
    // The best few facing directions, each fitted locally and globally; the lowest XOR wins.
    let mean_shape = vec![0.0; model.shape_count()];
    let pose0 = candidates
        .iter()
        .take(INIT_CANDIDATES)
        .map(|c| {
            let f = clip.fit_frame(0, &mean_shape, c, None, &mut timings);
            let covered = f.view.vis.covered().map(|(i, _)| i);
            let score =
                global::xor(covered, &mattes[0]) as f64 - init::facing_bonus(&f.pose, &mattes[0]);
            (score, f.pose)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|b| b.1)
        .ok_or(TrackerError::EmptyMatte { index: 0 })?;
    let mean = vec![0.0; model.shape_count()];
    let first = clip.pass(&mean, &pose0, progress, "initial pass", &mut timings)?;
    let shape = if opts.solve_shape {
        let mut poses: Vec<Pose> = first.iter().map(|f| f.pose).collect();
        let keys = keyframes(n, opts.keyframes);
        clip.solve_shape(&mut poses, &keys, progress, &mut timings)?
    } else {
        mean
    };
    let fits = clip.pass(&shape, &first[0].pose, progress, "frames", &mut timings)?;
    let mut track = Track::new(
        model.hash(),
        vec![clip.cam.clone()],
        shape.clone(),
        frame_rate,
    );
    track.first_frame = first_frame;
    track.pins = opts.pins.clone();
    track.last_frame = first_frame + n as i64 - 1;
    track.frames = fits
        .iter()
        .enumerate()
        .map(|(t, f)| {
            let iou = render::iou(
                &f.view.vis.mask(),
                &mattes[t]
                    .inside
                    .iter()
                    .map(|&b| b as u8)
                    .collect::<Vec<_>>(),
            );
            FrameTrack {
                frame: first_frame + t as i64,
                pose: f.pose,
                views: vec![ViewFit {
                    fit_error: f.error,
                    confident: f.error < 3.0 && iou > 0.85,
                }],
            }
        })
        .collect();
    Ok((track, timings))
}
