//! Re-tracking part of a monocular track from a frame, forward or backward, or between two
//! frames, as the user does after pinning a frame where the automatic fit went wrong: the pose
//! at the start frame is refitted with its pins, then each following frame (in the chosen
//! direction) is fitted from its predecessor. The shape and the camera stay the track's;
//! frames outside keep their poses. Backward runs the forward machinery (KLT features
//! included) on the reversed frames; between runs both ways and blends them. The re-tracked
//! frames are then smoothed as a track is ([`TrackOptions::smoothing`], `smooth_fit`: filter,
//! refit against the images, filter), from themselves only; they are not settled.

use super::{
    fit, pins_by_frame, silhouette, smooth, Clip, FrameFit, Progress, Timings, TrackOptions,
    TrackerError, View,
};
use crate::camera::Camera;
use crate::model::{BodyModel, Pose};
use crate::track::{image::Gray, mask::Mask};
use crate::trackfile::{FrameTrack, Pin, Track};

/// Which way a re-track runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// From the first frame towards later frames.
    Forward,
    /// From the last frame towards earlier frames.
    Backward,
    /// Both, blended: each frame leans on the run from its nearer end.
    Between,
}

/// Two runs of [`Direction::Between`] whose poses' joints project further apart than this
/// (pixels, mean) disagree (a limb pair crossed in one of them): the frame takes the better
/// fitting run's pose instead of a blend.
const AGREE_PX: f64 = 3.0;

/// Re-track `track` (one view) over `frames` and `mattes`, given in clip order and numbered
/// from `first_frame`: forward from the first of them, backward from the last, or between
/// the two. The start frames must be frames of `track`. `opts.pins` are all the track's pins:
/// those in the re-tracked frames are fitted, and all are kept in the result.
#[allow(clippy::too_many_arguments)]
pub fn retrack(
    model: &BodyModel,
    track: &Track,
    frames: &[Gray],
    mattes: &[Mask],
    first_frame: i64,
    direction: Direction,
    opts: &TrackOptions,
    progress: Progress,
) -> Result<(Track, Timings), TrackerError> {
    super::check_view(frames, mattes)?;
    let bad = |why: String| TrackerError::Retrack { why };
    let [cam] = track.views.as_slice() else {
        return Err(bad(format!(
            "the track has {} views; re-tracking takes one",
            track.views.len()
        )));
    };
    let size = [frames[0].width as u32, frames[0].height as u32];
    if cam.image_size() != size {
        return Err(bad(format!(
            "the frames are {}×{} but the track's camera is {}×{}",
            size[0],
            size[1],
            cam.image_size()[0],
            cam.image_size()[1]
        )));
    }
    let mut timings = Timings::default();
    let run = Run {
        model,
        track,
        frames,
        first_frame,
        opts,
        progress,
    };
    // A backward run tracks the frames reversed.
    let reversed = || -> (Vec<Gray>, Vec<Mask>) {
        (
            frames.iter().rev().cloned().collect(),
            mattes.iter().rev().cloned().collect(),
        )
    };
    // The fitted frames, and the forward run's clip where there is one (the smoothing's).
    let (fitted, forward) = match direction {
        Direction::Backward => {
            let (frames, mattes) = reversed();
            let clip = run.clip(Direction::Backward, &frames, &mattes, &mut timings)?;
            let b = run.one_way(&clip, Direction::Backward, "frames", &mut timings)?;
            (b, None)
        }
        Direction::Between if frames.len() > 1 => {
            let clip = run.clip(Direction::Forward, frames, mattes, &mut timings)?;
            let f = run.one_way(&clip, Direction::Forward, "forward", &mut timings)?;
            let (frames, mattes) = reversed();
            let back = run.clip(Direction::Backward, &frames, &mattes, &mut timings)?;
            let b = run.one_way(&back, Direction::Backward, "backward", &mut timings)?;
            (blend_runs(model, cam, &track.shape, f, b), Some(clip))
        }
        _ => {
            let clip = run.clip(Direction::Forward, frames, mattes, &mut timings)?;
            let f = run.one_way(&clip, Direction::Forward, "frames", &mut timings)?;
            (f, Some(clip))
        }
    };
    let fitted = if smooth::smooths(opts.smoothing) {
        let clip = match forward {
            Some(clip) => clip,
            None => run.clip(Direction::Forward, frames, mattes, &mut timings)?,
        };
        run.smoothed(&clip, fitted, &mut timings)?
    } else {
        fitted
    };
    let mut out = track.clone();
    out.pins = opts.pins.clone();
    for ft in fitted {
        match out.frames.binary_search_by_key(&ft.frame, |f| f.frame) {
            Ok(i) => out.frames[i] = ft,
            Err(i) => out.frames.insert(i, ft),
        }
    }
    let last = first_frame + frames.len() as i64 - 1;
    out.first_frame = out.first_frame.min(first_frame);
    out.last_frame = out.last_frame.max(last);
    Ok((out, timings))
}

/// What a re-track runs over.
struct Run<'a> {
    model: &'a BodyModel,
    track: &'a Track,
    frames: &'a [Gray],
    first_frame: i64,
    opts: &'a TrackOptions,
    progress: Progress<'a>,
}

