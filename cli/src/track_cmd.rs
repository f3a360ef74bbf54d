//! `bodyreshape track` and `bodyreshape eval track`.

use bodyreshape_core::camera::read_camera_file;
use bodyreshape_core::eval::{accuracy_3d, evaluate, jitter};
use bodyreshape_core::track::retrack::{retrack, Direction};
use bodyreshape_core::track::smooth::{smooth_track, DEFAULT_SMOOTHING};
use bodyreshape_core::track::{image::Gray, mask::Mask, track, track_views};
use bodyreshape_core::track::{CalibratedView, TrackOptions};
use bodyreshape_core::trackfile::Track;
use clap::{Args, Subcommand};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct TrackArgs {
    /// Folder of frames (PNG, sorted by name); once per view, in the camera file's order.
    #[arg(long, required = true)]
    frames: Vec<PathBuf>,
    /// Folder of mattes with the same file names (alpha or grey: ≥ 50 % is the person); once
    /// per view, in the order of --frames.
    #[arg(long, required = true)]
    masks: Vec<PathBuf>,
    /// Calibrated multi-view tracking: a camera file, `{"views": [camera, …]}` with one
    /// camera per --frames folder, each `{"kind": "perspective", "k": K, "r": R, "t": t,
    /// "image_size": [w, h]}` in the OpenCV convention (X_cam = R·X + t, pixels = K·X_cam, world
    /// y up, metres). Without it, one monocular view with an estimated camera.
    #[arg(long)]
    views: Option<PathBuf>,
    /// Keyframes the shape is solved on.
    #[arg(long, default_value_t = 20)]
    keyframes: usize,
    /// Frame number of the first file.
    #[arg(long, default_value_t = 1)]
    first_frame: i64,
    /// Frame rate recorded in the track file.
    #[arg(long, default_value_t = 25.0)]
    fps: f64,
    /// Temporal smoothing of the pose, σ in frames (0 = off): a zero-phase Gaussian-weighted
    /// local quadratic fit, each frame refitted against its image from the filtered pose, and
    /// the result filtered again at 4σ/7. Re-tracked frames (--retrack) are smoothed so too,
    /// from themselves only. σ is lowered where the motion is fast (see --fixed-smoothing).
    #[arg(long, default_value_t = DEFAULT_SMOOTHING)]
    smooth: f64,
    /// Smooth at σ everywhere. By default σ is lowered frame by frame where the filter would
    /// round off fast motion: where the filtered pose fits the mattes clearly worse than
    /// fitting noise explains.
    #[arg(long)]
    fixed_smoothing: bool,
    /// Weight of settling, which solves the whole track again against the images with the
    /// second differences of its motion in the image (pixels) as a smoothness term (0 = off).
    #[arg(long, default_value_t = TrackOptions::default().settle)]
    settle: f64,
    /// Settle at the --settle weight everywhere. By default (monocular, with shape
    /// refinement) the weight is lowered frame by frame where it would round off fast motion:
    /// where the settled track fits the mattes clearly worse than a weaker settling's.
    #[arg(long)]
    fixed_settling: bool,
    /// Rounds of shape refinement after settling (monocular): the shape solved again on the
    /// keyframes from the settled track, which is then settled again (0 = off).
    #[arg(long, default_value_t = TrackOptions::default().shape_refinements)]
    shape_refinements: usize,
    /// Do not relabel limb pairs crossed over (monocular: each frame's limb pairs are refitted
    /// from their swap, and a clearly better swap confirmed over the next frames is kept).
    #[arg(long)]
    no_relabel: bool,
    /// Do not repair bad stretches (monocular: frames whose silhouette fits clearly worse
    /// than the clip's usual are tracked again backward from the good frame after them).
    #[arg(long)]
    no_repair: bool,
    /// Do not test turns for their depth mirror (monocular: the stretches between side views
    /// are tracked again from their mirror, and it is kept where the features fit it better).
    #[arg(long)]
    no_turns: bool,
    /// Do not test folded elbows (monocular: an elbow folded through most of the track is
    /// tried straightened in every frame, and kept so where the silhouettes fit it better).
    #[arg(long)]
    no_unfold_elbows: bool,
    /// Do not test a head held turned (monocular: a head turned more than 0.3 rad from the
    /// torso through most of the track is tried facing forward in every frame, and kept so
    /// where the silhouettes fit it better).
    #[arg(long)]
    no_face_forward: bool,
    /// User pins, a JSON array of `{"frame": N, "view": 0, "vertex": V, "image": [x, y]}`:
    /// model vertex V projects to pixel position (x, y) (origin top-left, pixel centres at
    /// +0.5) at frame N of view 0, 1, … They are fitted with high weight and kept in the
    /// track file.
    #[arg(long)]
    pins: Option<PathBuf>,
    /// Re-track part of this (monocular) track file instead of tracking from scratch: its
    /// body shape, camera and pins (with --pins added) are kept; see --from.
    #[arg(long)]
    retrack: Option<PathBuf>,
    /// With --retrack: the frame it starts from (a frame of the track).
    #[arg(long, requires = "retrack")]
    from: Option<i64>,
    /// With --retrack: the other end (default: the clip's last frame forward, its first
    /// backward; required between).
    #[arg(long, requires = "retrack")]
    to: Option<i64>,
    /// With --retrack: forward (to later frames), backward, or between --from and --to from
    /// both ends, blended.
    #[arg(long, value_enum, default_value_t = RetrackDirection::Forward)]
    direction: RetrackDirection,
    /// Body model file (default: the embedded model).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Output track file.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
}

