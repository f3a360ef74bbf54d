//! The only `unsafe` code of the plugin (with its [`interact`] part): the host pointer and its
//! suites, raw handles, and the `extern "C"` entry points. Everything here presents a safe interface; the invariants
//! it relies on are the OFX API's (handles valid for the duration of an action, suites valid
//! while the binary is loaded, image data valid until the image is released).

use super::{Error, Result};
use bodyreshape_core::warp::image::{ImageView, ImageViewMut, Sample};
use bodyreshape_core::warp::Rect;
use openfx_sys as ofx;
use std::ffi::{c_char, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Mutex;

/// OFX status codes. bindgen keeps only `kOfxStatOK`: the others are `((int) N)` macros.
pub mod stat {
    use openfx_sys::OfxStatus;
    pub const OK: OfxStatus = 0;
    pub const FAILED: OfxStatus = 1;
    pub const ERR_FATAL: OfxStatus = 2;
    pub const ERR_UNKNOWN: OfxStatus = 3;
    pub const ERR_MISSING_HOST_FEATURE: OfxStatus = 4;
    pub const ERR_UNSUPPORTED: OfxStatus = 5;
    pub const ERR_EXISTS: OfxStatus = 6;
    pub const ERR_FORMAT: OfxStatus = 7;
    pub const ERR_MEMORY: OfxStatus = 8;
    pub const ERR_BAD_HANDLE: OfxStatus = 9;
    pub const ERR_BAD_INDEX: OfxStatus = 10;
    pub const ERR_VALUE: OfxStatus = 11;
    pub const REPLY_YES: OfxStatus = 12;
    pub const REPLY_NO: OfxStatus = 13;
    pub const REPLY_DEFAULT: OfxStatus = 14;
}

/// An OFX name constant from openfx-sys (NUL-terminated bytes) as a C string.
pub fn cstr(name: &[u8]) -> &CStr {
    CStr::from_bytes_with_nul(name).expect("OFX name constants are NUL-terminated")
}

fn check(what: &'static str, s: ofx::OfxStatus) -> Result<()> {
    if s == stat::OK {
        Ok(())
    } else {
        Err(Error::Status(what, s))
    }
}

#[derive(Clone, Copy)]
struct Suites {
    prop: *const ofx::OfxPropertySuiteV1,
    effect: *const ofx::OfxImageEffectSuiteV1,
    param: *const ofx::OfxParameterSuiteV1,
    message: *const ofx::OfxMessageSuiteV1,
    message2: *const ofx::OfxMessageSuiteV2,
    progress: *const ofx::OfxProgressSuiteV1,
    progress2: *const ofx::OfxProgressSuiteV2,
    thread: *const ofx::OfxMultiThreadSuiteV1,
    memory: *const ofx::OfxMemorySuiteV1,
    interact: *const ofx::OfxInteractSuiteV1,
    draw: *const ofx::OfxDrawSuiteV1,
}

// SAFETY: suites are immutable function tables, valid while the binary is loaded, and the
// OFX API requires them to be callable from any thread.
unsafe impl Send for Suites {}
unsafe impl Sync for Suites {}

struct HostPtr(*const ofx::OfxHost);
// SAFETY: the host struct is immutable and outlives the loaded binary.
unsafe impl Send for HostPtr {}

static HOST: Mutex<HostPtr> = Mutex::new(HostPtr(std::ptr::null()));
static SUITES: Mutex<Option<Suites>> = Mutex::new(None);

fn suites() -> Result<Suites> {
    SUITES
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .ok_or(Error::Msg("the OFX host suites are not loaded".into()))
}

/// `kOfxActionLoad`: fetch the suites the plugin uses. Property, image effect and parameter
/// suites are required; the message and progress suites (V2 preferred), the multithread and
/// the memory suite are optional.
pub fn load_suites() -> Result<()> {
    let host = HOST.lock().unwrap_or_else(|e| e.into_inner()).0;
    if host.is_null() {
        return Err(Error::Msg("OfxSetHost was not called".into()));
    }
    // SAFETY: the host pointer was given by the host in setHost and stays valid.
    let h = unsafe { &*host };
    let fetch = h
        .fetchSuite
        .ok_or(Error::Msg("host has no fetchSuite".into()))?;
    let get = |name: &[u8], v: i32| -> *const c_void {
        // SAFETY: fetchSuite is the host's function, called with its own host property set.
        unsafe { fetch(h.host, cstr(name).as_ptr(), v) }
    };
    let need = |p: *const c_void, what: &str| {
        if p.is_null() {
            Err(Error::Msg(format!("host lacks the {what} suite")))
        } else {
            Ok(p)
        }
    };
    let s = Suites {
        prop: need(get(ofx::kOfxPropertySuite, 1), "property")?.cast(),
        effect: need(get(ofx::kOfxImageEffectSuite, 1), "image effect")?.cast(),
        param: need(get(ofx::kOfxParameterSuite, 1), "parameter")?.cast(),
        message: get(ofx::kOfxMessageSuite, 1).cast(),
        message2: get(ofx::kOfxMessageSuite, 2).cast(),
        progress: get(ofx::kOfxProgressSuite, 1).cast(),
        progress2: get(ofx::kOfxProgressSuite, 2).cast(),
        thread: get(ofx::kOfxMultiThreadSuite, 1).cast(),
        memory: get(ofx::kOfxMemorySuite, 1).cast(),
        interact: get(ofx::kOfxInteractSuite, 1).cast(),
        draw: get(ofx::kOfxDrawSuite, 1).cast(),
    };
    *SUITES.lock().unwrap_or_else(|e| e.into_inner()) = Some(s);
    Ok(())
}

/// `kOfxActionUnload`: forget the suites.
pub fn unload_suites() {
    *SUITES.lock().unwrap_or_else(|e| e.into_inner()) = None;
}

macro_rules! call {
    ($suite:expr, $f:ident ( $($a:expr),* )) => {{
        let f = $suite.$f.ok_or(Error::Status(stringify!($f), stat::ERR_MISSING_HOST_FEATURE))?;
        // SAFETY: a host suite function called with handles the host gave us for this
        // action and pointers to live locals.
        unsafe { f($($a),*) }
    }};
}

pub mod interact;

fn prop_suite() -> Result<&'static ofx::OfxPropertySuiteV1> {
    // SAFETY: non-null (checked at load), immutable and valid while loaded.
    Ok(unsafe { &*suites()?.prop })
}
fn effect_suite() -> Result<&'static ofx::OfxImageEffectSuiteV1> {
    // SAFETY: as above.
    Ok(unsafe { &*suites()?.effect })
}
fn param_suite() -> Result<&'static ofx::OfxParameterSuiteV1> {
    // SAFETY: as above.
    Ok(unsafe { &*suites()?.param })
}

