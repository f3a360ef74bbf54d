//! Running the tracker from kOfxActionInstanceChanged: on a rayon pool sized by the host's
//! multithread suite, while the calling (host UI) thread drives the progress bar, since
//! hosts expect progress suite calls from the thread that called the action. The tracker
//! polls an abort flag the progress bar sets.

use crate::ofx::{self, Progress};
use bodyreshape_core::camera::Camera;
use bodyreshape_core::model::BodyModel;
use bodyreshape_core::track::retrack::{retrack, Direction};
use bodyreshape_core::track::CalibratedView;
use bodyreshape_core::track::{self, image::Gray, mask::Mask, TrackOptions, TrackerError};
use bodyreshape_core::trackfile::Track;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::Duration;

/// How often the progress bar is updated (and the abort button read).
const POLL: Duration = Duration::from_millis(100);

/// Share (start, length) of the tracker's run per stage of `core::track::track`; a re-track
/// has only the frames stage, or a forward and a backward one, and the smoothing.
fn stage_span(stage: &str, retrack: bool) -> Option<(f64, f64)> {
    match stage {
        "frames" if retrack => Some((0.0, 0.9)),
        // The two runs of a re-track between two frames.
        "forward" => Some((0.0, 0.45)),
        "backward" => Some((0.45, 0.45)),
        "smoothing" if retrack => Some((0.9, 0.1)),
        "features" => Some((0.0, 0.1)),
        // Monocular clips only: the first frames tracked facing both ways.
        "facing" => Some((0.1, 0.1)),
        "initial pass" => Some((0.2, 0.25)),
        "keyframes" => Some((0.45, 0.2)),
        "frames" => Some((0.65, 0.2)),
        // Monocular clips only: bad stretches tracked again backward.
        "repairing" => Some((0.85, 0.04)),
        // Monocular clips only: the stretches between side views tracked from their mirror.
        "turning" => Some((0.89, 0.03)),
        "settling" => Some((0.92, 0.06)),
        // The frames refitted between the two filters of the smoothing.
        "smoothing" => Some((0.98, 0.02)),
        _ => None,
    }
}

/// The clip tracked by `core::track::track` (one view) or `track_views` (calibrated views),
/// or re-tracked from a track by `core::track::retrack`; the bar goes from `start` to 1.
pub struct Run<'a> {
    pub model: &'a BodyModel,
    /// Frames and mattes per view.
    pub views: &'a [(Vec<Gray>, Vec<Mask>)],
    /// The calibrated cameras of the views (`core::track::track_views`), if any.
    pub cameras: Option<&'a [Camera]>,
    pub first_frame: i64,
    pub frame_rate: f64,
    pub options: TrackOptions,
    /// Re-track this track in this direction (`frames` in clip order, from the start frame).
    pub retrack: Option<(&'a Track, Direction)>,
}

impl Run<'_> {
    /// Track; `Err(TrackerError::Aborted)` when the user stopped it in the progress bar.
    pub fn run(&self, bar: &Progress, start: f64) -> ofx::Result<Result<Track, TrackerError>> {
        let threads = ofx::host_cpu_count()
            .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()))
            .unwrap_or(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| ofx::Error::Msg(format!("cannot start {threads} threads: {e}")))?;
        // Fraction done as f64 bits: non-negative floats order like their bits.
        let done = AtomicU64::new(0);
        let stop = AtomicBool::new(false);
        let progress = |stage: &str, d: usize, n: usize| {
            if let Some((s, len)) = stage_span(stage, self.retrack.is_some()) {
                let f = s + len * d as f64 / n.max(1) as f64;
                done.fetch_max(f.to_bits(), Ordering::Relaxed);
            }
            !stop.load(Ordering::Relaxed)
        };
        let (tx, rx) = mpsc::channel();
        std::thread::scope(|scope| {
            let worker = scope.spawn(move || {
                let (frames, mattes) = (&self.views[0].0, &self.views[0].1);
                let r = pool.install(|| match (self.retrack, self.cameras) {
                    (Some((old, direction)), _) => retrack(
                        self.model,
                        old,
                        frames,
                        mattes,
                        self.first_frame,
                        direction,
                        &self.options,
                        &progress,
                    ),
                    (None, Some(cameras)) => {
                        let views: Vec<CalibratedView> = cameras
                            .iter()
                            .zip(self.views)
                            .map(|(camera, (frames, mattes))| CalibratedView {
                                camera: camera.clone(),
                                frames,
                                mattes,
                            })
                            .collect();
                        track::track_views(
                            self.model,
                            &views,
                            self.first_frame,
                            self.frame_rate,
                            &self.options,
                            &progress,
                        )
                    }
                    (None, None) => track::track(
                        self.model,
                        frames,
                        mattes,
                        self.first_frame,
                        self.frame_rate,
                        &self.options,
                        &progress,
                    ),
                });
                let _ = tx.send(r.map(|(t, _)| t));
            });
            loop {
                match rx.recv_timeout(POLL) {
                    Ok(r) => return Ok(r),
                    // Once the user said stop, wait for the tracker without asking again.
                    Err(mpsc::RecvTimeoutError::Timeout) if !stop.load(Ordering::Relaxed) => {
                        let f = f64::from_bits(done.load(Ordering::Relaxed));
                        if !bar.update(start + (1.0 - start) * f) {
                            stop.store(true, Ordering::Relaxed);
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => {
                        // The worker panicked before sending: report its message.
                        let why = worker
                            .join()
                            .err()
                            .and_then(|p| {
                                p.downcast_ref::<&str>()
                                    .map(|s| s.to_string())
                                    .or_else(|| p.downcast_ref::<String>().cloned())
                            })
                            .unwrap_or_else(|| "unknown".into());
                        return Err(ofx::Error::Msg(format!(
                            "internal error in the tracker ({why})"
                        )));
                    }
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::stage_span;

    #[test]
    fn stages_tile_the_bar_in_tracker_order() {
        let mut end = 0.0;
        let stages = [
            "features",
            "facing",
            "initial pass",
            "keyframes",
            "frames",
            "repairing",
            "turning",
            "settling",
            "smoothing",
        ];
        for stage in stages {
            let (start, len) = stage_span(stage, false).unwrap();
            assert!((start - end).abs() < 1e-12 && len > 0.0, "{stage}");
            end = start + len;
        }
        assert!((end - 1.0).abs() < 1e-12);
        assert_eq!(stage_span("unknown", false), None);
        assert_eq!(stage_span("frames", true), Some((0.0, 0.9)));
        assert_eq!(stage_span("backward", true), Some((0.45, 0.45)));
        assert_eq!(stage_span("smoothing", true), Some((0.9, 0.1)));
    }
}
