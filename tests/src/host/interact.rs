//! The host side of overlay interacts: an [`Overlay`] is an instance of a plugin's overlay
//! interact (kOfxImageEffectPluginPropOverlayInteractV1) on an effect instance. The host sends
//! it draw and pen actions with the arguments the OFX reference gives them (effect instance,
//! time, render scale, pixel scale, pen position in canonical coordinates, and for drawing a
//! Draw Suite context), and records what it drew and how often it asked for a redraw.

use super::{stat, Instance, PropSet, Value};
use openfx_sys as ofx;
use std::ffi::{c_char, c_int, c_void, CString};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

type Entry = unsafe extern "C" fn(
    *const c_char,
    *const c_void,
    ofx::OfxPropertySetHandle,
    ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus;

/// An interact (descriptor or instance): its property set and the redraws it asked for.
#[derive(Default)]
struct Interact {
    props: PropSet,
    redraws: AtomicUsize,
}

unsafe fn interact<'a>(h: ofx::OfxInteractHandle) -> &'a Interact {
    &*h.cast::<Interact>()
}

unsafe extern "C" fn swap_buffers(_h: ofx::OfxInteractHandle) -> ofx::OfxStatus {
    stat::OK
}
unsafe extern "C" fn redraw(h: ofx::OfxInteractHandle) -> ofx::OfxStatus {
    interact(h).redraws.fetch_add(1, Ordering::SeqCst);
    stat::OK
}
unsafe extern "C" fn get_property_set(
    h: ofx::OfxInteractHandle,
    p: *mut ofx::OfxPropertySetHandle,
) -> ofx::OfxStatus {
    *p = interact(h).props.handle();
    stat::OK
}

/// The interact suite.
pub static INTERACT_SUITE: ofx::OfxInteractSuiteV1 = ofx::OfxInteractSuiteV1 {
    interactSwapBuffers: Some(swap_buffers),
    interactRedraw: Some(redraw),
    interactGetPropertySet: Some(get_property_set),
};

/// One Draw Suite primitive as drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct DrawCall {
    /// OfxDrawPrimitive.
    pub primitive: u32,
    pub colour: [f32; 4],
    pub line_width: f32,
    /// Canonical coordinates.
    pub points: Vec<[f64; 2]>,
}

/// A draw context: the current colour and line width, and the primitives drawn.
#[derive(Default)]
struct DrawContext {
    state: Mutex<([f32; 4], f32)>,
    calls: Mutex<Vec<DrawCall>>,
}

unsafe fn context<'a>(h: ofx::OfxDrawContextHandle) -> &'a DrawContext {
    &*h.cast::<DrawContext>()
}

unsafe extern "C" fn get_colour(
    _h: ofx::OfxDrawContextHandle,
    _which: ofx::OfxStandardColour,
    c: *mut ofx::OfxRGBAColourF,
) -> ofx::OfxStatus {
    *c = ofx::OfxRGBAColourF {
        r: 1.0,
        g: 1.0,
        b: 1.0,
        a: 1.0,
    };
    stat::OK
}
unsafe extern "C" fn set_colour(
    h: ofx::OfxDrawContextHandle,
    c: *const ofx::OfxRGBAColourF,
) -> ofx::OfxStatus {
    let c = &*c;
    context(h).state.lock().unwrap().0 = [c.r, c.g, c.b, c.a];
    stat::OK
}
unsafe extern "C" fn set_line_width(h: ofx::OfxDrawContextHandle, w: f32) -> ofx::OfxStatus {
    context(h).state.lock().unwrap().1 = w;
    stat::OK
}
unsafe extern "C" fn set_line_stipple(
    _h: ofx::OfxDrawContextHandle,
    _p: ofx::OfxDrawLineStipplePattern,
) -> ofx::OfxStatus {
    stat::OK
}
unsafe extern "C" fn draw(
    h: ofx::OfxDrawContextHandle,
    primitive: ofx::OfxDrawPrimitive,
    points: *const ofx::OfxPointD,
    n: c_int,
) -> ofx::OfxStatus {
    if n < 0 || (n > 0 && points.is_null()) {
        return stat::ERR_VALUE;
    }
    let c = context(h);
    let (colour, line_width) = *c.state.lock().unwrap();
    let points = (0..n as usize)
        .map(|i| {
            let p = *points.add(i);
            [p.x, p.y]
        })
        .collect();
    c.calls.lock().unwrap().push(DrawCall {
        primitive,
        colour,
        line_width,
        points,
    });
    stat::OK
}
unsafe extern "C" fn draw_text(
    _h: ofx::OfxDrawContextHandle,
    _t: *const c_char,
    _p: *const ofx::OfxPointD,
    _a: c_int,
) -> ofx::OfxStatus {
    stat::OK
}

/// The Draw Suite.
pub static DRAW_SUITE: ofx::OfxDrawSuiteV1 = ofx::OfxDrawSuiteV1 {
    getColour: Some(get_colour),
    setColour: Some(set_colour),
    setLineWidth: Some(set_line_width),
    setLineStipple: Some(set_line_stipple),
    draw: Some(draw),
    drawText: Some(draw_text),
};

