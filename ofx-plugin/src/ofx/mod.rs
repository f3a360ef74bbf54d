//! Safe OFX layer over `openfx-sys`. [`sys`] holds all the `unsafe` code; this module adds
//! the error type and typed helpers for describing parameters and clips, so that a node is
//! plain Rust: a dispatch function from action names to handlers.

pub mod sys;

pub use sys::{
    host_cpu_count, stat, Clip, Depth, Effect, HostBuffer, Image, Param, ParamSet, Progress,
    PropSet,
};

use openfx_sys as ofx;
use std::fmt;

/// Why an action failed.
#[derive(Debug)]
pub enum Error {
    /// A host call returned this status.
    Status(&'static str, ofx::OfxStatus),
    /// A failure to report to the user.
    Msg(String),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Status(what, s) => write!(f, "host call {what} returned status {s}"),
            Error::Msg(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for Error {}

/// Result of OFX calls and actions.
pub type Result<T> = std::result::Result<T, Error>;

/// `kOfxStatReplyDefault`: let the host do its default.
pub fn reply_default() -> Result<ofx::OfxStatus> {
    Ok(stat::REPLY_DEFAULT)
}

/// Common descriptor properties of a parameter.
pub fn describe_param(p: &PropSet, label: &str, hint: &str) -> Result<()> {
    p.set_str(ofx::kOfxPropLabel, 0, label)?;
    p.set_str(ofx::kOfxParamPropHint, 0, hint)
}

/// A double parameter with default, hard range and display range.
pub struct DoubleParam<'a> {
    /// Script name.
    pub name: &'a str,
    /// UI label.
    pub label: &'a str,
    /// Tooltip.
    pub hint: &'a str,
    /// Default value.
    pub default: f64,
    /// Hard range.
    pub range: (f64, f64),
    /// Slider range.
    pub display: (f64, f64),
    /// Keyframable.
    pub animates: bool,
}

impl DoubleParam<'_> {
    /// Define it in `params`.
    pub fn define(&self, params: &ParamSet) -> Result<PropSet> {
        let p = params.define(ofx::kOfxParamTypeDouble, self.name)?;
        describe_param(&p, self.label, self.hint)?;
        p.set_double(ofx::kOfxParamPropDefault, 0, self.default)?;
        p.set_double(ofx::kOfxParamPropMin, 0, self.range.0)?;
        p.set_double(ofx::kOfxParamPropMax, 0, self.range.1)?;
        p.set_double(ofx::kOfxParamPropDisplayMin, 0, self.display.0)?;
        p.set_double(ofx::kOfxParamPropDisplayMax, 0, self.display.1)?;
        p.set_int(ofx::kOfxParamPropAnimates, 0, self.animates as i32)?;
        Ok(p)
    }
}

/// A boolean parameter.
pub fn define_bool(
    params: &ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    default: bool,
) -> Result<PropSet> {
    let p = params.define(ofx::kOfxParamTypeBoolean, name)?;
    describe_param(&p, label, hint)?;
    p.set_int(ofx::kOfxParamPropDefault, 0, default as i32)?;
    Ok(p)
}

/// A choice parameter with `options` (labels); default is option 0.
pub fn define_choice(
    params: &ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    options: &[&str],
) -> Result<PropSet> {
    let p = params.define(ofx::kOfxParamTypeChoice, name)?;
    describe_param(&p, label, hint)?;
    for (i, o) in options.iter().enumerate() {
        p.set_str(ofx::kOfxParamPropChoiceOption, i as i32, o)?;
    }
    p.set_int(ofx::kOfxParamPropDefault, 0, 0)?;
    p.set_int(ofx::kOfxParamPropAnimates, 0, 0)?;
    Ok(p)
}

/// An integer parameter with a range.
pub fn define_int(
    params: &ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    default: i32,
    range: (i32, i32),
) -> Result<PropSet> {
    let p = params.define(ofx::kOfxParamTypeInteger, name)?;
    describe_param(&p, label, hint)?;
    p.set_int(ofx::kOfxParamPropDefault, 0, default)?;
    p.set_int(ofx::kOfxParamPropMin, 0, range.0)?;
    p.set_int(ofx::kOfxParamPropMax, 0, range.1)?;
    p.set_int(ofx::kOfxParamPropDisplayMin, 0, range.0)?;
    p.set_int(ofx::kOfxParamPropDisplayMax, 0, range.1)?;
    p.set_int(ofx::kOfxParamPropAnimates, 0, 0)?;
    Ok(p)
}

/// A file-path string parameter (not animated): a file to open (`exists`, the host's file
/// chooser wants an existing file) or to save.
pub fn define_file_path(
    params: &ParamSet,
    name: &str,
    label: &str,
    hint: &str,
    exists: bool,
) -> Result<PropSet> {
    let p = params.define(ofx::kOfxParamTypeString, name)?;
    describe_param(&p, label, hint)?;
    p.set_names(
        ofx::kOfxParamPropStringMode,
        &[ofx::kOfxParamStringIsFilePath],
    )?;
    p.set_int(ofx::kOfxParamPropStringFilePathExists, 0, exists as i32)?;
    p.set_int(ofx::kOfxParamPropAnimates, 0, 0)?;
    p.set_str(ofx::kOfxParamPropDefault, 0, "")?;
    Ok(p)
}

/// The actions every node answers alike, or `None` for the others: load and unload (the host
/// suites), create and destroy (the instance data `make` builds), and the region of definition
/// (the Source's: the nodes warp or pass the frame, never grow it).
pub fn common_action<I: Send + Sync + 'static>(
    action: &str,
    effect: Effect,
    in_args: &PropSet,
    out_args: &PropSet,
    make: impl FnOnce(Effect) -> Result<I>,
) -> Option<Result<ofx::OfxStatus>> {
    let is = |name: &[u8]| is_name(name, action);
    let ok = |r: Result<()>| Some(r.map(|()| stat::OK));
    if is(ofx::kOfxActionLoad) {
        ok(sys::load_suites())
    } else if is(ofx::kOfxActionUnload) {
        sys::unload_suites();
        ok(Ok(()))
    } else if is(ofx::kOfxActionCreateInstance) {
        ok(make(effect).and_then(|i| sys::set_instance_data(effect, i)))
    } else if is(ofx::kOfxActionDestroyInstance) {
        ok(sys::take_instance_data::<I>(effect))
    } else if is(ofx::kOfxImageEffectActionGetRegionOfDefinition) {
        ok((|| {
            let time = in_args.get_double(ofx::kOfxPropTime, 0)?;
            let rod = effect
                .clip(ofx::kOfxImageEffectSimpleSourceClipName)?
                .region_of_definition(time)?;
            out_args.set_doubles(ofx::kOfxImageEffectPropRegionOfDefinition, &rod)
        })())
    } else {
        None
    }
}

