//! Triangle rasterisation with a depth buffer, sampling at pixel centres. A pixel is covered
//! when its centre lies inside or on the edge of a projected triangle; the nearest covering
//! triangle wins, ties going to the lower triangle index (so the result is deterministic).

pub const NO_TRIANGLE: u32 = u32::MAX;

/// Which triangles a scan draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Faces {
    /// Every triangle (any triangle soup).
    All,
    /// Only those facing the camera, wound clockwise on screen (negative signed area in
    /// y-down pixel coordinates). For a closed mesh wound counter-clockwise seen from outside,
    /// as the body model is, this draws the same at half the work: a ray from the camera
    /// meets the surface first where it enters, at a front face, so back faces never win the
    /// depth test and the front faces alone cover the silhouette. Coverage is exactly the
    /// same; the seen triangle can differ only where skinning folds the surface over itself
    /// at a sharply bent joint (one pixel, in about one random full-range pose in 27).
    Front,
}

/// A pixel rectangle [x0, x1) × [y0, y1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Window {
    pub fn width(&self) -> usize {
        self.x1 - self.x0
    }

    pub fn height(&self) -> usize {
        self.y1 - self.y0
    }

    /// Its pixel count: the length of buffers over it.
    pub fn area(&self) -> usize {
        self.width() * self.height()
    }

    /// Pixel indices (rows of an image `stride` wide) of the window, row by row.
    pub fn pixels(&self, stride: usize) -> impl Iterator<Item = usize> + '_ {
        (self.y0..self.y1).flat_map(move |y| (self.x0..self.x1).map(move |x| y * stride + x))
    }
}

/// What the rasteriser sees at each pixel of an image. The buffers cover only the window
/// around the drawn triangles (the body is a small part of a frame); every pixel outside it
/// shows no triangle. Accessors take image pixel indices.
#[derive(Clone)]
pub struct Visibility {
    pub width: usize,
    pub height: usize,
    pub window: Window,
    triangle: Vec<u32>,
    bary: Vec<[f32; 2]>,
    depth: Vec<f64>,
}

impl Visibility {
    /// Index into the window buffers of image pixel i.
    #[inline]
    fn local(&self, i: usize) -> Option<usize> {
        let (x, y) = (i % self.width, i / self.width);
        let w = &self.window;
        (x >= w.x0 && x < w.x1 && y >= w.y0 && y < w.y1)
            .then(|| (y - w.y0) * w.width() + (x - w.x0))
    }

    /// Triangle seen at image pixel i, or [`NO_TRIANGLE`].
    #[inline]
    pub fn triangle(&self, i: usize) -> u32 {
        self.local(i).map_or(NO_TRIANGLE, |l| self.triangle[l])
    }

    /// Barycentric weights of the triangle's second and third vertex at pixel i's centre.
    pub fn bary(&self, i: usize) -> [f32; 2] {
        self.local(i).map_or([0.0; 2], |l| self.bary[l])
    }

    /// Depth of the surface seen at pixel i (infinite where there is none).
    pub fn depth(&self, i: usize) -> f64 {
        self.local(i).map_or(f64::INFINITY, |l| self.depth[l])
    }

    /// The covered pixels (image index, triangle), in image order.
    pub fn covered(&self) -> impl Iterator<Item = (usize, u32)> + '_ {
        self.window
            .pixels(self.width)
            .zip(&self.triangle)
            .filter(|(_, &t)| t != NO_TRIANGLE)
            .map(|(i, &t)| (i, t))
    }

    /// Covered pixels with an uncovered 4-neighbour or on the image border, in image order.
    pub fn contour(&self) -> Vec<usize> {
        let w = &self.window;
        let ww = w.width();
        let on = |x: usize, y: usize| self.triangle[(y - w.y0) * ww + (x - w.x0)] != NO_TRIANGLE;
        let mut out = Vec::new();
        for y in w.y0..w.y1 {
            for x in w.x0..w.x1 {
                if !on(x, y) {
                    continue;
                }
                // Neighbours outside the window are uncovered.
                let edge = x == 0 || y == 0 || x + 1 == self.width || y + 1 == self.height;
                let open = edge
                    || x == w.x0
                    || x + 1 == w.x1
                    || y == w.y0
                    || y + 1 == w.y1
                    || !on(x - 1, y)
                    || !on(x + 1, y)
                    || !on(x, y - 1)
                    || !on(x, y + 1);
                if open {
                    out.push(y * self.width + x);
                }
            }
        }
        out
    }

    /// 0 / 255 per image pixel.
    pub fn mask(&self) -> Vec<u8> {
        let mut m = vec![0u8; self.width * self.height];
        for (i, _) in self.covered() {
            m[i] = 255;
        }
        m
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
    faces: Faces,
) -> Visibility {
    let (corners, window) = corners(uvz, width, height, min_depth);
    let n = window.area();
    let mut vis = Visibility {
        width,
        height,
        window,
        triangle: vec![NO_TRIANGLE; n],
        bary: vec![[0.0; 2]; n],
        depth: vec![f64::INFINITY; n],
    };
    scan(uvz, &corners, triangles, [width, height], faces, &mut vis);
    vis
}

