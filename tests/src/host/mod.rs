//! A small OFX host: loads the built `BodyReshape.ofx.bundle` from disk with libloading and
//! drives one of its plugins through the real C ABI, in the order Natron and Nuke use (load,
//! describe, describeInContext, createInstance, clip preferences, regions, isIdentity,
//! render, begin/instanceChanged/end, destroyInstance). Clips serve the render's images and,
//! to plugins with temporal clip access, their frames at any time; the progress,
//! multithread and memory suites ([`suites`]) record what the plugin asks of them, and
//! overlay interacts ([`interact`]) get draw and pen actions and draw through a recording
//! Draw Suite.
//!
//! The parameter suite's `paramGetValue*` and the message suites' functions are C-variadic;
//! stable Rust cannot define variadic functions, so the host defines them with the fixed
//! argument list the plugin passes and stores them under the variadic type. On x86-64 System V
//! (the only platform the bundle is built for) variadic and fixed arguments use the same
//! registers, so this is exact for pointer and double arguments.

pub mod gl;
pub mod interact;
pub mod props;
pub mod suites;

use openfx_sys as ofx;
pub use props::{key, PropSet, Value};
use std::collections::HashMap;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::thread::ThreadId;
pub use suites::{ProgressCall, CPU_QUERIES, HOST_CPUS};

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
compile_error!("the offline OFX host relies on the x86-64 System V variadic calling convention");

/// OFX status codes (bindgen drops the macros).
pub mod stat {
    pub const OK: i32 = 0;
    pub const FAILED: i32 = 1;
    pub const ERR_UNKNOWN: i32 = 3;
    pub const ERR_UNSUPPORTED: i32 = 5;
    pub const ERR_EXISTS: i32 = 6;
    pub const ERR_MEMORY: i32 = 8;
    pub const ERR_BAD_HANDLE: i32 = 9;
    pub const ERR_VALUE: i32 = 11;
    pub const REPLY_NO: i32 = 13;
    pub const REPLY_DEFAULT: i32 = 14;
}

/// Pixel depth of a host image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Depth {
    U8,
    U16,
    F32,
}

impl Depth {
    fn name(self) -> &'static str {
        match self {
            Depth::U8 => "OfxBitDepthByte",
            Depth::U16 => "OfxBitDepthShort",
            Depth::F32 => "OfxBitDepthFloat",
        }
    }
    /// Bytes per component.
    pub fn size(self) -> usize {
        match self {
            Depth::U8 => 1,
            Depth::U16 => 2,
            Depth::F32 => 4,
        }
    }
    /// Component white level.
    pub fn one(self) -> f32 {
        match self {
            Depth::U8 => 255.0,
            Depth::U16 => 65535.0,
            Depth::F32 => 1.0,
        }
    }
}

fn comp_name(c: usize) -> &'static str {
    match c {
        1 => "OfxImageComponentAlpha",
        3 => "OfxImageComponentRGB",
        _ => "OfxImageComponentRGBA",
    }
}

/// A host-side image: pixels of `bounds` (x0, y0, x1, y1), rows y0 first in memory unless
/// `bottom_up_negative` (then row y0 is last in memory and row bytes are negative).
#[derive(Clone, Debug, PartialEq)]
pub struct Img {
    pub depth: Depth,
    pub components: usize,
    pub bounds: [i32; 4],
    pub data: Vec<u8>,
    pub negative_row_bytes: bool,
}

impl Img {
    /// Zeroed image.
    pub fn new(depth: Depth, components: usize, bounds: [i32; 4]) -> Img {
        let n = (bounds[2] - bounds[0]) as usize * (bounds[3] - bounds[1]) as usize;
        Img {
            depth,
            components,
            bounds,
            data: vec![0; n * components * depth.size()],
            negative_row_bytes: false,
        }
    }
    fn width(&self) -> usize {
        (self.bounds[2] - self.bounds[0]) as usize
    }
    fn row_len(&self) -> usize {
        self.width() * self.components * self.depth.size()
    }
    fn offset(&self, x: i32, y: i32, c: usize) -> usize {
        let rows = (self.bounds[3] - self.bounds[1]) as usize;
        let r = (y - self.bounds[1]) as usize;
        let r = if self.negative_row_bytes {
            rows - 1 - r
        } else {
            r
        };
        r * self.row_len()
            + ((x - self.bounds[0]) as usize * self.components + c) * self.depth.size()
    }
    /// Component `c` at (x, y) as f32 in 0..1.
    pub fn get(&self, x: i32, y: i32, c: usize) -> f32 {
        let o = self.offset(x, y, c);
        let d = &self.data[o..o + self.depth.size()];
        match self.depth {
            Depth::U8 => d[0] as f32 / 255.0,
            Depth::U16 => u16::from_ne_bytes([d[0], d[1]]) as f32 / 65535.0,
            Depth::F32 => f32::from_ne_bytes([d[0], d[1], d[2], d[3]]),
        }
    }
    /// Set component `c` at (x, y) from a 0..1 value.
    pub fn set(&mut self, x: i32, y: i32, c: usize, v: f32) {
        let o = self.offset(x, y, c);
        match self.depth {
            Depth::U8 => self.data[o] = (v * 255.0).round().clamp(0.0, 255.0) as u8,
            Depth::U16 => self.data[o..o + 2]
                .copy_from_slice(&((v * 65535.0).round().clamp(0.0, 65535.0) as u16).to_ne_bytes()),
            Depth::F32 => self.data[o..o + 4].copy_from_slice(&v.to_ne_bytes()),
        }
    }
    /// Same pixels in another depth.
    pub fn convert(&self, depth: Depth) -> Img {
        let mut o = Img::new(depth, self.components, self.bounds);
        o.negative_row_bytes = self.negative_row_bytes;
        for y in self.bounds[1]..self.bounds[3] {
            for x in self.bounds[0]..self.bounds[2] {
                for c in 0..self.components {
                    o.set(x, y, c, self.get(x, y, c));
                }
            }
        }
        o
    }
    /// Image properties; `data` is the address of `self.data` (mutable for the output).
    /// Copy the pixels of `self` into `layout` (same bounds, any row order).
    pub fn convert_layout_into(&self, mut layout: Img) -> Img {
        for y in self.bounds[1]..self.bounds[3] {
            for x in self.bounds[0]..self.bounds[2] {
                for c in 0..self.components {
                    layout.set(x, y, c, self.get(x, y, c));
                }
            }
        }
        layout
    }