/// `--direction` of a re-track.
#[derive(Clone, Copy, clap::ValueEnum)]
enum RetrackDirection {
    Forward,
    Backward,
    Between,
}

/// The pins of a `--pins` file.
fn read_pins(path: &Path) -> Result<Vec<bodyreshape_core::trackfile::Pin>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: not a pin list: {e}", path.display()))
}

#[derive(Subcommand)]
pub enum EvalCommand {
    /// Accuracy of a track: silhouette IoU against mattes and, with --truth, 2D joint error.
    Track {
        /// Track file to measure.
        #[arg(long)]
        track: PathBuf,
        /// The true track (e.g. `truth.track` of `bodyreshape synth`): adds joint errors, IoU
        /// against the true silhouette and the jitter of the error.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Folder of mattes named like the frames (0001.png for frame 1), of the view measured.
        #[arg(long)]
        masks: PathBuf,
        /// The view measured in 2D (1 = the first camera); 3D joint error and body height,
        /// for calibrated views, use all.
        #[arg(long, default_value_t = 1)]
        view: usize,
        /// Body model file (default: the embedded model).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Print JSON (the only format; kept for scripts).
        #[arg(long)]
        json: bool,
    },
}

/// PNG files of a folder, sorted by name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let rd =
        std::fs::read_dir(dir).map_err(|e| format!("cannot read folder {}: {e}", dir.display()))?;
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(format!("{} holds no PNG frames", dir.display()));
    }
    Ok(v)
}

fn load_matte(p: &Path) -> Result<(usize, usize, Vec<u8>), String> {
    let img = image::open(p).map_err(|e| format!("cannot read matte {}: {e}", p.display()))?;
    let a = if img.color().has_alpha() {
        img.to_rgba8().pixels().map(|p| p.0[3]).collect()
    } else {
        img.to_luma8().into_raw()
    };
    Ok((img.width() as usize, img.height() as usize, a))
}

/// Frames (grey) and their mattes from two folders of PNGs with the same file names.
pub fn load_clip(frames: &Path, masks: &Path) -> Result<(Vec<Gray>, Vec<Mask>), String> {
    let files = list_images(frames)?;
    let mut grays = Vec::new();
    let mut mattes = Vec::new();
    for f in &files {
        let img = image::open(f)
            .map_err(|e| format!("cannot read frame {}: {e}", f.display()))?
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        grays.push(Gray::from_rgb8(w, h, img.as_raw()));
        let name = f.file_name().expect("a file");
        let mp = masks.join(name);
        if !mp.is_file() {
            return Err(format!(
                "missing matte {} for frame {}",
                mp.display(),
                f.display()
            ));
        }
        let (mw, mh, alpha) = load_matte(&mp)?;
        if (mw, mh) != (w, h) {
            return Err(format!(
                "matte {} is {mw}×{mh}, frame is {w}×{h}",
                mp.display()
            ));
        }
        mattes.push(Mask::from_alpha(w, h, &alpha));
    }
    Ok((grays, mattes))
}

