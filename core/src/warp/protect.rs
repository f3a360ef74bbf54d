//! Background protection (paper §7: halos and bent background lines).
//!
//! MLS weights 1/d² decay slowly, so an edit of the body leaks into the
//! whole frame. Zero-displacement anchors pin the background: a ring just
//! outside the dilated silhouette (where the deformation must die out), a
//! coarse lattice over the rest of the background, and the frame border.
//! Add them with [`super::Constraints::with_anchors`].

use super::image::{ImageView, ImageViewMut, Sample};
use super::Rect;

/// Anchor layout, in full-resolution pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Protection {
    /// Dilation of the silhouette before the ring (px); the band inside it is
    /// free to deform.
    pub margin: f32,
    /// Spacing of ring and border anchors (px).
    pub spacing: f32,
    /// Spacing of the background lattice beyond the ring (px); 0 disables it.
    pub lattice: f32,
    /// Frame whose border (and background) is anchored.
    pub frame: Rect,
}

impl Protection {
    /// Defaults for a frame: 40 px margin, anchors every 24 px, lattice every 96 px.
    pub fn for_frame(frame: Rect) -> Self {
        Self {
            margin: 40.0,
            spacing: 24.0,
            lattice: 96.0,
            frame,
        }
    }
}

/// Anchor points for a body given by its constraint points `body` (the
/// silhouette is their union dilated by `margin`, holes filled). Every anchor
/// keeps at least `margin` px from every body point.
pub fn anchors(body: &[[f32; 2]], p: &Protection) -> Vec<[f32; 2]> {
    let h = p.spacing.max(1.0);
    let f = p.frame;
    let (gx0, gy0) = (f.x0 as f32, f.y0 as f32);
    let nx = ((f.x1 - f.x0) as f32 / h).ceil() as usize + 1;
    let ny = ((f.y1 - f.y0) as f32 / h).ceil() as usize + 1;
    let centre = |i: usize, j: usize| [gx0 + (i as f32 + 0.5) * h, gy0 + (j as f32 + 0.5) * h];
    // Cells whose centre is within `margin` of a body point: the dilated body.
    let mut inside = vec![false; nx * ny];
    let r = (p.margin / h).ceil() as i64 + 1;
    for b in body {
        let (ci, cj) = (
            ((b[0] - gx0) / h).floor() as i64,
            ((b[1] - gy0) / h).floor() as i64,
        );
        for j in (cj - r).max(0)..=(cj + r).min(ny as i64 - 1) {
            for i in (ci - r).max(0)..=(ci + r).min(nx as i64 - 1) {
                let c = centre(i as usize, j as usize);
                if dist2(c, *b) < p.margin * p.margin {
                    inside[j as usize * nx + i as usize] = true;
                }
            }
        }
    }
    // Flood the outside from the grid border; unreached free cells are holes.
    let mut outside = vec![false; nx * ny];
    let mut stack: Vec<usize> = (0..nx * ny)
        .filter(|&c| {
            let (i, j) = (c % nx, c / nx);
            (i == 0 || j == 0 || i == nx - 1 || j == ny - 1) && !inside[c]
        })
        .collect();
    while let Some(c) = stack.pop() {
        if outside[c] || inside[c] {
            continue;
        }
        outside[c] = true;
        let (i, j) = (c % nx, c / nx);
        if i > 0 {
            stack.push(c - 1);
        }
        if i + 1 < nx {
            stack.push(c + 1);
        }
        if j > 0 {
            stack.push(c - nx);
        }
        if j + 1 < ny {
            stack.push(c + nx);
        }
    }
    let clear = |q: [f32; 2]| body.iter().all(|b| dist2(q, *b) >= p.margin * p.margin);
    let lattice_step = if p.lattice > 0.0 {
        (p.lattice / h).round().max(1.0) as usize
    } else {
        0
    };
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let c = j * nx + i;
            if !outside[c] {
                continue;
            }
            let ring = (i > 0 && !outside[c - 1])
                || (i + 1 < nx && !outside[c + 1])
                || (j > 0 && !outside[c - nx])
                || (j + 1 < ny && !outside[c + nx]);
            let lattice = lattice_step > 0 && i % lattice_step == 0 && j % lattice_step == 0;
            let q = centre(i, j);
            let in_frame = q[0] < f.x1 as f32 && q[1] < f.y1 as f32;
            if (ring || lattice) && in_frame {
                out.push(q);
            }
        }
    }
    // Frame border, every `spacing` px along each edge.
    let (x0, y0, x1, y1) = (f.x0 as f32, f.y0 as f32, f.x1 as f32, f.y1 as f32);
    let steps = |a: f32, b: f32| {
        let n = ((b - a) / h).ceil().max(1.0) as usize;
        (0..=n).map(move |i| a + (b - a) * i as f32 / n as f32)
    };
    for x in steps(x0, x1) {
        out.push([x, y0]);
        out.push([x, y1]);
    }
    for y in steps(y0, y1).skip(1) {
        if y < y1 {
            out.push([x0, y]);
            out.push([x1, y]);
        }
    }
    out.retain(|q| clear(*q));
    out
}

fn dist2(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Fade from the warped output `dst` back to `src` outside a body's falloff box
/// `[x0, y0, x1, y1, feather]` (full-resolution px, see `edit::FrameEdit::falloff`): the
/// blend weight rises smoothly (smoothstep) over `feather` px beyond the box, and past it the
/// output is the source exactly. MLS displacements decay only as 1/d², so anchors alone leave
/// sub-pixel drift far from the body. `scale` is the render scale.
pub fn pin_background<T: Sample>(
    src: &ImageView<T>,
    dst: &mut ImageViewMut<T>,
    window: Rect,
    falloff: [f32; 5],
    scale: [f32; 2],
) {
    let [x0, y0, x1, y1, feather] = falloff;
    let c = src.components();
    for (y, row) in dst.rows_mut(window) {
        let yc = (y as f32 + 0.5) / scale[1];
        let dy = (y0 - yc).max(yc - y1).max(0.0);
        for (i, px) in row.chunks_mut(c).enumerate() {
            let x = window.x0 + i as i32;
            let xc = (x as f32 + 0.5) / scale[0];
            let d = (x0 - xc).max(xc - x1).max(0.0).hypot(dy);
            if d <= 0.0 {
                continue;
            }
            let t = (d / feather).min(1.0);
            let keep = t * t * (3.0 - 2.0 * t);
            for (ch, v) in px.iter_mut().enumerate() {
                let s = src.component_or_zero(x, y, ch);
                *v = T::from_f32(if keep >= 1.0 {
                    s
                } else {
                    v.to_f32() + (s - v.to_f32()) * keep
                });
            }
        }
    }
}