    fn props(&self, data: usize) -> PropSet {
        let p = PropSet::default();
        let rb = self.row_len() as i32;
        let ptr = data + self.offset(self.bounds[0], self.bounds[1], 0);
        p.set(key(ofx::kOfxImagePropData), 0, Value::Ptr(ptr));
        p.set_ints(ofx::kOfxImagePropBounds, &self.bounds);
        p.set_ints(
            ofx::kOfxImagePropRowBytes,
            &[if self.negative_row_bytes { -rb } else { rb }],
        );
        p.set_str(ofx::kOfxImageEffectPropPixelDepth, self.depth.name());
        p.set_str(
            ofx::kOfxImageEffectPropComponents,
            comp_name(self.components),
        );
        p.set_str(
            ofx::kOfxImageEffectPropPreMultiplication,
            if self.components == 3 {
                "OfxImageOpaque"
            } else {
                "OfxImageAlphaPremultiplied"
            },
        );
        p.set_doubles(ofx::kOfxImagePropPixelAspectRatio, &[1.0]);
        p
    }
}

/// A clip: properties, the image each render thread currently provides, and the clip's
/// frames (time, image) that clipGetImage returns at other times.
#[derive(Default)]
struct Clip {
    props: PropSet,
    images: Mutex<HashMap<ThreadId, (usize, usize)>>,
    frames: Mutex<Vec<(f64, Box<Img>)>>,
    /// The plugin declared kOfxImageEffectPropTemporalClipAccess.
    temporal: bool,
    rod: Mutex<[f64; 4]>,
}

/// A parameter: type, properties, value and keyframes (double parameters).
struct Param {
    kind: String,
    props: PropSet,
    value: Mutex<Value>,
    keys: Mutex<Vec<(f64, f64)>>,
    string: Mutex<CString>,
}

#[derive(Default)]
struct ParamSet {
    props: PropSet,
    params: Mutex<Vec<(String, Box<Param>)>>,
}

/// An effect (descriptor or instance).
#[derive(Default)]
struct Effect {
    props: PropSet,
    params: ParamSet,
    clips: Mutex<Vec<(String, Box<Clip>)>>,
    /// Persistent message, if set.
    persistent: Mutex<Option<String>>,
    /// Every message posted (V1 or V2).
    messages: Mutex<Vec<String>>,
    progress: Mutex<suites::ProgressLog>,
    /// Memory suite allocations made for this instance.
    allocations: std::sync::atomic::AtomicUsize,
}

unsafe fn effect<'a>(h: ofx::OfxImageEffectHandle) -> &'a Effect {
    &*h.cast::<Effect>()
}

unsafe fn cs<'a>(p: *const c_char) -> &'a str {
    CStr::from_ptr(p).to_str().unwrap()
}

// ---- image effect suite ----

unsafe extern "C" fn get_property_set(
    h: ofx::OfxImageEffectHandle,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    *p = effect(h).props.handle();
    stat::OK
}
unsafe extern "C" fn get_param_set(
    h: ofx::OfxImageEffectHandle,
    p: *mut ofx::OfxParamSetHandle,
) -> ofx::OfxStatus {
    *p = (&effect(h).params as *const ParamSet).cast_mut().cast();
    stat::OK
}
unsafe extern "C" fn clip_define(
    h: ofx::OfxImageEffectHandle,
    name: *const c_char,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    let c = Box::<Clip>::default();
    c.props.set_str(ofx::kOfxPropName, cs(name));
    *p = c.props.handle();
    effect(h)
        .clips
        .lock()
        .unwrap()
        .push((cs(name).to_string(), c));
    stat::OK
}
unsafe extern "C" fn clip_get_handle(
    h: ofx::OfxImageEffectHandle,
    name: *const c_char,
    clip: *mut ofx::OfxImageClipHandle,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    let clips = effect(h).clips.lock().unwrap();
    let Some((_, c)) = clips.iter().find(|(n, _)| n == cs(name)) else {
        return stat::ERR_UNKNOWN;
    };
    *clip = (&**c as *const Clip).cast_mut().cast();
    if !p.is_null() {
        *p = c.props.handle();
    }
    stat::OK
}
unsafe extern "C" fn clip_get_property_set(
    clip: ofx::OfxImageClipHandle,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    *p = (*clip.cast::<Clip>()).props.handle();
    stat::OK
}
/// The image this thread's render provides; else, for a plugin with temporal clip access
/// (OFX: needed to fetch images at other times, e.g. in instanceChanged), the clip's frame at
/// `time`; kOfxStatFailed when there is none.
unsafe extern "C" fn clip_get_image(
    clip: ofx::OfxImageClipHandle,
    time: f64,
    _region: *const ofx::OfxRectD,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    let c = &*clip.cast::<Clip>();
    if let Some(&(img, data)) = c.images.lock().unwrap().get(&std::thread::current().id()) {
        let img = &*(img as *const Img);
        *p = Box::into_raw(Box::new(img.props(data))).cast();
        return stat::OK;
    }
    if !c.temporal {
        return stat::FAILED;
    }
    let frames = c.frames.lock().unwrap();
    let Some((_, img)) = frames.iter().find(|(t, _)| *t == time) else {
        return stat::FAILED;
    };
    // Read-only for the plugin: the address stays valid while the clip holds the frame.
    *p = Box::into_raw(Box::new(img.props(img.data.as_ptr() as usize))).cast();
    stat::OK
}
unsafe extern "C" fn clip_release_image(p: ofx::OfxPropertySetHandle) -> ofx::OfxStatus {
    drop(Box::from_raw(p.cast::<PropSet>()));
    stat::OK
}
unsafe extern "C" fn clip_get_rod(
    clip: ofx::OfxImageClipHandle,
    _time: f64,
    r: *mut ofx::OfxRectD,
) -> ofx::OfxStatus {
    let b = *(*clip.cast::<Clip>()).rod.lock().unwrap();
    *r = ofx::OfxRectD {
        x1: b[0],
        y1: b[1],
        x2: b[2],
        y2: b[3],
    };
    stat::OK
}
unsafe extern "C" fn abort(_h: ofx::OfxImageEffectHandle) -> c_int {
    0
}

