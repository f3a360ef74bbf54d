//! `bodyreshape demo`: the whole mission on the embedded default — a synthetic clip made from
//! the CC0 model, tracked by the real tracker (not its truth), reshaped with three presets,
//! with pictures, a summary and the OFX bundle.

use crate::frames::{self, Format};
use crate::progress::{self, Stages};
use crate::reshape_cmd::{edit_of, Reshaper, Settings};
use bodyreshape_core::edit::overlay::{draw_points, SOURCE_RGB, TARGET_RGB};
use bodyreshape_core::eval::{evaluate, TrackEval};
use bodyreshape_core::model::Attribute;
use bodyreshape_core::synth::{motion::Motion, Scene, SynthOptions};
use bodyreshape_core::track::{image::Gray, mask::Mask, track, Timings, TrackOptions};
use bodyreshape_core::trackfile::Track;
use bodyreshape_core::warp::image::ImageViewMut;
use bodyreshape_core::warp::{Backend, Rect, WarpParams};
use clap::Args;
use image::{imageops, Rgba, RgbaImage};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct DemoArgs {
    /// Output folder (created).
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
    /// Frames of the synthetic clip.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// Motion of the synthetic actor: walk, jog, turn or arms.
    #[arg(long, default_value = "walk")]
    motion: Motion,
    /// Random seed of the synthetic clip (body shape, heading, gait, textures).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Matte edge noise in pixels, as a keyer or roto would leave it.
    #[arg(long, default_value_t = 1.0)]
    mask_noise: f64,
    /// Skip building the OFX bundle.
    #[arg(long)]
    no_bundle: bool,
}

const WIDTH: usize = 640;
const HEIGHT: usize = 360;

/// The presets: (folder, label, attribute, change).
const PRESETS: [(&str, &str, Attribute, f64); 3] = [
    (
        "muscularity+20",
        "muscularity +20 %",
        Attribute::Muscularity,
        20.0,
    ),
    (
        "waist+20",
        "waist girth +20 cm",
        Attribute::WaistGirth,
        20.0,
    ),
    ("height+10", "height +10 cm", Attribute::Height, 10.0),
];

/// Frames shown on the contact sheet.
const SHEET_FRAMES: usize = 3;

fn create(dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))
}