/// A property set handle (host-owned).
#[derive(Clone, Copy, Debug)]
pub struct PropSet(ofx::OfxPropertySetHandle);
// SAFETY: OFX handles are opaque tokens the host accepts from any render thread.
unsafe impl Send for PropSet {}
unsafe impl Sync for PropSet {}

impl PropSet {
    /// String property `name`, index `i`.
    pub fn get_str(&self, name: &[u8], i: i32) -> Result<String> {
        let mut v: *mut c_char = std::ptr::null_mut();
        check(
            "propGetString",
            call!(
                prop_suite()?,
                propGetString(self.0, cstr(name).as_ptr(), i, &mut v)
            ),
        )?;
        if v.is_null() {
            return Ok(String::new());
        }
        // SAFETY: the host returns a NUL-terminated string valid for this action.
        Ok(unsafe { CStr::from_ptr(v) }.to_string_lossy().into_owned())
    }

    /// Int property.
    pub fn get_int(&self, name: &[u8], i: i32) -> Result<i32> {
        let mut v = 0;
        check(
            "propGetInt",
            call!(
                prop_suite()?,
                propGetInt(self.0, cstr(name).as_ptr(), i, &mut v)
            ),
        )?;
        Ok(v)
    }

    /// Double property.
    pub fn get_double(&self, name: &[u8], i: i32) -> Result<f64> {
        let mut v = 0.0;
        check(
            "propGetDouble",
            call!(
                prop_suite()?,
                propGetDouble(self.0, cstr(name).as_ptr(), i, &mut v)
            ),
        )?;
        Ok(v)
    }

    /// `n` doubles.
    pub fn get_doubles<const N: usize>(&self, name: &[u8]) -> Result<[f64; N]> {
        let mut v = [0.0; N];
        check(
            "propGetDoubleN",
            call!(
                prop_suite()?,
                propGetDoubleN(self.0, cstr(name).as_ptr(), N as i32, v.as_mut_ptr())
            ),
        )?;
        Ok(v)
    }

    /// `n` ints.
    pub fn get_ints<const N: usize>(&self, name: &[u8]) -> Result<[i32; N]> {
        let mut v = [0; N];
        check(
            "propGetIntN",
            call!(
                prop_suite()?,
                propGetIntN(self.0, cstr(name).as_ptr(), N as i32, v.as_mut_ptr())
            ),
        )?;
        Ok(v)
    }

    /// Pointer property (as an address; never dereferenced outside this module).
    fn get_ptr(&self, name: &[u8]) -> Result<*mut c_void> {
        let mut v = std::ptr::null_mut();
        check(
            "propGetPointer",
            call!(
                prop_suite()?,
                propGetPointer(self.0, cstr(name).as_ptr(), 0, &mut v)
            ),
        )?;
        Ok(v)
    }

