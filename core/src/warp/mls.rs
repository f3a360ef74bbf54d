//! Moving-least-squares deformation (Schaefer, McPhail & Warren 2006), in
//! displacement form.
//!
//! For an evaluation point v with weights w_i = 1/|p_i − v|^(2α) (eq. 1),
//! weighted centroids p*, q* (eq. 2) and centred p̂_i = p_i − p*,
//! q̂_i = q_i − q*, the best transform l_v(x) = M(x − p*) + q* is
//! * affine (eq. 5): M = (Σ w q̂ p̂ᵀ)(Σ w p̂ p̂ᵀ)⁻¹,
//! * similarity (eq. 6–7, as a complex number): M = Σ w conj(p̂) q̂ / Σ w |p̂|²,
//! * rigid (eq. 8–9): the similarity's complex M normalised to unit length.
//!
//! We write q_i = p_i + u_i and solve for the *displacement* f(v) − v. With
//! d* = p* − v and û_i = u_i − u*, M − I = (Σ w û p̂ᵀ)(Σ w p̂ p̂ᵀ)⁻¹ (affine)
//! or Σ w conj(p̂) û / Σ w |p̂|² (similarity), and
//!   f(v) − v = u* − (M − I) d*.
//! This form is exactly zero when no constraint moves (no cancellation
//! between f(v) and v) and keeps f32 accurate far from the origin. Both
//! passes work in coordinates relative to v.
//!
//! `map.wgsl` is this file's GPU twin: `mls_displacement` there mirrors
//! [`MlsField::displacement`] here step by step.

use super::Mls;

/// Below this squared distance (px²) the evaluation point *is* the
/// constraint: return its displacement exactly (w_i would be infinite).
pub const SNAP2: f32 = 1e-20;

/// How the field is evaluated (uniform `kind` in `map.wgsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldKind {
    /// MLS with the given transform class.
    Mls(Mls),
    /// A single (deduplicated) constraint: pure translation.
    Translation,
    /// No constraints: zero displacement.
    Identity,
}

impl FieldKind {
    /// Code shared with the shader.
    pub fn code(self) -> u32 {
        match self {
            FieldKind::Mls(Mls::Affine) => 0,
            FieldKind::Mls(Mls::Similarity) => 1,
            FieldKind::Mls(Mls::Rigid) => 2,
            FieldKind::Translation => 3,
            FieldKind::Identity => 4,
        }
    }
}

/// Validated, scaled constraints of the *backward* map: positions p_i in the
/// output image and displacements u_i to where the source is sampled.
#[derive(Clone, Debug)]
pub struct MlsField {
    /// Evaluation kind.
    pub kind: FieldKind,
    /// Weight exponent α (w = |d|^(−2α)).
    pub alpha: f32,
    /// Positions and displacements, one `[px, py, ux, uy]` per constraint.
    pub points: Vec<[f32; 4]>,
}

/// Sums of the first pass (centroids).
#[derive(Clone, Copy, Default)]
struct Pass1 {
    sw: f32,
    sdx: f32,
    sdy: f32,
    sux: f32,
    suy: f32,
}

/// Sums of the second pass (centred moments), see module docs.
#[derive(Clone, Copy, Default)]
struct Pass2 {
    sxx: f32,
    sxy: f32,
    syy: f32,
    /// Σ w û_x p̂_x, Σ w û_x p̂_y, Σ w û_y p̂_x, Σ w û_y p̂_y.
    dxx: f32,
    dxy: f32,
    dyx: f32,
    dyy: f32,
}

#[inline(always)]
fn weight(d2: f32, alpha: f32) -> f32 {
    if alpha == 1.0 {
        1.0 / d2
    } else {
        d2.powf(-alpha)
    }
}

impl MlsField {
    /// Displacement f(v) − v at point v (pixel coordinates).
    pub fn displacement(&self, v: [f32; 2]) -> [f32; 2] {
        let variant = match self.kind {
            FieldKind::Identity => return [0.0, 0.0],
            FieldKind::Translation => return [self.points[0][2], self.points[0][3]],
            FieldKind::Mls(m) => m,
        };
        // Pass 1: weights and centroids (relative to v).
        let mut a = Pass1::default();
        for p in &self.points {
            let (dx, dy) = (p[0] - v[0], p[1] - v[1]);
            let d2 = dx * dx + dy * dy;
            if d2 < SNAP2 {
                return [p[2], p[3]];
            }
            let w = weight(d2, self.alpha);
            a.sw += w;
            a.sdx += w * dx;
            a.sdy += w * dy;
            a.sux += w * p[2];
            a.suy += w * p[3];
        }
        let ds = [a.sdx / a.sw, a.sdy / a.sw];
        let us = [a.sux / a.sw, a.suy / a.sw];
        // Pass 2: centred moments.
        let mut b = Pass2::default();
        for p in &self.points {
            let (dx, dy) = (p[0] - v[0], p[1] - v[1]);
            let w = weight(dx * dx + dy * dy, self.alpha);
            let (hx, hy) = (dx - ds[0], dy - ds[1]);
            let (ex, ey) = (p[2] - us[0], p[3] - us[1]);
            b.sxx += w * hx * hx;
            b.sxy += w * hx * hy;
            b.syy += w * hy * hy;
            b.dxx += w * ex * hx;
            b.dxy += w * ex * hy;
            b.dyx += w * ey * hx;
            b.dyy += w * ey * hy;
        }
        finish(variant, ds, us, &b)
    }
}