pub fn run(a: DemoArgs) -> Result<(), String> {
    if a.frames < 2 {
        return Err(format!("--frames {}: the demo needs at least 2", a.frames));
    }
    let t_all = Instant::now();
    create(&a.out)?;
    let model = crate::model_cmd::load(None)?;

    // 1. The clip, written like `bodyreshape synth` does.
    let t0 = Instant::now();
    let opts = SynthOptions {
        motion: a.motion,
        views: 1,
        frames: a.frames,
        width: WIDTH,
        height: HEIGHT,
        seed: a.seed,
        fps: 25.0,
        mask_noise: a.mask_noise,
        motion_blur: false,
        sensor_noise: 0.01,
    };
    let scene = Scene::new(&model, &opts)?;
    let clip = a.out.join("clip");
    let (fdir, mdir) = (clip.join("frames"), clip.join("masks"));
    create(&fdir)?;
    create(&mdir)?;
    let bar = progress::bar("synth", a.frames);
    let rendered: Vec<(Gray, Mask, PathBuf)> = (0..a.frames)
        .into_par_iter()
        .map(|i| -> Result<_, String> {
            let r = scene.render(i, 0);
            let name = format!("{:04}.png", Scene::frame_number(i));
            let save = |p: PathBuf, data: &[u8], colour| {
                image::save_buffer(&p, data, WIDTH as u32, HEIGHT as u32, colour)
                    .map_err(|e| format!("cannot write {}: {e}", p.display()))
            };
            save(fdir.join(&name), &r.rgb, image::ExtendedColorType::Rgb8)?;
            save(mdir.join(&name), &r.mask, image::ExtendedColorType::L8)?;
            bar.inc(1);
            Ok((
                Gray::from_rgb8(WIDTH, HEIGHT, &r.rgb),
                Mask::from_alpha(WIDTH, HEIGHT, &r.mask),
                fdir.join(name),
            ))
        })
        .collect::<Result<_, _>>()?;
    bar.finish();
    let truth = scene.track();
    truth
        .write(&clip.join("truth.track"))
        .map_err(|e| e.to_string())?;
    let synth_s = t0.elapsed().as_secs_f64();

    // 2. Track it with the real tracker.
    let t1 = Instant::now();
    let mut grays = Vec::with_capacity(a.frames);
    let mut mattes = Vec::with_capacity(a.frames);
    let mut files = Vec::with_capacity(a.frames);
    for (g, m, f) in rendered {
        grays.push(g);
        mattes.push(m);
        files.push(f);
    }
    let stages = Stages::new("track");
    let progress = |s: &str, d: usize, t: usize| stages.update(s, d, t);
    let (fit, timings) = track(
        &model,
        &grays,
        &mattes,
        Scene::frame_number(0),
        opts.fps,
        &TrackOptions::default(),
        &progress,
    )
    .map_err(|e| e.to_string())?;
    let track_path = a.out.join("fit.track");
    fit.write(&track_path).map_err(|e| e.to_string())?;
    let track_s = t1.elapsed().as_secs_f64();
    let matte = |f: i64| {
        let i = (f - Scene::frame_number(0)) as usize;
        mattes.get(i).map(|m| {
            m.inside
                .iter()
                .map(|&b| if b { 255 } else { 0 })
                .collect::<Vec<u8>>()
        })
    };
    let ev = evaluate(&model, &fit, Some(&truth), &matte, 0);

    // 3. Reshape with each preset.
    let mut reshaper = Reshaper::new(&model, &fit, Backend::Auto)?;
    let device = reshaper.device_name();
    let mut reshape_s = Vec::new();
    for (dir, label, attr, amount) in PRESETS {
        let t = Instant::now();
        let s = settings(attr, amount, false);
        crate::reshape_cmd::reshape_sequence(
            &mut reshaper,
            &files,
            fit.first_frame,
            &s,
            Some(Format::Png),
            &a.out.join("reshaped").join(dir),
            label,
        )?;
        reshape_s.push(t.elapsed().as_secs_f64());
    }

    // 4. Pictures.
    let t2 = Instant::now();
    let gif = a.out.join("before-after.gif");
    write_gif(&gif, &files, &a.out)?;
    let sheet = a.out.join("contact-sheet.png");
    contact_sheet(&sheet, &files, &fit, &mut reshaper, &a.out)?;
    let pictures_s = t2.elapsed().as_secs_f64();

    // 5. The OFX bundle.
    let bundle = if a.no_bundle {
        None
    } else {
        Some(build_bundle(&a.out))
    };

    let summary = Summary {
        out: &a.out,
        frames: a.frames,
        motion: a.motion,
        ev: &ev,
        timings: &timings,
        synth_s,
        track_s,
        reshape_s: &reshape_s,
        pictures_s,
        device: &device,
        bundle: bundle.as_ref(),
        total_s: t_all.elapsed().as_secs_f64(),
    };
    let text = summary.text();
    let p = a.out.join("summary.txt");
    std::fs::write(&p, &text).map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    print!("{text}");
    Ok(())
}

fn settings(attr: Attribute, amount: f64, overlay: bool) -> Settings {
    Settings {
        edit: edit_of(&[(attr, amount)], &[], &[]),
        params: WarpParams {
            alpha: 2.0,
            ..WarpParams::default()
        },
        protect: true,
        view: 0,
        overlay,
    }
}

fn open(p: &Path) -> Result<RgbaImage, String> {
    Ok(image::open(p)
        .map_err(|e| format!("cannot read {}: {e}", p.display()))?
        .to_rgba8())
}

/// The reshaped file of `src` for preset folder `dir`.
fn reshaped(out: &Path, dir: &str, src: &Path) -> PathBuf {
    frames::output_path(&out.join("reshaped").join(dir), src, Format::Png)
}