    fn set_ptr(&self, name: &[u8], v: *mut c_void) -> Result<()> {
        check(
            "propSetPointer",
            call!(
                prop_suite()?,
                propSetPointer(self.0, cstr(name).as_ptr(), 0, v)
            ),
        )
    }

    /// Set string property `name[i]`.
    pub fn set_str(&self, name: &[u8], i: i32, v: &str) -> Result<()> {
        let v = CString::new(v).map_err(|_| Error::Msg("string with a NUL byte".into()))?;
        check(
            "propSetString",
            call!(
                prop_suite()?,
                propSetString(self.0, cstr(name).as_ptr(), i, v.as_ptr())
            ),
        )
    }

    /// Set a string property to the OFX name constants `values`.
    pub fn set_names(&self, name: &[u8], values: &[&[u8]]) -> Result<()> {
        for (i, v) in values.iter().enumerate() {
            check(
                "propSetString",
                call!(
                    prop_suite()?,
                    propSetString(self.0, cstr(name).as_ptr(), i as i32, cstr(v).as_ptr())
                ),
            )?;
        }
        Ok(())
    }

    /// Set int property `name[i]`.
    pub fn set_int(&self, name: &[u8], i: i32, v: i32) -> Result<()> {
        check(
            "propSetInt",
            call!(prop_suite()?, propSetInt(self.0, cstr(name).as_ptr(), i, v)),
        )
    }

    /// Set double property `name[i]`.
    pub fn set_double(&self, name: &[u8], i: i32, v: f64) -> Result<()> {
        check(
            "propSetDouble",
            call!(
                prop_suite()?,
                propSetDouble(self.0, cstr(name).as_ptr(), i, v)
            ),
        )
    }

    /// Set `name[0..]` to `v`.
    pub fn set_doubles(&self, name: &[u8], v: &[f64]) -> Result<()> {
        v.iter()
            .enumerate()
            .try_for_each(|(i, &x)| self.set_double(name, i as i32, x))
    }
}

/// An image effect (descriptor or instance) handle.
#[derive(Clone, Copy, Debug)]
pub struct Effect(ofx::OfxImageEffectHandle);
// SAFETY: see PropSet.
unsafe impl Send for Effect {}
unsafe impl Sync for Effect {}

impl Effect {
    /// Its property set.
    pub fn props(&self) -> Result<PropSet> {
        let mut p = std::ptr::null_mut();
        check(
            "getPropertySet",
            call!(effect_suite()?, getPropertySet(self.0, &mut p)),
        )?;
        Ok(PropSet(p))
    }

    /// Its parameter set.
    pub fn params(&self) -> Result<ParamSet> {
        let mut p = std::ptr::null_mut();
        check(
            "getParamSet",
            call!(effect_suite()?, getParamSet(self.0, &mut p)),
        )?;
        Ok(ParamSet(p))
    }

    /// Define clip `name` (describeInContext); returns its descriptor properties.
    pub fn define_clip(&self, name: &[u8]) -> Result<PropSet> {
        let mut p = std::ptr::null_mut();
        check(
            "clipDefine",
            call!(
                effect_suite()?,
                clipDefine(self.0, cstr(name).as_ptr(), &mut p)
            ),
        )?;
        Ok(PropSet(p))
    }

    /// Instance clip `name`, if connected or defined.
    pub fn clip(&self, name: &[u8]) -> Result<Clip> {
        let mut c = std::ptr::null_mut();
        check(
            "clipGetHandle",
            call!(
                effect_suite()?,
                clipGetHandle(self.0, cstr(name).as_ptr(), &mut c, std::ptr::null_mut())
            ),
        )?;
        Ok(Clip(c))
    }

    /// The host asks to stop rendering.
    pub fn aborted(&self) -> bool {
        effect_suite()
            .ok()
            .and_then(|s| s.abort)
            // SAFETY: host function on our instance handle.
            .is_some_and(|f| unsafe { f(self.0) } != 0)
    }

    /// Post an error: a persistent message with the V2 message suite, else a V1 message.
    pub fn error_message(&self, text: &str) {
        self.message(ofx::kOfxMessageError, true, text);
    }

    /// Post a warning the user has to see now (a dialog in Natron and Nuke), not persistent.
    pub fn warning_message(&self, text: &str) {
        self.message(ofx::kOfxMessageWarning, false, text);
    }

