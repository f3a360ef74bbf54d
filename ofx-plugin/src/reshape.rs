//! The Body Reshape node: warps each frame so the tracked actor takes the edited shape.

use crate::ofx::sys::interact::{effect_of, set_overlay, Interact, Overlay};
use crate::ofx::{
    self, is_name, stat, sys, Depth, DoubleParam, Effect, Image, ParamSet, PropSet, RenderArgs,
};
use crate::shared::{self, TrackCache, TrackResult};
use crate::viewer;
use bodyreshape_core::edit::overlay::{draw_points, SOURCE_RGB, TARGET_RGB};
use bodyreshape_core::edit::{constraint_vertices, constraints_for_frame, FrameEdit};
use bodyreshape_core::model::{Attribute, BodyModel, Edit};
use bodyreshape_core::warp::image::{ImageView, ImageViewMut, Sample};
use bodyreshape_core::warp::protect::pin_background;
use bodyreshape_core::warp::{self, Backend, Constraints, Mls, Quality, Rect, WarpParams, Warper};
use openfx_sys as k;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, OnceLock};

/// Plugin identifier (reverse domain); also the icon's file name.
pub const PLUGIN_ID: &std::ffi::CStr = c"org.bodyreshape.BodyReshape";
/// Plugin version (major, minor).
pub const VERSION: (u32, u32) = (1, 0);
/// The host-visible plugin record.
pub static RECORD: sys::PluginRecord = sys::PluginRecord::new::<BodyReshape>(PLUGIN_ID, VERSION);

/// The node type.
pub struct BodyReshape;

impl sys::Node for BodyReshape {
    const LABEL: &'static str = "Body Reshape";
    fn dispatch(
        action: &str,
        effect: Effect,
        in_args: PropSet,
        out_args: PropSet,
    ) -> ofx::Result<i32> {
        dispatch(action, effect, in_args, out_args)
    }
}

const DESCRIPTION: &str = "Changes the body shape of a tracked actor: taller, slimmer, more \
muscular, a wider waist. Connect the footage to Source and set Track File to the file the \
Body Track node wrote for this clip. Each attribute slider is an offset in real units (cm, kg, %) \
and can be keyframed; attributes marked Fixed keep their value while others change. The frame is \
warped with moving least squares so the background stays in place (Protect Background). Output \
'Constraints' shows the tracked (red) and target (green) body points for checking.";

/// Default MLS weight exponent: with 10 constraints per body part, α = 2 carries the
/// projected silhouette change to the waist within 15 % (α = 1: 28 % short), measured by the
/// `waist_edit_widens_the_silhouette_by_the_projected_amount` test.
const DEFAULT_ALPHA: f64 = 2.0;

/// Parameter script names.
const TRACK_FILE: &str = "trackFile";
const VARIANT: &str = "mlsVariant";
const ALPHA: &str = "falloff";
const QUALITY: &str = "quality";
const BACKEND: &str = "backend";
const PROTECT: &str = "protectBackground";
const VIEW: &str = "view";
const OUTPUT: &str = "output";
const MIX: &str = "mix";
const MASK_INVERT: &str = "maskInvert";
const MASK_CLIP: &[u8] = b"Mask\0";

/// Hard and slider range of each attribute offset, in its unit.
fn attribute_range(a: Attribute) -> (f64, f64) {
    match a {
        Attribute::Height => (40.0, 20.0),
        Attribute::Weight => (60.0, 30.0),
        Attribute::BreastGirth | Attribute::WaistGirth | Attribute::HipGirth => (60.0, 30.0),
        Attribute::LegLength => (30.0, 15.0),
        Attribute::Muscularity => (50.0, 25.0),
    }
}

fn fixed_name(a: Attribute) -> String {
    format!("{}_fixed", a.name())
}

/// The paper's default holds: height is kept unless edited (§5.1: most edits keep it).
fn fixed_default(a: Attribute) -> bool {
    a == Attribute::Height
}

fn label(a: Attribute) -> String {
    let n = a.name().replace('_', " ");
    let mut c = n.chars();
    let first = c.next().map(|f| f.to_ascii_uppercase()).unwrap_or(' ');
    format!("{first}{}", c.as_str())
}