/// M − I applied to d*, subtracted from u* (module docs). Falls back to the
/// translation u* where the local moment matrix is singular.
#[inline(always)]
fn finish(variant: Mls, ds: [f32; 2], us: [f32; 2], b: &Pass2) -> [f32; 2] {
    let (re, im) = match variant {
        Mls::Affine => {
            let tr = b.sxx + b.syy;
            let det = b.sxx * b.syy - b.sxy * b.sxy;
            let regular = det > 1e-10 * tr * tr; // false for NaN too
            if !regular {
                return us;
            }
            // y = S⁻¹ d*, then (M − I) d* = D y.
            let yx = (b.syy * ds[0] - b.sxy * ds[1]) / det;
            let yy = (b.sxx * ds[1] - b.sxy * ds[0]) / det;
            return [
                us[0] - (b.dxx * yx + b.dxy * yy),
                us[1] - (b.dyx * yx + b.dyy * yy),
            ];
        }
        Mls::Similarity => {
            let mu = b.sxx + b.syy;
            let regular = mu > 0.0;
            if !regular {
                return us;
            }
            ((b.dxx + b.dyy) / mu, (b.dyx - b.dxy) / mu)
        }
        Mls::Rigid => {
            // c = μ + δ; rotation r = c/|c|; r − 1 without cancellation.
            let cr = b.sxx + b.syy + (b.dxx + b.dyy);
            let ci = b.dyx - b.dxy;
            let h = (cr * cr + ci * ci).sqrt();
            let regular = h > 0.0;
            if !regular {
                return us;
            }
            let re = if cr > 0.0 {
                -(ci * ci) / (h * (cr + h))
            } else {
                (cr - h) / h
            };
            (re, ci / h)
        }
    };
    [
        us[0] - (re * ds[0] - im * ds[1]),
        us[1] - (im * ds[0] + re * ds[1]),
    ]
}

/// Lanes evaluated together by [`MlsField::displacement_row`].
const LANES: usize = 8;

impl MlsField {
    /// Displacements at `(xs[j], y)` for all j; bit-identical to calling
    /// [`Self::displacement`] on each point (same operations per lane, in the
    /// same constraint order), but vectorised across points.
    pub fn displacement_row(&self, xs: &[f32], y: f32, out: &mut [[f32; 2]]) {
        let FieldKind::Mls(variant) = self.kind else {
            for (o, &x) in out.iter_mut().zip(xs) {
                *o = self.displacement([x, y]);
            }
            return;
        };
        for (xc, oc) in xs.chunks(LANES).zip(out.chunks_mut(LANES)) {
            if xc.len() < LANES {
                for (o, &x) in oc.iter_mut().zip(xc) {
                    *o = self.displacement([x, y]);
                }
                continue;
            }
            let mut vx = [0f32; LANES];
            vx.copy_from_slice(xc);
            self.lanes(variant, &vx, y, oc);
        }
    }

    #[inline(always)]
    fn lanes(&self, variant: Mls, vx: &[f32; LANES], vy: f32, out: &mut [[f32; 2]]) {
        let alpha = self.alpha;
        let mut snapped = [false; LANES];
        let (mut sw, mut sdx, mut sdy, mut sux, mut suy) = (
            [0f32; LANES],
            [0f32; LANES],
            [0f32; LANES],
            [0f32; LANES],
            [0f32; LANES],
        );
        for p in &self.points {
            let dy = p[1] - vy;
            for l in 0..LANES {
                let dx = p[0] - vx[l];
                let d2 = dx * dx + dy * dy;
                snapped[l] |= d2 < SNAP2;
                let w = weight(d2, alpha);
                sw[l] += w;
                sdx[l] += w * dx;
                sdy[l] += w * dy;
                sux[l] += w * p[2];
                suy[l] += w * p[3];
            }
        }
        let mut ds = [[0f32; 2]; LANES];
        let mut us = [[0f32; 2]; LANES];
        for l in 0..LANES {
            ds[l] = [sdx[l] / sw[l], sdy[l] / sw[l]];
            us[l] = [sux[l] / sw[l], suy[l] / sw[l]];
        }
        let mut b = [Pass2::default(); LANES];
        for p in &self.points {
            let dy = p[1] - vy;
            for l in 0..LANES {
                let dx = p[0] - vx[l];
                let w = weight(dx * dx + dy * dy, alpha);
                let (hx, hy) = (dx - ds[l][0], dy - ds[l][1]);
                let (ex, ey) = (p[2] - us[l][0], p[3] - us[l][1]);
                let s = &mut b[l];
                s.sxx += w * hx * hx;
                s.sxy += w * hx * hy;
                s.syy += w * hy * hy;
                s.dxx += w * ex * hx;
                s.dxy += w * ex * hy;
                s.dyx += w * ey * hx;
                s.dyy += w * ey * hy;
            }
        }
        for l in 0..LANES {
            out[l] = if snapped[l] {
                self.displacement([vx[l], vy])
            } else {
                finish(variant, ds[l], us[l], &b[l])
            };
        }
    }
}