impl Target for Visibility {
    fn window(&self) -> Window {
        self.window
    }

    /// Finds the row's covered run first, without a branch per pixel (whether a centre is
    /// inside is unpredictable), then divides and depth-tests only there.
    #[inline(always)]
    fn row(&mut self, ti: usize, row: &Row, xs: [usize; 2], tri: &Triangle) {
        let (mut lo, mut hi) = (usize::MAX, 0);
        for x in xs[0]..=xs[1] {
            let inside = tri.covers(tri.edges(x as f64 + 0.5, row.py));
            lo = if inside { lo.min(x) } else { lo };
            hi = if inside { x } else { hi };
        }
        for x in lo..=hi {
            let e = tri.edges(x as f64 + 0.5, row.py);
            if !tri.covers(e) {
                continue;
            }
            let i = row.index(x);
            let (w0, w1, w2) = (e[0] / tri.area, e[1] / tri.area, e[2] / tri.area);
            let z = w0 * tri.v[0][2] + w1 * tri.v[1][2] + w2 * tri.v[2][2];
            if z < self.depth[i] {
                self.depth[i] = z;
                self.triangle[i] = ti as u32;
                self.bary[i] = [w1 as f32, w2 as f32];
            }
        }
    }
}

/// Which pixels of an image the drawn triangles cover: the pixel set of [`rasterize`],
/// without depths or barycentrics (for silhouette scores).
pub struct Coverage {
    pub width: usize,
    pub window: Window,
    inside: Vec<bool>,
}

impl Coverage {
    /// The covered pixels' image indices, in image order.
    pub fn covered(&self) -> impl Iterator<Item = usize> + '_ {
        self.window
            .pixels(self.width)
            .zip(&self.inside)
            .filter_map(|(i, &b)| b.then_some(i))
    }
}

/// The coverage of projected vertices, as [`rasterize`] would draw them.
pub fn coverage(
    uvz: &[[f64; 3]],
    triangles: &[[u32; 3]],
    width: usize,
    height: usize,
    min_depth: f64,
    faces: Faces,
) -> Coverage {
    let (corners, window) = corners(uvz, width, height, min_depth);
    let mut cov = Coverage {
        width,
        window,
        inside: vec![false; window.area()],
    };
    scan(uvz, &corners, triangles, [width, height], faces, &mut cov);
    cov
}

impl Target for Coverage {
    fn window(&self) -> Window {
        self.window
    }

    /// Without a branch per pixel: whether a centre is inside is unpredictable.
    #[inline(always)]
    fn row(&mut self, _: usize, row: &Row, xs: [usize; 2], tri: &Triangle) {
        for x in xs[0]..=xs[1] {
            self.inside[row.index(x)] |= tri.covers(tri.edges(x as f64 + 0.5, row.py));
        }
    }
}

/// What a scan draws into: buffers over a window, indexed row by row within it; triangles are
/// clipped to it.
trait Target {
    fn window(&self) -> Window;
    /// Draws triangle `ti` over the pixels xs[0]..=xs[1] (image columns) of a row.
    fn row(&mut self, ti: usize, row: &Row, xs: [usize; 2], tri: &Triangle);
}

/// An image row within a target's window: where it starts in the buffers, the window's first
/// column, and the height of the row's pixel centres.
struct Row {
    start: usize,
    x0: usize,
    py: f64,
}

impl Row {
    /// Buffer index of image column x.
    #[inline(always)]
    fn index(&self, x: usize) -> usize {
        self.start + x - self.x0
    }
}

/// A drawable triangle: its projected corners and signed area.
struct Triangle {
    v: [[f64; 3]; 3],
    area: f64,
}

impl Triangle {
    /// The edge functions at a point: e_i is twice the signed area the point spans with the
    /// edge opposite corner i, so the barycentric weights are e_i / area.
    #[inline(always)]
    fn edges(&self, x: f64, y: f64) -> [f64; 3] {
        let [a, b, c] = self.v;
        [edge(b, c, x, y), edge(c, a, x, y), edge(a, b, x, y)]
    }

