//! Image views: pixel types, component counts, row strides (possibly
//! negative, as OFX allows) and pixel bounds that need not match the render
//! window.
//!
//! Memory layout of a view over a slice: rows are `|row_bytes|` apart; the
//! row at `bounds.y0` is the first row in memory when `row_bytes > 0` and the
//! last one when `row_bytes < 0` (OFX bottom-up buffers walked upwards).

use super::{Rect, WarpError};

/// A pixel component type. Values are processed as `f32` in the component's
/// own range (0..255 for `u8`, 0..65535 for `u16`, unbounded for `f32`).
pub trait Sample: Copy + Default + Send + Sync + 'static {
    /// The type is `f32` (sampled in place; integers go through an f32 copy).
    const FLOAT: bool = false;
    /// Full intensity (white, opaque alpha) in the component's range.
    const WHITE: f32;
    /// Component value as f32, unscaled.
    fn to_f32(self) -> f32;
    /// Nearest representable value (clamped and rounded half up for
    /// integers; NaN maps to 0).
    fn from_f32(v: f32) -> Self;
}

impl Sample for u8 {
    const WHITE: f32 = 255.0;
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        // Round half up (inputs are clamped ≥ 0); NaN → 0. No libm call.
        (v.clamp(0.0, 255.0) + 0.5) as u8
    }
}

impl Sample for u16 {
    const WHITE: f32 = 65535.0;
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        (v.clamp(0.0, 65535.0) + 0.5) as u16
    }
}

impl Sample for f32 {
    const FLOAT: bool = true;
    const WHITE: f32 = 1.0;
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        v
    }
}

/// Validated geometry shared by the read-only and the mutable view.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Pixel bounds (half open) of the data.
    pub bounds: Rect,
    /// Components per pixel: 1, 3 or 4.
    pub components: usize,
    /// Distance between rows y and y+1, in elements (negative: bottom-up).
    pub stride: isize,
    /// Element offset of pixel (x0, y0).
    origin: usize,
}

impl Layout {
    fn new<T>(
        len: usize,
        bounds: Rect,
        components: usize,
        row_bytes: isize,
    ) -> Result<Self, WarpError> {
        if !matches!(components, 1 | 3 | 4) {
            return Err(WarpError::Image("components must be 1, 3 or 4"));
        }
        if bounds.is_empty() {
            return Err(WarpError::Image("empty image bounds"));
        }
        let size = std::mem::size_of::<T>() as isize;
        if row_bytes % size != 0 {
            return Err(WarpError::Image(
                "row bytes not a multiple of the component size",
            ));
        }
        let stride = row_bytes / size;
        let row_len = bounds.width() * components;
        if stride.unsigned_abs() < row_len {
            return Err(WarpError::Image("row bytes smaller than a row of pixels"));
        }
        let rows = bounds.height();
        let span = (rows - 1).checked_mul(stride.unsigned_abs());
        if span
            .and_then(|s| s.checked_add(row_len))
            .is_none_or(|needed| len < needed)
        {
            return Err(WarpError::Image(
                "buffer too small for bounds and row bytes",
            ));
        }
        let origin = if stride < 0 { span.unwrap_or(0) } else { 0 };
        Ok(Self {
            bounds,
            components,
            stride,
            origin,
        })
    }

    /// Element offset of the first component of pixel (bounds.x0, y).
    #[inline(always)]
    fn row_offset(&self, y: i32) -> usize {
        (self.origin as isize + (y - self.bounds.y0) as isize * self.stride) as usize
    }
}

/// Read-only view of an image.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a, T> {
    data: &'a [T],
    layout: Layout,
}

impl<'a, T: Sample> ImageView<'a, T> {
    /// View `data` as an image with the given pixel `bounds`, `components`
    /// per pixel and `row_bytes` between rows y and y+1 (negative allowed).
    pub fn new(
        data: &'a [T],
        bounds: Rect,
        components: usize,
        row_bytes: isize,
    ) -> Result<Self, WarpError> {
        let layout = Layout::new::<T>(data.len(), bounds, components, row_bytes)?;
        Ok(Self { data, layout })
    }

    /// Tightly packed, top row (y0) first.
    pub fn packed(data: &'a [T], bounds: Rect, components: usize) -> Result<Self, WarpError> {
        let rb = (bounds.width() * components * std::mem::size_of::<T>()) as isize;
        Self::new(data, bounds, components, rb)
    }

