//! `bodyreshape reshape`: warp an image sequence so the tracked body takes an edited shape
//! (paper §5), the batch twin of the Body Reshape node.

use crate::frames::{self, Format, Frame, Pixels};
use crate::progress;
use bodyreshape_core::edit::overlay::{draw_points, SOURCE_RGB, TARGET_RGB};
use bodyreshape_core::edit::{constraint_vertices, constraints_for_frame, FrameEdit};
use bodyreshape_core::model::{Attribute, BodyModel, Edit};
use bodyreshape_core::trackfile::Track;
use bodyreshape_core::warp::image::{ImageView, ImageViewMut, Sample};
use bodyreshape_core::warp::protect::pin_background;
use bodyreshape_core::warp::{Backend, Mls, Quality, Rect, WarpParams, Warper};
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct ReshapeArgs {
    /// Folder of frames (PNG, TIFF or EXR, sorted by name; the first is the track's first frame
    /// unless --first-frame says otherwise).
    #[arg(long)]
    frames: PathBuf,
    /// Track file written by `bodyreshape track` or the Body Track node.
    #[arg(long)]
    track: PathBuf,
    /// An attribute change, NAME=VALUE in the attribute's unit: height, leg_length and the
    /// girths (breast, waist, hip) in cm, weight in kg, muscularity in %. Repeatable, e.g.
    /// --set waist=+20 --set height=+10.
    #[arg(long = "set", value_parser = parse_set, required = true)]
    set: Vec<(Attribute, f64)>,
    /// Hold an attribute at its tracked value (repeatable). Default: the paper's companions of
    /// each edited attribute (height edits keep the waist; girth, weight and muscularity edits
    /// keep the height).
    #[arg(long, value_parser = parse_attribute)]
    fix: Vec<Attribute>,
    /// Let an attribute follow the edit even where it is held by default (repeatable).
    #[arg(long, value_parser = parse_attribute)]
    free: Vec<Attribute>,
    /// Frame number of the first file (default: the track's first frame).
    #[arg(long)]
    first_frame: Option<i64>,
    /// View of a multi-view track (1-based).
    #[arg(long, default_value_t = 1)]
    view: usize,
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    backend: BackendArg,
    #[arg(long, value_enum, default_value_t = VariantArg::Rigid)]
    variant: VariantArg,
    /// grid: MLS every 8 px, interpolated (≤ 0.25 px from exact); exact: at every pixel.
    #[arg(long, value_enum, default_value_t = QualityArg::Grid)]
    quality: QualityArg,
    /// MLS weight exponent α in w = 1/d^(2α): higher keeps the warp closer to the body.
    #[arg(long, default_value_t = 2.0)]
    falloff: f32,
    /// Let the warp reach the background (default: background protection on).
    #[arg(long)]
    no_protect: bool,
    /// Write the paper's Fig. 6 check instead of the warp: source (red) and target (green)
    /// constraint points over the frame.
    #[arg(long)]
    overlay: bool,
    /// Output format (default: the input's).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Body model file (default: the embedded model).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Output folder (created); files keep the input names.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Auto,
    Gpu,
    Cpu,
}

#[derive(Clone, Copy, ValueEnum)]
enum VariantArg {
    Rigid,
    Similarity,
    Affine,
}

#[derive(Clone, Copy, ValueEnum)]
enum QualityArg {
    Grid,
    Exact,
}

/// An attribute by its name or a short alias (waist, hip, breast/bust/chest, leg, muscle).
pub fn parse_attribute(s: &str) -> Result<Attribute, String> {
    let n = s.trim().to_ascii_lowercase().replace('-', "_");
    let alias = match n.as_str() {
        "waist" => "waist_girth",
        "hip" | "hips" => "hip_girth",
        "breast" | "bust" | "chest" => "breast_girth",
        "leg" | "legs" => "leg_length",
        "muscle" => "muscularity",
        other => other,
    };
    Attribute::ALL
        .into_iter()
        .find(|a| a.name() == alias)
        .ok_or_else(|| {
            let names: Vec<&str> = Attribute::ALL.iter().map(|a| a.name()).collect();
            format!("unknown attribute `{s}` (one of {})", names.join(", "))
        })
}

