//! An OpenGL context for overlays of a host without the Draw Suite (Natron draws overlays
//! only with OpenGL): an offscreen Mesa context (EGL, surfaceless platform, a pbuffer) made
//! current on the calling thread, with the canonical-coordinate projection a host sets up
//! before an overlay's draw action, and the pixels read back.

use std::ffi::c_void;

type Egl = *mut c_void;

const EGL_PLATFORM_SURFACELESS_MESA: u32 = 0x31DD;
const EGL_NONE: i32 = 0x3038;
const EGL_SURFACE_TYPE: i32 = 0x3033;
const EGL_PBUFFER_BIT: i32 = 0x0001;
const EGL_RENDERABLE_TYPE: i32 = 0x3040;
const EGL_OPENGL_BIT: i32 = 0x0008;
const EGL_RED_SIZE: i32 = 0x3024;
const EGL_GREEN_SIZE: i32 = 0x3023;
const EGL_BLUE_SIZE: i32 = 0x3022;
const EGL_ALPHA_SIZE: i32 = 0x3021;
const EGL_WIDTH: i32 = 0x3057;
const EGL_HEIGHT: i32 = 0x3056;
const EGL_OPENGL_API: u32 = 0x30A2;
const GL_PROJECTION: u32 = 0x1701;
const GL_MODELVIEW: u32 = 0x1700;
const GL_COLOR_BUFFER_BIT: u32 = 0x4000;
const GL_RGBA: u32 = 0x1908;
const GL_UNSIGNED_BYTE: u32 = 0x1401;

/// A current offscreen OpenGL context of `width`×`height` pixels, one pixel per canonical unit.
pub struct GlContext {
    egl: libloading::Library,
    gl: libloading::Library,
    display: Egl,
    surface: Egl,
    context: Egl,
    pub width: usize,
    pub height: usize,
}

impl GlContext {
    /// Create the context and make it current, or say why it cannot be.
    pub fn new(width: usize, height: usize) -> Result<GlContext, String> {
        unsafe {
            let egl = libloading::Library::new("libEGL.so.1").map_err(|e| e.to_string())?;
            let gl = libloading::Library::new("libGL.so.1").map_err(|e| e.to_string())?;
            let sym = |n: &[u8]| -> Result<*mut c_void, String> {
                egl.get::<*mut c_void>(n)
                    .map(|s| *s)
                    .map_err(|e| e.to_string())
            };
            let get_display: extern "C" fn(u32, *mut c_void, *const isize) -> Egl =
                std::mem::transmute(sym(b"eglGetPlatformDisplay\0")?);
            let initialize: extern "C" fn(Egl, *mut i32, *mut i32) -> u32 =
                std::mem::transmute(sym(b"eglInitialize\0")?);
            let bind_api: extern "C" fn(u32) -> u32 = std::mem::transmute(sym(b"eglBindAPI\0")?);
            let choose: extern "C" fn(Egl, *const i32, *mut Egl, i32, *mut i32) -> u32 =
                std::mem::transmute(sym(b"eglChooseConfig\0")?);
            let pbuffer: extern "C" fn(Egl, Egl, *const i32) -> Egl =
                std::mem::transmute(sym(b"eglCreatePbufferSurface\0")?);
            let create: extern "C" fn(Egl, Egl, Egl, *const i32) -> Egl =
                std::mem::transmute(sym(b"eglCreateContext\0")?);
            let make_current: extern "C" fn(Egl, Egl, Egl, Egl) -> u32 =
                std::mem::transmute(sym(b"eglMakeCurrent\0")?);
            let display = get_display(
                EGL_PLATFORM_SURFACELESS_MESA,
                std::ptr::null_mut(),
                std::ptr::null(),
            );
            let (mut major, mut minor) = (0, 0);
            if display.is_null() || initialize(display, &mut major, &mut minor) == 0 {
                return Err("no EGL surfaceless display (Mesa's libEGL)".into());
            }
            if bind_api(EGL_OPENGL_API) == 0 {
                return Err("EGL cannot bind desktop OpenGL".into());
            }
            let attribs = [
                EGL_SURFACE_TYPE,
                EGL_PBUFFER_BIT,
                EGL_RENDERABLE_TYPE,
                EGL_OPENGL_BIT,
                EGL_RED_SIZE,
                8,
                EGL_GREEN_SIZE,
                8,
                EGL_BLUE_SIZE,
                8,
                EGL_ALPHA_SIZE,
                8,
                EGL_NONE,
            ];
            let (mut config, mut n) = (std::ptr::null_mut(), 0);
            if choose(display, attribs.as_ptr(), &mut config, 1, &mut n) == 0 || n < 1 {
                return Err("no EGL config for an OpenGL pbuffer".into());
            }
            let size = [EGL_WIDTH, width as i32, EGL_HEIGHT, height as i32, EGL_NONE];
            let surface = pbuffer(display, config, size.as_ptr());
            let context = create(display, config, std::ptr::null_mut(), [EGL_NONE].as_ptr());
            if surface.is_null()
                || context.is_null()
                || make_current(display, surface, surface, context) == 0
            {
                return Err("cannot make an OpenGL pbuffer context current".into());
            }
            let c = GlContext {
                egl,
                gl,
                display,
                surface,
                context,
                width,
                height,
            };
            c.canonical_view()?;
            Ok(c)
        }
    }