    fn message(&self, kind: &[u8], persistent: bool, text: &str) {
        let Ok(s) = suites() else { return };
        let Ok(text) = CString::new(text.replace('\0', " ")) else {
            return;
        };
        let (kind, id, fmt) = (cstr(kind).as_ptr(), c"bodyreshape".as_ptr(), c"%s".as_ptr());
        // SAFETY: message suites are optional and null-checked; the format "%s" consumes
        // exactly the one C-string argument passed.
        unsafe {
            let v2 = s.message2.as_ref();
            let persistent = v2
                .and_then(|m| m.setPersistentMessage)
                .filter(|_| persistent);
            if let Some(f) = persistent {
                f(self.0.cast(), kind, id, fmt, text.as_ptr());
            } else if let Some(f) = v2
                .and_then(|m| m.message)
                .or_else(|| s.message.as_ref().and_then(|m| m.message))
            {
                f(self.0.cast(), kind, id, fmt, text.as_ptr());
            }
        }
    }

    /// Start a host progress bar labelled `label` (progress suite, V2 preferred); it ends
    /// when the returned [`Progress`] drops.
    pub fn progress(&self, label: &str) -> Progress {
        let started = suites().is_ok_and(|s| {
            let Ok(label) = CString::new(label.replace('\0', " ")) else {
                return false;
            };
            // SAFETY: optional suites, null-checked; our instance handle and a live string.
            unsafe {
                if let Some(f) = s.progress2.as_ref().and_then(|p| p.progressStart) {
                    f(self.0.cast(), label.as_ptr(), c"bodyreshape".as_ptr()) == stat::OK
                } else if let Some(f) = s.progress.as_ref().and_then(|p| p.progressStart) {
                    f(self.0.cast(), label.as_ptr()) == stat::OK
                } else {
                    false
                }
            }
        });
        Progress {
            effect: *self,
            started,
        }
    }

    /// Clear a persistent message (V2 only).
    pub fn clear_message(&self) {
        let Ok(s) = suites() else { return };
        // SAFETY: optional suite, null-checked; instance handle from the host.
        unsafe {
            if let Some(f) = s.message2.as_ref().and_then(|m| m.clearPersistentMessage) {
                f(self.0.cast());
            }
        }
    }
}

/// A host progress bar (see [`Effect::progress`]). Without the suite, or when the host
/// refused to start one, updates do nothing and never ask to abort.
pub struct Progress {
    effect: Effect,
    started: bool,
}

impl Progress {
    /// Report `fraction` (0..1) done. False when the user asked to stop: progressUpdate
    /// returned kOfxStatReplyNo.
    pub fn update(&self, fraction: f64) -> bool {
        if !self.started {
            return true;
        }
        let Ok(s) = suites() else { return true };
        let h = self.effect.0.cast();
        let f = fraction.clamp(0.0, 1.0);
        // SAFETY: the bar was started on this instance; optional suites are null-checked.
        let status = unsafe {
            if let Some(u) = s.progress2.as_ref().and_then(|p| p.progressUpdate) {
                u(h, f)
            } else if let Some(u) = s.progress.as_ref().and_then(|p| p.progressUpdate) {
                u(h, f)
            } else {
                stat::OK
            }
        };
        status != stat::REPLY_NO
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if !self.started {
            return;
        }
        let Ok(s) = suites() else { return };
        let h = self.effect.0.cast();
        // SAFETY: ends the bar this value started, once.
        unsafe {
            if let Some(e) = s.progress2.as_ref().and_then(|p| p.progressEnd) {
                e(h);
            } else if let Some(e) = s.progress.as_ref().and_then(|p| p.progressEnd) {
                e(h);
            }
        }
    }
}

/// CPUs the host lets a plugin use (multithread suite, `multiThreadNumCPUs`: may be fewer
/// than the machine has, the host keeping some for itself); None without the suite.
pub fn host_cpu_count() -> Option<usize> {
    let s = suites().ok()?;
    // SAFETY: optional suite, null-checked.
    let f = unsafe { s.thread.as_ref() }?.multiThreadNumCPUs?;
    let mut n: std::ffi::c_uint = 0;
    // SAFETY: host function writing to a live local.
    (unsafe { f(&mut n) } == stat::OK && n > 0).then_some(n as usize)
}

/// A zeroed temporary byte buffer from the host's memory suite, so that the host accounts
/// for and can manage large plugin allocations (OFX memory suite); from the Rust heap when
/// the host has no memory suite. Freed on drop.
pub struct HostBuffer {
    ptr: *mut u8,
    len: usize,
    heap: Vec<u8>,
}

// SAFETY: the buffer is exclusively owned; host memory may be freed from any thread.
unsafe impl Send for HostBuffer {}

