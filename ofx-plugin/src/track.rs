//! The Body Track node: fits the body model to the actor in the clip when the user presses
//! Track, and writes the track file Body Reshape reads. Renders the Source, or the fitted
//! model's outline and joints over it for checking.

mod frames;
mod interact;
mod overlay;
mod run;

use crate::ofx::sys::interact::set_overlay;
use crate::ofx::{self, is_name, stat, sys, Depth, Effect, Image, ParamSet, PropSet, RenderArgs};
use crate::shared::{self, TrackCache};
use bodyreshape_core::camera::{read_camera_file, Camera};
use bodyreshape_core::model::BodyModel;
use bodyreshape_core::track::retrack::Direction;
use bodyreshape_core::track::smooth::DEFAULT_SMOOTHING;
use bodyreshape_core::track::{TrackOptions, TrackerError};
use bodyreshape_core::trackfile::{Link, Pin, Track};
use bodyreshape_core::warp::image::Sample;
use frames::{MatteSource, ViewInput};
use openfx_sys as k;
use overlay::Marks;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// Plugin identifier (reverse domain); also the icon's file name.
pub const PLUGIN_ID: &std::ffi::CStr = c"org.bodyreshape.BodyTrack";
/// Plugin version (major, minor).
pub const VERSION: (u32, u32) = (1, 0);

/// The host-visible plugin record.
pub static RECORD: sys::PluginRecord = sys::PluginRecord::new::<BodyTrack>(PLUGIN_ID, VERSION);

/// The node type.
pub struct BodyTrack;

impl sys::Node for BodyTrack {
    const LABEL: &'static str = "Body Track";
    fn dispatch(
        action: &str,
        effect: Effect,
        in_args: PropSet,
        out_args: PropSet,
    ) -> ofx::Result<i32> {
        dispatch(action, effect, in_args, out_args)
    }
}

const DESCRIPTION: &str = "Tracks the actor's body: fits the body model's shape and its pose \
in every frame to the actor's matte (alpha) and the image. Connect the footage to Source and, \
in the General context, the actor's matte (a keyer or roto) to Matte; in the Filter context the \
Source's alpha is the matte. Choose the Track File, press Track, then point Body Reshape at the \
same file. Output 'Overlay' draws the tracked model's outline and joints over the Source.";

/// Parameter script names.
const TRACK_FILE: &str = "trackFile";
const WHOLE_RANGE: &str = "wholeRange";
const FIRST: &str = "firstFrame";
const LAST: &str = "lastFrame";
const KEYFRAMES: &str = "keyframes";
const SMOOTHING: &str = "smoothing";
const ADAPTIVE_SMOOTHING: &str = "adaptiveSmoothing";
const TRACK: &str = "track";
const TRACK_FORWARD: &str = "trackForward";
const TRACK_BACKWARD: &str = "trackBackward";
const TRACK_BETWEEN: &str = "trackBetween";
const PIN_EDITING: &str = "pinEditing";
const CLEAR_PINS: &str = "clearPins";
const OUTPUT: &str = "output";
/// The matte input of the General context; its alpha is the actor's silhouette.
const MATTE_CLIP: &[u8] = b"Matte\0";
/// Views of a calibrated multi-view clip: Source (view 1) and the View 2 … View 8 inputs.
const MAX_VIEWS: usize = 8;
const CAMERA_FILE: &str = "cameraFile";

/// The clip name of View input `v` (2 ≤ v ≤ [`MAX_VIEWS`]), NUL-terminated.
fn view_clip(v: usize) -> String {
    format!("View{v}\0")
}

/// Share of the progress bar for fetching the frames; the tracker gets the rest.
const FETCH_SHARE: f64 = 0.1;

fn dispatch(action: &str, effect: Effect, in_args: PropSet, out_args: PropSet) -> ofx::Result<i32> {
    let is = |name: &[u8]| is_name(name, action);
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
    } else if is(k::kOfxImageEffectActionGetClipPreferences) {
        crate::reshape::clip_preferences(effect, &out_args)
    } else if is(k::kOfxActionInstanceChanged) {
        sys::with_instance_data(effect, |i: &Instance| i.instance_changed(effect, &in_args))
    } else {
        ofx::reply_default()
    }
}

