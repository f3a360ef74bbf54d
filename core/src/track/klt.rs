//! Feature trajectories (paper §4.2, Fig. 4a): Shi-Tomasi corners inside the matte, tracked frame
//! to frame with pyramidal Lucas-Kanade (Bouguet's formulation) and kept only when tracking back
//! returns to the start (forward-backward check). Computed for the whole sequence before fitting.

use super::image::{pyramid, Gray};
use super::mask::Mask;

pub const LEVELS: usize = 3;
const HALF_WINDOW: i32 = 4;
const ITERATIONS: usize = 12;
/// Largest forward-backward disagreement accepted (pixels).
pub const FB_THRESHOLD: f32 = 0.7;
const MIN_DISTANCE: f32 = 6.0;
const MAX_FEATURES: usize = 500;

/// Features of one frame: (trajectory id, position).
pub type FrameFeatures = Vec<(u32, [f32; 2])>;

struct Level {
    img: Gray,
    gx: Gray,
    gy: Gray,
}

pub struct Pyramid {
    levels: Vec<Level>,
}

impl Pyramid {
    pub fn new(img: &Gray) -> Pyramid {
        Pyramid {
            levels: pyramid(img, LEVELS)
                .into_iter()
                .map(|img| {
                    let (gx, gy) = img.gradients();
                    Level { img, gx, gy }
                })
                .collect(),
        }
    }
}

/// Shi-Tomasi corners (minimum eigenvalue of the 5×5 structure tensor) at least `MIN_DISTANCE`
/// apart, inside the matte and away from its edge, not closer than `MIN_DISTANCE` to `existing`.
pub fn corners(p: &Pyramid, mask: &Mask, existing: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let l = &p.levels[0];
    let (w, h) = (l.img.width, l.img.height);
    let mut score = vec![0f32; w * h];
    let mut best = 0f32;
    for y in 3..h.saturating_sub(3) {
        for x in 3..w.saturating_sub(3) {
            if mask.inside_distance(x, y) < 3.0 {
                continue;
            }
            let (mut a, mut b, mut c) = (0f32, 0f32, 0f32);
            for dy in -2i32..=2 {
                for dx in -2i32..=2 {
                    let (xx, yy) = ((x as i32 + dx) as usize, (y as i32 + dy) as usize);
                    let (ix, iy) = (l.gx.at(xx, yy), l.gy.at(xx, yy));
                    a += ix * ix;
                    b += ix * iy;
                    c += iy * iy;
                }
            }
            let s = 0.5 * (a + c - ((a - c) * (a - c) + 4.0 * b * b).sqrt());
            score[y * w + x] = s;
            best = best.max(s);
        }
    }
    let mut cand: Vec<(f32, usize)> = score
        .iter()
        .enumerate()
        .filter(|(_, &s)| s > 0.01 * best && s > 1e-5)
        .map(|(i, &s)| (s, i))
        .collect();
    cand.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let cell = MIN_DISTANCE;
    let gw = (w as f32 / cell).ceil() as usize + 1;
    let gh = (h as f32 / cell).ceil() as usize + 1;
    let mut grid: Vec<Vec<[f32; 2]>> = vec![Vec::new(); gw * gh];
    let taken = |p: [f32; 2], grid: &mut Vec<Vec<[f32; 2]>>, add: bool| -> bool {
        let (cx, cy) = ((p[0] / cell) as usize, (p[1] / cell) as usize);
        for yy in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
            for xx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                for q in &grid[yy * gw + xx] {
                    if (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) < cell * cell {
                        return true;
                    }
                }
            }
        }
        if add {
            grid[cy * gw + cx].push(p);
        }
        false
    };
    for &e in existing {
        taken(e, &mut grid, true);
    }
    let mut out = Vec::new();
    for (_, i) in cand {
        if existing.len() + out.len() >= MAX_FEATURES {
            break;
        }
        let p = [(i % w) as f32, (i / w) as f32];
        if !taken(p, &mut grid, true) {
            out.push(p);
        }
    }
    out
}

