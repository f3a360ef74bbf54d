//! Overlay interacts (the OFX Interact API): the interact's entry point, its handle and its
//! instance data, and drawing. Drawing goes through the host's Draw Suite where it has one
//! (a draw context in the draw action's arguments), else through OpenGL, which OFX overlays
//! draw with (Natron has only that); OpenGL is loaded at run time so the plugin does not link
//! it, and draws in the context the host made current.

use super::{check, guarded, set_data, stat, suites, take_data, with_data};
use super::{Effect, Error, PropSet, Result};
use openfx_sys as ofx;
use std::ffi::{c_char, c_void};
use std::sync::OnceLock;

/// An overlay interact: its action handler, called with the action name and the handles.
pub trait Overlay {
    /// Node name that prefixes its error messages.
    const LABEL: &'static str;
    /// Handle `action`; errors become `kOfxStatFailed` and a message on the effect.
    fn dispatch(
        action: &str,
        interact: Interact,
        in_args: PropSet,
        out_args: PropSet,
    ) -> Result<ofx::OfxStatus>;
}

/// Give the effect described by `props` the overlay `O`
/// (kOfxImageEffectPluginPropOverlayInteractV1: the interact's entry point).
pub fn set_overlay<O: Overlay>(props: &PropSet) -> Result<()> {
    let entry: unsafe extern "C" fn(
        *const c_char,
        *const c_void,
        ofx::OfxPropertySetHandle,
        ofx::OfxPropertySetHandle,
    ) -> ofx::OfxStatus = interact_entry::<O>;
    props.set_ptr(
        ofx::kOfxImageEffectPluginPropOverlayInteractV1,
        entry as *mut c_void,
    )
}

/// Every overlay's entry point: as the effects' `main_entry`, errors and panics become
/// `kOfxStatFailed` plus a message on the effect the action is for. Never unwinds.
unsafe extern "C" fn interact_entry<O: Overlay>(
    action: *const c_char,
    handle: *const c_void,
    in_args: ofx::OfxPropertySetHandle,
    out_args: ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    let interact = Interact(handle.cast_mut().cast());
    guarded(
        action,
        &format!("{} overlay", O::LABEL),
        |name| O::dispatch(name, interact, PropSet(in_args), PropSet(out_args)),
        |msg| {
            if !in_args.is_null() {
                if let Ok(e) = effect_of(&PropSet(in_args)) {
                    e.error_message(msg);
                }
            }
        },
    )
}

/// The effect instance an interact action is for (kOfxPropEffectInstance of its arguments).
pub fn effect_of(in_args: &PropSet) -> Result<Effect> {
    let p = in_args.get_ptr(ofx::kOfxPropEffectInstance)?;
    if p.is_null() {
        return Err(Error::Msg("the interact action names no effect".into()));
    }
    Ok(Effect(p.cast()))
}

fn interact_suite() -> Result<&'static ofx::OfxInteractSuiteV1> {
    let p = suites()?.interact;
    if p.is_null() {
        return Err(Error::Msg("host lacks the interact suite".into()));
    }
    // SAFETY: non-null, immutable and valid while loaded.
    Ok(unsafe { &*p })
}

/// An interact instance (or descriptor) handle.
#[derive(Clone, Copy, Debug)]
pub struct Interact(ofx::OfxInteractHandle);
// SAFETY: see PropSet.
unsafe impl Send for Interact {}
unsafe impl Sync for Interact {}

impl Interact {
    /// Its property set.
    pub fn props(&self) -> Result<PropSet> {
        let mut p = std::ptr::null_mut();
        check(
            "interactGetPropertySet",
            call!(interact_suite()?, interactGetPropertySet(self.0, &mut p)),
        )?;
        Ok(PropSet(p))
    }

    /// Ask the host to draw the overlay again (after a pen event changed it).
    pub fn redraw(&self) -> Result<()> {
        check(
            "interactRedraw",
            call!(interact_suite()?, interactRedraw(self.0)),
        )
    }

    /// createInstance: its per-instance state.
    pub fn set_data<T: Send + Sync + 'static>(&self, data: T) -> Result<()> {
        set_data(self.props()?, data)
    }

    /// Run `f` on the state given by [`Interact::set_data`] with the same `T`.
    pub fn with_data<T: Send + Sync + 'static, R>(
        &self,
        f: impl FnOnce(&T) -> Result<R>,
    ) -> Result<R> {
        with_data(self.props()?, f)
    }

    /// destroyInstance: free the state.
    pub fn take_data<T: Send + Sync + 'static>(&self) -> Result<()> {
        take_data::<T>(self.props()?)
    }
}