impl HostBuffer {
    /// `len` zero bytes for `effect`'s instance.
    pub fn zeroed(effect: Effect, len: usize) -> Result<HostBuffer> {
        let alloc = suites()
            .ok()
            // SAFETY: optional suite, null-checked.
            .and_then(|s| unsafe { s.memory.as_ref() })
            .and_then(|m| m.memoryAlloc.zip(m.memoryFree));
        let Some((alloc, _)) = alloc.filter(|_| len > 0) else {
            return Ok(HostBuffer {
                ptr: std::ptr::null_mut(),
                len,
                heap: vec![0; len],
            });
        };
        let mut p: *mut c_void = std::ptr::null_mut();
        // SAFETY: host allocation for our instance, result written to a live local.
        let s = unsafe { alloc(effect.0.cast(), len, &mut p) };
        if s != stat::OK || p.is_null() {
            return Err(Error::Msg(format!(
                "the host could not allocate {len} bytes (status {s})"
            )));
        }
        // SAFETY: the host returned `len` writable bytes at `p`.
        unsafe { std::ptr::write_bytes(p.cast::<u8>(), 0, len) };
        Ok(HostBuffer {
            ptr: p.cast(),
            len,
            heap: Vec::new(),
        })
    }

    /// The bytes.
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        if self.ptr.is_null() {
            &mut self.heap
        } else {
            // SAFETY: `len` bytes owned by this buffer until drop; `&mut self` is exclusive.
            unsafe { std::slice::from_raw_parts_mut(self.ptr, self.len) }
        }
    }

    /// The bytes, read-only.
    pub fn as_slice(&self) -> &[u8] {
        if self.ptr.is_null() {
            &self.heap
        } else {
            // SAFETY: as in `as_mut_slice`, shared.
            unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
        }
    }
}

impl Drop for HostBuffer {
    fn drop(&mut self) {
        if self.ptr.is_null() {
            return;
        }
        if let Some(free) = suites()
            .ok()
            // SAFETY: the suite that allocated the buffer, still loaded.
            .and_then(|s| unsafe { s.memory.as_ref() })
            .and_then(|m| m.memoryFree)
        {
            // SAFETY: frees the host allocation made in `zeroed`, once.
            unsafe { free(self.ptr.cast()) };
        }
    }
}

/// A clip handle.
#[derive(Clone, Copy, Debug)]
pub struct Clip(ofx::OfxImageClipHandle);
// SAFETY: see PropSet.
unsafe impl Send for Clip {}
unsafe impl Sync for Clip {}

impl Clip {
    /// Its property set.
    pub fn props(&self) -> Result<PropSet> {
        let mut p = std::ptr::null_mut();
        check(
            "clipGetPropertySet",
            call!(effect_suite()?, clipGetPropertySet(self.0, &mut p)),
        )?;
        Ok(PropSet(p))
    }

    /// Region of definition at `time`, canonical coordinates.
    pub fn region_of_definition(&self, time: f64) -> Result<[f64; 4]> {
        let mut r = ofx::OfxRectD {
            x1: 0.0,
            y1: 0.0,
            x2: 0.0,
            y2: 0.0,
        };
        check(
            "clipGetRegionOfDefinition",
            call!(
                effect_suite()?,
                clipGetRegionOfDefinition(self.0, time, &mut r)
            ),
        )?;
        Ok([r.x1, r.y1, r.x2, r.y2])
    }

    /// The image at `time` (whole region if `region` is None), or None if the host has none
    /// (unconnected optional clip).
    pub fn image(&self, time: f64, region: Option<[f64; 4]>) -> Result<Option<Image>> {
        let r = region.map(|r| ofx::OfxRectD {
            x1: r[0],
            y1: r[1],
            x2: r[2],
            y2: r[3],
        });
        let rp = r.as_ref().map_or(std::ptr::null(), |r| r as *const _);
        let mut p = std::ptr::null_mut();
        let s = call!(effect_suite()?, clipGetImage(self.0, time, rp, &mut p));
        if s != stat::OK || p.is_null() {
            return Ok(None);
        }
        Image::new(PropSet(p)).map(Some)
    }
}

/// Component type of an image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Depth {
    /// 8-bit.
    U8,
    /// 16-bit.
    U16,
    /// 32-bit float.
    F32,
}

/// A fetched image; released on drop.
pub struct Image {
    props: PropSet,
    data: *mut u8,
    /// Pixel bounds.
    pub bounds: Rect,
    /// Bytes from row y to y+1 (may be negative).
    pub row_bytes: isize,
    /// Component type.
    pub depth: Depth,
    /// Components per pixel (1, 3, 4).
    pub components: usize,
    /// Premultiplication state (an OFX name).
    pub premult: String,
}

// SAFETY: the pixel memory belongs to this image until release; access goes through the
// views, which borrow the image.
unsafe impl Send for Image {}
unsafe impl Sync for Image {}