fn describe(effect: Effect) -> ofx::Result<i32> {
    // Track fetches every frame of the range (OFX: images at other times need temporal
    // clip access).
    ofx::describe_effect(effect, "Body Track", DESCRIPTION, true)?;
    set_overlay::<interact::TrackOverlay>(&effect.props()?)?;
    Ok(stat::OK)
}

fn describe_in_context(effect: Effect, in_args: &PropSet) -> ofx::Result<i32> {
    let general = is_name(
        k::kOfxImageEffectContextGeneral,
        &in_args.get_str(k::kOfxImageEffectPropContext, 0)?,
    );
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
        c.set_int(k::kOfxImageEffectPropTemporalClipAccess, 0, 1)?;
    }
    if general {
        let m = effect.define_clip(MATTE_CLIP)?;
        m.set_names(
            k::kOfxImageEffectPropSupportedComponents,
            &[k::kOfxImageComponentAlpha, k::kOfxImageComponentRGBA],
        )?;
        m.set_int(k::kOfxImageClipPropOptional, 0, 0)?;
        m.set_int(k::kOfxImageEffectPropSupportsTiles, 0, 1)?;
        m.set_int(k::kOfxImageEffectPropTemporalClipAccess, 0, 1)?;
        // Calibrated multi-view footage: views 2… as optional inputs, each the view's
        // footage with the actor's matte in its alpha.
        for v in 2..=MAX_VIEWS {
            let c = effect.define_clip(view_clip(v).as_bytes())?;
            c.set_names(
                k::kOfxImageEffectPropSupportedComponents,
                &[k::kOfxImageComponentRGBA, k::kOfxImageComponentAlpha],
            )?;
            c.set_int(k::kOfxImageClipPropOptional, 0, 1)?;
            c.set_int(k::kOfxImageEffectPropSupportsTiles, 0, 1)?;
            c.set_int(k::kOfxImageEffectPropTemporalClipAccess, 0, 1)?;
        }
    }
    let params = effect.params()?;
    ofx::define_file_path(
        &params,
        TRACK_FILE,
        "Track File",
        "Where Track writes the track file (.track, JSON): the body shape and a pose per frame. \
         Body Reshape reads the same file.",
        false,
    )?;
    ofx::define_file_path(
        &params,
        CAMERA_FILE,
        "Camera File",
        "Calibrated multi-view footage: the camera file (JSON, one camera per view, OpenCV K, R, \
         t; see the README). View 1 is the Source with its Matte, views 2… the View 2… inputs \
         (footage with the actor's matte as alpha). Empty: monocular.",
        true,
    )?;
    ofx::define_bool(
        &params,
        WHOLE_RANGE,
        "Whole Source Range",
        "Track every frame of the Source clip. Off: track First Frame to Last Frame.",
        true,
    )?;
    ofx::define_int(
        &params,
        FIRST,
        "First Frame",
        "First frame tracked when Whole Source Range is off.",
        1,
        (-100_000, 1_000_000),
    )?;
    ofx::define_int(
        &params,
        LAST,
        "Last Frame",
        "Last frame tracked when Whole Source Range is off.",
        100,
        (-100_000, 1_000_000),
    )?;
    ofx::define_int(
        &params,
        KEYFRAMES,
        "Keyframes",
        "Frames, spread over the range, on which the body shape is solved together with the pose \
         (the paper uses about 20).",
        20,
        (1, 500),
    )?;
    ofx::DoubleParam {
        name: SMOOTHING,
        label: "Smoothing",
        hint: "Temporal smoothing of the tracked pose, in frames, so the reshape does not jitter \
with per-frame fitting noise: a zero-phase Gaussian-weighted local quadratic fit of this σ, each \
frame refitted to its image from the filtered pose, then filtered again at 4σ/7 (a re-track \
smooths the frames it re-tracks, from themselves only). 0 is off; see also Adapt Smoothing To \
Motion.",
        default: DEFAULT_SMOOTHING,
        range: (0.0, 10.0),
        display: (0.0, 4.0),
        animates: false,
    }
    .define(&params)?;
    ofx::define_bool(
        &params,
        ADAPTIVE_SMOOTHING,
        "Adapt Smoothing To Motion",
        "Lower the smoothing's σ frame by frame where filtering would round off fast motion (a \
         swing, a jog's stride, a quick turn): where the filtered pose fits the matte clearly \
         worse than fitting noise explains. Off: the Smoothing σ everywhere.",
        true,
    )?;
    ofx::define_button(
        &params,
        TRACK,
        "Track",
        "Track the frame range and write the track file. The previous file stays untouched if \
         tracking fails or is cancelled.",
    )?;
    ofx::define_button(
        &params,
        TRACK_FORWARD,
        "Track Forward",
        "Re-track from the current frame to the end of the range with the track file's body \
         shape and pins (place pins in the viewer where the fit is wrong). Earlier frames keep \
         their poses.",
    )?;
    ofx::define_button(
        &params,
        TRACK_BACKWARD,
        "Track Backward",
        "Re-track from the current frame back to the start of the range with the track file's \
         body shape and pins. Later frames keep their poses.",
    )?;
    ofx::define_button(
        &params,
        TRACK_BETWEEN,
        "Track Between Pins",
        "Re-track the frames between the pinned frames around the current one (or the range's \
         ends) from both ends, blending the two runs, with the track file's body shape and pins.",
    )?;
    ofx::define_bool(
        &params,
        PIN_EDITING,
        "Edit Pins in Viewer",
        "The viewer shows the tracked model (outline, skeleton, joints) and the pins of the \
         current frame. Drag a point of the model to where it belongs in the image to pin it \
         there (drag a pin to move it); then Track Forward, Track Backward or Track fit the pins.",
        true,
    )?;
    ofx::define_button(
        &params,
        CLEAR_PINS,
        "Clear Frame Pins",
        "Remove the pins of the current frame from the track file.",
    )?;
    ofx::define_choice(
        &params,
        OUTPUT,
        "Output",
        "Source: the Source unchanged. Overlay: the tracked model's outline (yellow) and joints \
         (red) from the track file over the Source.",
        &["Source", "Overlay"],
    )?;
    Ok(stat::OK)
}

