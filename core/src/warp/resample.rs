//! Backward resampling: output pixel (x, y) reads the source at
//! (x + dx, y + dy) in pixel-index space (pixel centres at integer + ½ on
//! both sides, so the ½ cancels). Samples outside the source bounds read as
//! transparent black (all components 0), the OFX convention for pixels
//! outside an image's region of definition.
//!
//! `resample.wgsl` mirrors `fetch`, `bilinear` and `bicubic` here; its
//! `resample_main` does per pixel what `Block::locate` and `row_with` do
//! per block.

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

/// `x.floor() as i32` for |x| < [`LIM`] (0 otherwise, NaN included)
/// without a libm call (baseline x86-64 has no SSE4.1 `roundps`) and
/// without the saturating conversion, which does not vectorise.
#[inline(always)]
pub fn ifloor(x: f32) -> i32 {
    let x = if x.abs() < LIM { x } else { 0.0 };
    // SAFETY: x is finite and |x| < 10⁹ < 2³¹, so it truncates into range.
    let i = unsafe { x.to_int_unchecked::<i32>() };
    i - ((i as f32) > x) as i32
}

/// Bilinear sample at source index position (sx, sy) = (ix + tx, iy + ty).
#[inline(always)]
pub fn bilinear<T: Sample, const C: usize>(
    src: &ImageView<T>,
    (ix, iy): (i32, i32),
    (tx, ty): (f32, f32),
) -> [f32; C] {
    let p00 = fetch::<T, C>(src, ix, iy);
    let p10 = fetch::<T, C>(src, ix + 1, iy);
    let p01 = fetch::<T, C>(src, ix, iy + 1);
    let p11 = fetch::<T, C>(src, ix + 1, iy + 1);
    bilinear_mix(p00, p10, p01, p11, tx, ty)
}

#[inline(always)]
fn bilinear_mix<const C: usize>(
    p00: [f32; C],
    p10: [f32; C],
    p01: [f32; C],
    p11: [f32; C],
    tx: f32,
    ty: f32,
) -> [f32; C] {
    std::array::from_fn(|c| lerp(lerp(p00[c], p10[c], tx), lerp(p01[c], p11[c], tx), ty))
}