impl Image {
    fn new(props: PropSet) -> Result<Image> {
        let img = Image {
            props,
            data: props.get_ptr(ofx::kOfxImagePropData)?.cast(),
            bounds: {
                let b = props.get_ints::<4>(ofx::kOfxImagePropBounds)?;
                Rect::new(b[0], b[1], b[2], b[3])
            },
            row_bytes: props.get_int(ofx::kOfxImagePropRowBytes, 0)? as isize,
            depth: match props
                .get_str(ofx::kOfxImageEffectPropPixelDepth, 0)?
                .as_bytes()
            {
                b"OfxBitDepthByte" => Depth::U8,
                b"OfxBitDepthShort" => Depth::U16,
                b"OfxBitDepthFloat" => Depth::F32,
                d => {
                    return Err(Error::Msg(format!(
                        "unsupported pixel depth {}",
                        String::from_utf8_lossy(d)
                    )))
                }
            },
            components: match props
                .get_str(ofx::kOfxImageEffectPropComponents, 0)?
                .as_str()
            {
                "OfxImageComponentRGBA" => 4,
                "OfxImageComponentRGB" => 3,
                "OfxImageComponentAlpha" => 1,
                c => return Err(Error::Msg(format!("unsupported components {c}"))),
            },
            premult: props
                .get_str(ofx::kOfxImageEffectPropPreMultiplication, 0)
                .unwrap_or_default(),
        };
        if img.data.is_null() || img.bounds.is_empty() {
            return Err(Error::Msg("host gave an image without pixels".into()));
        }
        let elem = match img.depth {
            Depth::U8 => 1,
            Depth::U16 => 2,
            Depth::F32 => 4,
        };
        if img.row_bytes.unsigned_abs() < img.bounds.width() * img.components * elem {
            return Err(Error::Msg("image row bytes smaller than a row".into()));
        }
        Ok(img)
    }

    /// Lowest address and element count covering all rows.
    fn span<T>(&self) -> (*mut T, usize) {
        let rows = self.bounds.height();
        let step = self.row_bytes.unsigned_abs();
        let len = (rows - 1) * step + self.bounds.width() * self.components * size_of::<T>();
        let low = if self.row_bytes < 0 {
            // SAFETY: row y0 is at `data`; with negative row bytes the top row is lowest.
            unsafe { self.data.offset((rows as isize - 1) * self.row_bytes) }
        } else {
            self.data
        };
        (low.cast(), len / size_of::<T>())
    }

    fn check_type<T: Sample>(&self) -> Result<()> {
        let want = match self.depth {
            Depth::U8 => size_of::<u8>(),
            Depth::U16 => size_of::<u16>(),
            Depth::F32 => size_of::<f32>(),
        };
        if size_of::<T>() != want || self.data.align_offset(align_of::<T>()) != 0 {
            return Err(Error::Msg(
                "image viewed with the wrong component type".into(),
            ));
        }
        Ok(())
    }

    /// Read-only view as components of type `T` (must match [`Image::depth`]).
    pub fn view<T: Sample>(&self) -> Result<ImageView<'_, T>> {
        self.check_type::<T>()?;
        let (p, n) = self.span::<T>();
        // SAFETY: the host guarantees `rows × row_bytes` bytes from `data` stay valid until
        // release; the span covers exactly the rows, and the type and alignment are checked.
        let data = unsafe { std::slice::from_raw_parts(p, n) };
        ImageView::new(data, self.bounds, self.components, self.row_bytes)
            .map_err(|e| Error::Msg(e.to_string()))
    }

    /// Mutable view (the output image).
    pub fn view_mut<T: Sample>(&mut self) -> Result<ImageViewMut<'_, T>> {
        self.check_type::<T>()?;
        let (p, n) = self.span::<T>();
        // SAFETY: as in `view`; `&mut self` makes the view exclusive.
        let data = unsafe { std::slice::from_raw_parts_mut(p, n) };
        ImageViewMut::new(data, self.bounds, self.components, self.row_bytes)
            .map_err(|e| Error::Msg(e.to_string()))
    }
}

impl Drop for Image {
    fn drop(&mut self) {
        if let Ok(s) = effect_suite() {
            if let Some(f) = s.clipReleaseImage {
                // SAFETY: releases the image the host gave us, exactly once.
                unsafe { f(self.props.0) };
            }
        }
    }
}

/// A parameter set handle.
#[derive(Clone, Copy, Debug)]
pub struct ParamSet(ofx::OfxParamSetHandle);
// SAFETY: see PropSet.
unsafe impl Send for ParamSet {}
unsafe impl Sync for ParamSet {}