fn parse_set(s: &str) -> Result<(Attribute, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not NAME=VALUE (e.g. waist=+20)"))?;
    let v: f64 = value
        .trim()
        .parse()
        .map_err(|_| format!("`{value}` in `{s}` is not a number"))?;
    if !v.is_finite() {
        return Err(format!("`{s}`: the change must be finite"));
    }
    Ok((parse_attribute(name)?, v))
}

/// The edit of `set` with the default holds (see `--fix`), plus `fix`, minus `free`.
pub fn edit_of(set: &[(Attribute, f64)], fix: &[Attribute], free: &[Attribute]) -> Edit {
    let mut e = Edit::with_default_holds(set);
    fix.iter().for_each(|a| e.fixed[a.index()] = true);
    free.iter().for_each(|a| e.fixed[a.index()] = false);
    e
}

/// How frames are reshaped.
pub struct Settings {
    pub edit: Edit,
    pub params: WarpParams,
    pub protect: bool,
    /// 0-based view of the track.
    pub view: usize,
    pub overlay: bool,
}

/// The model's constraint subset and a warper, kept across frames.
pub struct Reshaper<'a> {
    pub model: &'a BodyModel,
    pub track: &'a Track,
    vertices: Vec<u32>,
    warper: Warper,
}

impl<'a> Reshaper<'a> {
    pub fn new(model: &'a BodyModel, track: &'a Track, backend: Backend) -> Result<Self, String> {
        Ok(Reshaper {
            model,
            track,
            vertices: constraint_vertices(model),
            warper: Warper::new(backend).map_err(|e| format!("warp backend: {e}"))?,
        })
    }

    pub fn device_name(&self) -> String {
        self.warper.device_name()
    }

    /// The constraints of track frame `number`, or None outside the track.
    pub fn frame_edit(&self, number: i64, s: &Settings) -> Result<Option<FrameEdit>, String> {
        constraints_for_frame(
            self.model,
            &self.vertices,
            self.track,
            number,
            s.view,
            &s.edit,
        )
        .map_err(|e| e.to_string())
    }

    /// Frame `number` reshaped (a copy outside the track), with its constraints.
    pub fn frame(
        &mut self,
        number: i64,
        src: &Frame,
        s: &Settings,
    ) -> Result<(Frame, Option<FrameEdit>), String> {
        let fe = self.frame_edit(number, s)?;
        let [cw, ch] = self.track.views[s.view].image_size();
        if fe.is_some() && (src.width, src.height) != (cw, ch) {
            return Err(format!(
                "frame {number} is {}×{} but the track's camera expects {cw}×{ch}",
                src.width, src.height
            ));
        }
        let pixels = match &src.pixels {
            Pixels::U8(p) => Pixels::U8(self.typed(p, src, fe.as_ref(), s)?),
            Pixels::U16(p) => Pixels::U16(self.typed(p, src, fe.as_ref(), s)?),
            Pixels::F32(p) => Pixels::F32(self.typed(p, src, fe.as_ref(), s)?),
        };
        let out = Frame {
            width: src.width,
            height: src.height,
            pixels,
        };
        Ok((out, fe))
    }