fn dispatch(action: &str, effect: Effect, in_args: PropSet, out_args: PropSet) -> ofx::Result<i32> {
    let is = |name: &[u8]| ofx::is_name(name, action);
    if let Some(r) = ofx::common_action(action, effect, &in_args, &out_args, Instance::new) {
        return r;
    }
    if is(k::kOfxActionDescribe) {
        describe(effect)
    } else if is(k::kOfxImageEffectActionDescribeInContext) {
        describe_in_context(effect, &in_args)
    } else if is(k::kOfxImageEffectActionRender) {
        sys::with_instance_data(effect, |i: &Instance| i.render(effect, &in_args))
    } else if is(k::kOfxImageEffectActionIsIdentity) {
        sys::with_instance_data(effect, |i: &Instance| {
            i.is_identity(effect, &in_args, &out_args)
        })
    } else if is(k::kOfxImageEffectActionGetRegionsOfInterest) {
        sys::with_instance_data(effect, |i: &Instance| {
            i.regions_of_interest(effect, &in_args, &out_args)
        })
    } else if is(k::kOfxImageEffectActionGetClipPreferences) {
        clip_preferences(effect, &out_args)
    } else if is(k::kOfxActionInstanceChanged) {
        sys::with_instance_data(effect, |i: &Instance| i.instance_changed(effect, &in_args))
    } else if is(k::kOfxImageEffectActionBeginSequenceRender)
        || is(k::kOfxImageEffectActionEndSequenceRender)
    {
        Ok(stat::OK)
    } else {
        ofx::reply_default()
    }
}

fn describe(effect: Effect) -> ofx::Result<i32> {
    ofx::describe_effect(effect, "Body Reshape", DESCRIPTION, false)?;
    set_overlay::<ReshapeOverlay>(&effect.props()?)?;
    Ok(stat::OK)
}

/// The read-only overlay: the tracked model and the pins of the current frame in the
/// chosen view, as Body Track draws them (pins are edited there).
struct ReshapeOverlay;

impl Overlay for ReshapeOverlay {
    const LABEL: &'static str = "Body Reshape";
    fn dispatch(
        action: &str,
        _interact: Interact,
        in_args: PropSet,
        _out_args: PropSet,
    ) -> ofx::Result<i32> {
        let is = |name: &[u8]| is_name(name, action);
        if is(k::kOfxActionDescribe)
            || is(k::kOfxActionCreateInstance)
            || is(k::kOfxActionDestroyInstance)
        {
            return Ok(stat::OK);
        }
        if !is(k::kOfxInteractActionDraw) {
            return ofx::reply_default();
        }
        let effect = effect_of(&in_args)?;
        let time = in_args.get_double(k::kOfxPropTime, 0)?;
        let settings = Settings::at(&effect.params()?, time)?;
        sys::with_instance_data(effect, |i: &Instance| {
            match i.track(&settings.track_file).as_deref() {
                Ok(Ok(track)) => viewer::draw(&in_args, i.shared.model, track, settings.view),
                // Nothing to draw; the render reports why.
                _ => Ok(stat::OK),
            }
        })
    }
}

