//! Triangle rasterisation with a depth buffer, sampling at pixel centres. A pixel is covered
//! when its centre lies inside or on the edge of a projected triangle; the nearest covering
//! triangle wins, ties going to the lower triangle index (so the result is deterministic).

pub const NO_TRIANGLE: u32 = u32::MAX;

pub struct Visibility {
    pub width: usize,
    pub height: usize,
    /// Triangle seen at each pixel, or [`NO_TRIANGLE`].
    pub triangle: Vec<u32>,
    /// Barycentric weights of the triangle's second and third vertex at the pixel centre.
    pub bary: Vec<[f32; 2]>,
    pub depth: Vec<f64>,
}

impl Visibility {
    pub fn mask(&self) -> Vec<u8> {
        self.triangle
            .iter()
            .map(|&t| if t == NO_TRIANGLE { 0 } else { 255 })
            .collect()
    }
}

/// Rasterise projected vertices (u, v, depth); triangles with a vertex nearer than
/// `min_depth` are skipped.
pub fn rasterize(
    uvz: &[[f64; 3]],
    triangles: &[[u32; 3]],
    width: usize,
    height: usize,
    min_depth: f64,
) -> Visibility {
    let n = width * height;
    let mut vis = Visibility {
        width,
        height,
        triangle: vec![NO_TRIANGLE; n],
        bary: vec![[0.0; 2]; n],
        depth: vec![f64::INFINITY; n],
    };
    let edge = |a: [f64; 3], b: [f64; 3], x: f64, y: f64| {
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
    };
    for (ti, t) in triangles.iter().enumerate() {
        let [a, b, c] = t.map(|i| uvz[i as usize]);
        if a[2] < min_depth || b[2] < min_depth || c[2] < min_depth {
            continue;
        }
        if !(a.iter().chain(&b).chain(&c).all(|v| v.is_finite())) {
            continue;
        }
        let area = edge(a, b, c[0], c[1]);
        if area == 0.0 {
            continue;
        }
        // Pixel centres x + ½ in [min, max]: x from ⌈min − ½⌉ to ⌊max − ½⌋, clipped to the
        // image (clamped first, so the inline floor below sees small values).
        let (w, h) = (width as f64, height as f64);
        let x0 = ceil_small((a[0].min(b[0]).min(c[0]) - 0.5).clamp(-1.0, w)).max(0);
        let x1 = floor_small((a[0].max(b[0]).max(c[0]) - 0.5).clamp(-1.0, w)).min(width as i64 - 1);
        let y0 = ceil_small((a[1].min(b[1]).min(c[1]) - 0.5).clamp(-1.0, h)).max(0);
        let y1 =
            floor_small((a[1].max(b[1]).max(c[1]) - 0.5).clamp(-1.0, h)).min(height as i64 - 1);
        if x0 > x1 || y0 > y1 {
            continue;
        }
        // w_i = e_i / area ≥ 0 exactly when e_i · sign(area) ≥ 0: the division is done only
        // for covered pixels, with the same operands as before.
        let sign = area.signum();
        for y in y0 as usize..=y1 as usize {
            let py = y as f64 + 0.5;
            for x in x0 as usize..=x1 as usize {
                let px = x as f64 + 0.5;
                let (e0, e1, e2) = (edge(b, c, px, py), edge(c, a, px, py), edge(a, b, px, py));
                if e0 * sign < 0.0 || e1 * sign < 0.0 || e2 * sign < 0.0 {
                    continue;
                }
                let (w0, w1, w2) = (e0 / area, e1 / area, e2 / area);
                let z = w0 * a[2] + w1 * b[2] + w2 * c[2];
                let i = y * width + x;
                if z < vis.depth[i] {
                    vis.depth[i] = z;
                    vis.triangle[i] = ti as u32;
                    vis.bary[i] = [w1 as f32, w2 as f32];
                }
            }
        }
    }
    vis
}

/// `v.floor()` for finite |v| < 2⁵³ without a libm call (baseline x86-64 has no rounding
/// instruction, and this runs for every triangle).
#[inline(always)]
fn floor_small(v: f64) -> i64 {
    let i = v as i64;
    i - ((i as f64) > v) as i64
}

/// `v.ceil()` for finite |v| < 2⁵³, as [`floor_small`].
#[inline(always)]
fn ceil_small(v: f64) -> i64 {
    -floor_small(-v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_of_two_triangles_covers_exactly_its_pixels() {
        // Square from (2, 2) to (6, 5): pixel centres 2.5..5.5 × 2.5..4.5 → 4 × 3 pixels.
        let v = [
            [2.0, 2.0, 1.0],
            [6.0, 2.0, 1.0],
            [6.0, 5.0, 1.0],
            [2.0, 5.0, 1.0],
        ];
        let t = [[0, 1, 2], [0, 2, 3]];
        let vis = rasterize(&v, &t, 8, 8, f64::NEG_INFINITY);
        assert_eq!(vis.mask().iter().filter(|&&m| m != 0).count(), 12);
        assert_eq!(vis.triangle[2 * 8 + 5], 0);
        assert_eq!(vis.triangle[4 * 8 + 2], 1);
        assert_eq!(vis.triangle[8 + 3], NO_TRIANGLE);
    }

    #[test]
    fn the_nearer_triangle_wins() {
        let far = [[0.0, 0.0, 5.0], [8.0, 0.0, 5.0], [0.0, 8.0, 5.0]];
        let near = [[0.0, 0.0, 1.0], [8.0, 0.0, 1.0], [0.0, 8.0, 1.0]];
        let v: Vec<[f64; 3]> = far.into_iter().chain(near).collect();
        let vis = rasterize(&v, &[[0, 1, 2], [3, 4, 5]], 8, 8, f64::NEG_INFINITY);
        assert_eq!(vis.triangle[8 + 1], 1);
        assert_eq!(vis.depth[8 + 1], 1.0);
        let clipped = rasterize(&v, &[[0, 1, 2], [3, 4, 5]], 8, 8, 2.0);
        assert_eq!(clipped.triangle[8 + 1], 0);
    }
}
