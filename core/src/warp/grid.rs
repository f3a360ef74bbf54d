//! Grid mode: evaluate MLS at nodes every k pixels, bilinearly interpolate
//! the displacement in between (coarse cells along x at their node rows,
//! then along y; fine-lattice cells along y, then x). Exact mode is the same
//! code with k = 1 (every pixel centre is a node and the interpolation
//! weights are 0).
//!
//! With α = 1 the MLS field has a narrow bump around every constraint (w_i
//! grows like 1/r², so f reaches the constraint's own displacement within a
//! few px) that no coarse grid resolves. Where the grid misses a
//! constraint's own displacement by more than [`REFINE_TOL`], the cells
//! within [`refine_radius`] of it are "refined": interpolated from a fine
//! lattice of spacing [`fine_spacing`] (k/4, or 1 = exact per pixel) whose
//! nodes are evaluated only where a refined cell needs them. The measured
//! deviation decides k (see the `grid_deviation` test). Nodes are evaluated
//! [`pad`] px beyond the window (a constraint up to 2k outside can refine a
//! cell inside, and needs its own cell's nodes), so the refinement
//! decision, like everything else, does not depend on the tiling.
//!
//! Nodes sit on the pixel centres (a·k + ½, b·k + ½) of a lattice anchored
//! at pixel (0, 0), not at the render window, so any tiling of a frame sees
//! the same nodes and renders the same pixels. `resample.wgsl`'s
//! `node_displacement` mirrors [`NodeGrid::displacement`].

use super::mls::MlsField;
use super::Rect;
use rayon::prelude::*;

/// Node displacements covering a render window.
#[derive(Clone, Debug)]
pub struct NodeGrid {
    /// Node spacing in pixels.
    pub k: i32,
    /// Lattice index of the first node column / row.
    pub a0: i32,
    /// See `a0`.
    pub b0: i32,
    /// Node columns.
    pub nx: usize,
    /// Node rows.
    pub ny: usize,
    /// Row-major displacements, `ny × nx`.
    pub disp: Vec<[f32; 2]>,
    /// Per cell (indexed like the node at its top-left corner): interpolate
    /// the fine lattice instead. Empty when k = 1.
    pub refine: Vec<bool>,
    /// Fine lattice spacing (px), divides k.
    pub kf: i32,
    /// Fine lattice, `((ny − 1)·k/kf + 1) × ((nx − 1)·k/kf + 1)`, starting at
    /// fine index (a0·k/kf, b0·k/kf); only nodes of refined cells are set.
    /// Empty when no cell is refined.
    pub fine: Vec<[f32; 2]>,
    /// Interpolation weight along a cell of pixel offset i: `fracs[i]` is the
    /// fraction [`cell`] gives, i / k (i = 0..k).
    pub fracs: Vec<f32>,
}

/// Fine lattice spacing for coarse spacing k: k/4 when that divides k, else 1.
pub fn fine_spacing(k: i32) -> i32 {
    if k % 4 == 0 {
        k / 4
    } else {
        1
    }
}

/// Cells closer than this to a badly interpolated constraint are refined (px).
pub fn refine_radius(k: i32) -> f32 {
    2.0 * k as f32
}

/// A constraint is badly interpolated when the grid misses its displacement
/// by more than this (px).
pub const REFINE_TOL: f32 = 0.05;

/// Margin (px) by which the node lattice extends beyond the window.
pub fn pad(k: i32) -> i32 {
    if k > 1 {
        3 * k
    } else {
        0
    }
}

/// `a + (b − a)·t`, exact at t = 0 (shared with the shaders).
#[inline(always)]
pub fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// Cell index and fraction of pixel index `x` on a lattice of spacing `k`.
#[inline(always)]
pub fn cell(x: i32, k: i32) -> (i32, f32) {
    let a = x.div_euclid(k);
    (a, (x - a * k) as f32 / k as f32)
}

/// Node lattice range `(a0, b0, nx, ny)` needed to render `window`.
pub fn node_range(window: Rect, k: i32) -> (i32, i32, usize, usize) {
    let m = pad(k);
    let window = Rect::new(window.x0 - m, window.y0 - m, window.x1 + m, window.y1 + m);
    let (a0, b0) = (window.x0.div_euclid(k), window.y0.div_euclid(k));
    let (a1, b1) = (
        (window.x1 - 1).div_euclid(k) + 1,
        (window.y1 - 1).div_euclid(k) + 1,
    );
    (a0, b0, (a1 - a0 + 1) as usize, (b1 - b0 + 1) as usize)
}