fn describe_in_context(effect: Effect, in_args: &PropSet) -> ofx::Result<i32> {
    let context = in_args.get_str(k::kOfxImageEffectPropContext, 0)?;
    let comps: &[&[u8]] = &[
        k::kOfxImageComponentRGBA,
        k::kOfxImageComponentRGB,
        k::kOfxImageComponentAlpha,
    ];
    for name in [
        k::kOfxImageEffectSimpleSourceClipName.as_slice(),
        k::kOfxImageEffectOutputClipName,
    ] {
        let c = effect.define_clip(name)?;
        c.set_names(k::kOfxImageEffectPropSupportedComponents, comps)?;
        c.set_int(k::kOfxImageEffectPropSupportsTiles, 0, 1)?;
    }
    if context.as_bytes()
        == &k::kOfxImageEffectContextGeneral[..k::kOfxImageEffectContextGeneral.len() - 1]
    {
        let m = effect.define_clip(MASK_CLIP)?;
        m.set_names(
            k::kOfxImageEffectPropSupportedComponents,
            &[k::kOfxImageComponentAlpha],
        )?;
        m.set_int(k::kOfxImageClipPropOptional, 0, 1)?;
        m.set_int(k::kOfxImageClipPropIsMask, 0, 1)?;
        m.set_int(k::kOfxImageEffectPropSupportsTiles, 0, 1)?;
    }
    let params = effect.params()?;
    ofx::define_file_path(
        &params,
        TRACK_FILE,
        "Track File",
        "The track file (.track) Body Track or bodyreshape track wrote for this clip (pose per frame and shape).",
        true,
    )?;
    for a in Attribute::ALL {
        let (hard, soft) = attribute_range(a);
        let lbl = format!("{} ({})", label(a), a.unit());
        let hint = format!(
            "Change of the actor's {} in {}. 0 keeps it.",
            a.name().replace('_', " "),
            a.unit()
        );
        DoubleParam {
            name: a.name(),
            label: &lbl,
            hint: &hint,
            default: 0.0,
            range: (-hard, hard),
            display: (-soft, soft),
            animates: true,
        }
        .define(&params)?;
        ofx::define_bool(
            &params,
            &fixed_name(a),
            &format!("Fixed {}", label(a).to_lowercase()),
            "Hold this attribute at its tracked value while other attributes change (unless it is edited itself).",
            fixed_default(a),
        )?;
    }
    ofx::define_choice(
        &params,
        VARIANT,
        "MLS Variant",
        "Moving least squares transform: rigid distorts least, similarity allows uniform scale, affine also shear.",
        &["Rigid", "Similarity", "Affine"],
    )?;
    DoubleParam {
        name: ALPHA,
        label: "Weight Falloff",
        hint: "Exponent α of the MLS weights 1/d^(2α). Higher keeps each body point's pull local, \
so silhouette edges follow the nearest body points (2 by default; Schaefer et al. use 1).",
        default: DEFAULT_ALPHA,
        range: (0.5, 4.0),
        display: (0.5, 4.0),
        animates: true,
    }
    .define(&params)?;
    ofx::define_choice(
        &params,
        QUALITY,
        "Quality",
        "Grid evaluates the warp every few pixels and interpolates (fast); Exact evaluates every pixel.",
        &["Grid", "Exact"],
    )?;
    ofx::define_choice(
        &params,
        BACKEND,
        "Backend",
        "Auto uses a hardware GPU when one is found, else the CPU; GPU also accepts a software Vulkan device.",
        &["Auto", "GPU", "CPU"],
    )?;
    ofx::define_bool(
        &params,
        PROTECT,
        "Protect Background",
        "Pin the background outside the actor so lines and edges away from the body do not bend.",
        true,
    )?;
    ofx::define_int(
        &params,
        VIEW,
        "View",
        "Which camera of a multi-view track this clip shows (1 = first).",
        1,
        (1, 16),
    )?;
    ofx::define_choice(
        &params,
        OUTPUT,
        "Output",
        "Reshaped: the edited frame. Constraints: the frame with the tracked (red) and target (green) body points.",
        &["Reshaped", "Constraints"],
    )?;
    DoubleParam {
        name: MIX,
        label: "Mix",
        hint: "Blend between the source (0) and the reshaped frame (1).",
        default: 1.0,
        range: (0.0, 1.0),
        display: (0.0, 1.0),
        animates: true,
    }
    .define(&params)?;
    ofx::define_bool(
        &params,
        MASK_INVERT,
        "Invert Mask",
        "Reshape outside the mask instead.",
        false,
    )?;
    Ok(stat::OK)
}

/// Output components and premultiplication follow the Source.
pub(crate) fn clip_preferences(effect: Effect, out_args: &PropSet) -> ofx::Result<i32> {
    let src = effect
        .clip(k::kOfxImageEffectSimpleSourceClipName)?
        .props()?;
    let comps = src.get_str(k::kOfxImageEffectPropComponents, 0)?;
    out_args.set_str(b"OfxImageClipPropComponents_Output\0", 0, &comps)?;
    if let Ok(pm) = src.get_str(k::kOfxImageEffectPropPreMultiplication, 0) {
        out_args.set_str(k::kOfxImageEffectPropPreMultiplication, 0, &pm)?;
    }
    Ok(stat::OK)
}

/// Node settings at one time.
struct Settings {
    track_file: PathBuf,
    edit: Edit,
    variant: Mls,
    alpha: f32,
    quality: Quality,
    backend: Backend,
    protect: bool,
    view: usize,
    overlay: bool,
    mix: f64,
    mask_invert: bool,
}