static EFFECT_SUITE: ofx::OfxImageEffectSuiteV1 = ofx::OfxImageEffectSuiteV1 {
    getPropertySet: Some(get_property_set),
    getParamSet: Some(get_param_set),
    clipDefine: Some(clip_define),
    clipGetHandle: Some(clip_get_handle),
    clipGetPropertySet: Some(clip_get_property_set),
    clipGetImage: Some(clip_get_image),
    clipReleaseImage: Some(clip_release_image),
    clipGetRegionOfDefinition: Some(clip_get_rod),
    abort: Some(abort),
    imageMemoryAlloc: None,
    imageMemoryFree: None,
    imageMemoryLock: None,
    imageMemoryUnlock: None,
};

// ---- parameter suite ----

unsafe fn param_set<'a>(h: ofx::OfxParamSetHandle) -> &'a ParamSet {
    &*h.cast::<ParamSet>()
}

unsafe extern "C" fn param_define(
    set: ofx::OfxParamSetHandle,
    kind: *const c_char,
    name: *const c_char,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    let prm = Box::new(Param {
        kind: cs(kind).to_string(),
        props: PropSet::default(),
        value: Mutex::new(Value::Int(0)),
        keys: Mutex::new(Vec::new()),
        string: Mutex::new(CString::default()),
    });
    prm.props.set_str(ofx::kOfxPropName, cs(name));
    prm.props.set_str(ofx::kOfxParamPropType, cs(kind));
    if !p.is_null() {
        *p = prm.props.handle();
    }
    param_set(set)
        .params
        .lock()
        .unwrap()
        .push((cs(name).to_string(), prm));
    stat::OK
}
unsafe extern "C" fn param_get_handle(
    set: ofx::OfxParamSetHandle,
    name: *const c_char,
    h: *mut ofx::OfxParamHandle,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    let params = param_set(set).params.lock().unwrap();
    let Some((_, prm)) = params.iter().find(|(n, _)| n == cs(name)) else {
        return stat::ERR_UNKNOWN;
    };
    *h = (&**prm as *const Param).cast_mut().cast();
    if !p.is_null() {
        *p = prm.props.handle();
    }
    stat::OK
}
unsafe extern "C" fn param_set_props(
    set: ofx::OfxParamSetHandle,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    *p = param_set(set).props.handle();
    stat::OK
}
unsafe extern "C" fn param_props(
    h: ofx::OfxParamHandle,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    *p = (*h.cast::<Param>()).props.handle();
    stat::OK
}

impl Param {
    fn double_at(&self, time: f64) -> f64 {
        let keys = self.keys.lock().unwrap();
        if keys.is_empty() {
            return match *self.value.lock().unwrap() {
                Value::Double(v) => v,
                Value::Int(v) => v as f64,
                _ => 0.0,
            };
        }
        // Linear interpolation, constant outside the keys.
        let i = keys.partition_point(|k| k.0 <= time);
        match i {
            0 => keys[0].1,
            i if i == keys.len() => keys[i - 1].1,
            i => {
                let (a, b) = (keys[i - 1], keys[i]);
                a.1 + (b.1 - a.1) * (time - a.0) / (b.0 - a.0)
            }
        }
    }

    /// Write the value at `time` through the plugin's pointer.
    unsafe fn write(&self, time: f64, out: *mut c_void) -> ofx::OfxStatus {
        match self.kind.as_str() {
            "OfxParamTypeDouble" => *out.cast::<f64>() = self.double_at(time),
            "OfxParamTypeInteger" | "OfxParamTypeBoolean" | "OfxParamTypeChoice" => {
                *out.cast::<c_int>() = match *self.value.lock().unwrap() {
                    Value::Int(v) => v,
                    _ => 0,
                }
            }
            "OfxParamTypeString" => {
                *out.cast::<*const c_char>() = self.string.lock().unwrap().as_ptr();
            }
            _ => return stat::ERR_UNSUPPORTED,
        }
        stat::OK
    }
}

unsafe extern "C" fn param_get_value(h: ofx::OfxParamHandle, out: *mut c_void) -> ofx::OfxStatus {
    (*h.cast::<Param>()).write(0.0, out)
}
unsafe extern "C" fn param_get_value_at_time(
    h: ofx::OfxParamHandle,
    time: f64,
    out: *mut c_void,
) -> ofx::OfxStatus {
    (*h.cast::<Param>()).write(time, out)
}

type VarGetValue = unsafe extern "C" fn(ofx::OfxParamHandle, ...) -> ofx::OfxStatus;
type VarGetValueAtTime = unsafe extern "C" fn(ofx::OfxParamHandle, f64, ...) -> ofx::OfxStatus;
type VarMessage = unsafe extern "C" fn(
    *mut c_void,
    *const c_char,
    *const c_char,
    *const c_char,
    ...
) -> ofx::OfxStatus;
type FixedMessage = unsafe extern "C" fn(
    *mut c_void,
    *const c_char,
    *const c_char,
    *const c_char,
    *const c_char,
) -> ofx::OfxStatus;