/// Draws lines in canonical coordinates for a draw action.
pub enum Painter {
    /// The host's Draw Suite and the action's draw context.
    Suite(&'static ofx::OfxDrawSuiteV1, ofx::OfxDrawContextHandle),
    /// OpenGL immediate mode in the host's current context.
    Gl(&'static Gl),
}

impl Painter {
    /// The painter for a draw action with arguments `in_args`.
    pub fn new(in_args: &PropSet) -> Result<Painter> {
        let draw = suites()?.draw;
        if !draw.is_null() {
            if let Ok(ctx) = in_args.get_ptr(ofx::kOfxInteractPropDrawContext) {
                if !ctx.is_null() {
                    // SAFETY: non-null, immutable and valid while loaded.
                    return Ok(Painter::Suite(unsafe { &*draw }, ctx.cast()));
                }
            }
        }
        gl().map(Painter::Gl)
    }

    /// Colour of what is drawn next (RGBA, 0–1).
    pub fn colour(&self, [r, g, b, a]: [f32; 4]) -> Result<()> {
        match self {
            Painter::Suite(s, ctx) => {
                let c = ofx::OfxRGBAColourF { r, g, b, a };
                check("setColour", call!(s, setColour(*ctx, &c)))
            }
            // SAFETY: an OpenGL call in the context the host made current for this action.
            Painter::Gl(gl) => {
                unsafe { (gl.color)(r, g, b, a) };
                Ok(())
            }
        }
    }

    /// Line width of what is drawn next, in screen pixels.
    pub fn line_width(&self, width: f32) -> Result<()> {
        match self {
            Painter::Suite(s, ctx) => check("setLineWidth", call!(s, setLineWidth(*ctx, width))),
            // SAFETY: as in `colour`.
            Painter::Gl(gl) => {
                unsafe { (gl.line_width)(width) };
                Ok(())
            }
        }
    }

    /// Separate segments: points 0–1, 2–3, ….
    pub fn lines(&self, points: &[[f64; 2]]) -> Result<()> {
        self.primitive(
            ofx::OfxDrawPrimitive_kOfxDrawPrimitiveLines,
            GL_LINES,
            points,
        )
    }

    /// A closed polygon outline.
    pub fn line_loop(&self, points: &[[f64; 2]]) -> Result<()> {
        self.primitive(
            ofx::OfxDrawPrimitive_kOfxDrawPrimitiveLineLoop,
            GL_LINE_LOOP,
            points,
        )
    }

    fn primitive(
        &self,
        suite: ofx::OfxDrawPrimitive,
        gl_mode: u32,
        points: &[[f64; 2]],
    ) -> Result<()> {
        if points.is_empty() {
            return Ok(());
        }
        match self {
            Painter::Suite(s, ctx) => {
                let pts: Vec<ofx::OfxPointD> = points
                    .iter()
                    .map(|p| ofx::OfxPointD { x: p[0], y: p[1] })
                    .collect();
                let n =
                    i32::try_from(pts.len()).map_err(|_| Error::Msg("too many points".into()))?;
                check("draw", call!(s, draw(*ctx, suite, pts.as_ptr(), n)))
            }
            // SAFETY: as in `colour`; glBegin/glEnd bracket only glVertex calls.
            Painter::Gl(gl) => unsafe {
                (gl.begin)(gl_mode);
                for p in points {
                    (gl.vertex)(p[0], p[1]);
                }
                (gl.end)();
                Ok(())
            },
        }
    }
}

const GL_LINES: u32 = 0x0001;
const GL_LINE_LOOP: u32 = 0x0002;

/// The OpenGL library overlays draw with on this platform.
const GL_LIBRARY: &str = if cfg!(windows) {
    "opengl32.dll"
} else if cfg!(target_os = "macos") {
    "/System/Library/Frameworks/OpenGL.framework/OpenGL"
} else {
    "libGL.so.1"
};

/// The OpenGL 1.1 entry points the overlays use.
pub struct Gl {
    _lib: libloading::Library,
    color: unsafe extern "system" fn(f32, f32, f32, f32),
    line_width: unsafe extern "system" fn(f32),
    begin: unsafe extern "system" fn(u32),
    vertex: unsafe extern "system" fn(f64, f64),
    end: unsafe extern "system" fn(),
}

/// OpenGL, loaded once (the host has it loaded already when it draws GL overlays).
fn gl() -> Result<&'static Gl> {
    static GL: OnceLock<std::result::Result<Gl, String>> = OnceLock::new();
    GL.get_or_init(|| {
        let why = |e: libloading::Error| {
            format!("the host has no Draw Suite and OpenGL ({GL_LIBRARY}) cannot be loaded: {e}")
        };
        // SAFETY: the system OpenGL library; its initialisers are the platform's.
        let lib = unsafe { libloading::Library::new(GL_LIBRARY) }.map_err(why)?;
        // SAFETY: the OpenGL 1.1 signatures of these names.
        unsafe {
            Ok(Gl {
                color: *lib.get(b"glColor4f\0").map_err(why)?,
                line_width: *lib.get(b"glLineWidth\0").map_err(why)?,
                begin: *lib.get(b"glBegin\0").map_err(why)?,
                vertex: *lib.get(b"glVertex2d\0").map_err(why)?,
                end: *lib.get(b"glEnd\0").map_err(why)?,
                _lib: lib,
            })
        }
    })
    .as_ref()
    .map_err(|e| Error::Msg(e.clone()))
}
