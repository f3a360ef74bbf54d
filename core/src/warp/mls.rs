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
//! between f(v) and v) and keeps f32 accurate far from the origin.
//!
//! One pass over the constraints accumulates weighted raw moments in
//! coordinates relative to v (d_i = p_i − v); centred moments follow as
//! Σ w p̂ p̂ᵀ = Σ w d dᵀ − (Σ w d) d*ᵀ and Σ w û p̂ᵀ = Σ w u dᵀ − (Σ w u) d*ᵀ.
//! With α = 1, w|d|² = 1 per constraint, so these sums stay O(n) next to a
//! constraint and the subtraction loses little; far from all constraints
//! (distance R, spread s) the relative loss is ≈ ε·(R/s)², < 10⁻⁵ in a frame.
//!
//! Affine needs all 12 raw moments. Similarity and rigid need only the
//! complex ones: μ = Σ w |p̂|², Re δ = Σ w û·p̂ and Im δ = Σ w p̂ × û, from
//! Σ w |d|², Σ w u·d and Σ w d × u (8 sums, not 12, in the hot loop); with
//! α = 1, Σ w |d|² is exactly n and is not summed.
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

/// Raw moments relative to v: Σw, Σw d, Σw u, then for affine Σw d dᵀ
/// (xx, xy, yy) and Σw u dᵀ (ux·dx, ux·dy, uy·dx, uy·dy), for similarity
/// and rigid Σw |d|² (0 when α = 1), Σw u·d and Σw d × u (module docs).
type Sums = [f32; 12];

/// Which moments are summed: all 12 ([`AFFINE`]), the complex ones
/// ([`COMPLEX`]), or those without Σw |d|² ([`COMPLEX_UNIT`], α = 1).
const AFFINE: u8 = 0;
/// See [`AFFINE`].
const COMPLEX: u8 = 1;
/// See [`AFFINE`].
const COMPLEX_UNIT: u8 = 2;

/// The moment set for `variant` and exponent `alpha`.
fn form(variant: Mls, alpha: f32) -> u8 {
    match (variant, alpha == 1.0) {
        (Mls::Affine, _) => AFFINE,
        (_, true) => COMPLEX_UNIT,
        (_, false) => COMPLEX,
    }
}

/// Add constraint `p` at offset (dx, dy) with weight w, d2 = |d|² (the one
/// loop body shared by the scalar and the lane evaluation).
#[inline(always)]
fn accumulate<const FORM: u8>(a: &mut Sums, p: &[f32; 4], (dx, dy, d2): (f32, f32, f32), w: f32) {
    let (wx, wy) = (w * dx, w * dy);
    a[0] += w;
    a[1] += wx;
    a[2] += wy;
    a[3] += w * p[2];
    a[4] += w * p[3];
    if FORM == AFFINE {
        a[5] += wx * dx;
        a[6] += wx * dy;
        a[7] += wy * dy;
        a[8] += wx * p[2];
        a[9] += wy * p[2];
        a[10] += wx * p[3];
        a[11] += wy * p[3];
    } else {
        if FORM == COMPLEX {
            a[5] += w * d2;
        }
        a[6] += wx * p[2] + wy * p[3];
        a[7] += wx * p[3] - wy * p[2];
    }
}

