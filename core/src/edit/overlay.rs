//! The constraint overlay of the paper's Fig. 6: source points (tracked shape) in red, target
//! points (edited shape) in green, drawn over a frame for checking.

use crate::warp::image::{ImageViewMut, Sample};
use crate::warp::Rect;

/// Source-point colour (red).
pub const SOURCE_RGB: [f32; 3] = [1.0, 0.0, 0.0];
/// Target-point colour (green).
pub const TARGET_RGB: [f32; 3] = [0.0, 1.0, 0.0];

/// A 3×3 px dot of `rgb` (0..1) at each point (full-resolution OFX px, scaled by `scale`),
/// clipped to `window`. Alpha is set opaque; a single-channel image gets white dots.
pub fn draw_points<T: Sample>(
    dst: &mut ImageViewMut<T>,
    window: Rect,
    pts: &[[f32; 2]],
    scale: [f32; 2],
    rgb: [f32; 3],
) {
    let c = dst.components();
    let w = T::WHITE;
    let centres: Vec<(i32, i32)> = pts
        .iter()
        .map(|p| {
            (
                (p[0] * scale[0]).floor() as i32,
                (p[1] * scale[1]).floor() as i32,
            )
        })
        .collect();
    let value = |ch: usize| match (c, ch) {
        (1, _) | (_, 3) => w,
        (_, ch) => rgb[ch] * w,
    };
    for (y, row) in dst.rows_mut(window) {
        for &(px, py) in &centres {
            if (py - y).abs() > 1 {
                continue;
            }
            for x in (px - 1).max(window.x0)..=(px + 1).min(window.x1 - 1) {
                let o = (x - window.x0) as usize * c;
                for ch in 0..c {
                    row[o + ch] = T::from_f32(value(ch));
                }
            }
        }
    }
}