/// What a track run reads from the node.
struct Setup {
    path: PathBuf,
    /// View 1 (Source and its matte), then the connected View inputs.
    views: Vec<ViewInput>,
    /// The Camera File's cameras, one per view, when set.
    cameras: Option<Vec<Camera>>,
    /// The node's frame range.
    range: (i64, i64),
    frame_rate: f64,
    keyframes: usize,
    smoothing: f64,
    adaptive_smoothing: bool,
}

/// Per-instance state; render threads share it.
struct Instance {
    model: &'static BodyModel,
    track: TrackCache,
    message_posted: AtomicBool,
}

impl Instance {
    fn new(effect: Effect) -> ofx::Result<Instance> {
        let bundle = effect.props()?.get_str(k::kOfxPluginPropFilePath, 0)?;
        Ok(Instance {
            model: shared::model(Path::new(&bundle)).map_err(ofx::Error::Msg)?,
            track: TrackCache::default(),
            message_posted: AtomicBool::new(false),
        })
    }

    fn overlay(params: &ParamSet, time: f64) -> ofx::Result<bool> {
        Ok(params.get(OUTPUT)?.int_at(time)? == 1)
    }

    fn track_path(params: &ParamSet) -> ofx::Result<PathBuf> {
        Ok(PathBuf::from(params.get(TRACK_FILE)?.string()?))
    }

    fn is_identity(
        &self,
        effect: Effect,
        in_args: &PropSet,
        out_args: &PropSet,
    ) -> ofx::Result<i32> {
        let time = in_args.get_double(k::kOfxPropTime, 0)?;
        let params = effect.params()?;
        // A track that cannot be read is not identity: the render reports it.
        let identity = !Self::overlay(&params, time)?
            || self
                .track
                .get(self.model, &Self::track_path(&params)?)
                .is_ok_and(|t| {
                    t.as_ref()
                        .as_ref()
                        .is_ok_and(|t| t.frame(time.round() as i64).is_none())
                });
        if !identity {
            return ofx::reply_default();
        }
        out_args.set_str(k::kOfxPropName, 0, "Source")?;
        out_args.set_double(k::kOfxPropTime, 0, time)?;
        Ok(stat::OK)
    }

