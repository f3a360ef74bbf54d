//! The nearest model contour pixel to each matte contour pixel, for the silhouette term's
//! matte → model direction. The model contour's pixels are binned into square buckets, and a
//! query searches rings of buckets outward from its own until no bucket left can hold a
//! nearer pixel: exact, at a cost set by the contour's length rather than the area it spans.
//! Ties go to the leftmost pixel, then the upper one, as in the distance transform
//! (`mask::feature_transform`) this replaces: a tie rule biases the residuals' directions, and
//! this one's is the one the tracker's weights were chosen with.

/// Bucket side (pixels).
const BUCKET: i64 = 8;

pub(super) struct NearestContour {
    /// Image width: pixel index = y · stride + x.
    stride: usize,
    /// The bucket grid's origin (pixels) and size (buckets).
    origin: [i64; 2],
    size: [i64; 2],
    /// Bucket b (row-major) holds `pixels[start[b]..start[b + 1]]`, as (x, y).
    start: Vec<u32>,
    pixels: Vec<[i64; 2]>,
}

impl NearestContour {
    /// The buckets of `contour` (pixel indices in an image `stride` wide).
    pub(super) fn new(contour: &[usize], stride: usize) -> NearestContour {
        let xy = |i: usize| [(i % stride) as i64, (i / stride) as i64];
        let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
        for p in contour.iter().map(|&i| xy(i)) {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let size = if contour.is_empty() {
            [0, 0]
        } else {
            [0, 1].map(|a| (hi[a] - lo[a]) / BUCKET + 1)
        };
        let bucket =
            |p: [i64; 2]| ((p[1] - lo[1]) / BUCKET * size[0] + (p[0] - lo[0]) / BUCKET) as usize;
        // Counting sort by bucket.
        let mut start = vec![0u32; (size[0] * size[1]) as usize + 1];
        for &i in contour {
            start[bucket(xy(i)) + 1] += 1;
        }
        for b in 1..start.len() {
            start[b] += start[b - 1];
        }
        let mut next = start.clone();
        let mut pixels = vec![[0; 2]; contour.len()];
        for &i in contour {
            let b = bucket(xy(i));
            pixels[next[b] as usize] = xy(i);
            next[b] += 1;
        }
        NearestContour {
            stride,
            origin: lo,
            size,
            start,
            pixels,
        }
    }

    /// The image index of the contour pixel nearest to pixel `i`, if within `max` pixels.
    pub(super) fn get(&self, i: usize, max: f64) -> Option<usize> {
        if self.pixels.is_empty() {
            return None;
        }
        let q = [(i % self.stride) as i64, (i / self.stride) as i64];
        let home = [0, 1].map(|a| (q[a] - self.origin[a]).div_euclid(BUCKET));
        // The ring that takes in the farthest bucket.
        let reach = (0..2)
            .map(|a| home[a].max(self.size[a] - 1 - home[a]))
            .fold(0, i64::max);
        // (squared distance, x, y): nearest, then leftmost, then upper.
        let mut best: Option<(i64, i64, i64)> = None;
        for r in 0..=reach {
            // A pixel in ring r (buckets r apart in x or y) is at least (r − 1)·BUCKET + 1 away.
            let bound = if r == 0 { 0 } else { (r - 1) * BUCKET + 1 };
            if bound as f64 > max || best.is_some_and(|(d, ..)| d < bound * bound) {
                break;
            }
            for b in ring(home, r) {
                if (0..2).any(|a| b[a] < 0 || b[a] >= self.size[a]) {
                    continue;
                }
                let k = (b[1] * self.size[0] + b[0]) as usize;
                for p in &self.pixels[self.start[k] as usize..self.start[k + 1] as usize] {
                    let key = ((p[0] - q[0]).pow(2) + (p[1] - q[1]).pow(2), p[0], p[1]);
                    if best.is_none_or(|b| key < b) {
                        best = Some(key);
                    }
                }
            }
        }
        let (d, x, y) = best?;
        ((d as f64).sqrt() <= max).then(|| y as usize * self.stride + x as usize)
    }
}

/// The buckets r apart (Chebyshev) from bucket `c`.
fn ring(c: [i64; 2], r: i64) -> impl Iterator<Item = [i64; 2]> {
    // Ring 0 is the bucket itself: its top row is its bottom one.
    let rows = [-r, r].into_iter().take(if r == 0 { 1 } else { 2 });
    let top_bottom = rows.flat_map(move |dy| (-r..=r).map(move |dx| [c[0] + dx, c[1] + dy]));
    let sides = (r > 0)
        .then(|| (-r + 1..r).flat_map(move |dy| [[c[0] - r, c[1] + dy], [c[0] + r, c[1] + dy]]))
        .into_iter()
        .flatten();
    top_bottom.chain(sides)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The same pixel as the exact distance transform over the whole image, ties included, and
    /// none beyond the limit; queries inside, around and far outside the contour's box.
    #[test]
    fn nearest_contour_matches_the_distance_transform() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (w, h) = (97, 61);
        for trial in 0..40 {
            let count = [0, 1, 5, 60, 400][trial % 5];
            let contour: Vec<usize> = (0..count)
                .map(|_| rng.gen_range(20..50) * w + rng.gen_range(30..70))
                .collect();
            let nearest = NearestContour::new(&contour, w);
            let mut seed = vec![false; w * h];
            contour.iter().for_each(|&i| seed[i] = true);
            let (dist, want) = crate::track::mask::feature_transform(&seed, w, h);
            let max = [5.0, 12.5, 80.0][trial % 3];
            for i in 0..w * h {
                let within = !contour.is_empty() && dist[i] as f64 <= max;
                let want = within.then_some(want[i] as usize);
                assert_eq!(nearest.get(i, max), want, "pixel {i}, trial {trial}");
            }
        }
    }
}