pub fn run_track(a: TrackArgs) -> Result<(), String> {
    let model = crate::model_cmd::load(a.model.as_ref())?;
    if a.frames.len() != a.masks.len() {
        return Err(format!(
            "{} --frames folders but {} --masks folders: give one of each per view",
            a.frames.len(),
            a.masks.len()
        ));
    }
    if !(a.smooth >= 0.0 && a.smooth.is_finite()) {
        return Err(format!(
            "--smooth must be a finite σ ≥ 0 (frames), not {}",
            a.smooth
        ));
    }
    if !(a.settle >= 0.0 && a.settle.is_finite()) {
        return Err(format!(
            "--settle must be a finite weight ≥ 0, not {}",
            a.settle
        ));
    }
    let cams = a.views.as_deref().map(read_camera_file).transpose()?;
    match &cams {
        Some(c) if c.len() != a.frames.len() => {
            return Err(format!(
                "the camera file has {} views, but {} --frames folders are given",
                c.len(),
                a.frames.len()
            ))
        }
        None if a.frames.len() > 1 => {
            return Err("several views need a camera file (--views cams.json)".into())
        }
        _ => {}
    }
    let clips = a
        .frames
        .iter()
        .zip(&a.masks)
        .map(|(f, m)| load_clip(f, m))
        .collect::<Result<Vec<_>, _>>()?;
    let opts = TrackOptions {
        keyframes: a.keyframes,
        settle: a.settle,
        shape_refinements: a.shape_refinements,
        smoothing: a.smooth,
        adaptive_smoothing: !a.fixed_smoothing,
        adaptive_settling: !a.fixed_settling,
        relabel: !a.no_relabel,
        repair: !a.no_repair,
        turns: !a.no_turns,
        unfold_elbows: !a.no_unfold_elbows,
        face_forward: !a.no_face_forward,
        pins: a
            .pins
            .as_deref()
            .map(read_pins)
            .transpose()?
            .unwrap_or_default(),
        ..Default::default()
    };
    if let Some(path) = &a.retrack {
        return run_retrack(&a, &model, path, &clips[0], opts);
    }
    let t0 = std::time::Instant::now();
    let progress = progress_line;
    let (t, timings) = match cams {
        None => track(
            &model,
            &clips[0].0,
            &clips[0].1,
            a.first_frame,
            a.fps,
            &opts,
            &progress,
        ),
        Some(cams) => {
            let views: Vec<CalibratedView> = cams
                .into_iter()
                .zip(&clips)
                .map(|(camera, (frames, mattes))| CalibratedView {
                    camera,
                    frames,
                    mattes,
                })
                .collect();
            track_views(&model, &views, a.first_frame, a.fps, &opts, &progress)
        }
    }
    .map_err(|e| e.to_string())?;
    let n = clips[0].0.len();
    t.write(&a.out).map_err(|e| e.to_string())?;
    println!(
        "{}",
        serde_json::json!({
            "out": a.out,
            "frames": n,
            "views": clips.len(),
            "seconds": t0.elapsed().as_secs_f64(),
            "seconds_per_frame": t0.elapsed().as_secs_f64() / n as f64,
            "stages": timings,
        })
    );
    Ok(())
}

/// The tracker's progress on one line of stderr.
fn progress_line(stage: &str, done: usize, total: usize) -> bool {
    eprint!("\rtrack: {stage:<14} {done:>5}/{total:<5}");
    if done == total {
        eprintln!();
    }
    let _ = std::io::stderr().flush();
    true
}