/// Half-size tiles side by side; `tiles` are full-size frames.
fn row(tiles: &[RgbaImage]) -> RgbaImage {
    let (w, h) = ((WIDTH / 2) as u32, (HEIGHT / 2) as u32);
    let mut out = RgbaImage::from_pixel(w * tiles.len() as u32, h, Rgba([0, 0, 0, 255]));
    for (i, t) in tiles.iter().enumerate() {
        let small = imageops::resize(t, w, h, imageops::FilterType::Triangle);
        imageops::replace(&mut out, &small, (i as u32 * w) as i64, 0);
    }
    out
}

/// An animated GIF: the original and the three presets side by side, every frame.
fn write_gif(path: &Path, files: &[PathBuf], out: &Path) -> Result<(), String> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let f = std::fs::File::create(path)
        .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    let bar = progress::bar("gif", files.len());
    let strips: Vec<RgbaImage> = files
        .par_iter()
        .map(|src| -> Result<RgbaImage, String> {
            let mut tiles = vec![open(src)?];
            for (dir, ..) in PRESETS {
                tiles.push(open(&reshaped(out, dir, src))?);
            }
            bar.inc(1);
            Ok(row(&tiles))
        })
        .collect::<Result<_, _>>()?;
    bar.finish();
    let mut enc = GifEncoder::new_with_speed(std::io::BufWriter::new(f), 10);
    enc.set_repeat(Repeat::Infinite)
        .map_err(|e| format!("gif: {e}"))?;
    let frames = strips
        .into_iter()
        .map(|s| image::Frame::from_parts(s, 0, 0, image::Delay::from_numer_denom_ms(1000, 25)));
    enc.encode_frames(frames)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Contact sheet (paper Fig. 6): one row per preset and sheet frame — the frame with the
/// source (red) and target (green) constraint points, the reshaped frame, and the absolute
/// difference ×4, which is black wherever the background is untouched.
fn contact_sheet(
    path: &Path,
    files: &[PathBuf],
    track: &Track,
    reshaper: &mut Reshaper,
    out: &Path,
) -> Result<(), String> {
    let picks: Vec<usize> = (0..SHEET_FRAMES)
        .map(|i| (i * (files.len() - 1)) / (SHEET_FRAMES - 1))
        .collect();
    let mut rows = Vec::new();
    for (dir, _, attr, amount) in PRESETS {
        for &i in &picks {
            let src = open(&files[i])?;
            let after = open(&reshaped(out, dir, &files[i]))?;
            let mut marked = src.clone();
            let fe =
                reshaper.frame_edit(track.first_frame + i as i64, &settings(attr, amount, true))?;
            if let Some(fe) = fe {
                let bounds = Rect::new(0, 0, WIDTH as i32, HEIGHT as i32);
                let rb = -((WIDTH * 4) as isize);
                let mut v =
                    ImageViewMut::new(&mut marked, bounds, 4, rb).map_err(|e| e.to_string())?;
                draw_points(&mut v, bounds, &fe.constraints.src, [1.0; 2], SOURCE_RGB);
                draw_points(&mut v, bounds, &fe.constraints.dst, [1.0; 2], TARGET_RGB);
            }
            let diff = RgbaImage::from_fn(WIDTH as u32, HEIGHT as u32, |x, y| {
                let (p, q) = (src.get_pixel(x, y).0, after.get_pixel(x, y).0);
                let d = |c: usize| ((p[c] as i32 - q[c] as i32).unsigned_abs() * 4).min(255) as u8;
                Rgba([d(0), d(1), d(2), 255])
            });
            rows.push(row(&[marked, after, diff]));
        }
    }
    let (w, h) = (rows[0].width(), rows[0].height());
    let mut sheet = RgbaImage::new(w, h * rows.len() as u32);
    for (i, r) in rows.iter().enumerate() {
        imageops::replace(&mut sheet, r, 0, (i as u32 * h) as i64);
    }
    sheet
        .save(path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Build and assemble the bundle into `out` with the workspace's `bundle` tool, when run from
/// the source tree through cargo; otherwise say how.
fn build_bundle(out: &Path) -> Result<PathBuf, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("cli/ has a parent");
    let cargo = std::env::var_os("CARGO");
    if cargo.is_none() || !root.join("bundle").is_dir() {
        return Err(format!(
            "not run through cargo in the source tree; build it there with \
             `cargo run --release -p bundle -- --out {}`",
            out.display()
        ));
    }
    let abs = std::path::absolute(out).map_err(|e| e.to_string())?;
    eprintln!("bundle: building the OFX plugin (release)…");
    let status = std::process::Command::new(cargo.expect("checked"))
        .args(["run", "--release", "--quiet", "-p", "bundle", "--", "--out"])
        .arg(&abs)
        .current_dir(root)
        .stdout(std::process::Stdio::null())
        .status()
        .map_err(|e| format!("cannot run cargo: {e}"))?;
    if !status.success() {
        return Err("building the bundle failed (see the messages above)".into());
    }
    Ok(abs.join("BodyReshape.ofx.bundle"))
}

struct Summary<'a> {
    out: &'a Path,
    frames: usize,
    motion: Motion,
    ev: &'a TrackEval,
    timings: &'a Timings,
    synth_s: f64,
    track_s: f64,
    reshape_s: &'a [f64],
    pictures_s: f64,
    device: &'a str,
    bundle: Option<&'a Result<PathBuf, String>>,
    total_s: f64,
}