impl Settings {
    fn at(params: &ParamSet, time: f64) -> ofx::Result<Settings> {
        let mut edit = Edit {
            delta: [0.0; 7],
            fixed: [false; 7],
        };
        for a in Attribute::ALL {
            edit.delta[a.index()] = params.get(a.name())?.double_at(time)?;
            edit.fixed[a.index()] = params.get(&fixed_name(a))?.int_at(time)? != 0;
        }
        let choice = |n: &str| params.get(n)?.int_at(time);
        Ok(Settings {
            track_file: PathBuf::from(params.get(TRACK_FILE)?.string()?),
            edit,
            variant: [Mls::Rigid, Mls::Similarity, Mls::Affine]
                [choice(VARIANT)?.clamp(0, 2) as usize],
            alpha: params.get(ALPHA)?.double_at(time)? as f32,
            quality: if choice(QUALITY)? == 1 {
                Quality::Exact
            } else {
                Quality::default()
            },
            backend: [Backend::Auto, Backend::Gpu, Backend::Cpu]
                [choice(BACKEND)?.clamp(0, 2) as usize],
            protect: choice(PROTECT)? != 0,
            view: (choice(VIEW)?.max(1) - 1) as usize,
            overlay: choice(OUTPUT)? == 1,
            mix: params.get(MIX)?.double_at(time)?,
            mask_invert: choice(MASK_INVERT)? != 0,
        })
    }

    fn edits_nothing(&self) -> bool {
        self.edit.delta.iter().all(|&d| d == 0.0)
    }
}

/// The model and its constraint subset, loaded once from the bundle's Resources.
struct Shared {
    model: &'static BodyModel,
    vertices: Vec<u32>,
}