/// `track --retrack FILE --from N`: re-track part of a track (`core::track::retrack`) and
/// write it with the re-tracked frames smoothed.
fn run_retrack(
    a: &TrackArgs,
    model: &bodyreshape_core::model::BodyModel,
    path: &Path,
    (frames, mattes): &(Vec<Gray>, Vec<Mask>),
    mut opts: TrackOptions,
) -> Result<(), String> {
    if a.views.is_some() {
        return Err("--retrack re-tracks a monocular track; leave out --views".into());
    }
    let old = Track::read(path, Some(model.hash())).map_err(|e| e.to_string())?;
    let from = a.from.ok_or("--retrack needs --from FRAME")?;
    let (first, last) = (a.first_frame, a.first_frame + frames.len() as i64 - 1);
    let (lo, hi, direction) = match a.direction {
        RetrackDirection::Forward => (from, a.to.unwrap_or(last), Direction::Forward),
        RetrackDirection::Backward => (a.to.unwrap_or(first), from, Direction::Backward),
        RetrackDirection::Between => {
            let to = a.to.ok_or("--direction between needs --to FRAME")?;
            (from.min(to), from.max(to), Direction::Between)
        }
    };
    if lo > hi || lo < first || hi > last {
        return Err(format!(
            "frames {lo}–{hi} are not a range of the clip's frames {first}–{last}"
        ));
    }
    let mut pins = old.pins.clone();
    pins.append(&mut opts.pins);
    opts.pins = pins;
    let (i, j) = ((lo - first) as usize, (hi - first) as usize + 1);
    let t0 = std::time::Instant::now();
    let (t, timings) = retrack(
        model,
        &old,
        &frames[i..j],
        &mattes[i..j],
        lo,
        direction,
        &opts,
        &progress_line,
    )
    .map_err(|e| e.to_string())?;
    t.write(&a.out).map_err(|e| e.to_string())?;
    let n = j - i;
    println!(
        "{}",
        serde_json::json!({
            "out": a.out,
            "frames": n,
            "retracked": [lo, hi],
            "seconds": t0.elapsed().as_secs_f64(),
            "seconds_per_frame": t0.elapsed().as_secs_f64() / n as f64,
            "stages": timings,
        })
    );
    Ok(())
}

pub fn run_eval(c: EvalCommand) -> Result<(), String> {
    let EvalCommand::Track {
        track,
        truth,
        masks,
        view,
        model,
        json: _,
    } = c;
    let model = crate::model_cmd::load(model.as_ref())?;
    let t = Track::read(&track, Some(model.hash())).map_err(|e| e.to_string())?;
    let truth = truth
        .map(|p| Track::read(&p, Some(model.hash())).map_err(|e| e.to_string()))
        .transpose()?;
    let matte = |f: i64| {
        load_matte(&masks.join(format!("{f:04}.png")))
            .ok()
            .map(|m| m.2)
    };
    if view == 0 || view > t.views.len() {
        return Err(format!(
            "--view {view}: the track has views 1 to {}",
            t.views.len()
        ));
    }
    let ev = evaluate(&model, &t, truth.as_ref(), &matte, view - 1);
    if ev.frames.is_empty() {
        return Err(format!(
            "no matte in {} matches a tracked frame (expected 0001.png …)",
            masks.display()
        ));
    }
    let mut out = serde_json::to_value(&ev).expect("json");
    out["jitter"] =
        serde_json::to_value(jitter(&model, &t, truth.as_ref(), view - 1)).expect("json");
    if let Some(a) = truth.as_ref().and_then(|tt| accuracy_3d(&model, &t, tt)) {
        out["accuracy_3d"] = serde_json::to_value(a).expect("json");
    }
    println!("{}", serde_json::to_string_pretty(&out).expect("json"));
    Ok(())
}

#[derive(Args)]
pub struct SmoothArgs {
    /// Track file to smooth.
    #[arg(long)]
    track: PathBuf,
    /// σ of the zero-phase Gaussian-weighted local quadratic fit, in frames.
    #[arg(long, default_value_t = DEFAULT_SMOOTHING)]
    sigma: f64,
    /// Body model file (default: the embedded model).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Output track file (may be the input).
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
}

/// `bodyreshape smooth`: re-smooth a track's poses without re-tracking.
pub fn run_smooth(a: SmoothArgs) -> Result<(), String> {
    if !(a.sigma.is_finite() && a.sigma >= 0.0) {
        return Err(format!("--sigma {} must be ≥ 0", a.sigma));
    }
    let model = crate::model_cmd::load(a.model.as_ref())?;
    let mut t = Track::read(&a.track, Some(model.hash()))
        .map_err(|e| format!("track file {}: {e}", a.track.display()))?;
    smooth_track(&mut t, a.sigma);
    t.write(&a.out).map_err(|e| e.to_string())
}