fn param_suite() -> &'static ofx::OfxParameterSuiteV1 {
    static S: OnceLock<SuitePtr<ofx::OfxParameterSuiteV1>> = OnceLock::new();
    // SAFETY (module docs): same registers for these argument lists on x86-64 System V.
    let (gv, gvt) = unsafe {
        (
            std::mem::transmute::<
                unsafe extern "C" fn(ofx::OfxParamHandle, *mut c_void) -> i32,
                VarGetValue,
            >(param_get_value),
            std::mem::transmute::<
                unsafe extern "C" fn(ofx::OfxParamHandle, f64, *mut c_void) -> i32,
                VarGetValueAtTime,
            >(param_get_value_at_time),
        )
    };
    S.get_or_init(|| {
        SuitePtr(Box::leak(Box::new(ofx::OfxParameterSuiteV1 {
            paramDefine: Some(param_define),
            paramGetHandle: Some(param_get_handle),
            paramSetGetPropertySet: Some(param_set_props),
            paramGetPropertySet: Some(param_props),
            paramGetValue: Some(gv),
            paramGetValueAtTime: Some(gvt),
            paramGetDerivative: None,
            paramGetIntegral: None,
            paramSetValue: None,
            paramSetValueAtTime: None,
            paramGetNumKeys: None,
            paramGetKeyTime: None,
            paramGetKeyIndex: None,
            paramDeleteKey: None,
            paramDeleteAllKeys: None,
            paramCopy: None,
            paramEditBegin: None,
            paramEditEnd: None,
        })))
    })
    .0
}

// ---- message suites ----

unsafe fn format(fmt: *const c_char, arg: *const c_char) -> String {
    let f = cs(fmt);
    if f == "%s" && !arg.is_null() {
        cs(arg).to_string()
    } else {
        f.to_string()
    }
}
unsafe extern "C" fn message(
    h: *mut c_void,
    _kind: *const c_char,
    _id: *const c_char,
    fmt: *const c_char,
    arg: *const c_char,
) -> ofx::OfxStatus {
    if h.is_null() {
        return stat::ERR_BAD_HANDLE;
    }
    effect(h.cast())
        .messages
        .lock()
        .unwrap()
        .push(format(fmt, arg));
    stat::OK
}
unsafe extern "C" fn set_persistent(
    h: *mut c_void,
    _kind: *const c_char,
    _id: *const c_char,
    fmt: *const c_char,
    arg: *const c_char,
) -> ofx::OfxStatus {
    let e = effect(h.cast());
    let m = format(fmt, arg);
    e.messages.lock().unwrap().push(m.clone());
    *e.persistent.lock().unwrap() = Some(m);
    stat::OK
}
unsafe extern "C" fn clear_persistent(h: *mut c_void) -> ofx::OfxStatus {
    *effect(h.cast()).persistent.lock().unwrap() = None;
    stat::OK
}

struct SuitePtr<T: 'static>(&'static T);
// SAFETY: immutable tables of function pointers.
unsafe impl<T> Send for SuitePtr<T> {}
unsafe impl<T> Sync for SuitePtr<T> {}

fn message_suites() -> (
    &'static ofx::OfxMessageSuiteV1,
    &'static ofx::OfxMessageSuiteV2,
) {
    static S: OnceLock<(
        SuitePtr<ofx::OfxMessageSuiteV1>,
        SuitePtr<ofx::OfxMessageSuiteV2>,
    )> = OnceLock::new();
    // SAFETY (module docs).
    let (m, p) = unsafe {
        (
            std::mem::transmute::<FixedMessage, VarMessage>(message),
            std::mem::transmute::<FixedMessage, VarMessage>(set_persistent),
        )
    };
    let s = S.get_or_init(|| {
        (
            SuitePtr(Box::leak(Box::new(ofx::OfxMessageSuiteV1 {
                message: Some(m),
            }))),
            SuitePtr(Box::leak(Box::new(ofx::OfxMessageSuiteV2 {
                message: Some(m),
                setPersistentMessage: Some(p),
                clearPersistentMessage: Some(clear_persistent),
            }))),
        )
    });
    (s.0 .0, s.1 .0)
}

// ---- host ----

unsafe extern "C" fn fetch_suite(
    _host: ofx::OfxPropertySetHandle,
    name: *const c_char,
    version: c_int,
) -> *const c_void {
    let (m1, m2) = message_suites();
    match (cs(name), version) {
        ("OfxPropertySuite", 1) => (&props::SUITE as *const ofx::OfxPropertySuiteV1).cast(),
        ("OfxImageEffectSuite", 1) => (&EFFECT_SUITE as *const ofx::OfxImageEffectSuiteV1).cast(),
        ("OfxParameterSuite", 1) => (param_suite() as *const ofx::OfxParameterSuiteV1).cast(),
        ("OfxMessageSuite", 1) => (m1 as *const ofx::OfxMessageSuiteV1).cast(),
        ("OfxMessageSuite", 2) if !no_v2_messages() => (m2 as *const ofx::OfxMessageSuiteV2).cast(),
        ("OfxProgressSuite", 1) => (&suites::PROGRESS_V1 as *const ofx::OfxProgressSuiteV1).cast(),
        ("OfxProgressSuite", 2) => (&suites::PROGRESS_V2 as *const ofx::OfxProgressSuiteV2).cast(),
        ("OfxMultiThreadSuite", 1) => {
            (&suites::MULTI_THREAD as *const ofx::OfxMultiThreadSuiteV1).cast()
        }
        ("OfxMemorySuite", 1) => (&suites::MEMORY as *const ofx::OfxMemorySuiteV1).cast(),
        ("OfxInteractSuite", 1) => {
            (&interact::INTERACT_SUITE as *const ofx::OfxInteractSuiteV1).cast()
        }
        ("OfxDrawSuite", 1) => (&interact::DRAW_SUITE as *const ofx::OfxDrawSuiteV1).cast(),
        _ => std::ptr::null(),
    }
}

/// `BODYRESHAPE_HOST_NO_V2=1` hides the V2 message suite (tests the V1 fallback).
fn no_v2_messages() -> bool {
    std::env::var_os("BODYRESHAPE_HOST_NO_V2").is_some()
}