    fn render(&self, effect: Effect, in_args: &PropSet) -> ofx::Result<i32> {
        let args = RenderArgs::read(in_args)?;
        let params = effect.params()?;
        let marks = if Self::overlay(&params, args.time)? {
            let track = self
                .track
                .get(self.model, &Self::track_path(&params)?)
                .and_then(|t| t.as_ref().clone());
            match track {
                Ok(t) => Marks::new(effect, self.model, &t, args.time.round() as i64)?,
                Err(e) => {
                    self.post(effect, &e);
                    return Ok(stat::FAILED);
                }
            }
        } else {
            None
        };
        let src = effect
            .clip(k::kOfxImageEffectSimpleSourceClipName)?
            .image(args.time, None)?
            .ok_or(ofx::Error::Msg("no source image".into()))?;
        let mut dst = effect
            .clip(k::kOfxImageEffectOutputClipName)?
            .image(args.time, None)?
            .ok_or(ofx::Error::Msg("no output image".into()))?;
        if src.depth != dst.depth || src.components != dst.components {
            return Err(ofx::Error::Msg("source and output formats differ".into()));
        }
        match src.depth {
            Depth::U8 => draw::<u8>(&src, &mut dst, &args, marks.as_ref()),
            Depth::U16 => draw::<u16>(&src, &mut dst, &args, marks.as_ref()),
            Depth::F32 => draw::<f32>(&src, &mut dst, &args, marks.as_ref()),
        }?;
        self.clear_message(effect);
        Ok(stat::OK)
    }

    fn instance_changed(&self, effect: Effect, in_args: &PropSet) -> ofx::Result<i32> {
        let name = in_args.get_str(k::kOfxPropName, 0)?;
        let time = in_args.get_double(k::kOfxPropTime, 0)?;
        let direction = match name.as_str() {
            TRACK => Some(None),
            TRACK_FORWARD => Some(Some(Direction::Forward)),
            TRACK_BACKWARD => Some(Some(Direction::Backward)),
            TRACK_BETWEEN => Some(Some(Direction::Between)),
            _ => None,
        };
        if let Some(direction) = direction {
            self.clear_message(effect);
            return match self.track_clip(effect, time, direction) {
                Ok(()) => Ok(stat::OK),
                Err(e) => {
                    self.post(effect, &e.to_string());
                    Ok(stat::FAILED)
                }
            };
        }
        if name == CLEAR_PINS {
            return match self.clear_pins(effect, time.round() as i64) {
                Ok(()) => Ok(stat::OK),
                Err(e) => {
                    self.post(effect, &e.to_string());
                    Ok(stat::FAILED)
                }
            };
        }
        if name == TRACK_FILE || name == OUTPUT {
            self.clear_message(effect);
        }
        Ok(stat::OK)
    }