/// A parameter handle.
#[derive(Clone, Copy, Debug)]
pub struct Param(ofx::OfxParamHandle);
// SAFETY: see PropSet.
unsafe impl Send for Param {}
unsafe impl Sync for Param {}

impl ParamSet {
    /// Define parameter `name` of OFX type `kind`; returns its descriptor properties.
    pub fn define(&self, kind: &[u8], name: &str) -> Result<PropSet> {
        let n = CString::new(name).map_err(|_| Error::Msg("bad param name".into()))?;
        let mut p = std::ptr::null_mut();
        check(
            "paramDefine",
            call!(
                param_suite()?,
                paramDefine(self.0, cstr(kind).as_ptr(), n.as_ptr(), &mut p)
            ),
        )?;
        Ok(PropSet(p))
    }

    /// Instance parameter `name`.
    pub fn get(&self, name: &str) -> Result<Param> {
        let n = CString::new(name).map_err(|_| Error::Msg("bad param name".into()))?;
        let mut h = std::ptr::null_mut();
        check(
            "paramGetHandle",
            call!(
                param_suite()?,
                paramGetHandle(self.0, n.as_ptr(), &mut h, std::ptr::null_mut())
            ),
        )?;
        Ok(Param(h))
    }
}

impl Param {
    /// Double parameter value at `time`.
    pub fn double_at(&self, time: f64) -> Result<f64> {
        let mut v = 0.0f64;
        check(
            "paramGetValueAtTime",
            call!(
                param_suite()?,
                paramGetValueAtTime(self.0, time, &mut v as *mut f64)
            ),
        )?;
        Ok(v)
    }

    /// Int, boolean or choice parameter value at `time`.
    pub fn int_at(&self, time: f64) -> Result<i32> {
        let mut v: i32 = 0;
        check(
            "paramGetValueAtTime",
            call!(
                param_suite()?,
                paramGetValueAtTime(self.0, time, &mut v as *mut i32)
            ),
        )?;
        Ok(v)
    }

    /// String parameter value.
    pub fn string(&self) -> Result<String> {
        let mut v: *mut c_char = std::ptr::null_mut();
        check(
            "paramGetValue",
            call!(
                param_suite()?,
                paramGetValue(self.0, &mut v as *mut *mut c_char)
            ),
        )?;
        if v.is_null() {
            return Ok(String::new());
        }
        // SAFETY: the host returns a NUL-terminated string valid for this action.
        Ok(unsafe { CStr::from_ptr(v) }.to_string_lossy().into_owned())
    }
}

/// What a plugin's instance pointer (kOfxPropInstanceData) holds.
pub fn set_instance_data<T: Send + Sync + 'static>(effect: Effect, data: T) -> Result<()> {
    set_data(effect.props()?, data)
}

/// Run `f` on the instance data set by [`set_instance_data`] with the same `T`.
pub fn with_instance_data<T: Send + Sync + 'static, R>(
    effect: Effect,
    f: impl FnOnce(&T) -> Result<R>,
) -> Result<R> {
    with_data(effect.props()?, f)
}

/// destroyInstance: free the instance data.
pub fn take_instance_data<T: Send + Sync + 'static>(effect: Effect) -> Result<()> {
    take_data::<T>(effect.props()?)
}

/// Box `data` into the kOfxPropInstanceData of `props` (an effect's or an interact's).
fn set_data<T: Send + Sync + 'static>(props: PropSet, data: T) -> Result<()> {
    let ptr = Box::into_raw(Box::new(data));
    props
        .set_ptr(ofx::kOfxPropInstanceData, ptr.cast())
        .inspect_err(|_| {
            // SAFETY: the box was just leaked and never shared.
            drop(unsafe { Box::from_raw(ptr) });
        })
}

fn with_data<T: Send + Sync + 'static, R>(
    props: PropSet,
    f: impl FnOnce(&T) -> Result<R>,
) -> Result<R> {
    let p = props.get_ptr(ofx::kOfxPropInstanceData)?;
    if p.is_null() {
        return Err(Error::Msg(
            "instance has no data (createInstance failed?)".into(),
        ));
    }
    // SAFETY: set by `set_data::<T>` for this plugin's instances and freed only by
    // `take_data` in destroyInstance, which the host never runs concurrently with other
    // actions on the instance.
    f(unsafe { &*p.cast::<T>() })
}

fn take_data<T: Send + Sync + 'static>(props: PropSet) -> Result<()> {
    let p = props.get_ptr(ofx::kOfxPropInstanceData)?;
    if !p.is_null() {
        props.set_ptr(ofx::kOfxPropInstanceData, std::ptr::null_mut())?;
        // SAFETY: see `with_data`; the pointer is cleared so it is freed once.
        drop(unsafe { Box::from_raw(p.cast::<T>()) });
    }
    Ok(())
}