struct HostBox {
    host: Box<ofx::OfxHost>,
    /// Owns the property set `host.host` points to.
    _props: Box<PropSet>,
}
// SAFETY: immutable after creation.
unsafe impl Send for HostBox {}
unsafe impl Sync for HostBox {}

/// The loaded plugin with its descriptors.
pub struct Plugin {
    _lib: libloading::Library,
    _host: HostBox,
    record: *const ofx::OfxPlugin,
    /// Bundle directory.
    pub bundle: PathBuf,
    base: Box<Effect>,
    contexts: Vec<(String, Box<Effect>)>,
}

// SAFETY: the record is static data in the loaded library; descriptors are only read.
unsafe impl Send for Plugin {}
unsafe impl Sync for Plugin {}

/// Filter or General.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Context {
    Filter,
    General,
}

impl Context {
    fn name(self) -> &'static str {
        match self {
            Context::Filter => "OfxImageEffectContextFilter",
            Context::General => "OfxImageEffectContextGeneral",
        }
    }
}

/// Build the cdylib with cargo (same target directory and profile as this test) and
/// assemble the bundle next to it. Returns the bundle path. A child test process gets the
/// parent's bundle through `BODYRESHAPE_TEST_BUNDLE` and uses it as it is.
pub fn build_bundle() -> PathBuf {
    if let Some(p) = std::env::var_os("BODYRESHAPE_TEST_BUNDLE") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    let target = profile_dir.parent().unwrap();
    let release = profile_dir.file_name().is_some_and(|n| n == "release");
    let root = bundle::workspace_root();
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = std::process::Command::new(cargo);
    cmd.args(["build", "-p", "bodyreshape-ofx", "--target-dir"])
        .arg(target)
        .current_dir(&root);
    if release {
        cmd.arg("--release");
    }
    let status = cmd.status().expect("run cargo");
    assert!(status.success(), "building bodyreshape-ofx failed");
    bundle::assemble(
        &profile_dir.join(bundle::CDYLIB),
        &root.join("resources/body-model.brm"),
        &profile_dir.join("ofx-host-test"),
    )
    .expect("assemble bundle")
}

/// The assembled bundle the host loads (built once per process).
pub fn bundle_path() -> &'static Path {
    static B: OnceLock<PathBuf> = OnceLock::new();
    B.get_or_init(build_bundle)
}

/// The Body Reshape plugin, loaded once per test process from the freshly built bundle.
pub fn plugin() -> &'static Plugin {
    static P: OnceLock<Plugin> = OnceLock::new();
    P.get_or_init(|| Plugin::load(bundle_path(), "org.bodyreshape.BodyReshape"))
}

/// The Body Track plugin of the same bundle.
pub fn track_plugin() -> &'static Plugin {
    static P: OnceLock<Plugin> = OnceLock::new();
    P.get_or_init(|| Plugin::load(bundle_path(), "org.bodyreshape.BodyTrack"))
}

/// Plugin identifiers in the bundle, in OfxGetPlugin order.
pub fn plugin_ids() -> Vec<String> {
    let so = bundle_path().join("Contents/Linux-x86-64/BodyReshape.ofx");
    // SAFETY: loading our own plugin binary; records are static data.
    unsafe {
        let lib = libloading::Library::new(&so).expect("dlopen the bundle");
        let n: libloading::Symbol<unsafe extern "C" fn() -> c_int> =
            lib.get(b"OfxGetNumberOfPlugins").unwrap();
        let get: libloading::Symbol<unsafe extern "C" fn(c_int) -> *mut ofx::OfxPlugin> =
            lib.get(b"OfxGetPlugin").unwrap();
        (0..n())
            .map(|i| cs((*get(i)).pluginIdentifier).to_string())
            .collect()
    }
}

impl Plugin {
    /// Load plugin `id` of the bundle: setHost, load, describe, describeInContext (Filter,
    /// General).
    fn load(bundle: &Path, id: &str) -> Plugin {
        let so = bundle.join("Contents/Linux-x86-64/BodyReshape.ofx");
        // SAFETY: loading our own plugin binary.
        let lib = unsafe { libloading::Library::new(&so) }.expect("dlopen the bundle");
        let record = unsafe {
            let n: libloading::Symbol<unsafe extern "C" fn() -> c_int> =
                lib.get(b"OfxGetNumberOfPlugins").unwrap();
            let get: libloading::Symbol<unsafe extern "C" fn(c_int) -> *mut ofx::OfxPlugin> =
                lib.get(b"OfxGetPlugin").unwrap();
            (0..n())
                .map(|i| get(i) as *const ofx::OfxPlugin)
                .find(|&r| cs((*r).pluginIdentifier) == id)
                .unwrap_or_else(|| panic!("no plugin {id} in the bundle"))
        };
        let host_props = Box::<PropSet>::default();
        host_props.set_str(ofx::kOfxPropName, "org.bodyreshape.testhost");
        host_props.set_str(ofx::kOfxPropLabel, "Body Reshape test host");
        host_props.set_ints(ofx::kOfxImageEffectPropSupportsMultiResolution, &[1]);
        host_props.set_ints(ofx::kOfxImageEffectPropSupportsTiles, &[1]);
        let host = Box::new(ofx::OfxHost {
            host: host_props.handle(),
            fetchSuite: Some(fetch_suite),
        });
        let mut p = Plugin {
            _lib: lib,
            record,
            bundle: bundle.to_path_buf(),
            base: Box::default(),
            contexts: Vec::new(),
            _host: HostBox {
                host,
                _props: host_props,
            },
        };
        unsafe { ((*record).setHost.unwrap())((&*p._host.host as *const ofx::OfxHost).cast_mut()) };
        assert_eq!(
            p.action("OfxActionLoad", std::ptr::null(), None, None),
            stat::OK
        );
        p.base
            .props
            .set_str(ofx::kOfxPluginPropFilePath, bundle.to_str().unwrap());
        let h = (&*p.base as *const Effect).cast();
        assert_eq!(p.action("OfxActionDescribe", h, None, None), stat::OK);
        for ctx in [Context::Filter, Context::General] {
            let d = Box::new(Effect {
                props: p.base.props.clone(),
                ..Effect::default()
            });
            let inargs = PropSet::default();
            inargs.set_str(ofx::kOfxImageEffectPropContext, ctx.name());
            let st = p.action(
                "OfxImageEffectActionDescribeInContext",
                (&*d as *const Effect).cast(),
                Some(&inargs),
                None,
            );
            assert_eq!(st, stat::OK, "describeInContext {ctx:?}");
            p.contexts.push((ctx.name().to_string(), d));
        }
        p
    }