impl Summary<'_> {
    fn text(&self) -> String {
        let shown = self.out.display().to_string();
        let o = match shown.trim_end_matches('/') {
            "" => "/",
            t => t,
        };
        let ev = self.ev;
        let t = self.timings;
        let n = self.frames as f64;
        let mut s = format!(
            "Body Reshape demo — {o}\n\n\
             clip      synthetic {:?}, {} frames {WIDTH}×{HEIGHT}, matte noise on: {o}/clip \
             (frames/, masks/, truth.track)\n\
             track     the real tracker (not the truth): {o}/fit.track\n\
             \x20         silhouette IoU vs mattes: mean {:.3}, min {:.3}\n",
            self.motion, self.frames, ev.mean_iou, ev.min_iou
        );
        if let (Some(pct), Some(px), Some(max)) = (
            ev.joint_mean_pct_height,
            ev.joint_mean_px,
            ev.joint_max_pct_height,
        ) {
            s += &format!(
                "          2D joint error vs truth: mean {px:.1} px = {pct:.2} % of body \
                 height (worst frame {max:.1} %)\n"
            );
        }
        s += &format!(
            "          {:.2} s/frame (features {:.2} s, keyframes {:.2} s, local {:.2} s, \
             global {:.2} s, repair {:.2} s, turns {:.2} s, smoothing {:.2} s in all)\n",
            self.track_s / n,
            t.features,
            t.keyframes,
            t.local,
            t.global,
            t.repair,
            t.turns,
            t.smoothing
        );
        s += "reshaped  (PNG sequences, warp on ";
        s += self.device;
        s += ")\n";
        for ((dir, label, ..), secs) in PRESETS.iter().zip(self.reshape_s) {
            s += &format!(
                "          {label:<20} {o}/reshaped/{dir}/  ({:.0} ms/frame)\n",
                1000.0 * secs / n
            );
        }
        s += &format!(
            "pictures  {o}/before-after.gif    original | muscularity +20 % | waist +20 cm | \
             height +10 cm\n\
             \x20         {o}/contact-sheet.png  per preset, 3 frames: constraint points \
             (red: tracked, green: edited) | reshaped | difference ×4 (black = untouched)\n"
        );
        match self.bundle {
            Some(Ok(b)) => {
                s += &format!(
                    "bundle    {}\n          install: cp -r {} /usr/OFX/Plugins/  (or any \
                     folder on OFX_PLUGIN_PATH), or `cargo run --release -p bundle -- \
                     --install [DIR]`\n",
                    b.display(),
                    b.display()
                );
            }
            Some(Err(e)) => s += &format!("bundle    not built: {e}\n"),
            None => s += "bundle    skipped (--no-bundle)\n",
        }
        s += &format!(
            "time      {:.1} s in all: synth {:.1} s, track {:.1} s, reshape {:.1} s, \
             pictures {:.1} s\n",
            self.total_s,
            self.synth_s,
            self.track_s,
            self.reshape_s.iter().sum::<f64>(),
            self.pictures_s
        );
        s
    }
}