/// A node: its action handler, called with the action name and the handles.
pub trait Node {
    /// Node name that prefixes its error messages.
    const LABEL: &'static str;
    /// Handle `action`; errors become `kOfxStatFailed` and a message.
    fn dispatch(
        action: &str,
        effect: Effect,
        in_args: PropSet,
        out_args: PropSet,
    ) -> Result<ofx::OfxStatus>;
}

/// The `OfxPlugin` record the host reads.
#[repr(transparent)]
pub struct PluginRecord(pub ofx::OfxPlugin);
// SAFETY: immutable static data (string pointers to statics and function pointers).
unsafe impl Sync for PluginRecord {}

impl PluginRecord {
    /// A record for image effect node `N` with identifier `id`.
    pub const fn new<N: Node>(id: &'static CStr, version: (u32, u32)) -> Self {
        PluginRecord(ofx::OfxPlugin {
            pluginApi: ofx::kOfxImageEffectPluginApi.as_ptr().cast(),
            apiVersion: 1,
            pluginIdentifier: id.as_ptr(),
            pluginVersionMajor: version.0,
            pluginVersionMinor: version.1,
            setHost: Some(set_host),
            mainEntry: Some(main_entry::<N>),
        })
    }

    /// Pointer handed to the host.
    pub fn as_ptr(&'static self) -> *mut ofx::OfxPlugin {
        (&self.0 as *const ofx::OfxPlugin).cast_mut()
    }
}

unsafe extern "C" fn set_host(host: *mut ofx::OfxHost) {
    // Never unwinds: only a store (a poisoned lock is recovered).
    HOST.lock().unwrap_or_else(|e| e.into_inner()).0 = host;
}

/// Every node's `mainEntry`: decodes the arguments, runs the node's dispatch, and turns
/// errors and panics into `kOfxStatFailed` plus a host message. Never unwinds.
unsafe extern "C" fn main_entry<N: Node>(
    action: *const c_char,
    handle: *const c_void,
    in_args: ofx::OfxPropertySetHandle,
    out_args: ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    let effect = Effect(handle.cast_mut().cast());
    guarded(
        action,
        N::LABEL,
        |name| N::dispatch(name, effect, PropSet(in_args), PropSet(out_args)),
        |msg| {
            if !handle.is_null() {
                effect.error_message(msg);
            }
        },
    )
}

/// The body of every entry point: the action's name (NUL-terminated from the host) to
/// `dispatch`; an error or a panic is given to `report` as "`label`: message" (itself guarded)
/// and becomes `kOfxStatFailed`. Never unwinds.
fn guarded(
    action: *const c_char,
    label: &str,
    dispatch: impl FnOnce(&str) -> Result<ofx::OfxStatus>,
    report: impl Fn(&str),
) -> ofx::OfxStatus {
    let run = || -> Result<ofx::OfxStatus> {
        if action.is_null() {
            return Ok(stat::ERR_UNKNOWN);
        }
        // SAFETY: the host passes a NUL-terminated action name.
        let name = unsafe { CStr::from_ptr(action) }
            .to_str()
            .map_err(|_| Error::Msg("action name is not UTF-8".into()))?;
        dispatch(name)
    };
    let fail = |msg: String| {
        let _ = catch_unwind(AssertUnwindSafe(|| report(&msg)));
        stat::FAILED
    };
    match catch_unwind(AssertUnwindSafe(run)) {
        Ok(Ok(s)) => s,
        Ok(Err(Error::Status(_, s))) if s == stat::REPLY_DEFAULT => s,
        Ok(Err(e)) => fail(format!("{label}: {e}")),
        Err(p) => fail(format!("{label}: internal error ({})", panic_text(&*p))),
    }
}

/// The message of a caught panic.
fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown".into())
}

/// Define `OfxGetNumberOfPlugins` and `OfxGetPlugin` over a list of [`PluginRecord`]s.
#[macro_export]
macro_rules! export_plugins {
    ($($rec:expr),+ $(,)?) => {
        static PLUGINS: &[&$crate::ofx::sys::PluginRecord] = &[$(&$rec),+];

        /// OFX: number of plugins in this binary.
        #[no_mangle]
        pub extern "C" fn OfxGetNumberOfPlugins() -> std::ffi::c_int {
            PLUGINS.len() as std::ffi::c_int
        }

        /// OFX: the nth plugin record (null if out of range).
        #[no_mangle]
        pub extern "C" fn OfxGetPlugin(nth: std::ffi::c_int) -> *mut openfx_sys::OfxPlugin {
            usize::try_from(nth)
                .ok()
                .and_then(|i| PLUGINS.get(i))
                .map_or(std::ptr::null_mut(), |r| r.as_ptr())
        }
    };
}