    /// Plugin identifier.
    pub fn id(&self) -> String {
        unsafe { cs((*self.record).pluginIdentifier).to_string() }
    }

    /// Plugin version (major, minor).
    pub fn version(&self) -> (u32, u32) {
        unsafe {
            (
                (*self.record).pluginVersionMajor,
                (*self.record).pluginVersionMinor,
            )
        }
    }

    fn action(
        &self,
        action: &str,
        handle: *const c_void,
        in_args: Option<&PropSet>,
        out_args: Option<&PropSet>,
    ) -> i32 {
        let a = CString::new(action).unwrap();
        let h = |p: Option<&PropSet>| p.map_or(std::ptr::null_mut(), |p| p.handle());
        unsafe { ((*self.record).mainEntry.unwrap())(a.as_ptr(), handle, h(in_args), h(out_args)) }
    }

    /// Descriptor properties set in describe.
    pub fn descriptor(&self) -> &PropSet {
        &self.base.props
    }

    fn context(&self, ctx: Context) -> &Effect {
        &self
            .contexts
            .iter()
            .find(|(n, _)| n == ctx.name())
            .unwrap()
            .1
    }

    /// Clip names defined in a context.
    pub fn clip_names(&self, ctx: Context) -> Vec<String> {
        self.context(ctx)
            .clips
            .lock()
            .unwrap()
            .iter()
            .map(|(n, _)| n.clone())
            .collect()
    }

    /// Descriptor properties of clip `name` in a context.
    pub fn clip_props(&self, ctx: Context, name: &str) -> Option<PropSet> {
        let clips = self.context(ctx).clips.lock().unwrap();
        clips
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c.props.clone())
    }

    /// Parameter names and their descriptor properties in a context.
    pub fn param_props(&self, ctx: Context, name: &str) -> Option<PropSet> {
        let ps = self.context(ctx).params.params.lock().unwrap();
        ps.iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| p.props.clone())
    }

    /// Create an instance in `ctx` whose clips carry images of `depth`/`components` with the
    /// full-resolution frame `rod`; optional clips (Body Reshape's Mask) are connected if
    /// `mask`, the others always.
    pub fn create(
        &'static self,
        ctx: Context,
        depth: Depth,
        components: usize,
        rod: [f64; 4],
        mask: bool,
    ) -> Result<Instance, i32> {
        let d = self.context(ctx);
        let e = Box::<Effect>::default();
        e.props
            .set_str(ofx::kOfxPluginPropFilePath, self.bundle.to_str().unwrap());
        e.props.set_str(ofx::kOfxImageEffectPropContext, ctx.name());
        e.props
            .set(key(ofx::kOfxPropInstanceData), 0, Value::Ptr(0));
        let temporal = self
            .base
            .props
            .int("OfxImageEffectPropTemporalClipAccess", 0)
            == Some(1);
        for (n, c) in d.clips.lock().unwrap().iter() {
            let ic = Box::new(Clip {
                props: c.props.clone(),
                temporal,
                ..Clip::default()
            });
            let optional = c.props.int("OfxImageClipPropOptional", 0) == Some(1);
            let connected = !optional || mask;
            ic.props
                .set_ints(ofx::kOfxImageClipPropConnected, &[connected as i32]);
            // Mattes are Alpha; the View inputs of a multi-view clip are keyed RGBA.
            let comps = if n == "Mask" || n == "Matte" {
                1
            } else if n.starts_with("View") {
                4
            } else {
                components
            };
            ic.props
                .set_str(ofx::kOfxImageEffectPropComponents, comp_name(comps));
            ic.props
                .set_str(ofx::kOfxImageEffectPropPixelDepth, depth.name());
            ic.props.set_str(
                ofx::kOfxImageEffectPropPreMultiplication,
                if comps == 3 {
                    "OfxImageOpaque"
                } else {
                    "OfxImageAlphaPremultiplied"
                },
            );
            *ic.rod.lock().unwrap() = rod;
            e.clips.lock().unwrap().push((n.clone(), ic));
        }
        for (n, p) in d.params.params.lock().unwrap().iter() {
            let props = p.props.clone();
            let value = props.get("OfxParamPropDefault", 0).unwrap_or(Value::Int(0));
            let string = match &value {
                Value::Str(s) => s.clone(),
                _ => CString::default(),
            };
            let ip = Box::new(Param {
                kind: p.kind.clone(),
                props,
                value: Mutex::new(value),
                keys: Mutex::new(Vec::new()),
                string: Mutex::new(string),
            });
            e.params.params.lock().unwrap().push((n.clone(), ip));
        }
        let inst = Instance {
            plugin: self,
            e: Box::into_raw(e),
        };
        match self.action("OfxActionCreateInstance", inst.handle(), None, None) {
            stat::OK => Ok(inst),
            s => {
                // The plugin refused: free without destroyInstance.
                unsafe { drop(Box::from_raw(inst.e)) };
                std::mem::forget(inst);
                Err(s)
            }
        }
    }
}

/// A plugin instance; destroyed on drop.
pub struct Instance {
    plugin: &'static Plugin,
    e: *mut Effect,
}

// SAFETY: the host's effect state is behind mutexes; OFX allows concurrent renders.
unsafe impl Send for Instance {}
unsafe impl Sync for Instance {}