/// Position of lattice node index `a` (a pixel centre).
#[inline(always)]
pub fn node_pos(a: i32, k: i32) -> f32 {
    (a * k) as f32 + 0.5
}

impl NodeGrid {
    /// Evaluate the field at every node needed for `window` (rows in parallel).
    pub fn build(field: &MlsField, window: Rect, k: u32) -> Self {
        let k = k as i32;
        let (a0, b0, nx, ny) = node_range(window, k);
        let xs: Vec<f32> = (0..nx as i32).map(|i| node_pos(a0 + i, k)).collect();
        let mut disp = vec![[0f32; 2]; nx * ny];
        disp.par_chunks_mut(nx).enumerate().for_each(|(j, row)| {
            field.displacement_row(&xs, node_pos(b0 + j as i32, k), row);
        });
        let mut g = Self {
            k,
            a0,
            b0,
            nx,
            ny,
            disp,
            refine: Vec::new(),
            kf: fine_spacing(k),
            fine: Vec::new(),
            fracs: (0..k).map(|i| i as f32 / k as f32).collect(),
        };
        if k > 1 {
            let mut refine = vec![false; nx * ny];
            for p in &field.points {
                if g.misses(p) {
                    mark_cells(
                        &mut refine,
                        (a0, b0, nx, ny),
                        k,
                        [p[0], p[1]],
                        refine_radius(k),
                    );
                }
            }
            g.refine = refine;
            if g.refine.iter().any(|&r| r) {
                g.fill_fine(field);
            }
        }
        g
    }

    /// Fine lattice size `(m = k/kf, columns, rows)`.
    pub fn fine_dims(&self) -> (i32, usize, usize) {
        let m = self.k / self.kf;
        let f = |n: usize| (n - 1) * m as usize + 1;
        (m, f(self.nx), f(self.ny))
    }

    /// Fine node (i, j) (relative indices) borders a refined cell.
    pub fn fine_needed(&self, i: i32, j: i32) -> bool {
        let (m, _, _) = self.fine_dims();
        let (cx, cy) = (self.nx as i32 - 1, self.ny as i32 - 1);
        let cells = |i: i32, n: i32| {
            let c = i / m;
            let prev = if i % m == 0 && c > 0 { c - 1 } else { -1 };
            [c, prev].map(move |c| (c >= 0 && c < n).then_some(c))
        };
        cells(j, cy).into_iter().flatten().any(|b| {
            cells(i, cx)
                .into_iter()
                .flatten()
                .any(|a| self.refine[b as usize * self.nx + a as usize])
        })
    }

    /// Evaluate the fine nodes that refined cells need (rows in parallel).
    fn fill_fine(&mut self, field: &MlsField) {
        let (m, fnx, fny) = self.fine_dims();
        let (fa0, fb0) = (self.a0 * m, self.b0 * m);
        let mut fine = vec![[0f32; 2]; fnx * fny];
        let this = &*self;
        let (cx, m) = (self.nx - 1, m as usize);
        fine.par_chunks_mut(fnx).enumerate().for_each(|(j, row)| {
            // The nodes `fine_needed` selects, found from the refined cells of
            // the one or two cell rows this fine row touches.
            let mut need = vec![false; fnx];
            let (b, on_edge) = (j / m, j % m == 0);
            for cb in [Some(b), (on_edge && b > 0).then(|| b - 1)]
                .into_iter()
                .flatten()
            {
                if cb >= this.ny - 1 {
                    continue;
                }
                for a in (0..cx).filter(|&a| this.refine[cb * this.nx + a]) {
                    need[a * m..=a * m + m].iter_mut().for_each(|n| *n = true);
                }
            }
            let idx: Vec<usize> = (0..fnx).filter(|&i| need[i]).collect();
            if idx.is_empty() {
                return;
            }
            let xs: Vec<f32> = idx
                .iter()
                .map(|&i| node_pos(fa0 + i as i32, this.kf))
                .collect();
            let mut vals = vec![[0f32; 2]; idx.len()];
            field.displacement_row(&xs, node_pos(fb0 + j as i32, this.kf), &mut vals);
            for (i, v) in idx.into_iter().zip(vals) {
                row[i] = v;
            }
        });
        self.fine = fine;
    }