/// Displacement from the raw moments of `n` constraints.
#[inline(always)]
fn from_sums(variant: Mls, form: u8, n: usize, a: &Sums) -> [f32; 2] {
    let ds = [a[1] / a[0], a[2] / a[0]];
    let us = [a[3] / a[0], a[4] / a[0]];
    if variant == Mls::Affine {
        let b = Affine {
            sxx: a[5] - a[1] * ds[0],
            sxy: a[6] - a[1] * ds[1],
            syy: a[7] - a[2] * ds[1],
            dxx: a[8] - a[3] * ds[0],
            dxy: a[9] - a[3] * ds[1],
            dyx: a[10] - a[4] * ds[0],
            dyy: a[11] - a[4] * ds[1],
        };
        return finish_affine(ds, us, &b);
    }
    let s = if form == COMPLEX_UNIT { n as f32 } else { a[5] };
    let mu = s - (a[1] * ds[0] + a[2] * ds[1]);
    let dr = a[6] - (a[3] * ds[0] + a[4] * ds[1]);
    let di = a[7] - (a[4] * ds[0] - a[3] * ds[1]);
    finish_complex(variant == Mls::Rigid, ds, us, mu, (dr, di))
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
        let form = form(variant, self.alpha);
        let add = match form {
            AFFINE => accumulate::<AFFINE>,
            COMPLEX => accumulate::<COMPLEX>,
            _ => accumulate::<COMPLEX_UNIT>,
        };
        let mut a: Sums = [0.0; 12];
        for p in &self.points {
            let (dx, dy) = (p[0] - v[0], p[1] - v[1]);
            let d2 = dx * dx + dy * dy;
            if d2 < SNAP2 {
                return [p[2], p[3]];
            }
            add(&mut a, p, (dx, dy, d2), weight(d2, self.alpha));
        }
        from_sums(variant, form, self.points.len(), &a)
    }
}

/// Σ w p̂ p̂ᵀ (sxx, sxy, syy) and Σ w û p̂ᵀ (dxx = Σ w û_x p̂_x, dxy, dyx, dyy).
struct Affine {
    sxx: f32,
    sxy: f32,
    syy: f32,
    dxx: f32,
    dxy: f32,
    dyx: f32,
    dyy: f32,
}

/// Affine (M − I) d* subtracted from u*; the translation u* where the
/// moment matrix is singular.
#[inline(always)]
fn finish_affine(ds: [f32; 2], us: [f32; 2], b: &Affine) -> [f32; 2] {
    let tr = b.sxx + b.syy;
    let det = b.sxx * b.syy - b.sxy * b.sxy;
    let regular = det > 1e-10 * tr * tr; // false for NaN too
    if !regular {
        return us;
    }
    // y = S⁻¹ d*, then (M − I) d* = D y.
    let yx = (b.syy * ds[0] - b.sxy * ds[1]) / det;
    let yy = (b.sxx * ds[1] - b.sxy * ds[0]) / det;
    [
        us[0] - (b.dxx * yx + b.dxy * yy),
        us[1] - (b.dyx * yx + b.dyy * yy),
    ]
}

/// Similarity M − I = δ/μ or rigid M − I = c/|c| − 1 with c = μ + δ (as
/// complex numbers), applied to d* and subtracted from u*; the translation
/// u* where μ (or |c|) is 0.
#[inline(always)]
fn finish_complex(
    rigid: bool,
    ds: [f32; 2],
    us: [f32; 2],
    mu: f32,
    (dr, di): (f32, f32),
) -> [f32; 2] {
    let (re, im) = if rigid {
        // r − 1 without cancellation for the rotation r = c/|c|.
        let (cr, ci) = (mu + dr, di);
        let h = (cr * cr + ci * ci).sqrt();
        let regular = h > 0.0; // false for NaN too
        if !regular {
            return us;
        }
        let re = if cr > 0.0 {
            -(ci * ci) / (h * (cr + h))
        } else {
            (cr - h) / h
        };
        (re, ci / h)
    } else {
        let regular = mu > 0.0;
        if !regular {
            return us;
        }
        (dr / mu, di / mu)
    };
    [
        us[0] - (re * ds[0] - im * ds[1]),
        us[1] - (im * ds[0] + re * ds[1]),
    ]
}

/// Vector extension the lane loop is compiled for (detected at run time).
/// The same IEEE operations (no FMA) give the same bits on each.
#[derive(Clone, Copy, PartialEq)]
enum Isa {
    /// Baseline x86-64 (SSE2) or another architecture: 8 lanes in two
    /// registers per moment.
    Base,
    /// AVX: 8 lanes, one register per moment.
    Avx,
    /// AVX-512: 16 lanes, one register per moment (32 registers, no spills).
    Avx512,
}