/// Result of a render call.
#[derive(Debug, PartialEq, Eq)]
pub struct Status(pub i32);

impl Instance {
    fn handle(&self) -> *const c_void {
        self.e.cast_const().cast()
    }
    fn effect(&self) -> &Effect {
        unsafe { &*self.e }
    }
    fn param(&self, name: &str) -> &Param {
        let ps = self.effect().params.params.lock().unwrap();
        let p: &Param = &ps
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no param {name}"))
            .1;
        // Params are boxed and live as long as the instance.
        unsafe { &*(p as *const Param) }
    }

    /// Set a double parameter (clears keys).
    pub fn set_double(&self, name: &str, v: f64) {
        let p = self.param(name);
        p.keys.lock().unwrap().clear();
        *p.value.lock().unwrap() = Value::Double(v);
    }
    /// Keyframes (time, value) of a double parameter, linearly interpolated.
    pub fn set_keys(&self, name: &str, keys: &[(f64, f64)]) {
        *self.param(name).keys.lock().unwrap() = keys.to_vec();
    }
    /// Set an int, bool or choice parameter.
    pub fn set_int(&self, name: &str, v: i32) {
        *self.param(name).value.lock().unwrap() = Value::Int(v);
    }
    /// Set a string parameter and send instanceChanged for it, as a host does.
    pub fn set_string(&self, name: &str, v: &str) -> i32 {
        *self.param(name).string.lock().unwrap() = CString::new(v).unwrap();
        self.instance_changed(name)
    }
    /// kOfxActionInstanceChanged for a user edit of `name` at frame 1.
    pub fn instance_changed(&self, name: &str) -> i32 {
        self.instance_changed_at(name, 1.0)
    }
    /// A user pressing push button `name` at `time`: kOfxActionInstanceChanged with
    /// kOfxPropChangeReason = kOfxChangeUserEdited, as Natron and Nuke send it.
    pub fn press(&self, name: &str, time: f64) -> i32 {
        assert_eq!(self.param(name).kind, "OfxParamTypePushButton", "{name}");
        self.instance_changed_at(name, time)
    }
    /// begin/instanceChanged/end, as hosts bracket a change.
    fn instance_changed_at(&self, name: &str, time: f64) -> i32 {
        let bracket = PropSet::default();
        bracket.set_str(ofx::kOfxPropChangeReason, "OfxChangeUserEdited");
        let h = self.handle();
        let s = self
            .plugin
            .action("OfxActionBeginInstanceChanged", h, Some(&bracket), None);
        assert!(matches!(s, stat::OK | stat::REPLY_DEFAULT), "begin: {s}");
        let a = PropSet::default();
        a.set_str(ofx::kOfxPropType, "OfxTypeParameter");
        a.set_str(ofx::kOfxPropName, name);
        a.set_str(ofx::kOfxPropChangeReason, "OfxChangeUserEdited");
        a.set_doubles(ofx::kOfxPropTime, &[time]);
        a.set_doubles(ofx::kOfxImageEffectPropRenderScale, &[1.0, 1.0]);
        let changed = self
            .plugin
            .action("OfxActionInstanceChanged", h, Some(&a), None);
        let s = self
            .plugin
            .action("OfxActionEndInstanceChanged", h, Some(&bracket), None);
        assert!(matches!(s, stat::OK | stat::REPLY_DEFAULT), "end: {s}");
        changed
    }

    /// Connect (or disconnect) clip `clip`, as the user wiring an input.
    pub fn connect(&self, clip: &str, connected: bool) {
        let clips = self.effect().clips.lock().unwrap();
        let (_, c) = clips
            .iter()
            .find(|(n, _)| n == clip)
            .unwrap_or_else(|| panic!("no clip {clip}"));
        c.props
            .set_ints(ofx::kOfxImageClipPropConnected, &[connected as i32]);
    }

    /// Give clip `clip` the frames `first, first + 1, …` (clipGetImage at those times), its
    /// frame range and frame rate, as a host does for footage.
    pub fn set_frames(&self, clip: &str, first: f64, rate: f64, frames: Vec<Img>) {
        let clips = self.effect().clips.lock().unwrap();
        let (_, c) = clips
            .iter()
            .find(|(n, _)| n == clip)
            .unwrap_or_else(|| panic!("no clip {clip}"));
        let last = first + frames.len() as f64 - 1.0;
        c.props
            .set_doubles(ofx::kOfxImageEffectPropFrameRange, &[first, last]);
        c.props
            .set_doubles(ofx::kOfxImageEffectPropFrameRate, &[rate]);
        *c.frames.lock().unwrap() = frames
            .into_iter()
            .enumerate()
            .map(|(i, f)| (first + i as f64, Box::new(f)))
            .collect();
    }

    /// Progress suite calls so far, with the thread that made each.
    pub fn progress_calls(&self) -> Vec<(ProgressCall, ThreadId)> {
        self.effect().progress.lock().unwrap().calls.clone()
    }
    /// Answer "abort" (kOfxStatReplyNo) from the `n`th progress update after this call on.
    pub fn abort_progress_after(&self, n: usize) {
        let mut l = self.effect().progress.lock().unwrap();
        l.abort_after = Some(n);
        l.updates = 0;
    }
    /// Memory suite allocations made for this instance: (all so far, not yet freed).
    pub fn host_allocations(&self) -> (usize, usize) {
        (
            self.effect()
                .allocations
                .load(std::sync::atomic::Ordering::SeqCst),
            suites::live_allocations(self.e),
        )
    }

    /// Current persistent message.
    pub fn persistent_message(&self) -> Option<String> {
        self.effect().persistent.lock().unwrap().clone()
    }
    /// Every message posted so far.
    pub fn messages(&self) -> Vec<String> {
        self.effect().messages.lock().unwrap().clone()
    }

