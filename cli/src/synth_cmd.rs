//! `bodyreshape synth`: synthetic footage with exact ground truth.

use bodyreshape_core::synth::{motion::Motion, Scene, SynthOptions};
use clap::Args;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct SynthArgs {
    /// walk, jog, turn or arms.
    #[arg(long, default_value = "walk")]
    motion: Motion,
    /// 1: one scaled-orthographic camera; N > 1: N calibrated perspective cameras in a ring.
    #[arg(long, default_value_t = 1)]
    views: usize,
    /// Frames to render (numbered from 0001).
    #[arg(long, default_value_t = 48)]
    frames: usize,
    /// WIDTHxHEIGHT.
    #[arg(long, default_value = "640x360", value_parser = parse_size)]
    size: (usize, usize),
    /// Random seed: body shape, heading, speed, gait phase, textures (same seed, same clip).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Frame rate recorded in truth.track; also sets the motion's time step.
    #[arg(long, default_value_t = 25.0)]
    fps: f64,
    /// Matte edge noise in pixels (eroded, dilated, blobby edges); 0 = exact mattes.
    #[arg(long, default_value_t = 0.0)]
    mask_noise: f64,
    /// Average sub-frame renders over a half-frame shutter.
    #[arg(long)]
    motion_blur: bool,
    /// Standard deviation of sensor noise (0..1 intensity).
    #[arg(long, default_value_t = 0.0)]
    sensor_noise: f64,
    /// Body model file (default: the embedded model).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Output folder.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("size `{s}` is not WIDTHxHEIGHT"))?;
    let p = |v: &str| {
        v.parse::<usize>()
            .map_err(|_| format!("size `{s}` is not WIDTHxHEIGHT"))
    };
    Ok((p(w)?, p(h)?))
}

fn create(dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))
}

pub fn run(a: SynthArgs) -> Result<(), String> {
    let t0 = std::time::Instant::now();
    let model = crate::model_cmd::load(a.model.as_ref())?;
    let opts = SynthOptions {
        motion: a.motion,
        views: a.views,
        frames: a.frames,
        width: a.size.0,
        height: a.size.1,
        seed: a.seed,
        fps: a.fps,
        mask_noise: a.mask_noise,
        motion_blur: a.motion_blur,
        sensor_noise: a.sensor_noise,
    };
    let scene = Scene::new(&model, &opts)?;
    let view_dir = |kind: &str, v: usize| {
        if a.views == 1 {
            a.out.join(kind)
        } else {
            a.out.join(kind).join(format!("view{}", v + 1))
        }
    };
    for v in 0..a.views {
        create(&view_dir("frames", v))?;
        create(&view_dir("masks", v))?;
    }
    let jobs: Vec<(usize, usize)> = (0..a.frames)
        .flat_map(|i| (0..a.views).map(move |v| (i, v)))
        .collect();
    let (w, h) = (a.size.0 as u32, a.size.1 as u32);
    jobs.par_iter()
        .try_for_each(|&(i, v)| -> Result<(), String> {
            let r = scene.render(i, v);
            let name = format!("{:04}.png", Scene::frame_number(i));
            let save = |dir: PathBuf, data: &[u8], colour| {
                let p = dir.join(&name);
                image::save_buffer(&p, data, w, h, colour)
                    .map_err(|e| format!("cannot write {}: {e}", p.display()))
            };
            save(
                view_dir("frames", v),
                &r.rgb,
                image::ExtendedColorType::Rgb8,
            )?;
            save(view_dir("masks", v), &r.mask, image::ExtendedColorType::L8)
        })?;
    let track = scene.track();
    track
        .write(&a.out.join("truth.track"))
        .map_err(|e| e.to_string())?;
    let cams = serde_json::json!({ "views": track.views });
    let cams_path = a.out.join("cameras.json");
    std::fs::write(
        &cams_path,
        serde_json::to_string_pretty(&cams).expect("json"),
    )
    .map_err(|e| format!("cannot write {}: {e}", cams_path.display()))?;
    println!(
        "{}",
        serde_json::json!({
            "out": a.out,
            "frames": a.frames,
            "views": a.views,
            "size": [w, h],
            "seconds": t0.elapsed().as_secs_f64(),
        })
    );
    Ok(())
}
