//! `bodyreshape bench track`: seconds per frame of each tracker stage on a clip — a synthetic
//! one generated in memory (default: a 720×576 walk with realistic matte noise) or frames and
//! mattes from folders.

use crate::track_cmd::load_clip;
use bodyreshape_core::synth::{motion::Motion, Scene, SynthOptions};
use bodyreshape_core::track::{image::Gray, mask::Mask, track, TrackOptions};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Options of `bench track`.
#[derive(Args, Debug)]
pub struct TrackBench {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Folder of frames (PNG) to track instead of a synthetic clip (needs --masks).
    #[arg(long, requires = "masks")]
    pub frames: Option<PathBuf>,
    /// Folder of mattes named like the frames.
    #[arg(long, requires = "frames")]
    pub masks: Option<PathBuf>,
    /// Synthetic clip: motion (walk, jog, turn, arms).
    #[arg(long, default_value = "walk")]
    pub motion: Motion,
    /// Synthetic clip: frame count.
    #[arg(long, default_value_t = 24)]
    pub count: usize,
    /// Synthetic clip: size WIDTHxHEIGHT.
    #[arg(long, default_value = "720x576")]
    pub size: String,
    /// Synthetic clip: random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Synthetic clip: matte edge noise (pixels).
    #[arg(long, default_value_t = 1.5)]
    pub mask_noise: f64,
    /// Do not repair bad stretches (as `track --no-repair`), to time the repair side by side.
    #[arg(long)]
    pub no_repair: bool,
    /// Rounds of shape refinement (as `track --shape-refinements`), to time it side by side.
    #[arg(long, default_value_t = TrackOptions::default().shape_refinements)]
    pub shape_refinements: usize,
}

fn synthetic(b: &TrackBench) -> Result<(Vec<Gray>, Vec<Mask>), String> {
    let (w, h) = b
        .size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
        .ok_or_else(|| format!("--size {}: expected WIDTHxHEIGHT", b.size))?;
    let model = crate::model_cmd::load(None)?;
    let opts = SynthOptions {
        motion: b.motion,
        frames: b.count,
        width: w,
        height: h,
        seed: b.seed,
        mask_noise: b.mask_noise,
        ..Default::default()
    };
    let scene = Scene::new(&model, &opts)?;
    Ok(scene.tracker_inputs(0))
}

/// Run the tracker once and report seconds per frame (wall clock, per stage and in all, and
/// CPU time over all threads).
pub fn run(b: &TrackBench) -> Result<(), String> {
    let (frames, mattes) = match (&b.frames, &b.masks) {
        (Some(f), Some(m)) => load_clip(f, m)?,
        _ => synthetic(b)?,
    };
    let model = crate::model_cmd::load(None)?;
    let (t0, c0) = (Instant::now(), crate::bench::cpu_ms());
    let (_, t) = track(
        &model,
        &frames,
        &mattes,
        1,
        25.0,
        &TrackOptions {
            repair: !b.no_repair,
            shape_refinements: b.shape_refinements,
            ..Default::default()
        },
        &|_, _, _| true,
    )
    .map_err(|e| e.to_string())?;
    let n = frames.len() as f64;
    let total = t0.elapsed().as_secs_f64();
    // CPU time of all threads: the work done, which a busy machine does not inflate.
    let cpu = c0
        .zip(crate::bench::cpu_ms())
        .map(|(a, b)| (b - a) / 1e3 / n);
    let out = json!({
        "frames": frames.len(),
        "size": [frames[0].width, frames[0].height],
        "threads": rayon::current_num_threads(),
        "seconds_per_frame": total / n,
        "cpu_seconds_per_frame": cpu,
        "stages_seconds_per_frame": {
            "features": t.features / n,
            "keyframes": t.keyframes / n,
            "local": t.local / n,
            "global": t.global / n,
            "repair": t.repair / n,
            "turns": t.turns / n,
            "smoothing": t.smoothing / n,
        },
    });
    if b.json {
        println!("{out}");
    } else {
        println!(
            "{} frames {}×{}: {:.3} s/frame (features {:.3}, keyframes {:.3}, local {:.3}, global {:.3}, repair {:.3}, turns {:.3}, smoothing {:.3})",
            frames.len(),
            frames[0].width,
            frames[0].height,
            total / n,
            t.features / n,
            t.keyframes / n,
            t.local / n,
            t.global / n,
            t.repair / n,
            t.turns / n,
            t.smoothing / n
        );
    }
    Ok(())
}