/// The describe properties both nodes share: label, grouping, description, the Filter and
/// General contexts, 8/16-bit and float, fully thread-safe rendering with tiles and
/// multi-resolution; `temporal`: the node reads clip images at other times.
pub fn describe_effect(
    effect: Effect,
    label: &str,
    description: &str,
    temporal: bool,
) -> Result<()> {
    let p = effect.props()?;
    p.set_str(ofx::kOfxPropLabel, 0, label)?;
    p.set_str(ofx::kOfxImageEffectPluginPropGrouping, 0, "Transform")?;
    p.set_str(ofx::kOfxPropPluginDescription, 0, description)?;
    p.set_names(
        ofx::kOfxImageEffectPropSupportedContexts,
        &[
            ofx::kOfxImageEffectContextFilter,
            ofx::kOfxImageEffectContextGeneral,
        ],
    )?;
    p.set_names(
        ofx::kOfxImageEffectPropSupportedPixelDepths,
        &[
            ofx::kOfxBitDepthByte,
            ofx::kOfxBitDepthShort,
            ofx::kOfxBitDepthFloat,
        ],
    )?;
    p.set_int(ofx::kOfxImageEffectPluginPropSingleInstance, 0, 0)?;
    p.set_int(ofx::kOfxImageEffectPluginPropHostFrameThreading, 0, 0)?;
    p.set_names(
        ofx::kOfxImageEffectPluginRenderThreadSafety,
        &[ofx::kOfxImageEffectRenderFullySafe],
    )?;
    p.set_int(ofx::kOfxImageEffectPropSupportsMultiResolution, 0, 1)?;
    p.set_int(ofx::kOfxImageEffectPropSupportsTiles, 0, 1)?;
    p.set_int(
        ofx::kOfxImageEffectPropTemporalClipAccess,
        0,
        temporal as i32,
    )?;
    p.set_int(ofx::kOfxImageEffectPropSupportsMultipleClipDepths, 0, 0)?;
    p.set_int(ofx::kOfxImageEffectPropSupportsMultipleClipPARs, 0, 0)?;
    Ok(())
}

/// A push button; pressing it sends kOfxActionInstanceChanged with its name.
pub fn define_button(params: &ParamSet, name: &str, label: &str, hint: &str) -> Result<PropSet> {
    let p = params.define(ofx::kOfxParamTypePushButton, name)?;
    describe_param(&p, label, hint)?;
    Ok(p)
}

/// Is OFX name constant `name` (NUL-terminated) equal to `s`?
pub fn is_name(name: &[u8], s: &str) -> bool {
    &name[..name.len() - 1] == s.as_bytes()
}

/// Render arguments of `kOfxImageEffectActionRender`.
pub struct RenderArgs {
    /// Frame time.
    pub time: f64,
    /// Render scale (x, y).
    pub scale: [f64; 2],
    /// Output pixels to fill.
    pub window: bodyreshape_core::warp::Rect,
}

impl RenderArgs {
    /// Read them from the action's in-arguments.
    pub fn read(in_args: &PropSet) -> Result<RenderArgs> {
        let w = in_args.get_ints::<4>(ofx::kOfxImageEffectPropRenderWindow)?;
        Ok(RenderArgs {
            time: in_args.get_double(ofx::kOfxPropTime, 0)?,
            scale: in_args.get_doubles::<2>(ofx::kOfxImageEffectPropRenderScale)?,
            window: bodyreshape_core::warp::Rect::new(w[0], w[1], w[2], w[3]),
        })
    }
}