    /// Fine-lattice interpolation at pixel (x, y) of a refined cell.
    #[inline(always)]
    fn fine_at(&self, x: i32, y: i32) -> [f32; 2] {
        let (m, fnx, _) = self.fine_dims();
        let (i, tx) = cell(x, self.kf);
        let (j, ty) = cell(y, self.kf);
        let o = (j - self.b0 * m) as usize * fnx + (i - self.a0 * m) as usize;
        let (n00, n10, n01, n11) = (
            self.fine[o],
            self.fine[o + 1],
            self.fine[o + fnx],
            self.fine[o + fnx + 1],
        );
        let c0 = [lerp(n00[0], n01[0], ty), lerp(n00[1], n01[1], ty)];
        let c1 = [lerp(n10[0], n11[0], ty), lerp(n10[1], n11[1], ty)];
        [lerp(c0[0], c1[0], tx), lerp(c0[1], c1[1], tx)]
    }

    /// [`Self::fine_at`] for pixels `x..x + out.len()` of row `y`, with the
    /// row terms and the fine cell index carried along instead of redone.
    fn fine_span(&self, x: i32, y: i32, out: &mut [[f32; 2]]) {
        let (m, fnx, _) = self.fine_dims();
        let (kf, fa0) = (self.kf, self.a0 * m);
        let (j, ty) = cell(y, kf);
        let (mut i, _) = cell(x, kf);
        let row = &self.fine[(j - self.b0 * m) as usize * fnx..];
        for (xi, o) in (x..).zip(out) {
            if xi - i * kf == kf {
                i += 1;
            }
            let tx = (xi - i * kf) as f32 / kf as f32;
            let c = (i - fa0) as usize;
            let (n00, n10, n01, n11) = (row[c], row[c + 1], row[c + fnx], row[c + fnx + 1]);
            let c0 = [lerp(n00[0], n01[0], ty), lerp(n00[1], n01[1], ty)];
            let c1 = [lerp(n10[0], n11[0], ty), lerp(n10[1], n11[1], ty)];
            *o = [lerp(c0[0], c1[0], tx), lerp(c0[1], c1[1], tx)];
        }
    }

    /// The grid interpolated at constraint `p` (`[px, py, ux, uy]`) misses its
    /// displacement by more than [`REFINE_TOL`]; false outside the lattice.
    pub fn misses(&self, p: &[f32; 4]) -> bool {
        let k = self.k as f32;
        // Continuous cell coordinates of the point in pixel-index space.
        let (sx, sy) = ((p[0] - 0.5) / k, (p[1] - 0.5) / k);
        let (fa, fb) = (sx.floor(), sy.floor());
        let (a, b) = (fa as i32, fb as i32);
        if a < self.a0
            || b < self.b0
            || a + 1 >= self.a0 + self.nx as i32
            || b + 1 >= self.b0 + self.ny as i32
        {
            return false;
        }
        let (tx, ty) = (sx - fa, sy - fb);
        let col = |a| {
            let (n0, n1) = (self.node(a, b), self.node(a, b + 1));
            [lerp(n0[0], n1[0], ty), lerp(n0[1], n1[1], ty)]
        };
        let (c0, c1) = (col(a), col(a + 1));
        let (ex, ey) = (lerp(c0[0], c1[0], tx) - p[2], lerp(c0[1], c1[1], tx) - p[3]);
        ex * ex + ey * ey > REFINE_TOL * REFINE_TOL
    }

    #[inline(always)]
    fn refined(&self, a: i32, b: i32) -> bool {
        !self.refine.is_empty()
            && self.refine[(b - self.b0) as usize * self.nx + (a - self.a0) as usize]
    }

    #[inline(always)]
    fn node(&self, a: i32, b: i32) -> [f32; 2] {
        self.disp[(b - self.b0) as usize * self.nx + (a - self.a0) as usize]
    }

    /// Displacement at pixel (x, y): from the fine lattice in refined cells;
    /// elsewhere interpolated along x at the cell's two node rows, then
    /// along y.
    pub fn displacement(&self, x: i32, y: i32) -> [f32; 2] {
        let (b, ty) = cell(y, self.k);
        let (a, tx) = cell(x, self.k);
        if self.refined(a, b) {
            return self.fine_at(x, y);
        }
        let row = |b| {
            let (n0, n1) = (self.node(a, b), self.node(a + 1, b));
            [lerp(n0[0], n1[0], tx), lerp(n0[1], n1[1], tx)]
        };
        let (r0, r1) = (row(b), row(b + 1));
        [lerp(r0[0], r1[0], ty), lerp(r0[1], r1[1], ty)]
    }