/// [`bilinear`] where all four taps lie inside the source: `o` is the
/// offset of tap (ix, iy), no per-tap bounds test.
#[inline(always)]
fn bilinear_inner<T: Sample, const C: usize>(
    src: &ImageView<T>,
    o: usize,
    (tx, ty): (f32, f32),
) -> [f32; C] {
    let (d, o1) = (src.data(), (o as isize + src.stride()) as usize);
    debug_assert!(o + 2 * C <= d.len() && o1 + 2 * C <= d.len());
    // SAFETY: the caller found all four taps inside the source bounds, whose
    // rows the validated layout keeps inside `d`; this loop is the hot path
    // and the slice checks were a fifth of its instructions.
    let tap = |i: usize| -> [f32; C] {
        // One C-wide load (element loads come out as split 8-byte loads).
        let p: [T; C] = unsafe { d.as_ptr().add(i).cast::<[T; C]>().read_unaligned() };
        p.map(Sample::to_f32)
    };
    bilinear_mix(tap(o), tap(o + C), tap(o1), tap(o1 + C), tx, ty)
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

/// Bicubic (Catmull-Rom) sample at source index position (ix + tx, iy + ty).
#[inline(always)]
pub fn bicubic<T: Sample, const C: usize>(
    src: &ImageView<T>,
    (ix, iy): (i32, i32),
    (tx, ty): (f32, f32),
) -> [f32; C] {
    bicubic_taps(tx, ty, |i, j| {
        fetch::<T, C>(src, ix - 1 + i as i32, iy - 1 + j as i32)
    })
}

/// [`bicubic`] where all 16 taps lie inside the source: `o` is the offset of
/// tap (ix, iy).
#[inline(always)]
fn bicubic_inner<T: Sample, const C: usize>(
    src: &ImageView<T>,
    o: usize,
    (tx, ty): (f32, f32),
) -> [f32; C] {
    let (d, s) = (src.data(), src.stride());
    bicubic_taps(tx, ty, |i, j| {
        let o = (o as isize + (j as isize - 1) * s) as usize + i * C - C;
        std::array::from_fn(|c| d[o + c].to_f32())
    })
}

/// Catmull-Rom sum of taps `tap(i, j)` (i, j = 0..4 for offsets −1..=2).
#[inline(always)]
fn bicubic_taps<const C: usize>(
    tx: f32,
    ty: f32,
    tap: impl Fn(usize, usize) -> [f32; C],
) -> [f32; C] {
    let (wx, wy) = (cubic_weights(tx), cubic_weights(ty));
    let mut acc = [0f32; C];
    for (j, wyj) in wy.iter().enumerate() {
        let mut row = [0f32; C];
        for (i, wxi) in wx.iter().enumerate() {
            let p = tap(i, j);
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

/// Positions beyond this magnitude (px) are not addressable: transparent black.
const LIM: f32 = 1.0e9;

/// Pixels per block of [`render_row`]: their source positions are found in
/// one vectorised pass, then their taps are read.
const BLOCK: usize = 64;

/// Where the pixels of a block sample: source position (ix + tx, iy + ty)
/// and class: 0 unaddressable (not finite or beyond [`LIM`]), 1 some tap
/// outside the source, 2 all taps inside.
struct Block {
    ix: [i32; BLOCK],
    iy: [i32; BLOCK],
    tx: [f32; BLOCK],
    ty: [f32; BLOCK],
    class: [u8; BLOCK],
    /// Every pixel of the block is class 2 (the common case, sampled
    /// without a per-pixel branch).
    all_inner: bool,
}

impl Block {
    /// Locate pixels `x0..x0 + disp.len()` of row `y` (at most [`BLOCK`]);
    /// taps reach `reach = (before, after)` pixels around (ix, iy).
    #[inline(always)]
    fn locate(&mut self, src: Rect, reach: (i32, i32), x0: i32, y: i32, disp: &[[f32; 2]]) {
        // All taps inside: ix − before ≥ x0 and ix + after < x1 (same in y).
        let (lo_x, hi_x) = (src.x0 + reach.0, src.x1 - reach.1);
        let (lo_y, hi_y) = (src.y0 + reach.0, src.y1 - reach.1);
        let n = disp.len().min(BLOCK);
        let mut all_inner = true;
        for (l, d) in disp[..n].iter().enumerate() {
            let (sx, sy) = ((x0 + l as i32) as f32 + d[0], y as f32 + d[1]);
            let ok = sx.abs() < LIM && sy.abs() < LIM;
            let (ix, iy) = (ifloor(sx), ifloor(sy));
            let inner = ix >= lo_x && ix < hi_x && iy >= lo_y && iy < hi_y;
            self.ix[l] = ix;
            self.iy[l] = iy;
            self.tx[l] = sx - ix as f32;
            self.ty[l] = sy - iy as f32;
            self.class[l] = ok as u8 + (ok && inner) as u8;
            all_inner &= ok && inner;
        }
        self.all_inner = all_inner;
    }
}

/// Render pixels `x0..x0 + disp.len()` of output row `y` with
/// displacements `disp` into `out` (`C` components per pixel). The source
/// type `S` may differ from the output type `T` (integer frames are sampled
/// from an f32 copy, see `warp_cpu`).
pub fn render_row<S: Sample, T: Sample, const C: usize>(
    src: &ImageView<S>,
    filter: Filter,
    disp: &[[f32; 2]],
    y: i32,
    x0: i32,
    out: &mut [T],
) {
    // One loop per filter, so the choice is not re-made at every pixel.
    match filter {
        Filter::Bilinear => row_with::<S, T, C>(
            src,
            (0, 1),
            (disp, x0, y),
            out,
            bilinear::<S, C>,
            bilinear_inner::<S, C>,
        ),
        Filter::Bicubic => row_with::<S, T, C>(
            src,
            (1, 2),
            (disp, x0, y),
            out,
            bicubic::<S, C>,
            bicubic_inner::<S, C>,
        ),
    }
}

/// Block by block: locate, then sample with `inner` (all taps inside, from
/// the offset of tap (ix, iy)) or `edge` (taps may fall outside).
#[inline(always)]
fn row_with<S: Sample, T: Sample, const C: usize>(
    src: &ImageView<S>,
    reach: (i32, i32),
    (disp, x0, y): (&[[f32; 2]], i32, i32),
    out: &mut [T],
    edge: impl Fn(&ImageView<S>, (i32, i32), (f32, f32)) -> [f32; C],
    inner: impl Fn(&ImageView<S>, usize, (f32, f32)) -> [f32; C],
) {
    let mut b = Block {
        ix: [0; BLOCK],
        iy: [0; BLOCK],
        tx: [0.0; BLOCK],
        ty: [0.0; BLOCK],
        class: [0; BLOCK],
        all_inner: false,
    };
    for ((i, d), o) in disp
        .chunks(BLOCK)
        .enumerate()
        .zip(out.chunks_mut(BLOCK * C))
    {
        b.locate(src.bounds(), reach, x0 + (i * BLOCK) as i32, y, d);
        if b.all_inner {
            for (px, l) in o.chunks_exact_mut(C).zip(0..BLOCK) {
                let o = src.offset::<C>(b.ix[l], b.iy[l]);
                if l % 4 == 0 {
                    // Tap row iy + 1 is the one the previous output row did not
                    // read: ask for it a block ahead.
                    prefetch(src.data(), (o as isize + src.stride()) as usize + BLOCK * C);
                }
                let v = inner(src, o, (b.tx[l], b.ty[l]));
                for c in 0..C {
                    px[c] = T::from_f32(v[c]);
                }
            }
            continue;
        }
        for (px, l) in o.chunks_exact_mut(C).zip(0..BLOCK) {
            let (p, t) = ((b.ix[l], b.iy[l]), (b.tx[l], b.ty[l]));
            let v = match b.class[l] {
                2 => inner(src, src.offset::<C>(p.0, p.1), t),
                1 => edge(src, p, t),
                _ => [0.0; C],
            };
            for c in 0..C {
                px[c] = T::from_f32(v[c]);
            }
        }
    }
}

/// Hint that element `i` of `d` (possibly past its end) is read soon.
#[inline(always)]
fn prefetch<T>(d: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults; the address is only a hint.
    unsafe {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        _mm_prefetch::<_MM_HINT_T0>(d.as_ptr().wrapping_add(i) as *const i8);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (d, i);
}