impl Run<'_> {
    /// One pass of `clip` (the frames in tracking order, [`Run::clip`]) from the first frame
    /// forward or from the last backward; the fitted frames in clip order.
    fn one_way(
        &self,
        clip: &Clip,
        direction: Direction,
        stage: &str,
        timings: &mut Timings,
    ) -> Result<Vec<FrameTrack>, TrackerError> {
        let n = self.frames.len();
        // Tracking order: index k is clip frame `number(k)`.
        let number = |k: usize| match direction {
            Direction::Backward => self.first_frame + (n - 1 - k) as i64,
            _ => self.first_frame + k as i64,
        };
        let from = number(0);
        let start = self
            .track
            .frame(from)
            .ok_or_else(|| TrackerError::Retrack {
                why: format!("frame {from} is not in the track: track it first"),
            })?
            .pose;
        let fits = clip.pass(&self.track.shape, &start, self.progress, stage, timings)?;
        let mut out: Vec<FrameTrack> = fits
            .iter()
            .enumerate()
            .map(|(k, f)| clip.frame_track(k, f, number(k)))
            .collect();
        out.sort_by_key(|f| f.frame);
        Ok(out)
    }

    /// The re-tracked frames `frames` and `mattes`, in the tracking order of `direction`
    /// (reversed backward), as a clip with their pins; its features count in `timings`.
    fn clip<'b>(
        &'b self,
        direction: Direction,
        frames: &[Gray],
        mattes: &'b [Mask],
        timings: &mut Timings,
    ) -> Result<Clip<'b>, TrackerError> {
        let (model, opts, n) = (self.model, self.opts, frames.len());
        let t0 = std::time::Instant::now();
        // Tracking index of clip frame `frame`, if re-tracked.
        let tracking_index = |frame: i64| {
            let k = match direction {
                Direction::Backward => self.first_frame + n as i64 - 1 - frame,
                _ => frame - self.first_frame,
            };
            (0..n as i64).contains(&k).then_some(k as usize)
        };
        // The pins of the re-tracked frames, renumbered by tracking index (errors name the
        // track's own pin index).
        let (index, pins): (Vec<usize>, Vec<Pin>) = opts
            .pins
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let k = tracking_index(p.frame)?;
                Some((
                    i,
                    Pin {
                        frame: k as i64,
                        ..*p
                    },
                ))
            })
            .unzip();
        let pins = pins_by_frame(model, &pins, 0, n, 1).map_err(|e| match e {
            TrackerError::BadPin { index: i, why } => TrackerError::BadPin {
                index: index[i],
                why,
            },
            e => e,
        })?;
        let clip = Clip {
            model,
            views: pins
                .into_iter()
                .map(|p| View::new(self.track.views[0].clone(), frames, mattes, p))
                .collect(),
            splits: silhouette::splits(model),
            opts,
            anchor_first: true,
        };
        timings.features += t0.elapsed().as_secs_f64();
        Ok(clip)
    }

    /// The re-tracked frames `fitted` (clip order) smoothed as `Clip::smooth` smooths a track,
    /// with their forward clip `clip`.
    fn smoothed(
        &self,
        clip: &Clip,
        mut fitted: Vec<FrameTrack>,
        timings: &mut Timings,
    ) -> Result<Vec<FrameTrack>, TrackerError> {
        use rayon::prelude::*;
        let shape = &self.track.shape;
        let rest = self.model.rest_shape(shape);
        let cam = &self.track.views[0];
        // A frame's silhouette gives the next frame's features their surface points; the
        // refit renders and scores each frame anew.
        let mut fits: Vec<FrameFit> = fitted
            .par_iter()
            .map(|f| FrameFit {
                pose: f.pose,
                error: f.views[0].fit_error,
                views: vec![fit::model_view(self.model, &rest, &f.pose, cam)],
                relabelled: Vec::new(),
            })
            .collect();
        clip.smooth(shape, &mut fits, false, self.progress, timings)?;
        for (k, (ft, f)) in fitted.iter_mut().zip(&fits).enumerate() {
            *ft = clip.frame_track(k, f, ft.frame);
        }
        Ok(fitted)
    }
}

/// The frames of a between re-track from its forward and backward runs (clip order): a blend
/// weighted towards the run from the nearer end where the runs agree, else the better fit.
fn blend_runs(
    model: &BodyModel,
    cam: &Camera,
    shape: &[f64],
    forward: Vec<FrameTrack>,
    backward: Vec<FrameTrack>,
) -> Vec<FrameTrack> {
    let n = forward.len();
    let joints = |p: &Pose| -> Vec<[f64; 3]> {
        model
            .pose(p, shape)
            .joints
            .iter()
            .map(|&j| cam.project(j))
            .collect()
    };
    forward
        .into_iter()
        .zip(backward)
        .enumerate()
        .map(|(k, (f, b))| {
            let w = k as f64 / (n - 1) as f64;
            let (jf, jb) = (joints(&f.pose), joints(&b.pose));
            let apart = jf
                .iter()
                .zip(&jb)
                .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
                .sum::<f64>()
                / jf.len() as f64;
            let error = |t: &FrameTrack| t.views.iter().map(|v| v.fit_error).sum::<f64>();
            if apart <= AGREE_PX {
                let views = if w < 0.5 { f.views } else { b.views };
                FrameTrack {
                    frame: f.frame,
                    pose: smooth::blend(&f.pose, &b.pose, w),
                    views,
                }
            } else if error(&b) < error(&f) {
                b
            } else {
                f
            }
        })
        .collect()
}
