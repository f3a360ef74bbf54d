//! The Body Track overlay: draws the tracked model and the pins over the viewer, and lets the
//! user drag a model point to where it belongs on the current frame. Releasing the pen pins
//! that vertex there, in the track file (the only state the node's instances share), where
//! Track, Track Forward and Track Backward fit it. Pressing on an existing pin moves it.

use super::{Instance, PIN_EDITING};
use crate::ofx::sys::interact::{Interact, Overlay, Painter};
use crate::ofx::sys::with_instance_data;
use crate::ofx::{self, is_name, stat, PropSet};
use crate::viewer::{Drawing, Frame, PinMark};
use bodyreshape_core::render::pick_vertex;
use bodyreshape_core::trackfile::{Pin, Track};
use openfx_sys as k;
use std::sync::Mutex;

/// How near the pen (screen pixels) a model point or a pin must be to be grabbed.
const PICK_RADIUS: f64 = 8.0;

/// The overlay type.
pub struct TrackOverlay;

impl Overlay for TrackOverlay {
    const LABEL: &'static str = "Body Track";
    fn dispatch(
        action: &str,
        interact: Interact,
        in_args: PropSet,
        _out_args: PropSet,
    ) -> ofx::Result<i32> {
        let is = |name: &[u8]| is_name(name, action);
        if is(k::kOfxActionDescribe) {
            Ok(stat::OK)
        } else if is(k::kOfxActionCreateInstance) {
            interact.set_data(State::default())?;
            Ok(stat::OK)
        } else if is(k::kOfxActionDestroyInstance) {
            interact.take_data::<State>()?;
            Ok(stat::OK)
        } else if is(k::kOfxInteractActionDraw) {
            interact.with_data(|s: &State| s.draw(&in_args))
        } else if is(k::kOfxInteractActionPenDown) {
            interact.with_data(|s: &State| s.pen_down(interact, &in_args))
        } else if is(k::kOfxInteractActionPenMotion) {
            interact.with_data(|s: &State| s.pen_motion(interact, &in_args))
        } else if is(k::kOfxInteractActionPenUp) {
            interact.with_data(|s: &State| s.pen_up(interact, &in_args))
        } else {
            ofx::reply_default()
        }
    }
}

/// A pin being dragged.
#[derive(Clone, Copy, Debug)]
struct Drag {
    frame: i64,
    vertex: u32,
    /// Canonical pen position and the model point's position.
    mark: PinMark,
}

/// Per-interact state: the drag in progress.
#[derive(Default)]
struct State {
    drag: Mutex<Option<Drag>>,
}

impl State {
    fn drag(&self) -> std::sync::MutexGuard<'_, Option<Drag>> {
        self.drag.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn draw(&self, in_args: &PropSet) -> ofx::Result<i32> {
        let f = Frame::of(in_args)?;
        let dragged = self
            .drag()
            .filter(|d| d.frame == f.number())
            .map(|d| d.mark);
        with_track(&f, |i, track| {
            let Some(canvas) = f.canvas(track, 0)? else {
                return Ok(stat::OK);
            };
            if let Some(d) = Drawing::new(i.model, track, f.number(), 0, canvas) {
                d.paint(&Painter::new(in_args)?, f.pixel_scale, dragged)?;
            }
            Ok(stat::OK)
        })
    }

    /// Grab the pin or the visible model point under the pen.
    fn pen_down(&self, interact: Interact, in_args: &PropSet) -> ofx::Result<i32> {
        let f = Frame::of(in_args)?;
        if f.effect.params()?.get(PIN_EDITING)?.int_at(f.time)? == 0 {
            return ofx::reply_default();
        }
        let pen = in_args.get_doubles::<2>(k::kOfxInteractPropPenPosition)?;
        let frame = f.number();
        let grabbed = with_track(&f, |i, track| {
            let (Some(canvas), Some(ft)) = (f.canvas(track, 0)?, track.frame(frame)) else {
                return Ok(None);
            };
            let at = canvas.to_image(pen);
            let radius = PICK_RADIUS * f.pixel_scale[0] / canvas.pixel_aspect;
            let pinned = track
                .pins
                .iter()
                .filter(|p| p.frame == frame && p.view == 0)
                .map(|p| ((p.image[0] - at[0]).hypot(p.image[1] - at[1]), p))
                .filter(|(d, _)| *d <= radius)
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, p)| p.vertex);
            let vertex = pinned.or_else(|| {
                pick_vertex(i.model, &ft.pose, &track.shape, &track.views[0], at, radius)
            });
            Ok(vertex.map(|vertex| {
                let posed = i.model.pose(&ft.pose, &track.shape).vertices;
                let p = track.views[0].project(posed[vertex as usize].map(|c| c as f64));
                Drag {
                    frame,
                    vertex,
                    mark: PinMark {
                        at: pen,
                        model: canvas.to_canonical([p[0], p[1]]),
                    },
                }
            }))
        })?;
        let Some(drag) = grabbed else {
            return ofx::reply_default();
        };
        *self.drag() = Some(drag);
        interact.redraw()?;
        Ok(stat::OK)
    }

    fn pen_motion(&self, interact: Interact, in_args: &PropSet) -> ofx::Result<i32> {
        let pen = in_args.get_doubles::<2>(k::kOfxInteractPropPenPosition)?;
        match self.drag().as_mut() {
            Some(d) => d.mark.at = pen,
            None => return ofx::reply_default(),
        }
        interact.redraw()?;
        Ok(stat::OK)
    }

    /// Pin the dragged vertex where the pen was released (replacing its pin at that frame).
    fn pen_up(&self, interact: Interact, in_args: &PropSet) -> ofx::Result<i32> {
        let Some(drag) = self.drag().take() else {
            return ofx::reply_default();
        };
        let f = Frame::of(in_args)?;
        let pen = in_args.get_doubles::<2>(k::kOfxInteractPropPenPosition)?;
        with_instance_data(f.effect, |i: &Instance| {
            i.edit_track(f.effect, "add the pin", |track| {
                let canvas = f
                    .canvas(track, 0)?
                    .ok_or_else(|| ofx::Error::Msg("the track has no view".into()))?;
                track
                    .pins
                    .retain(|p| !(p.frame == drag.frame && p.view == 0 && p.vertex == drag.vertex));
                track.pins.push(Pin {
                    frame: drag.frame,
                    view: 0,
                    vertex: drag.vertex,
                    image: canvas.to_image(pen),
                });
                Ok(())
            })
        })?;
        interact.redraw()?;
        Ok(stat::OK)
    }
}

/// Run `f` on the node's track file, or return OK (draw nothing, grab nothing) when there is
/// none to read yet: the render reports a track file that cannot be read.
fn with_track<R: Default>(
    f: &Frame,
    run: impl FnOnce(&Instance, &Track) -> ofx::Result<R>,
) -> ofx::Result<R> {
    with_instance_data(f.effect, |i: &Instance| {
        let path = Instance::track_path(&f.effect.params()?)?;
        match i.track.get(i.model, &path) {
            Ok(t) => match t.as_ref() {
                Ok(track) => run(i, track),
                Err(_) => Ok(R::default()),
            },
            Err(_) => Ok(R::default()),
        }
    })
}