impl Isa {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx") {
                return Isa::Avx;
            }
        }
        Isa::Base
    }
}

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
        match Isa::detect() {
            Isa::Avx512 => self.row_in::<16>(Isa::Avx512, variant, xs, y, out),
            isa => self.row_in::<8>(isa, variant, xs, y, out),
        }
    }

    /// [`Self::displacement_row`] in blocks of `N` lanes.
    fn row_in<const N: usize>(
        &self,
        isa: Isa,
        variant: Mls,
        xs: &[f32],
        y: f32,
        out: &mut [[f32; 2]],
    ) {
        // d2 = dx² + dy² ≥ dy² in floats too, so a lane can only snap to a
        // constraint with dy² < SNAP2; most rows have none and skip the test.
        let snap = self.points.iter().any(|p| (p[1] - y) * (p[1] - y) < SNAP2);
        for (xc, oc) in xs.chunks(N).zip(out.chunks_mut(N)) {
            if xc.len() == 1 {
                oc[0] = self.displacement([xc[0], y]);
                continue;
            }
            // A short last block repeats its last point in the spare lanes.
            let vx: [f32; N] = std::array::from_fn(|l| xc[l.min(xc.len() - 1)]);
            let r = match form(variant, self.alpha) {
                AFFINE => self.block::<AFFINE, N>(isa, variant, &vx, y, snap),
                COMPLEX => self.block::<COMPLEX, N>(isa, variant, &vx, y, snap),
                _ => self.block::<COMPLEX_UNIT, N>(isa, variant, &vx, y, snap),
            };
            for (l, o) in oc.iter_mut().enumerate() {
                *o = r[l].unwrap_or_else(|| self.displacement([vx[l], y]));
            }
        }
    }

    /// One block of lanes summing moment set `FORM`.
    #[inline(always)]
    fn block<const FORM: u8, const N: usize>(
        &self,
        isa: Isa,
        variant: Mls,
        vx: &[f32; N],
        y: f32,
        snap: bool,
    ) -> [Option<[f32; 2]>; N] {
        let a = self.alpha;
        match (a == 1.0, snap) {
            (true, false) => self.lanes::<false, FORM, N>(isa, variant, vx, y, |d2| 1.0 / d2),
            (true, true) => self.lanes::<true, FORM, N>(isa, variant, vx, y, |d2| 1.0 / d2),
            (false, false) => self.lanes::<false, FORM, N>(isa, variant, vx, y, |d2| d2.powf(-a)),
            (false, true) => self.lanes::<true, FORM, N>(isa, variant, vx, y, |d2| d2.powf(-a)),
        }
    }

    /// One block of lanes; `None` for lanes that sit on a constraint (only
    /// tested with `SNAP`), compiled for `isa`.
    #[inline(always)]
    fn lanes<const SNAP: bool, const FORM: u8, const N: usize>(
        &self,
        isa: Isa,
        variant: Mls,
        vx: &[f32; N],
        vy: f32,
        weight: impl Fn(f32) -> f32,
    ) -> [Option<[f32; 2]>; N] {
        #[cfg(target_arch = "x86_64")]
        match isa {
            // SAFETY: `Isa::detect` found the extension on this CPU.
            Isa::Avx512 => {
                return unsafe { self.lanes_avx512::<SNAP, FORM, N>(variant, vx, vy, weight) }
            }
            // SAFETY: as above.
            Isa::Avx => return unsafe { self.lanes_avx::<SNAP, FORM, N>(variant, vx, vy, weight) },
            Isa::Base => {}
        }
        let _ = isa;
        self.lanes_base::<SNAP, FORM, N>(variant, vx, vy, weight)
    }

    // Not inlined: inlined into the chunk loop it stops vectorising (3× slower).
    #[inline(never)]
    fn lanes_base<const SNAP: bool, const FORM: u8, const N: usize>(
        &self,
        variant: Mls,
        vx: &[f32; N],
        vy: f32,
        weight: impl Fn(f32) -> f32,
    ) -> [Option<[f32; 2]>; N] {
        self.lanes_body::<SNAP, FORM, N>(variant, vx, vy, weight)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    #[inline(never)]
    unsafe fn lanes_avx<const SNAP: bool, const FORM: u8, const N: usize>(
        &self,
        variant: Mls,
        vx: &[f32; N],
        vy: f32,
        weight: impl Fn(f32) -> f32,
    ) -> [Option<[f32; 2]>; N] {
        self.lanes_body::<SNAP, FORM, N>(variant, vx, vy, weight)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[inline(never)]
    unsafe fn lanes_avx512<const SNAP: bool, const FORM: u8, const N: usize>(
        &self,
        variant: Mls,
        vx: &[f32; N],
        vy: f32,
        weight: impl Fn(f32) -> f32,
    ) -> [Option<[f32; 2]>; N] {
        self.lanes_body::<SNAP, FORM, N>(variant, vx, vy, weight)
    }

    /// Sums are kept as one array per moment so the lane loop vectorises.
    #[inline(always)]
    fn lanes_body<const SNAP: bool, const FORM: u8, const N: usize>(
        &self,
        variant: Mls,
        vx: &[f32; N],
        vy: f32,
        weight: impl Fn(f32) -> f32,
    ) -> [Option<[f32; 2]>; N] {
        let mut snapped = [false; N];
        let mut a = [[0f32; N]; 12];
        for p in &self.points {
            let dy = p[1] - vy;
            for l in 0..N {
                let dx = p[0] - vx[l];
                let d2 = dx * dx + dy * dy;
                if SNAP {
                    snapped[l] |= d2 < SNAP2;
                }
                let w = weight(d2);
                // Same operations as `accumulate`, lane l.
                let (wx, wy) = (w * dx, w * dy);
                a[0][l] += w;
                a[1][l] += wx;
                a[2][l] += wy;
                a[3][l] += w * p[2];
                a[4][l] += w * p[3];
                if FORM == AFFINE {
                    a[5][l] += wx * dx;
                    a[6][l] += wx * dy;
                    a[7][l] += wy * dy;
                    a[8][l] += wx * p[2];
                    a[9][l] += wy * p[2];
                    a[10][l] += wx * p[3];
                    a[11][l] += wy * p[3];
                } else {
                    if FORM == COMPLEX {
                        a[5][l] += w * d2;
                    }
                    a[6][l] += wx * p[2] + wy * p[3];
                    a[7][l] += wx * p[3] - wy * p[2];
                }
            }
        }
        let sums = per_lane(a);
        let n = self.points.len();
        std::array::from_fn(|l| (!snapped[l]).then(|| from_sums(variant, FORM, n, &sums[l])))
    }
}

/// Moment arrays to per-lane sums. Taking `a` by value keeps the loop's
/// array from being borrowed, so it stays in registers (else 12 stores per
/// constraint).
#[inline(never)]
fn per_lane<const N: usize>(a: [[f32; N]; 12]) -> [Sums; N] {
    std::array::from_fn(|l| std::array::from_fn(|i| a[i][l]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::warp::synth::body_scene;
    use crate::warp::{prepare, WarpParams};

    /// Every lane path this CPU can run gives the scalar bits.
    #[test]
    fn each_isa_matches_scalar_bitwise() {
        let cons = body_scene(640, 360, 80, 0.1, 2).constraints;
        let mut isas = vec![Isa::Base];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx") {
                isas.push(Isa::Avx);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                isas.push(Isa::Avx512);
            }
        }
        for variant in [Mls::Affine, Mls::Similarity, Mls::Rigid] {
            for alpha in [1.0, 1.5] {
                let p = WarpParams {
                    variant,
                    alpha,
                    ..WarpParams::default()
                };
                let f = prepare(&p, &cons).unwrap();
                let FieldKind::Mls(v) = f.kind else {
                    unreachable!("80 constraints")
                };
                let (px, py) = (f.points[3][0], f.points[3][1]);
                let mut xs: Vec<f32> = (0..53).map(|i| -9.75 + 12.5 * i as f32).collect();
                xs[7] = px; // one lane on a constraint
                for y in [py, 100.5, 200.25] {
                    let want: Vec<[f32; 2]> = xs.iter().map(|&x| f.displacement([x, y])).collect();
                    for &isa in &isas {
                        let mut got = vec![[0f32; 2]; xs.len()];
                        match isa {
                            Isa::Avx512 => f.row_in::<16>(isa, v, &xs, y, &mut got),
                            _ => f.row_in::<8>(isa, v, &xs, y, &mut got),
                        }
                        assert!(got == want, "{variant:?} α {alpha} y {y}: lanes differ");
                    }
                }
            }
        }
    }
}