    /// getClipPreferences: the out-args.
    pub fn clip_preferences(&self) -> (i32, PropSet) {
        let out = PropSet::default();
        let s = self.plugin.action(
            "OfxImageEffectActionGetClipPreferences",
            self.handle(),
            None,
            Some(&out),
        );
        (s, out)
    }

    /// Region of definition at `time`.
    pub fn region_of_definition(&self, time: f64, scale: f64) -> (i32, [f64; 4]) {
        let a = PropSet::default();
        a.set_doubles(ofx::kOfxPropTime, &[time]);
        a.set_doubles(ofx::kOfxImageEffectPropRenderScale, &[scale, scale]);
        let out = PropSet::default();
        let s = self.plugin.action(
            "OfxImageEffectActionGetRegionOfDefinition",
            self.handle(),
            Some(&a),
            Some(&out),
        );
        let r = "OfxImageEffectPropRegionOfDefinition";
        (
            s,
            std::array::from_fn(|i| out.double(r, i).unwrap_or(f64::NAN)),
        )
    }

    /// Region of the Source clip needed for output region `roi` (canonical).
    pub fn region_of_interest(&self, time: f64, scale: f64, roi: [f64; 4]) -> (i32, [f64; 4]) {
        let a = PropSet::default();
        a.set_doubles(ofx::kOfxPropTime, &[time]);
        a.set_doubles(ofx::kOfxImageEffectPropRenderScale, &[scale, scale]);
        a.set_doubles(ofx::kOfxImageEffectPropRegionOfInterest, &roi);
        let out = PropSet::default();
        let s = self.plugin.action(
            "OfxImageEffectActionGetRegionsOfInterest",
            self.handle(),
            Some(&a),
            Some(&out),
        );
        let r = "OfxImageClipPropRoI_Source";
        (
            s,
            std::array::from_fn(|i| out.double(r, i).unwrap_or(f64::NAN)),
        )
    }

    /// isIdentity: Some((clip, time)) when the plugin says the output is that input.
    pub fn is_identity(&self, time: f64, scale: f64, window: [i32; 4]) -> Option<(String, f64)> {
        let a = PropSet::default();
        a.set_doubles(ofx::kOfxPropTime, &[time]);
        a.set_doubles(ofx::kOfxImageEffectPropRenderScale, &[scale, scale]);
        a.set_ints(ofx::kOfxImageEffectPropRenderWindow, &window);
        a.set_str(ofx::kOfxImageEffectPropFieldToRender, "OfxImageFieldNone");
        let out = PropSet::default();
        out.set_str(ofx::kOfxPropName, "");
        out.set_doubles(ofx::kOfxPropTime, &[time]);
        match self.plugin.action(
            "OfxImageEffectActionIsIdentity",
            self.handle(),
            Some(&a),
            Some(&out),
        ) {
            stat::OK => Some((out.str("OfxPropName", 0)?, out.double("OfxPropTime", 0)?)),
            _ => None,
        }
    }

    fn sequence(&self, action: &str, frames: (f64, f64), scale: f64) -> i32 {
        let a = PropSet::default();
        a.set_doubles(ofx::kOfxImageEffectPropFrameRange, &[frames.0, frames.1]);
        a.set_doubles(ofx::kOfxImageEffectPropFrameStep, &[1.0]);
        a.set_ints(ofx::kOfxPropIsInteractive, &[0]);
        a.set_doubles(ofx::kOfxImageEffectPropRenderScale, &[scale, scale]);
        self.plugin.action(action, self.handle(), Some(&a), None)
    }

    /// beginSequenceRender.
    pub fn begin_sequence(&self, frames: (f64, f64), scale: f64) -> i32 {
        self.sequence("OfxImageEffectActionBeginSequenceRender", frames, scale)
    }
    /// endSequenceRender.
    pub fn end_sequence(&self, frames: (f64, f64), scale: f64) -> i32 {
        self.sequence("OfxImageEffectActionEndSequenceRender", frames, scale)
    }

    /// Render `window` of `out` at `time` and `scale` from `src` (and `mask`). The images are
    /// what this thread's clipGetImage calls return during the action.
    pub fn render(
        &self,
        time: f64,
        scale: f64,
        window: [i32; 4],
        src: &Img,
        mask: Option<&Img>,
        out: &mut Img,
    ) -> i32 {
        let tid = std::thread::current().id();
        let set = |name: &str, img: Option<(usize, usize)>| {
            let clips = self.effect().clips.lock().unwrap();
            if let Some((_, c)) = clips.iter().find(|(n, _)| n == name) {
                let mut m = c.images.lock().unwrap();
                match img {
                    Some(p) => {
                        m.insert(tid, p);
                    }
                    None => {
                        m.remove(&tid);
                    }
                }
            }
        };
        let addr = |i: &Img| (i as *const Img as usize, i.data.as_ptr() as usize);
        set("Source", Some(addr(src)));
        set("Mask", mask.map(addr));
        let out_data = out.data.as_mut_ptr() as usize;
        set("Output", Some((out as *const Img as usize, out_data)));
        let a = PropSet::default();
        a.set_doubles(ofx::kOfxPropTime, &[time]);
        a.set_doubles(ofx::kOfxImageEffectPropRenderScale, &[scale, scale]);
        a.set_ints(ofx::kOfxImageEffectPropRenderWindow, &window);
        a.set_str(ofx::kOfxImageEffectPropFieldToRender, "OfxImageFieldNone");
        a.set_ints(ofx::kOfxImageEffectPropSequentialRenderStatus, &[0]);
        a.set_ints(ofx::kOfxImageEffectPropInteractiveRenderStatus, &[0]);
        let s = self
            .plugin
            .action("OfxImageEffectActionRender", self.handle(), Some(&a), None);
        set("Source", None);
        set("Output", None);
        set("Mask", None);
        s
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        let s = self
            .plugin
            .action("OfxActionDestroyInstance", self.handle(), None, None);
        assert_eq!(s, stat::OK, "destroyInstance");
        unsafe { drop(Box::from_raw(self.e)) };
    }
}