    /// What a track run reads from the node at `time`.
    fn setup(&self, effect: Effect, time: f64) -> ofx::Result<Setup> {
        let params = effect.params()?;
        let path = Self::track_path(&params)?;
        if path.as_os_str().is_empty() {
            return Err(ofx::Error::Msg(
                "no track file set: choose where Track writes it".into(),
            ));
        }
        let source = effect.clip(k::kOfxImageEffectSimpleSourceClipName)?;
        let src_props = source.props()?;
        let range = if params.get(WHOLE_RANGE)?.int_at(time)? != 0 {
            let r = src_props.get_doubles::<2>(k::kOfxImageEffectPropFrameRange)?;
            (r[0].ceil() as i64, r[1].floor() as i64)
        } else {
            (
                params.get(FIRST)?.int_at(time)? as i64,
                params.get(LAST)?.int_at(time)? as i64,
            )
        };
        if range.1 < range.0 {
            return Err(ofx::Error::Msg(format!(
                "empty frame range {}–{}",
                range.0, range.1
            )));
        }
        let frame_rate = src_props
            .get_double(k::kOfxImageEffectPropFrameRate, 0)
            .or_else(|_| {
                effect
                    .props()?
                    .get_double(k::kOfxImageEffectPropFrameRate, 0)
            })?;
        let general = is_name(
            k::kOfxImageEffectContextGeneral,
            &effect.props()?.get_str(k::kOfxImageEffectPropContext, 0)?,
        );
        let connected = |c: &ofx::Clip| -> ofx::Result<bool> {
            Ok(c.props()?.get_int(k::kOfxImageClipPropConnected, 0)? != 0)
        };
        let matte = if general {
            let m = effect.clip(MATTE_CLIP)?;
            if !connected(&m)? {
                return Err(ofx::Error::Msg(
                    "connect the actor's matte (a keyer or roto) to the Matte input".into(),
                ));
            }
            MatteSource::Clip(m)
        } else {
            MatteSource::SourceAlpha
        };
        let mut views = vec![ViewInput {
            clip: source,
            name: "Source".into(),
            matte,
        }];
        if general {
            // The View inputs in order; a gap would leave the views unmatched to cameras.
            let mut gap = None;
            for v in 2..=MAX_VIEWS {
                let c = effect.clip(view_clip(v).as_bytes())?;
                match (connected(&c)?, gap) {
                    (true, Some(g)) => {
                        return Err(ofx::Error::Msg(format!(
                            "View {v} is connected but View {g} is not: connect the views in order"
                        )))
                    }
                    (true, None) => views.push(ViewInput {
                        clip: c,
                        name: format!("View {v}"),
                        matte: MatteSource::SourceAlpha,
                    }),
                    (false, None) => gap = Some(v),
                    (false, Some(_)) => {}
                }
            }
        }
        let camera_file = params.get(CAMERA_FILE)?.string()?;
        let cameras = if camera_file.is_empty() {
            if views.len() > 1 {
                return Err(ofx::Error::Msg(format!(
                    "{} views are connected but no Camera File is set: multi-view tracking \
                     needs the calibrated cameras",
                    views.len()
                )));
            }
            None
        } else {
            let cams = read_camera_file(Path::new(&camera_file)).map_err(ofx::Error::Msg)?;
            if cams.len() != views.len() {
                return Err(ofx::Error::Msg(format!(
                    "the Camera File has {} cameras but {} views are connected (Source{})",
                    cams.len(),
                    views.len(),
                    match views.len() {
                        1 => String::new(),
                        2 => " and View 2".into(),
                        n => format!(" and View 2–{n}"),
                    }
                )));
            }
            Some(cams)
        };
        Ok(Setup {
            path,
            views,
            cameras,
            range,
            frame_rate,
            keyframes: params.get(KEYFRAMES)?.int_at(time)?.max(1) as usize,
            smoothing: params.get(SMOOTHING)?.double_at(time)?,
            adaptive_smoothing: params.get(ADAPTIVE_SMOOTHING)?.int_at(time)? != 0,
        })
    }