fn shared(bundle: &Path) -> Result<&'static Shared, String> {
    static SHARED: OnceLock<Result<Shared, String>> = OnceLock::new();
    SHARED
        .get_or_init(|| {
            let model = shared::model(bundle)?;
            let vertices = constraint_vertices(model);
            Ok(Shared { model, vertices })
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// Per-instance state; every field is safe to share between render threads.
struct Instance {
    shared: &'static Shared,
    track: TrackCache,
    gpu: Mutex<Option<(Backend, Warper)>>,
    message_posted: AtomicBool,
}

impl Instance {
    fn new(effect: Effect) -> ofx::Result<Instance> {
        let bundle = effect.props()?.get_str(k::kOfxPluginPropFilePath, 0)?;
        let shared = shared(Path::new(&bundle)).map_err(ofx::Error::Msg)?;
        Ok(Instance {
            shared,
            track: TrackCache::default(),
            gpu: Mutex::new(None),
            message_posted: AtomicBool::new(false),
        })
    }

    /// The track at `path`, read once per (path, size, mtime).
    fn track(&self, path: &Path) -> Result<TrackResult, String> {
        self.track.get(self.shared.model, path)
    }

    /// Constraints for `time`, or None when the frame is outside the track.
    fn frame_edit(&self, s: &Settings, time: f64) -> Result<Option<FrameEdit>, String> {
        let track = self.track(&s.track_file)?;
        let track = track.as_ref().as_ref().map_err(Clone::clone)?;
        constraints_for_frame(
            self.shared.model,
            &self.shared.vertices,
            track,
            time.round() as i64,
            s.view,
            &s.edit,
        )
        .map_err(|e| e.to_string())
    }

    fn is_identity(
        &self,
        effect: Effect,
        in_args: &PropSet,
        out_args: &PropSet,
    ) -> ofx::Result<i32> {
        let time = in_args.get_double(k::kOfxPropTime, 0)?;
        let s = Settings::at(&effect.params()?, time)?;
        // A track that cannot be read is not identity: the render reports it.
        let outside_track = self.track(&s.track_file).is_ok_and(|t| {
            t.as_ref()
                .as_ref()
                .is_ok_and(|t| t.frame(time.round() as i64).is_none())
        });
        let identity = s.mix == 0.0 || (!s.overlay && s.edits_nothing()) || outside_track;
        if !identity {
            return ofx::reply_default();
        }
        out_args.set_str(k::kOfxPropName, 0, "Source")?;
        out_args.set_double(k::kOfxPropTime, 0, time)?;
        Ok(stat::OK)
    }

    fn regions_of_interest(
        &self,
        effect: Effect,
        in_args: &PropSet,
        out_args: &PropSet,
    ) -> ofx::Result<i32> {
        let time = in_args.get_double(k::kOfxPropTime, 0)?;
        let roi = in_args.get_doubles::<4>(k::kOfxImageEffectPropRegionOfInterest)?;
        let s = Settings::at(&effect.params()?, time)?;
        let need = match self.frame_edit(&s, time) {
            Ok(Some(fe)) if !s.overlay => source_region(&fe.warp_constraints(s.protect), &s, roi),
            _ => roi,
        };
        out_args.set_doubles(b"OfxImageClipPropRoI_Source\0", &need)?;
        Ok(stat::OK)
    }

    fn instance_changed(&self, effect: Effect, in_args: &PropSet) -> ofx::Result<i32> {
        let name = in_args.get_str(k::kOfxPropName, 0)?;
        if name == TRACK_FILE {
            let time = in_args.get_double(k::kOfxPropTime, 0)?;
            let s = Settings::at(&effect.params()?, time)?;
            match self
                .track(&s.track_file)
                .and_then(|t| t.as_ref().clone().map(|_| ()))
            {
                Ok(()) => self.clear_message(effect),
                Err(e) => self.post(effect, &e),
            }
        }
        Ok(stat::OK)
    }

    fn post(&self, effect: Effect, msg: &str) {
        effect.error_message(&format!("Body Reshape: {msg}"));
        self.message_posted.store(true, Ordering::SeqCst);
    }

    fn clear_message(&self, effect: Effect) {
        if self.message_posted.swap(false, Ordering::SeqCst) {
            effect.clear_message();
        }
    }

    fn render(&self, effect: Effect, in_args: &PropSet) -> ofx::Result<i32> {
        let args = RenderArgs::read(in_args)?;
        let s = Settings::at(&effect.params()?, args.time)?;
        let fe = match self.frame_edit(&s, args.time) {
            Ok(fe) => fe,
            Err(e) => {
                self.post(effect, &e);
                return Ok(stat::FAILED);
            }
        };
        let src = effect
            .clip(k::kOfxImageEffectSimpleSourceClipName)?
            .image(args.time, None)?
            .ok_or(ofx::Error::Msg("no source image".into()))?;
        let mut dst = effect
            .clip(k::kOfxImageEffectOutputClipName)?
            .image(args.time, None)?
            .ok_or(ofx::Error::Msg("no output image".into()))?;
        let mask = match effect.clip(MASK_CLIP) {
            Ok(c) if c.props()?.get_int(k::kOfxImageClipPropConnected, 0)? != 0 => {
                c.image(args.time, None)?
            }
            _ => None,
        };
        if effect.aborted() {
            return Ok(stat::OK);
        }
        if src.depth != dst.depth || src.components != dst.components {
            return Err(ofx::Error::Msg("source and output formats differ".into()));
        }
        let job = Job {
            settings: &s,
            frame: fe.as_ref(),
            args: &args,
            mask: mask.as_ref(),
        };
        let r = match src.depth {
            Depth::U8 => self.render_typed::<u8>(&job, &src, &mut dst),
            Depth::U16 => self.render_typed::<u16>(&job, &src, &mut dst),
            Depth::F32 => self.render_typed::<f32>(&job, &src, &mut dst),
        };
        match r {
            Ok(()) => {
                self.clear_message(effect);
                Ok(stat::OK)
            }
            Err(e) => {
                self.post(effect, &e.to_string());
                Ok(stat::FAILED)
            }
        }
    }

    fn render_typed<T: Sample>(&self, job: &Job, src: &Image, dst: &mut Image) -> ofx::Result<()> {
        let sv = src.view::<T>()?;
        let mut dv = dst.view_mut::<T>()?;
        let window = job.args.window;
        let scale = job.args.scale.map(|v| v as f32);
        match job.frame {
            None => copy(&sv, &mut dv, window),
            Some(fe) if job.settings.overlay => {
                copy(&sv, &mut dv, window);
                draw_points(&mut dv, window, &fe.constraints.src, scale, SOURCE_RGB);
                draw_points(&mut dv, window, &fe.constraints.dst, scale, TARGET_RGB);
            }
            Some(fe) => {
                let c = fe.warp_constraints(job.settings.protect);
                let params = warp_params(job.settings, scale);
                self.warp(job.settings.backend, &params, &c, &sv, &mut dv, window)?;
                if job.settings.protect {
                    pin_background(&sv, &mut dv, window, fe.falloff, scale);
                }
            }
        }
        let mask = match job.mask {
            Some(m) => Some(m.view::<T>()?),
            None => None,
        };
        if job.settings.mix < 1.0 || mask.is_some() {
            blend(
                &sv,
                &mut dv,
                window,
                job.settings.mix as f32,
                mask.as_ref(),
                job.settings.mask_invert,
            );
        }
        Ok(())
    }

    fn warp<T: Sample>(
        &self,
        backend: Backend,
        params: &WarpParams,
        c: &Constraints,
        src: &ImageView<T>,
        dst: &mut ImageViewMut<T>,
        window: Rect,
    ) -> ofx::Result<()> {
        let err = |e: warp::WarpError| ofx::Error::Msg(format!("warp failed: {e}"));
        if backend == Backend::Cpu {
            return warp::warp_cpu(params, c, src, dst, window).map_err(err);
        }
        let mut gpu = self.gpu.lock().unwrap_or_else(|e| e.into_inner());
        if gpu.as_ref().is_none_or(|(b, _)| *b != backend) {
            *gpu = Some((backend, Warper::new(backend).map_err(err)?));
        }
        let (_, w) = gpu.as_mut().expect("set above");
        w.warp(params, c, src, dst, window).map_err(err)
    }
}

struct Job<'a> {
    settings: &'a Settings,
    frame: Option<&'a FrameEdit>,
    args: &'a RenderArgs,
    mask: Option<&'a Image>,
}

fn warp_params(s: &Settings, scale: [f32; 2]) -> WarpParams {
    WarpParams {
        variant: s.variant,
        quality: s.quality,
        render_scale: scale,
        alpha: s.alpha,
        ..WarpParams::default()
    }
}

/// Source region (canonical) that output region `roi` reads: the backward map evaluated on a
/// lattice over `roi`, padded by one lattice step (the map is smooth at that scale) and the
/// filter footprint.
fn source_region(c: &Constraints, s: &Settings, roi: [f64; 4]) -> [f64; 4] {
    const STEP: f64 = 4.0;
    let Ok(field) = warp::prepare(&warp_params(s, [1.0, 1.0]), c) else {
        return roi;
    };
    let mut b = roi;
    let nx = ((roi[2] - roi[0]) / STEP).ceil().max(1.0) as usize;
    let ny = ((roi[3] - roi[1]) / STEP).ceil().max(1.0) as usize;
    let mut pad = 0.0f64;
    for j in 0..=ny {
        for i in 0..=nx {
            let x = (roi[0] + (roi[2] - roi[0]) * i as f64 / nx as f64) as f32;
            let y = (roi[1] + (roi[3] - roi[1]) * j as f64 / ny as f64) as f32;
            let d = field.displacement([x, y]);
            let (sx, sy) = ((x + d[0]) as f64, (y + d[1]) as f64);
            b = [b[0].min(sx), b[1].min(sy), b[2].max(sx), b[3].max(sy)];
            pad = pad.max(d[0].abs().max(d[1].abs()) as f64);
        }
    }
    // Between lattice points the displacement can exceed the sampled values by at most its
    // variation over one step; bound that by 25 % of the largest displacement plus 2 px.
    let m = 0.25 * pad + STEP + 2.0;
    [b[0] - m, b[1] - m, b[2] + m, b[3] + m]
}

/// Copy `src` into `window` of `dst` (transparent black outside the source).
pub(crate) fn copy<T: Sample>(src: &ImageView<T>, dst: &mut ImageViewMut<T>, window: Rect) {
    let c = src.components();
    let sb = src.bounds();
    for (y, row) in dst.rows_mut(window) {
        for (i, px) in row.chunks_mut(c).enumerate() {
            let x = window.x0 + i as i32;
            if x >= sb.x0 && x < sb.x1 && y >= sb.y0 && y < sb.y1 {
                let o = (x - sb.x0) as usize * c;
                px.copy_from_slice(&src.row(y)[o..o + c]);
            } else {
                px.fill(T::default());
            }
        }
    }
}

/// out = src + (out − src)·mix·mask, mask from the last component of the mask image.
fn blend<T: Sample>(
    src: &ImageView<T>,
    dst: &mut ImageViewMut<T>,
    window: Rect,
    mix: f32,
    mask: Option<&ImageView<T>>,
    invert: bool,
) {
    let c = src.components();
    for (y, row) in dst.rows_mut(window) {
        for (i, px) in row.chunks_mut(c).enumerate() {
            let x = window.x0 + i as i32;
            let mut m = mix;
            if let Some(mv) = mask {
                let a = mv.component_or_zero(x, y, mv.components() - 1) / T::WHITE;
                let a = a.clamp(0.0, 1.0);
                m *= if invert { 1.0 - a } else { a };
            }
            for (ch, v) in px.iter_mut().enumerate() {
                let s = src.component_or_zero(x, y, ch);
                *v = T::from_f32(s + (v.to_f32() - s) * m);
            }
        }
    }
}