    fn gl<T: Copy>(&self, name: &[u8]) -> Result<T, String> {
        unsafe {
            self.gl
                .get::<T>(name)
                .map(|s| *s)
                .map_err(|e| e.to_string())
        }
    }

    /// The projection a host sets for an overlay: canonical (x, y) to the pixel (x, y), y up.
    fn canonical_view(&self) -> Result<(), String> {
        let viewport: extern "C" fn(i32, i32, i32, i32) = self.gl(b"glViewport\0")?;
        let mode: extern "C" fn(u32) = self.gl(b"glMatrixMode\0")?;
        let identity: extern "C" fn() = self.gl(b"glLoadIdentity\0")?;
        let ortho: extern "C" fn(f64, f64, f64, f64, f64, f64) = self.gl(b"glOrtho\0")?;
        let clear_colour: extern "C" fn(f32, f32, f32, f32) = self.gl(b"glClearColor\0")?;
        let clear: extern "C" fn(u32) = self.gl(b"glClear\0")?;
        viewport(0, 0, self.width as i32, self.height as i32);
        mode(GL_PROJECTION);
        identity();
        ortho(0.0, self.width as f64, 0.0, self.height as f64, -1.0, 1.0);
        mode(GL_MODELVIEW);
        identity();
        clear_colour(0.0, 0.0, 0.0, 0.0);
        clear(GL_COLOR_BUFFER_BIT);
        Ok(())
    }

    /// RGBA8 pixels, rows from the bottom (canonical y).
    pub fn pixels(&self) -> Result<Vec<u8>, String> {
        let finish: extern "C" fn() = self.gl(b"glFinish\0")?;
        let read: extern "C" fn(i32, i32, i32, i32, u32, u32, *mut c_void) =
            self.gl(b"glReadPixels\0")?;
        finish();
        let mut px = vec![0u8; self.width * self.height * 4];
        read(
            0,
            0,
            self.width as i32,
            self.height as i32,
            GL_RGBA,
            GL_UNSIGNED_BYTE,
            px.as_mut_ptr().cast(),
        );
        Ok(px)
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        unsafe {
            if let (Ok(make_current), Ok(destroy_ctx), Ok(destroy_surf)) = (
                self.egl
                    .get::<extern "C" fn(Egl, Egl, Egl, Egl) -> u32>(b"eglMakeCurrent\0"),
                self.egl
                    .get::<extern "C" fn(Egl, Egl) -> u32>(b"eglDestroyContext\0"),
                self.egl
                    .get::<extern "C" fn(Egl, Egl) -> u32>(b"eglDestroySurface\0"),
            ) {
                let none = std::ptr::null_mut();
                make_current(self.display, none, none, none);
                destroy_ctx(self.display, self.context);
                destroy_surf(self.display, self.surface);
            }
        }
    }
}