    /// Geometry of the view.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Pixel bounds.
    #[inline(always)]
    pub fn bounds(&self) -> Rect {
        self.layout.bounds
    }

    /// Components per pixel.
    pub fn components(&self) -> usize {
        self.layout.components
    }

    /// Packed f32 copy of the whole view (rows in parallel), same bounds.
    pub fn to_f32(&self) -> Vec<f32> {
        use rayon::prelude::*;
        let (b, c) = (self.layout.bounds, self.layout.components);
        let w = b.width() * c;
        let mut out = vec![0f32; w * b.height()];
        out.par_chunks_mut(w).enumerate().for_each(|(i, row)| {
            for (o, v) in row.iter_mut().zip(self.row(b.y0 + i as i32)) {
                *o = v.to_f32();
            }
        });
        out
    }

    /// All elements of the view (see [`Self::offset`]).
    #[inline(always)]
    pub fn data(&self) -> &'a [T] {
        self.data
    }

    /// Distance between rows y and y+1, in elements.
    #[inline(always)]
    pub fn stride(&self) -> isize {
        self.layout.stride
    }

    /// Element offset in [`Self::data`] of pixel (x, y), which must lie inside the bounds,
    /// for `C` = [`Self::components`] (a constant, so no multiply).
    #[inline(always)]
    pub fn offset<const C: usize>(&self, x: i32, y: i32) -> usize {
        debug_assert_eq!(C, self.layout.components);
        self.layout.row_offset(y) + (x - self.layout.bounds.x0) as usize * C
    }

    /// Components of row `y` (inside the bounds), from x0 to x1.
    #[inline(always)]
    pub fn row(&self, y: i32) -> &'a [T] {
        let o = self.layout.row_offset(y);
        &self.data[o..o + self.layout.bounds.width() * self.layout.components]
    }

    /// Component `ch` of pixel (x, y) as f32; 0 outside the bounds (transparent black, the OFX
    /// convention outside an image's region of definition).
    #[inline]
    pub fn component_or_zero(&self, x: i32, y: i32, ch: usize) -> f32 {
        let b = self.layout.bounds;
        if x < b.x0 || x >= b.x1 || y < b.y0 || y >= b.y1 {
            return 0.0;
        }
        self.row(y)[(x - b.x0) as usize * self.layout.components + ch].to_f32()
    }
}

/// Mutable view of an image (the render destination).
#[derive(Debug)]
pub struct ImageViewMut<'a, T> {
    data: &'a mut [T],
    layout: Layout,
}

impl<'a, T: Sample> ImageViewMut<'a, T> {
    /// See [`ImageView::new`].
    pub fn new(
        data: &'a mut [T],
        bounds: Rect,
        components: usize,
        row_bytes: isize,
    ) -> Result<Self, WarpError> {
        let layout = Layout::new::<T>(data.len(), bounds, components, row_bytes)?;
        Ok(Self { data, layout })
    }

    /// Tightly packed, top row (y0) first.
    pub fn packed(data: &'a mut [T], bounds: Rect, components: usize) -> Result<Self, WarpError> {
        let rb = (bounds.width() * components * std::mem::size_of::<T>()) as isize;
        Self::new(data, bounds, components, rb)
    }

    /// Geometry of the view.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Pixel bounds.
    #[inline(always)]
    pub fn bounds(&self) -> Rect {
        self.layout.bounds
    }

    /// Components per pixel.
    pub fn components(&self) -> usize {
        self.layout.components
    }

    /// Mutable rows `(y, components of x0..x1)` for every row of `window`
    /// (which must lie inside the bounds), in no particular order; rows are
    /// disjoint so they can be filled in parallel.
    pub fn rows_mut(&mut self, window: Rect) -> Vec<(i32, &mut [T])> {
        let l = self.layout;
        let step = l.stride.unsigned_abs();
        let c = l.components;
        let (xa, xb) = (
            (window.x0 - l.bounds.x0) as usize * c,
            (window.x1 - l.bounds.x0) as usize * c,
        );
        let rows = l.bounds.height();
        self.data
            .chunks_mut(step)
            .take(rows)
            .enumerate()
            .filter_map(|(i, chunk)| {
                let y = if l.stride < 0 {
                    l.bounds.y1 - 1 - i as i32
                } else {
                    l.bounds.y0 + i as i32
                };
                (y >= window.y0 && y < window.y1).then(|| (y, &mut chunk[xa..xb]))
            })
            .collect()
    }
}