/// A pen action.
#[derive(Clone, Copy, Debug)]
pub enum Pen {
    Down,
    Motion,
    Up,
}

/// An instance of the plugin's overlay on an effect instance; destroyed on drop.
pub struct Overlay<'a> {
    instance: &'a Instance,
    entry: Entry,
    interact: Box<Interact>,
}

impl Instance {
    /// The plugin's overlay on this instance (describe, then createInstance), or None when
    /// the plugin has none.
    pub fn overlay(&self) -> Option<Overlay<'_>> {
        let Value::Ptr(p) = self
            .plugin
            .descriptor()
            .get("OfxImageEffectPluginPropOverlayInteractV1", 0)?
        else {
            return None;
        };
        if p == 0 {
            return None;
        }
        // SAFETY: the plugin set this property to its interact entry point.
        let entry: Entry = unsafe { std::mem::transmute::<usize, Entry>(p) };
        let descriptor = Interact::default();
        let new = |interact: &Interact| {
            interact.props.set(
                "OfxPropEffectInstance",
                0,
                Value::Ptr(self.handle() as usize),
            );
            interact.props.set("OfxPropInstanceData", 0, Value::Ptr(0));
        };
        new(&descriptor);
        let o = Overlay {
            instance: self,
            entry,
            interact: Box::new(Interact::default()),
        };
        let describe = o.call("OfxActionDescribe", &descriptor, None);
        assert_eq!(describe, stat::OK, "interact describe");
        new(&o.interact);
        let create = o.call("OfxActionCreateInstance", &o.interact, None);
        assert_eq!(create, stat::OK, "interact createInstance");
        Some(o)
    }
}

impl Overlay<'_> {
    fn call(&self, action: &str, interact: &Interact, args: Option<&PropSet>) -> i32 {
        let a = CString::new(action).unwrap();
        let h = (interact as *const Interact).cast();
        let args = args.map_or(std::ptr::null_mut(), |p| p.handle());
        unsafe { (self.entry)(a.as_ptr(), h, args, std::ptr::null_mut()) }
    }

    /// Arguments common to draw and pen actions.
    fn args(&self, time: f64, pixel_scale: f64) -> PropSet {
        let a = PropSet::default();
        a.set(
            "OfxPropEffectInstance",
            0,
            Value::Ptr(self.instance.handle() as usize),
        );
        a.set_doubles(ofx::kOfxPropTime, &[time]);
        a.set_doubles(ofx::kOfxImageEffectPropRenderScale, &[1.0, 1.0]);
        a.set_doubles(ofx::kOfxInteractPropPixelScale, &[pixel_scale; 2]);
        a.set_doubles(ofx::kOfxInteractPropBackgroundColour, &[0.0, 0.0, 0.0]);
        a
    }

    /// kOfxInteractActionDraw at `time` through the Draw Suite: the status and what it drew.
    pub fn draw(&self, time: f64, pixel_scale: f64) -> (i32, Vec<DrawCall>) {
        let ctx = DrawContext::default();
        let a = self.args(time, pixel_scale);
        a.set(
            "OfxInteractPropDrawContext",
            0,
            Value::Ptr(&ctx as *const DrawContext as usize),
        );
        let s = self.call("OfxInteractActionDraw", &self.interact, Some(&a));
        (s, ctx.calls.into_inner().unwrap())
    }

    /// kOfxInteractActionDraw at `time` without a draw context: the plugin draws with OpenGL
    /// in the current context, as for a host without the Draw Suite.
    pub fn draw_gl(&self, time: f64, pixel_scale: f64) -> i32 {
        let a = self.args(time, pixel_scale);
        self.call("OfxInteractActionDraw", &self.interact, Some(&a))
    }

    /// A pen action at canonical position `at`.
    pub fn pen(&self, pen: Pen, time: f64, at: [f64; 2], pixel_scale: f64) -> i32 {
        let a = self.args(time, pixel_scale);
        a.set_doubles(ofx::kOfxInteractPropPenPosition, &at);
        a.set_ints(ofx::kOfxInteractPropPenViewportPosition, &[0, 0]);
        a.set_doubles(ofx::kOfxInteractPropPenPressure, &[1.0]);
        let action = match pen {
            Pen::Down => "OfxInteractActionPenDown",
            Pen::Motion => "OfxInteractActionPenMotion",
            Pen::Up => "OfxInteractActionPenUp",
        };
        self.call(action, &self.interact, Some(&a))
    }

    /// How many redraws the overlay has asked for.
    pub fn redraws(&self) -> usize {
        self.interact.redraws.load(Ordering::SeqCst)
    }
}

impl Drop for Overlay<'_> {
    fn drop(&mut self) {
        let s = self.call("OfxActionDestroyInstance", &self.interact, None);
        assert_eq!(s, stat::OK, "interact destroyInstance");
    }
}
