//! Re-tracking part of a monocular track from a frame, forward or backward, as the user does
//! after pinning a frame where the automatic fit went wrong: the pose at that frame is refitted
//! with its pins, then each following frame (in the chosen direction) is fitted from its
//! predecessor. The shape and the camera stay the track's; frames on the other side keep their
//! poses. Backward runs the forward machinery (KLT features included) on the reversed frames.

use super::{pins_by_frame, silhouette, Clip, Progress, Timings, TrackOptions, TrackerError, View};
use crate::model::BodyModel;
use crate::track::{image::Gray, mask::Mask};
use crate::trackfile::{Pin, Track};

/// Which way a re-track runs from its start frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Towards later frames.
    Forward,
    /// Towards earlier frames.
    Backward,
}

/// Re-track `track` (one view) from frame `from` in `direction` over `frames` and `mattes`,
/// given in clip order and numbered from `first_frame`; `from` must be the first of them
/// (forward) or the last (backward) and a frame of `track`. `opts.pins` are all the track's
/// pins: those in the re-tracked frames are fitted, and all are kept in the result.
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
    let n = frames.len();
    // Tracking order: index k is clip frame `number(k)`.
    let number = |k: usize| match direction {
        Direction::Forward => first_frame + k as i64,
        Direction::Backward => first_frame + (n - 1 - k) as i64,
    };
    let from = number(0);
    let start = track
        .frame(from)
        .ok_or_else(|| bad(format!("frame {from} is not in the track: track it first")))?
        .pose;
    let (frames, mattes): (Vec<Gray>, Vec<Mask>) = (0..n)
        .map(|k| {
            let i = (number(k) - first_frame) as usize;
            (frames[i].clone(), mattes[i].clone())
        })
        .unzip();
    // The pins of the re-tracked frames, renumbered by tracking index (errors name the
    // track's own pin index).
    let (index, pins): (Vec<usize>, Vec<Pin>) = opts
        .pins
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let k = (0..n).find(|&k| number(k) == p.frame)?;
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
    let mut timings = Timings::default();
    let clip = Clip {
        model,
        views: pins
            .into_iter()
            .map(|p| View::new(cam.clone(), &frames, &mattes, p))
            .collect(),
        splits: silhouette::splits(model),
        opts,
        anchor_first: true,
    };
    let fits = clip.pass(&track.shape, &start, progress, "frames", &mut timings)?;
    let mut out = track.clone();
    out.pins = opts.pins.clone();
    for (k, f) in fits.iter().enumerate() {
        let ft = clip.frame_track(k, f, number(k));
        match out.frames.binary_search_by_key(&ft.frame, |f| f.frame) {
            Ok(i) => out.frames[i] = ft,
            Err(i) => out.frames.insert(i, ft),
        }
    }
    out.first_frame = out.first_frame.min(number(0).min(number(n - 1)));
    out.last_frame = out.last_frame.max(number(0).max(number(n - 1)));
    Ok((out, timings))
}
