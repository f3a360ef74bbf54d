//! Backward resampling: output pixel (x, y) reads the source at
//! (x + dx, y + dy) in pixel-index space (pixel centres at integer + ½ on
//! both sides, so the ½ cancels). Samples outside the source bounds read as
//! transparent black (all components 0), the OFX convention for pixels
//! outside an image's region of definition.
//!
//! `resample.wgsl` mirrors `fetch`, `bilinear` and `bicubic` here.

use super::grid::lerp;
use super::image::{ImageView, Sample};
use super::{Filter, Rect};

/// Pixel (x, y) of `src` as f32 components, zero outside its bounds.
#[inline(always)]
fn fetch<T: Sample, const C: usize>(src: &ImageView<T>, x: i32, y: i32) -> [f32; C] {
    let b = src.bounds();
    if x < b.x0 || x >= b.x1 || y < b.y0 || y >= b.y1 {
        return [0.0; C];
    }
    let i = (x - b.x0) as usize * C;
    let row = &src.row(y)[i..i + C];
    std::array::from_fn(|c| row[c].to_f32())
}

/// `x.floor() as i32` for |x| < 2³¹ without a libm call (baseline x86-64
/// has no SSE4.1 `roundps`); identical results in that range.
#[inline(always)]
pub fn ifloor(x: f32) -> i32 {
    let i = x as i32;
    i - ((i as f32) > x) as i32
}

/// Bilinear sample at source index position (sx, sy).
#[inline(always)]
pub fn bilinear<T: Sample, const C: usize>(src: &ImageView<T>, sx: f32, sy: f32) -> [f32; C] {
    let (ix, iy) = (ifloor(sx), ifloor(sy));
    let (tx, ty) = (sx - ix as f32, sy - iy as f32);
    let (p00, p10, p01, p11): ([f32; C], [f32; C], [f32; C], [f32; C]);
    if let Some((r0, r1)) = src.quad(ix, iy) {
        // Interior fast path: same values as `fetch`, one bounds check.
        p00 = std::array::from_fn(|c| r0[c].to_f32());
        p10 = std::array::from_fn(|c| r0[C + c].to_f32());
        p01 = std::array::from_fn(|c| r1[c].to_f32());
        p11 = std::array::from_fn(|c| r1[C + c].to_f32());
    } else {
        p00 = fetch::<T, C>(src, ix, iy);
        p10 = fetch::<T, C>(src, ix + 1, iy);
        p01 = fetch::<T, C>(src, ix, iy + 1);
        p11 = fetch::<T, C>(src, ix + 1, iy + 1);
    }
    std::array::from_fn(|c| lerp(lerp(p00[c], p10[c], tx), lerp(p01[c], p11[c], tx), ty))
}

/// Catmull-Rom (cubic convolution, a = −½) weights for taps −1, 0, 1, 2.
#[inline(always)]
pub fn cubic_weights(t: f32) -> [f32; 4] {
    [
        ((-0.5 * t + 1.0) * t - 0.5) * t,
        (1.5 * t - 2.5) * t * t + 1.0,
        ((-1.5 * t + 2.0) * t + 0.5) * t,
        (0.5 * t - 0.5) * t * t,
    ]
}

/// Bicubic (Catmull-Rom) sample at source index position (sx, sy).
#[inline(always)]
pub fn bicubic<T: Sample, const C: usize>(src: &ImageView<T>, sx: f32, sy: f32) -> [f32; C] {
    let (ix, iy) = (ifloor(sx), ifloor(sy));
    let (wx, wy) = (cubic_weights(sx - ix as f32), cubic_weights(sy - iy as f32));
    let mut acc = [0f32; C];
    for (j, wyj) in wy.iter().enumerate() {
        let mut row = [0f32; C];
        for (i, wxi) in wx.iter().enumerate() {
            let p = fetch::<T, C>(src, ix - 1 + i as i32, iy - 1 + j as i32);
            for c in 0..C {
                row[c] += wxi * p[c];
            }
        }
        for c in 0..C {
            acc[c] += wyj * row[c];
        }
    }
    acc
}

/// Source position for pixel (x, y) with displacement d; `None` (transparent
/// black) if it is not finite or beyond any addressable pixel.
#[inline(always)]
pub fn source_pos(x: i32, y: i32, d: [f32; 2]) -> Option<(f32, f32)> {
    let (sx, sy) = (x as f32 + d[0], y as f32 + d[1]);
    const LIM: f32 = 1.0e9;
    (sx.abs() < LIM && sy.abs() < LIM).then_some((sx, sy))
}

/// Render one output row `y`, pixels `window.x0..window.x1` with
/// displacements `disp`, into `out` (`C` components per pixel). The source
/// type `S` may differ from the output type `T` (integer frames are sampled
/// from an f32 copy, see `warp_cpu`).
pub fn render_row<S: Sample, T: Sample, const C: usize>(
    src: &ImageView<S>,
    filter: Filter,
    disp: &[[f32; 2]],
    y: i32,
    window: Rect,
    out: &mut [T],
) {
    // One loop per filter, so the choice is not re-made at every pixel.
    match filter {
        Filter::Bilinear => row_with::<S, T, C>(src, disp, y, window, out, bilinear::<S, C>),
        Filter::Bicubic => row_with::<S, T, C>(src, disp, y, window, out, bicubic::<S, C>),
    }
}

#[inline(always)]
fn row_with<S: Sample, T: Sample, const C: usize>(
    src: &ImageView<S>,
    disp: &[[f32; 2]],
    y: i32,
    window: Rect,
    out: &mut [T],
    sample: impl Fn(&ImageView<S>, f32, f32) -> [f32; C],
) {
    for ((x, px), d) in (window.x0..window.x1)
        .zip(out.chunks_exact_mut(C))
        .zip(disp)
    {
        let v: [f32; C] = match source_pos(x, y, *d) {
            None => [0.0; C],
            Some((sx, sy)) => sample(src, sx, sy),
        };
        for c in 0..C {
            px[c] = T::from_f32(v[c]);
        }
    }
}