    /// The Track button (`direction` None): fetch the frames, track, write the file
    /// atomically. Track Forward / Backward: re-track the file's track from the current frame
    /// to the range's end or start, with the file's pins; Track Between Pins: between the pinned
    /// frames around the current one, from both ends. The other frames keep their poses.
    /// Errors leave the previous file untouched; so does a cancel, which the user is told about.
    fn track_clip(
        &self,
        effect: Effect,
        time: f64,
        direction: Option<Direction>,
    ) -> ofx::Result<()> {
        let s = self.setup(effect, time)?;
        let (first, last) = s.range;
        let from = time.round() as i64;
        let old = match direction {
            None => None,
            Some(_) if !(first..=last).contains(&from) => {
                return Err(ofx::Error::Msg(format!(
                    "the current frame {from} is outside the tracked range {first}–{last}"
                )))
            }
            Some(d) => Some((
                Track::read(&s.path, Some(self.model.hash())).map_err(|e| {
                    ofx::Error::Msg(format!(
                        "re-tracking needs the track file: press Track first ({e})"
                    ))
                })?,
                d,
            )),
        };
        let (first, last, label) = match (direction, &old) {
            (Some(Direction::Forward), _) => {
                (from, last, format!("Body Track: frames {from} → {last}"))
            }
            (Some(Direction::Backward), _) => {
                (first, from, format!("Body Track: frames {from} → {first}"))
            }
            (Some(Direction::Between), Some((t, _))) => {
                let (a, b) = between_pins(t, (first, last), from);
                (a, b, format!("Body Track: frames {a} ↔ {b}"))
            }
            _ => (first, last, format!("Body Track: frames {first}–{last}")),
        };
        let bar = effect.progress(&label);
        let cancelled = || {
            effect.warning_message(&format!(
                "Body Track: tracking cancelled; {} was left unchanged.",
                s.path.display()
            ));
            Ok(())
        };
        // A re-track is monocular: it reads only view 1 (the tracker refuses a multi-view
        // track before it fits anything).
        let inputs = if old.is_some() {
            &s.views[..1]
        } else {
            &s.views[..]
        };
        let nv = inputs.len();
        let mut views = Vec::with_capacity(nv);
        for (i, v) in inputs.iter().enumerate() {
            let span = (FETCH_SHARE * i as f64 / nv as f64, FETCH_SHARE / nv as f64);
            let Some(frames) = frames::fetch(v, (first, last), &bar, span)? else {
                return cancelled();
            };
            views.push(frames);
        }
        let (pins, links) = match &old {
            None => user_constraints(self.model, &s.path, first..=last, nv),
            Some((t, _)) => (t.pins.clone(), t.links.clone()),
        };
        let run = run::Run {
            model: self.model,
            views: &views,
            cameras: s.cameras.as_deref(),
            first_frame: first,
            frame_rate: s.frame_rate,
            options: TrackOptions {
                keyframes: s.keyframes,
                smoothing: s.smoothing,
                adaptive_smoothing: s.adaptive_smoothing,
                pins,
                ..TrackOptions::default()
            },
            retrack: old.as_ref().map(|(t, d)| (t, *d)),
        };
        let mut track = match run.run(&bar, FETCH_SHARE)? {
            Ok(t) => t,
            Err(TrackerError::Aborted) => return cancelled(),
            Err(e) => {
                let names: Vec<(&str, String)> = s
                    .views
                    .iter()
                    .map(|v| (v.name.as_str(), v.matte_name()))
                    .collect();
                return Err(ofx::Error::Msg(tracker_error(&e, first, &names)));
            }
        };
        track.links = links;
        track
            .write(&s.path)
            .map_err(|e| ofx::Error::Msg(format!("cannot write the track file: {e}")))?;
        bar.update(1.0);
        Ok(())
    }

    /// Clear Frame Pins: the track file without the pins of `frame`.
    fn clear_pins(&self, effect: Effect, frame: i64) -> ofx::Result<()> {
        self.edit_track(effect, "clear the pins", |track| {
            track.pins.retain(|p| !(p.frame == frame && p.view == 0));
            Ok(())
        })
    }

    /// Change the node's track file with `edit`: read it, edit it, write it atomically.
    /// `doing` names the change in the error when there is no file to change.
    fn edit_track(
        &self,
        effect: Effect,
        doing: &str,
        edit: impl FnOnce(&mut Track) -> ofx::Result<()>,
    ) -> ofx::Result<()> {
        let path = Self::track_path(&effect.params()?)?;
        let mut track = Track::read(&path, Some(self.model.hash()))
            .map_err(|e| ofx::Error::Msg(format!("cannot {doing}: {e}")))?;
        edit(&mut track)?;
        track
            .write(&path)
            .map_err(|e| ofx::Error::Msg(format!("cannot write the track file: {e}")))
    }

    fn post(&self, effect: Effect, msg: &str) {
        effect.error_message(&format!("Body Track: {msg}"));
        self.message_posted.store(true, Ordering::SeqCst);
    }

    fn clear_message(&self, effect: Effect) {
        if self.message_posted.swap(false, Ordering::SeqCst) {
            effect.clear_message();
        }
    }
}

/// The frames Track Between Pins re-tracks around frame `at` of `range`: from the latest
/// pinned frame at or before it (else the range's start) to the earliest pinned frame after
/// that (else the range's end).
fn between_pins(track: &Track, (first, last): (i64, i64), at: i64) -> (i64, i64) {
    let pinned = |f: i64| track.pins.iter().any(|p| p.frame == f && p.view == 0);
    let a = (first..=at).rev().find(|&f| pinned(f)).unwrap_or(first);
    let b = (a + 1..=last).find(|&f| pinned(f)).unwrap_or(last);
    (a, b)
}