/// Track one point from `a` to `b` (pyramidal Lucas-Kanade). None when lost.
pub fn track_point(a: &Pyramid, b: &Pyramid, p: [f32; 2]) -> Option<[f32; 2]> {
    let n = a.levels.len().min(b.levels.len());
    let mut g = [0f32; 2];
    for lev in (0..n).rev() {
        let (la, lb) = (&a.levels[lev], &b.levels[lev]);
        let s = (1 << lev) as f32;
        let c = [p[0] / s, p[1] / s];
        let (mut gxx, mut gxy, mut gyy) = (0f32, 0f32, 0f32);
        let mut patch =
            Vec::with_capacity(((2 * HALF_WINDOW + 1) * (2 * HALF_WINDOW + 1)) as usize);
        for dy in -HALF_WINDOW..=HALF_WINDOW {
            for dx in -HALF_WINDOW..=HALF_WINDOW {
                let (x, y) = (c[0] + dx as f32, c[1] + dy as f32);
                let (ix, iy) = (la.gx.sample(x, y), la.gy.sample(x, y));
                gxx += ix * ix;
                gxy += ix * iy;
                gyy += iy * iy;
                patch.push((x, y, la.img.sample(x, y), ix, iy));
            }
        }
        let det = gxx * gyy - gxy * gxy;
        if det < 1e-7 {
            return None;
        }
        let mut v = [0f32; 2];
        for _ in 0..ITERATIONS {
            let (mut bx, mut by) = (0f32, 0f32);
            for &(x, y, ia, ix, iy) in &patch {
                let d = ia - lb.img.sample(x + g[0] + v[0], y + g[1] + v[1]);
                bx += d * ix;
                by += d * iy;
            }
            let step = [(gyy * bx - gxy * by) / det, (gxx * by - gxy * bx) / det];
            v[0] += step[0];
            v[1] += step[1];
            if step[0].abs() + step[1].abs() < 0.01 {
                break;
            }
        }
        g = if lev > 0 {
            [2.0 * (g[0] + v[0]), 2.0 * (g[1] + v[1])]
        } else {
            [g[0] + v[0], g[1] + v[1]]
        };
    }
    let q = [p[0] + g[0], p[1] + g[1]];
    let l0 = &b.levels[0].img;
    let inside = q[0] >= 0.0
        && q[1] >= 0.0
        && q[0] <= (l0.width - 1) as f32
        && q[1] <= (l0.height - 1) as f32;
    (inside && q.iter().all(|v| v.is_finite())).then_some(q)
}

/// Trajectories over a sequence: features of every frame with stable ids. A feature survives
/// from t−1 to t when it tracks forward and back to within `FB_THRESHOLD` and lands in the
/// (slightly dilated) matte; new corners are added every frame.
pub fn trajectories(frames: &[Gray], masks: &[Mask]) -> Vec<FrameFeatures> {
    use rayon::prelude::*;
    let pyrs: Vec<Pyramid> = frames.par_iter().map(Pyramid::new).collect();
    let mut out: Vec<FrameFeatures> = Vec::with_capacity(frames.len());
    let mut next_id = 0u32;
    for t in 0..frames.len() {
        let mut cur: FrameFeatures = Vec::new();
        if t > 0 {
            let prev = &out[t - 1];
            let tracked: Vec<Option<(u32, [f32; 2])>> = prev
                .par_iter()
                .map(|&(id, p)| {
                    let q = track_point(&pyrs[t - 1], &pyrs[t], p)?;
                    let back = track_point(&pyrs[t], &pyrs[t - 1], q)?;
                    let fb = ((back[0] - p[0]).powi(2) + (back[1] - p[1]).powi(2)).sqrt();
                    let in_matte = masks[t].inside_distance(q[0] as usize, q[1] as usize) > -1.5;
                    (fb < FB_THRESHOLD && in_matte).then_some((id, q))
                })
                .collect();
            cur.extend(tracked.into_iter().flatten());
        }
        let existing: Vec<[f32; 2]> = cur.iter().map(|f| f.1).collect();
        for p in corners(&pyrs[t], &masks[t], &existing) {
            cur.push((next_id, p));
            next_id += 1;
        }
        out.push(cur);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(w: usize, h: usize, shift: [f32; 2]) -> Gray {
        let mut g = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f32 - shift[0], y as f32 - shift[1]);
                g.data[y * w + x] = 0.5
                    + 0.25 * (fx * 0.31).sin() * (fy * 0.23).cos()
                    + 0.2 * ((fx * 0.11 + fy * 0.07).sin() > 0.3) as i32 as f32;
            }
        }
        g
    }

    #[test]
    fn recovers_a_subpixel_translation() {
        let a = texture(128, 96, [0.0, 0.0]);
        let b = texture(128, 96, [3.4, -2.7]);
        let (pa, pb) = (Pyramid::new(&a), Pyramid::new(&b));
        let full = Mask::full(128, 96);
        let pts = corners(&pa, &full, &[]);
        assert!(pts.len() > 30, "{} corners", pts.len());
        let mut errs = Vec::new();
        for p in pts
            .iter()
            .filter(|p| p[0] > 20.0 && p[0] < 108.0 && p[1] > 20.0 && p[1] < 76.0)
        {
            let q = track_point(&pa, &pb, *p).expect("tracked");
            errs.push(((q[0] - p[0] - 3.4).powi(2) + (q[1] - p[1] + 2.7).powi(2)).sqrt());
        }
        errs.sort_by(|a, b| a.total_cmp(b));
        let median = errs[errs.len() / 2];
        assert!(median < 0.05, "median error {median} px");
    }
}