    /// Whether the point with edge values `e` is inside or on an edge: every w_i = e_i / area
    /// ≥ 0, tested without dividing (bitwise `&`, so no branch).
    #[inline(always)]
    fn covers(&self, e: [f64; 3]) -> bool {
        let s = self.area.signum();
        (e[0] * s >= 0.0) & (e[1] * s >= 0.0) & (e[2] * s >= 0.0)
    }
}

#[inline(always)]
fn edge(a: [f64; 3], b: [f64; 3], x: f64, y: f64) -> f64 {
    (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
}

/// A projected vertex as the scan sees it: whether triangles through it are drawn, and the
/// first and last pixel index whose centre lies at or beyond it on each axis, ⌈c − ½⌉ and
/// ⌊c − ½⌋ (clamped first to [−1, size], so the inline floor sees small values). A triangle's
/// pixel bounds are the min / max over its corners (rounding and ⌈⌉ are monotone).
#[derive(Clone, Copy)]
struct Corner {
    drawn: bool,
    first: [i64; 2],
    last: [i64; 2],
}

/// The corners of projected vertices and the window holding every drawable triangle (the
/// drawable vertices' pixel bounds, clipped to the image; empty when nothing can be drawn).
fn corners(uvz: &[[f64; 3]], width: usize, height: usize, min_depth: f64) -> (Vec<Corner>, Window) {
    let size = [width as f64, height as f64];
    let mut first = [i64::MAX; 2];
    let mut last = [i64::MIN; 2];
    let corners = uvz
        .iter()
        .map(|p| {
            let drawn = p.iter().all(|v| v.is_finite()) && p[2] >= min_depth;
            let mut c = Corner {
                drawn,
                first: [0; 2],
                last: [0; 2],
            };
            if drawn {
                for a in 0..2 {
                    let v = (p[a] - 0.5).clamp(-1.0, size[a]);
                    c.first[a] = ceil_small(v);
                    c.last[a] = floor_small(v);
                    first[a] = first[a].min(c.first[a]);
                    last[a] = last[a].max(c.last[a]);
                }
            }
            c
        })
        .collect();
    let span = |a: usize, n: usize| {
        if first[a] > last[a] {
            return (0, 0);
        }
        let hi = (last[a] + 1).clamp(0, n as i64) as usize;
        ((first[a].max(0) as usize).min(hi), hi)
    };
    let (x0, x1) = span(0, width);
    let (y0, y1) = span(1, height);
    (corners, Window { x0, y0, x1, y1 })
}

/// Draws every pixel centre inside or on the edge of each drawable triangle of `faces` into
/// `target`, in triangle order.
#[inline(always)]
fn scan(
    uvz: &[[f64; 3]],
    corners: &[Corner],
    triangles: &[[u32; 3]],
    [width, height]: [usize; 2],
    faces: Faces,
    target: &mut impl Target,
) {
    let window = target.window();
    for (ti, t) in triangles.iter().enumerate() {
        let [ca, cb, cc] = t.map(|i| corners[i as usize]);
        if !(ca.drawn && cb.drawn && cc.drawn) {
            continue;
        }
        // Culled before its bounds are taken (with `Faces::Front`, half the triangles).
        let v = t.map(|i| uvz[i as usize]);
        let tri = Triangle {
            v,
            area: edge(v[0], v[1], v[2][0], v[2][1]),
        };
        if tri.area == 0.0 || (faces == Faces::Front && tri.area > 0.0) {
            continue;
        }
        // Pixel centres inside the triangle's bounding box, clipped to the image.
        let x0 = ca.first[0].min(cb.first[0]).min(cc.first[0]).max(0);
        let x1 = ca.last[0]
            .max(cb.last[0])
            .max(cc.last[0])
            .min(width as i64 - 1);
        let y0 = ca.first[1]
            .min(cb.first[1])
            .min(cc.first[1])
            .max(window.y0 as i64);
        let y1 = ca.last[1]
            .max(cb.last[1])
            .max(cc.last[1])
            .min(height as i64 - 1)
            .min(window.y1 as i64 - 1);
        if x0 > x1 || y0 > y1 {
            continue;
        }
        let xs = [x0 as usize, x1 as usize];
        for y in y0 as usize..=y1 as usize {
            let row = Row {
                start: (y - window.y0) * window.width(),
                x0: window.x0,
                py: y as f64 + 0.5,
            };
            target.row(ti, &row, xs, &tri);
        }
    }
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
        let vis = rasterize(&v, &t, 8, 8, f64::NEG_INFINITY, Faces::All);
        assert_eq!(vis.mask().iter().filter(|&&m| m != 0).count(), 12);
        assert_eq!(vis.triangle(2 * 8 + 5), 0);
        assert_eq!(vis.triangle(4 * 8 + 2), 1);
        assert_eq!(vis.triangle(8 + 3), NO_TRIANGLE);
        // The buffers cover the square's pixels only.
        assert_eq!(
            vis.window,
            Window {
                x0: 2,
                y0: 2,
                x1: 6,
                y1: 5
            }
        );
        assert_eq!(vis.contour().len(), 10);
    }

    #[test]
    fn the_nearer_triangle_wins() {
        let far = [[0.0, 0.0, 5.0], [8.0, 0.0, 5.0], [0.0, 8.0, 5.0]];
        let near = [[0.0, 0.0, 1.0], [8.0, 0.0, 1.0], [0.0, 8.0, 1.0]];
        let v: Vec<[f64; 3]> = far.into_iter().chain(near).collect();
        let vis = rasterize(
            &v,
            &[[0, 1, 2], [3, 4, 5]],
            8,
            8,
            f64::NEG_INFINITY,
            Faces::All,
        );
        assert_eq!(vis.triangle(8 + 1), 1);
        assert_eq!(vis.depth(8 + 1), 1.0);
        let clipped = rasterize(&v, &[[0, 1, 2], [3, 4, 5]], 8, 8, 2.0, Faces::All);
        assert_eq!(clipped.triangle(8 + 1), 0);
    }

    /// Every pixel against every triangle, as the module doc defines it.
    fn reference(
        uvz: &[[f64; 3]],
        tris: &[[u32; 3]],
        w: usize,
        h: usize,
        faces: Faces,
    ) -> Vec<(u32, [f32; 2])> {
        let mut out = vec![(NO_TRIANGLE, [0.0; 2]); w * h];
        let mut depth = vec![f64::INFINITY; w * h];
        for (ti, t) in tris.iter().enumerate() {
            let [a, b, c] = t.map(|i| uvz[i as usize]);
            let area = edge(a, b, c[0], c[1]);
            if area == 0.0 || (faces == Faces::Front && area > 0.0) {
                continue;
            }
            for (i, d) in depth.iter_mut().enumerate() {
                let (x, y) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                let e = [edge(b, c, x, y), edge(c, a, x, y), edge(a, b, x, y)];
                if e.iter().any(|&e| e * area.signum() < 0.0) {
                    continue;
                }
                let wgt = e.map(|e| e / area);
                let z = wgt[0] * a[2] + wgt[1] * b[2] + wgt[2] * c[2];
                if z < *d {
                    *d = z;
                    out[i] = (ti as u32, [wgt[1] as f32, wgt[2] as f32]);
                }
            }
        }
        out
    }

    #[test]
    fn scans_match_testing_every_pixel_against_every_triangle() {
        // Small triangles of both windings on a quarter-pixel grid, so many pixel centres
        // fall exactly on edges and corners, partly outside the image.
        let (w, h) = (23, 17);
        let mut rng = 12345u64;
        let mut next = |n: u64| {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (rng >> 33) % n
        };
        for _ in 0..40 {
            let uvz: Vec<[f64; 3]> = (0..60)
                .map(|_| {
                    let mut q = |n| next(n) as f64 / 4.0 - 2.0;
                    [q(4 * 27), q(4 * 21), q(40)]
                })
                .collect();
            let tris: Vec<[u32; 3]> = (0..40)
                .map(|_| {
                    let a = next(60) as u32;
                    [
                        a,
                        (a + 1 + next(3) as u32) % 60,
                        (a + 4 + next(3) as u32) % 60,
                    ]
                })
                .collect();
            for faces in [Faces::All, Faces::Front] {
                let want = reference(&uvz, &tris, w, h, faces);
                let vis = rasterize(&uvz, &tris, w, h, f64::NEG_INFINITY, faces);
                let cov = coverage(&uvz, &tris, w, h, f64::NEG_INFINITY, faces);
                let covered: Vec<usize> = cov.covered().collect();
                for (i, &(t, b)) in want.iter().enumerate() {
                    assert_eq!(vis.triangle(i), t, "pixel {i}");
                    assert_eq!(vis.bary(i), b, "pixel {i}");
                    assert_eq!(
                        covered.binary_search(&i).is_ok(),
                        t != NO_TRIANGLE,
                        "pixel {i}"
                    );
                }
            }
        }
    }
}
