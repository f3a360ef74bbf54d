//! Mattes as the tracker sees them: inside/outside, the signed distance to the matte's edge
//! (exact Euclidean distance transform, Felzenszwalb & Huttenlocher 2012) for the silhouette
//! term, and nearest-point lookups and edge normals for correspondences in the other
//! direction.

/// Value standing in for "no seed" in the 1-D transform.
const FAR: f64 = 1e20;

/// Squared distance transform of a 1-D sampled function (lower envelope of parabolas), with
/// the index of the minimising sample.
fn edt_1d(f: &[f64], d: &mut [f64], arg: &mut [u32], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let sq = |q: usize| (q * q) as f64;
    let meet =
        |q: usize, p: usize| ((f[q] + sq(q)) - (f[p] + sq(p))) / (2.0 * (q as f64 - p as f64));
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let mut s = meet(q, v[k]);
        while s <= z[k] {
            k -= 1;
            s = meet(q, v[k]);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for q in 0..n {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        d[q] = (q as f64 - p as f64).powi(2) + f[p];
        arg[q] = p as u32;
    }
}

/// Euclidean distance from every pixel to the nearest seed pixel, and that seed's index
/// (`u32::MAX` when there are no seeds).
pub fn feature_transform(seed: &[bool], w: usize, h: usize) -> (Vec<f32>, Vec<u32>) {
    // Columns: squared distance to the nearest seed in the same column, and its row. For a
    // 0 / ∞ function the 1-D transform is the nearest seed, ties going to the upper one: one
    // scan down records the nearest seed above, one scan up picks between it and the one below
    // (row by row, so the scans read memory in order).
    const NONE: u32 = u32::MAX;
    let mut col_d = vec![FAR; w * h];
    let mut col_row = vec![NONE; w * h];
    let mut last = vec![NONE; w];
    for y in 0..h {
        for (l, &s) in last.iter_mut().zip(&seed[y * w..(y + 1) * w]) {
            if s {
                *l = y as u32;
            }
        }
        col_row[y * w..(y + 1) * w].copy_from_slice(&last);
    }
    last.fill(NONE);
    let gap = |y: usize, p: u32| (y as i64 - p as i64).abs();
    for y in (0..h).rev() {
        let row = y * w..(y + 1) * w;
        let cells = col_row[row.clone()].iter_mut().zip(&mut col_d[row.clone()]);
        for ((l, &s), (nearest, d)) in last.iter_mut().zip(&seed[row]).zip(cells) {
            if s {
                *l = y as u32;
            }
            let p = match (*nearest, *l) {
                (NONE, NONE) => continue,
                (NONE, below) => below,
                (above, NONE) => above,
                (above, below) if gap(y, above) <= gap(y, below) => above,
                (_, below) => below,
            };
            *nearest = p;
            *d = (gap(y, p) * gap(y, p)) as f64;
        }
    }
    // Rows: the 1-D transform of the column distances.
    let (mut d, mut arg, mut v, mut z) = (
        vec![0f64; w],
        vec![0u32; w],
        vec![0usize; w],
        vec![0f64; w + 1],
    );
    let mut dist = vec![f32::INFINITY; w * h];
    let mut nearest = vec![u32::MAX; w * h];
    for y in 0..h {
        edt_1d(&col_d[y * w..(y + 1) * w], &mut d, &mut arg, &mut v, &mut z);
        for x in 0..w {
            if d[x] < FAR / 2.0 {
                let sx = arg[x] as usize;
                dist[y * w + x] = d[x].sqrt() as f32;
                nearest[y * w + x] = col_row[y * w + sx] * w as u32 + sx as u32;
            }
        }
    }
    (dist, nearest)
}

/// Pixels of a region (given by `inside`) that have an outside 4-neighbour or lie on the
/// image border.
pub fn contour(w: usize, h: usize, inside: impl Fn(usize) -> bool) -> Vec<usize> {
    (0..w * h)
        .filter(|&i| {
            if !inside(i) {
                return false;
            }
            let (x, y) = (i % w, i / w);
            x == 0
                || y == 0
                || x == w - 1
                || y == h - 1
                || !inside(i - 1)
                || !inside(i + 1)
                || !inside(i - w)
                || !inside(i + w)
        })
        .collect()
}

#[derive(Clone, Debug)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub inside: Vec<bool>,
    /// Signed distance to the edge: negative inside, positive outside, 0 on the boundary
    /// between pixel centres.
    pub sdf: Vec<f32>,
    area: usize,
}

impl Mask {
    pub fn from_inside(width: usize, height: usize, inside: Vec<bool>) -> Mask {
        let outside: Vec<bool> = inside.iter().map(|b| !b).collect();
        let (to_in, _) = feature_transform(&inside, width, height);
        let (to_out, _) = feature_transform(&outside, width, height);
        let big = (width + height) as f32;
        let sdf = inside
            .iter()
            .enumerate()
            .map(|(i, &b)| {
                if b {
                    -(to_out[i].min(big) - 0.5)
                } else {
                    to_in[i].min(big) - 0.5
                }
            })
            .collect();
        Mask {
            width,
            height,
            area: inside.iter().filter(|b| **b).count(),
            inside,
            sdf,
        }
    }

    /// A matte from 8-bit alpha (inside where ≥ 128).
    pub fn from_alpha(width: usize, height: usize, alpha: &[u8]) -> Mask {
        Mask::from_inside(width, height, alpha.iter().map(|&a| a >= 128).collect())
    }