/// A tracker error with clip frame numbers (the tracker counts from 0), naming the view by its
/// input: `views` holds each view's input name and where its matte is.
fn tracker_error(e: &TrackerError, first: i64, views: &[(&str, String)]) -> String {
    match e {
        TrackerError::BadView { view, why } => match views.get(*view) {
            Some((name, _)) => format!("{name}: {why}"),
            None => e.to_string(),
        },
        TrackerError::InView { view, error } => match views.get(*view) {
            Some((name, matte)) => format!("{name}: {}", frame_error(error, first, matte)),
            None => e.to_string(),
        },
        e => frame_error(
            e,
            first,
            views.first().map_or("the matte", |v| v.1.as_str()),
        ),
    }
}

/// A single view's tracker error in clip frames; `matte` says where its matte is.
fn frame_error(e: &TrackerError, first: i64, matte: &str) -> String {
    match e {
        TrackerError::EmptyMatte { index } => format!(
            "frame {}: the matte is empty (no actor to track): check {matte}",
            first + *index as i64
        ),
        TrackerError::SizeMismatch { index } => format!(
            "frame {}: the image or matte size differs from the first frame's",
            first + *index as i64
        ),
        e => e.to_string(),
    }
}

/// Pins and links are the user's: a re-track fits the pins of the file it replaces that fall
/// in the new range and in the `views` tracked, and keeps them and the links there.
fn user_constraints(
    model: &BodyModel,
    path: &Path,
    range: std::ops::RangeInclusive<i64>,
    views: usize,
) -> (Vec<Pin>, Vec<Link>) {
    let Ok(old) = Track::read(path, Some(model.hash())) else {
        return (Vec::new(), Vec::new());
    };
    let pins = old
        .pins
        .into_iter()
        .filter(|p| (p.view as usize) < views && range.contains(&p.frame))
        .collect();
    let links = old
        .links
        .into_iter()
        .filter(|l| {
            (l.view as usize) < views
                && range.contains(&l.from_frame)
                && range.contains(&l.to_frame)
        })
        .collect();
    (pins, links)
}

fn draw<T: Sample>(
    src: &Image,
    dst: &mut Image,
    args: &RenderArgs,
    marks: Option<&Marks>,
) -> ofx::Result<()> {
    let sv = src.view::<T>()?;
    let mut dv = dst.view_mut::<T>()?;
    crate::reshape::copy(&sv, &mut dv, args.window);
    if let Some(m) = marks {
        m.draw(&mut dv, args.window, args.scale);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn between_pins_spans_the_pinned_frames_around_the_current_one() {
        let mut t = Track::new("m", Vec::new(), Vec::new(), 25.0);
        for frame in [10, 20] {
            t.pins.push(Pin {
                frame,
                view: 0,
                vertex: 0,
                image: [0.0; 2],
            });
        }
        assert_eq!(between_pins(&t, (1, 30), 15), (10, 20));
        assert_eq!(between_pins(&t, (1, 30), 10), (10, 20));
        assert_eq!(between_pins(&t, (1, 30), 5), (1, 10));
        assert_eq!(between_pins(&t, (1, 30), 25), (20, 30));
    }

    #[test]
    fn tracker_errors_name_clip_frames() {
        let mono = [("Source", "the Matte input's alpha".to_string())];
        let e = tracker_error(&TrackerError::EmptyMatte { index: 2 }, 11, &mono);
        assert!(e.starts_with("frame 13: the matte is empty"), "{e}");
        assert!(e.ends_with("check the Matte input's alpha"), "{e}");
        let e = tracker_error(&TrackerError::SizeMismatch { index: 0 }, -4, &mono);
        assert!(e.starts_with("frame -4:"), "{e}");
        let views = [mono[0].clone(), ("View 2", "View 2's alpha".to_string())];
        let bad = TrackerError::BadView {
            view: 1,
            why: "frames are 96×64, the camera expects 48×32".into(),
        };
        let e = tracker_error(&bad, 1, &views);
        assert_eq!(e, "View 2: frames are 96×64, the camera expects 48×32");
        let empty = TrackerError::InView {
            view: 1,
            error: Box::new(TrackerError::EmptyMatte { index: 3 }),
        };
        let e = tracker_error(&empty, 10, &views);
        assert_eq!(
            e,
            "View 2: frame 13: the matte is empty (no actor to track): check View 2's alpha"
        );
    }
}