    /// Node row `b` interpolated along x at pixels `x0..x1` (x1 > x0).
    fn node_row(&self, b: i32, x0: i32, x1: i32, out: &mut Vec<[f32; 2]>) {
        out.resize((x1 - x0) as usize, [0.0; 2]);
        // Cell by cell: spans of up to k pixels sharing a node pair.
        let (mut a, _) = cell(x0, self.k);
        let (mut x, mut rest) = (x0, &mut out[..]);
        while x < x1 {
            let end = ((a + 1) * self.k).min(x1);
            let (span, tail) = std::mem::take(&mut rest).split_at_mut((end - x) as usize);
            let (n0, n1) = (self.node(a, b), self.node(a + 1, b));
            let f = &self.fracs[(x - a * self.k) as usize..];
            for (o, &tx) in span.iter_mut().zip(f) {
                *o = [lerp(n0[0], n1[0], tx), lerp(n0[1], n1[1], tx)];
            }
            (x, rest, a) = (end, tail, a + 1);
        }
    }

    /// Displacements of pixels `x0..x1` of row `y` into `out`, identical to
    /// [`Self::displacement`] per pixel. The two node rows of the cell row,
    /// interpolated along x, are kept in `cache` while consecutive rows stay
    /// in that cell row, so a coarse pixel costs one vectorised lerp.
    pub fn row(&self, y: i32, x0: i32, x1: i32, cache: &mut RowCache, out: &mut Vec<[f32; 2]>) {
        // Every element is overwritten below: a same-length `out` (the next
        // row of the window) is not refilled.
        out.resize((x1 - x0).max(0) as usize, [0.0; 2]);
        if x1 <= x0 {
            return;
        }
        let (b, ty) = cell(y, self.k);
        if cache.key != Some((b, x0, x1)) {
            self.node_row(b, x0, x1, &mut cache.r0);
            self.node_row(b + 1, x0, x1, &mut cache.r1);
            let (first, last) = (cell(x0, self.k).0, cell(x1 - 1, self.k).0);
            cache.refined.clear();
            cache.refined.extend(
                (first..=last)
                    .filter(|&a| self.refined(a, b))
                    .map(|a| ((a * self.k).max(x0), ((a + 1) * self.k).min(x1))),
            );
            cache.key = Some((b, x0, x1));
        }
        for ((o, r0), r1) in out.iter_mut().zip(&cache.r0).zip(&cache.r1) {
            *o = [lerp(r0[0], r1[0], ty), lerp(r0[1], r1[1], ty)];
        }
        for &(s, e) in &cache.refined {
            self.fine_span(s, y, &mut out[(s - x0) as usize..(e - x0) as usize]);
        }
    }
}

/// Scratch of [`NodeGrid::row`], reused across the rows one thread renders.
#[derive(Default)]
pub struct RowCache {
    /// Cell row and pixel span the rest was made for.
    key: Option<(i32, i32, i32)>,
    /// Node rows b and b + 1 interpolated along x.
    r0: Vec<[f32; 2]>,
    r1: Vec<[f32; 2]>,
    /// Pixel spans `(start, end)` of the refined cells of cell row b.
    refined: Vec<(i32, i32)>,
}

/// Flag the cells of the lattice range `(a0, b0, nx, ny)` whose pixel
/// centres come within `r` of point `p`.
fn mark_cells(
    flags: &mut [bool],
    (a0, b0, nx, ny): (i32, i32, usize, usize),
    k: i32,
    p: [f32; 2],
    r: f32,
) {
    let kf = k as f32;
    // Cell a holds pixel centres [a·k + ½, a·k + k − ½].
    let lo = |v: f32| ((v - r - kf + 0.5) / kf).floor() as i64;
    let hi = |v: f32| ((v + r - 0.5) / kf).floor() as i64;
    let (al, ah) = (
        lo(p[0]).max(a0 as i64),
        hi(p[0]).min(a0 as i64 + nx as i64 - 2),
    );
    let (bl, bh) = (
        lo(p[1]).max(b0 as i64),
        hi(p[1]).min(b0 as i64 + ny as i64 - 2),
    );
    for b in bl..=bh {
        for a in al..=ah {
            let gap = |v: f32, c: i64| {
                let (c0, c1) = (c as f32 * kf + 0.5, c as f32 * kf + kf - 0.5);
                (c0 - v).max(v - c1).max(0.0)
            };
            let (gx, gy) = (gap(p[0], a), gap(p[1], b));
            if gx * gx + gy * gy <= r * r {
                flags[(b - b0 as i64) as usize * nx + (a - a0 as i64) as usize] = true;
            }
        }
    }
}