    pub fn full(width: usize, height: usize) -> Mask {
        Mask::from_inside(width, height, vec![true; width * height])
    }

    /// Inside pixels.
    pub fn area(&self) -> usize {
        self.area
    }

    /// Distance inside the matte (negative outside).
    pub fn inside_distance(&self, x: usize, y: usize) -> f32 {
        if x >= self.width || y >= self.height {
            return f32::NEG_INFINITY;
        }
        -self.sdf[y * self.width + x]
    }

    /// Bilinear signed distance at a sub-pixel position (pixel centres at +0.5) and its
    /// gradient; outside the image the distance grows linearly.
    pub fn sdf_at(&self, u: f64, v: f64) -> (f64, [f64; 2]) {
        let (w, h) = (self.width as f64, self.height as f64);
        let x = (u - 0.5).clamp(0.0, w - 1.0);
        let y = (v - 0.5).clamp(0.0, h - 1.0);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let s = |x: usize, y: usize| self.sdf[y * self.width + x] as f64;
        let (a, b, c, d) = (s(x0, y0), s(x1, y0), s(x0, y1), s(x1, y1));
        let val = (a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy;
        let gx = (b - a) * (1.0 - fy) + (d - c) * fy;
        let gy = (c - a) * (1.0 - fx) + (d - b) * fx;
        let out = (u - 0.5 - x).abs() + (v - 0.5 - y).abs();
        (val + out, [gx, gy])
    }

    /// The unit outward normal of the matte's edge at pixel i: the signed distance's gradient
    /// by Sobel differences (central, averaged over three rows or columns), `None` where it
    /// vanishes.
    pub fn normal(&self, i: usize) -> Option<[f64; 2]> {
        let (w, h) = (self.width, self.height);
        let (x, y) = (i % w, i / w);
        let s = |dx: isize, dy: isize| {
            let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
            let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
            self.sdf[yy * w + xx] as f64
        };
        let taps = [(-1, 1.0), (0, 2.0), (1, 1.0)];
        let gx: f64 = taps.iter().map(|&(d, k)| k * (s(1, d) - s(-1, d))).sum();
        let gy: f64 = taps.iter().map(|&(d, k)| k * (s(d, 1) - s(d, -1))).sum();
        let n = gx.hypot(gy);
        (n > 1e-9).then(|| [gx / n, gy / n])
    }

    /// Inside pixels with an outside 4-neighbour (or on the image border).
    pub fn contour(&self) -> Vec<usize> {
        contour(self.width, self.height, |i| self.inside[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a disc's edge the normal points away from the centre, to within the steps of the
    /// pixel edge (measured: 7.1° on average, 12.9° at worst).
    #[test]
    fn normals_point_out_of_a_disc() {
        let (w, h, c, r) = (64, 64, [31.5, 29.5], 20.0);
        let inside = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                (x - c[0]).hypot(y - c[1]) <= r
            })
            .collect();
        let m = Mask::from_inside(w, h, inside);
        let (mut worst, mut sum, mut n) = (0f64, 0.0, 0);
        for i in m.contour() {
            let d = m.normal(i).expect("a normal on the edge");
            let (x, y) = ((i % w) as f64 + 0.5 - c[0], (i / w) as f64 + 0.5 - c[1]);
            let angle = ((d[0] * x + d[1] * y) / x.hypot(y)).clamp(-1.0, 1.0).acos();
            (worst, sum, n) = (worst.max(angle), sum + angle, n + 1);
        }
        let (worst, mean) = (worst.to_degrees(), (sum / n as f64).to_degrees());
        println!("normals off the radius: mean {mean:.1}°, worst {worst:.1}°");
        assert!(
            mean < 10.0 && worst < 15.0,
            "mean {mean:.1}°, worst {worst:.1}°"
        );
        assert_eq!(Mask::full(8, 8).normal(27), None, "no edge, no normal");
    }

    #[test]
    fn feature_transform_matches_brute_force() {
        let (w, h) = (37, 23);
        let seed: Vec<bool> = (0..w * h).map(|i| (i * 7919) % 53 == 0).collect();
        let (d, nearest) = feature_transform(&seed, w, h);
        for i in 0..w * h {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let best = (0..w * h)
                .filter(|&j| seed[j])
                .map(|j| ((x - (j % w) as f32).powi(2) + (y - (j / w) as f32).powi(2)).sqrt())
                .fold(f32::INFINITY, f32::min);
            assert!((d[i] - best).abs() < 1e-4, "pixel {i}: {} vs {best}", d[i]);
            let j = nearest[i] as usize;
            assert!(seed[j]);
            let dj = ((x - (j % w) as f32).powi(2) + (y - (j / w) as f32).powi(2)).sqrt();
            assert!((dj - best).abs() < 1e-4);
        }
    }

    #[test]
    fn signed_distance_of_a_disc() {
        let (w, h) = (64, 64);
        let inside: Vec<bool> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                (x - 32.0).powi(2) + (y - 32.0).powi(2) < 15.0f64.powi(2)
            })
            .collect();
        let m = Mask::from_inside(w, h, inside);
        let (c, _) = m.sdf_at(32.0, 32.0);
        assert!((c + 15.0).abs() < 1.5, "centre {c}");
        let (o, g) = m.sdf_at(32.0 + 25.0, 32.0);
        assert!((o - 10.0).abs() < 1.5, "outside {o}");
        assert!(g[0] > 0.8 && g[1].abs() < 0.2);
        assert!(!m.contour().is_empty());
    }
}