    fn typed<T: Sample>(
        &mut self,
        data: &[T],
        f: &Frame,
        fe: Option<&FrameEdit>,
        s: &Settings,
    ) -> Result<Vec<T>, String> {
        let mut out = data.to_vec();
        let Some(fe) = fe else {
            return Ok(out);
        };
        let bounds = Rect::new(0, 0, f.width as i32, f.height as i32);
        // Files are stored top row first; the warp works in OFX's y-up pixels, so the rows are
        // walked with a negative stride.
        let rb = -((f.width as usize * 4 * size_of::<T>()) as isize);
        let err = |e| format!("warp: {e}");
        let sv = ImageView::new(data, bounds, 4, rb).map_err(err)?;
        let mut dv = ImageViewMut::new(&mut out, bounds, 4, rb).map_err(err)?;
        if s.overlay {
            draw_points(&mut dv, bounds, &fe.constraints.src, [1.0; 2], SOURCE_RGB);
            draw_points(&mut dv, bounds, &fe.constraints.dst, [1.0; 2], TARGET_RGB);
        } else {
            let c = fe.warp_constraints(s.protect);
            self.warper
                .warp(&s.params, &c, &sv, &mut dv, bounds)
                .map_err(err)?;
            if s.protect {
                pin_background(&sv, &mut dv, bounds, fe.falloff, [1.0; 2]);
            }
        }
        Ok(out)
    }
}

/// Reshape every file of `files` (file i is track frame `first + i`) into `out`.
/// Returns how many frames lay inside the track.
pub fn reshape_sequence(
    reshaper: &mut Reshaper,
    files: &[PathBuf],
    first: i64,
    s: &Settings,
    format: Option<Format>,
    out: &Path,
    label: &str,
) -> Result<usize, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let bar = progress::bar(label, files.len());
    let mut inside = 0;
    for (i, f) in files.iter().enumerate() {
        let src = frames::read(f)?;
        let (img, fe) = reshaper.frame(first + i as i64, &src, s)?;
        inside += fe.is_some() as usize;
        let fmt = format.or(Format::of(f)).unwrap_or(Format::Png);
        frames::write(&frames::output_path(out, f, fmt), &img, fmt)?;
        bar.inc(1);
    }
    bar.finish();
    Ok(inside)
}

pub fn run(a: ReshapeArgs) -> Result<(), String> {
    let t0 = std::time::Instant::now();
    let model = crate::model_cmd::load(a.model.as_ref())?;
    let track = Track::read(&a.track, Some(model.hash()))
        .map_err(|e| format!("track file {}: {e}", a.track.display()))?;
    if a.view == 0 || a.view > track.views.len() {
        return Err(format!(
            "--view {} but the track has {} view(s)",
            a.view,
            track.views.len()
        ));
    }
    if !(a.falloff.is_finite() && a.falloff > 0.0) {
        return Err(format!("--falloff {} must be positive", a.falloff));
    }
    let files = frames::list(&a.frames)?;
    let settings = Settings {
        edit: edit_of(&a.set, &a.fix, &a.free),
        params: WarpParams {
            variant: match a.variant {
                VariantArg::Rigid => Mls::Rigid,
                VariantArg::Similarity => Mls::Similarity,
                VariantArg::Affine => Mls::Affine,
            },
            quality: match a.quality {
                QualityArg::Grid => Quality::default(),
                QualityArg::Exact => Quality::Exact,
            },
            alpha: a.falloff,
            ..WarpParams::default()
        },
        protect: !a.no_protect,
        view: a.view - 1,
        overlay: a.overlay,
    };
    let backend = match a.backend {
        BackendArg::Auto => Backend::Auto,
        BackendArg::Gpu => Backend::Gpu,
        BackendArg::Cpu => Backend::Cpu,
    };
    let mut reshaper = Reshaper::new(&model, &track, backend)?;
    let first = a.first_frame.unwrap_or(track.first_frame);
    let inside = reshape_sequence(
        &mut reshaper,
        &files,
        first,
        &settings,
        a.format,
        &a.out,
        "reshape",
    )?;
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({
            "out": a.out,
            "frames": files.len(),
            "reshaped": inside,
            "copied_outside_track": files.len() - inside,
            "device": reshaper.device_name(),
            "edit": settings.edit,
            "seconds": secs,
        })
    );
    Ok(())
}
