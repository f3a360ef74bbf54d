//! The Overlay output: the fitted model's silhouette outline (yellow) and joints (red) from
//! the track file, drawn over the Source for checking a track.

use crate::ofx::{self, Effect, HostBuffer};
use bodyreshape_core::model::BodyModel;
use bodyreshape_core::render;
use bodyreshape_core::trackfile::Track;
use bodyreshape_core::warp::image::{ImageViewMut, Sample};
use bodyreshape_core::warp::Rect;

const OUTLINE: u8 = 1;
const JOINT: u8 = 2;
/// Half-size of a joint's square marker, in full-resolution pixels.
const JOINT_RADIUS: i64 = 2;

/// Full-resolution map of what to draw (0 nothing, [`OUTLINE`], [`JOINT`]) with rows top to
/// bottom like the track's camera image; a temporary frame-sized buffer from the host's
/// memory suite.
pub struct Marks {
    map: HostBuffer,
    width: usize,
    height: usize,
}

impl Marks {
    /// Marks of `frame` of `track` (view 0), or None when the track has no such frame.
    pub fn new(
        effect: Effect,
        model: &BodyModel,
        track: &Track,
        frame: i64,
    ) -> ofx::Result<Option<Marks>> {
        let Some(ft) = track.frame(frame) else {
            return Ok(None);
        };
        let cam = &track.views[0];
        let sil = render::silhouette(model, &ft.pose, &track.shape, cam);
        let [w, h] = cam.image_size().map(|v| v as usize);
        let mut map = HostBuffer::zeroed(effect, w * h)?;
        let m = map.as_mut_slice();
        let inside = crate::viewer::inside(&sil, w, h);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let edge = inside(x, y)
                    && [(-1, 0), (1, 0), (0, -1), (0, 1)]
                        .iter()
                        .any(|(dx, dy)| !inside(x + dx, y + dy));
                if edge {
                    m[y as usize * w + x as usize] = OUTLINE;
                }
            }
        }
        for j in model.pose(&ft.pose, &track.shape).joints {
            let p = cam.project(j);
            let (cx, cy) = (p[0].floor() as i64, p[1].floor() as i64);
            for y in (cy - JOINT_RADIUS).max(0)..=(cy + JOINT_RADIUS).min(h as i64 - 1) {
                for x in (cx - JOINT_RADIUS).max(0)..=(cx + JOINT_RADIUS).min(w as i64 - 1) {
                    m[y as usize * w + x as usize] = JOINT;
                }
            }
        }
        Ok(Some(Marks {
            map,
            width: w,
            height: h,
        }))
    }

    /// Draw over `dst` (already holding the Source) in `window` at render `scale`: each
    /// output pixel shows the mark under its centre at full resolution.
    pub fn draw<T: Sample>(&self, dst: &mut ImageViewMut<T>, window: Rect, scale: [f64; 2]) {
        let c = dst.components();
        let one = T::WHITE;
        let map = self.map.as_slice();
        for (y, row) in dst.rows_mut(window) {
            let fy = ((y as f64 + 0.5) / scale[1]).floor() as i64;
            let v = self.height as i64 - 1 - fy;
            if v < 0 || v >= self.height as i64 {
                continue;
            }
            for (i, px) in row.chunks_mut(c).enumerate() {
                let fx = (((window.x0 + i as i32) as f64 + 0.5) / scale[0]).floor() as i64;
                if fx < 0 || fx >= self.width as i64 {
                    continue;
                }
                let rgb = match map[v as usize * self.width + fx as usize] {
                    OUTLINE => [1.0, 1.0, 0.0],
                    JOINT => [1.0, 0.0, 0.0],
                    _ => continue,
                };
                for (k, p) in px.iter_mut().enumerate() {
                    let value = if c == 1 || k == 3 { 1.0 } else { rgb[k] };
                    *p = T::from_f32(value * one);
                }
            }
        }
    }
}
