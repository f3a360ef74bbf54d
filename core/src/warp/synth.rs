//! Synthetic scenes for warp tests and benchmarks: a standing body-shaped
//! region (union of ellipses) with well-spread constraint points, edited by
//! a smooth "wider waist" deformation, and a textured test frame.

use super::{Constraints, Rect};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A body and its edit in a frame.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Frame rectangle.
    pub frame: Rect,
    /// Tracked (src) and edited (dst) constraint points.
    pub constraints: Constraints,
    /// Body bounding-box width in px (arms included).
    pub body_width: f32,
    /// Body bounding box `[x0, y0, x1, y1]`.
    pub body_box: [f32; 4],
}

/// Ellipses `(cx, cy, rx, ry)` in body heights, x from the body axis, y from
/// the top of the head.
const PARTS: [(f32, f32, f32, f32); 8] = [
    (0.0, 0.065, 0.055, 0.065),
    (0.0, 0.30, 0.13, 0.17),
    (0.0, 0.50, 0.12, 0.08),
    (-0.055, 0.75, 0.05, 0.24),
    (0.055, 0.75, 0.05, 0.24),
    (-0.16, 0.38, 0.035, 0.20),
    (0.16, 0.38, 0.035, 0.20),
    (0.0, 0.16, 0.03, 0.05),
];

fn in_body(x: f32, y: f32) -> bool {
    PARTS
        .iter()
        .any(|&(cx, cy, rx, ry)| ((x - cx) / rx).powi(2) + ((y - cy) / ry).powi(2) <= 1.0)
}

/// `n` points spread over a body 0.85 frame-heights tall, centred in a
/// `width × height` frame, moved by a waist-widening edit of `strength`
/// (0.1 widens the torso by ~10 %). Deterministic in `seed`.
pub fn body_scene(width: u32, height: u32, n: usize, strength: f32, seed: u64) -> Scene {
    let hb = 0.85 * height as f32;
    let (ox, oy) = (0.5 * width as f32, 0.075 * height as f32);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Dart throwing with a shrinking minimum distance: well spread, like
    // projected mesh vertices.
    let area = 0.16f32; // body area in body-height², roughly
    let mut rmin = 0.8 * (area / n as f32).sqrt();
    let mut pts: Vec<[f32; 2]> = Vec::with_capacity(n);
    let mut misses = 0;
    while pts.len() < n {
        let (x, y) = (rng.gen_range(-0.25f32..0.25), rng.gen_range(0.0f32..1.0));
        if !in_body(x, y) {
            continue;
        }
        if pts
            .iter()
            .all(|p| (p[0] - x).powi(2) + (p[1] - y).powi(2) >= rmin * rmin)
        {
            pts.push([x, y]);
            misses = 0;
        } else {
            misses += 1;
            if misses > 2000 {
                rmin *= 0.9;
                misses = 0;
            }
        }
    }
    let mut src = Vec::with_capacity(n);
    let mut dst = Vec::with_capacity(n);
    let mut bb = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
    for [x, y] in pts {
        let s = [ox + x * hb, oy + y * hb];
        let g = strength * (-((y - 0.42) / 0.2).powi(2)).exp();
        src.push(s);
        dst.push([ox + x * hb * (1.0 + g), s[1]]);
        bb = [
            bb[0].min(s[0]),
            bb[1].min(s[1]),
            bb[2].max(s[0]),
            bb[3].max(s[1]),
        ];
    }
    Scene {
        frame: Rect::new(0, 0, width as i32, height as i32),
        constraints: Constraints { src, dst },
        body_width: bb[2] - bb[0],
        body_box: bb,
    }
}

/// Smooth test texture in [0, 1] for component `c` at pixel (x, y): mixed
/// sinusoids, gradients ≤ ~0.1 per px, different per component.
pub fn texture(x: i32, y: i32, c: usize) -> f32 {
    let (x, y) = (x as f32, y as f32);
    let f = 0.05 + 0.013 * c as f32;
    0.5 + 0.25 * (f * x + 0.7 * c as f32).sin() * (0.8 * f * y).cos()
        + 0.2 * ((x + 2.0 * y) * 0.011).sin()
}
