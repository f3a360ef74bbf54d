//! How synthetic actors and sets look: clothing and skin with procedural patterns fixed to the
//! body surface (evaluated at the rest-pose position, so KLT finds corners that move with the
//! body), Lambert shading so limbs in front of the torso stand out, and backgrounds with texture
//! and long straight lines (to measure how much a reshape bends the background).

use crate::model::skeleton::joint;
use crate::model::BodyModel;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    Skin,
    Shirt,
    Trousers,
    Shoes,
}

/// Integer hash → [0, 1).
pub fn hash01(a: i64, b: i64, c: i64, seed: u64) -> f64 {
    let mut h = seed ^ 0x9e37_79b9_7f4a_7c15;
    for v in [a, b, c] {
        h ^= v as u64;
        h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h ^= h >> 31;
    }
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1) with unit feature size.
pub fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (ix, iy) = (x.floor(), y.floor());
    let (fx, fy) = (x - ix, y - iy);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let h = |dx: i64, dy: i64| hash01(ix as i64 + dx, iy as i64 + dy, 0, seed);
    let top = h(0, 0) * (1.0 - sx) + h(1, 0) * sx;
    let bottom = h(0, 1) * (1.0 - sx) + h(1, 1) * sx;
    top * (1.0 - sy) + bottom * sy
}

pub struct Appearance {
    pub region: Vec<Region>,
    seed: u64,
    skin: [f64; 3],
    shirt: [[f64; 3]; 2],
    trousers: [[f64; 3]; 2],
    /// Pattern cell sizes (metres).
    shirt_cell: f64,
    trousers_cell: f64,
}

fn colour(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> [f64; 3] {
    [0, 1, 2].map(|_| rng.gen_range(lo..hi))
}

impl Appearance {
    /// Regions by the vertex's dominant joint: head, neck, forearms and hands are skin; the
    /// torso and upper arms wear a shirt down to the waist; hips and legs trousers; feet shoes.
    pub fn new(model: &BodyModel, rest: &[[f32; 3]], rng: &mut ChaCha8Rng) -> Appearance {
        let waist_y = rest[model.landmarks.waist_vertex as usize][1];
        let region = (0..model.vertex_count)
            .map(|v| match model.skin.dominant_joint(v) {
                joint::HEAD | joint::NECK | joint::L_ELBOW | joint::R_ELBOW => Region::Skin,
                joint::L_ANKLE | joint::R_ANKLE => Region::Shoes,
                joint::L_HIP | joint::R_HIP | joint::L_KNEE | joint::R_KNEE => Region::Trousers,
                _ if rest[v][1] < waist_y => Region::Trousers,
                _ => Region::Shirt,
            })
            .collect();
        let tone = rng.gen_range(0.25..0.95);
        Appearance {
            region,
            seed: rng.gen(),
            skin: [0.45 + 0.45 * tone, 0.3 + 0.4 * tone, 0.22 + 0.33 * tone],
            shirt: [colour(rng, 0.15, 0.95), colour(rng, 0.05, 0.6)],
            trousers: [colour(rng, 0.05, 0.45), colour(rng, 0.3, 0.7)],
            shirt_cell: rng.gen_range(0.04..0.07),
            trousers_cell: rng.gen_range(0.06..0.09),
        }
    }

    /// Surface colour at a rest-pose point of a region.
    pub fn albedo(&self, region: Region, p: [f64; 3]) -> [f64; 3] {
        let checker = |cell: f64, pair: &[[f64; 3]; 2]| {
            let c = p.map(|v| (v / cell).floor() as i64);
            let k = ((c[0] + c[1] + c[2]).rem_euclid(2)) as usize;
            let jitter = 0.75 + 0.5 * hash01(c[0], c[1], c[2], self.seed);
            pair[k].map(|v| (v * jitter).min(1.0))
        };
        match region {
            Region::Shirt => checker(self.shirt_cell, &self.shirt),
            Region::Trousers => checker(self.trousers_cell, &self.trousers),
            Region::Skin => {
                let n = 0.9 + 0.2 * value_noise(p[0] * 60.0 + p[2] * 40.0, p[1] * 60.0, self.seed);
                self.skin.map(|v| (v * n).min(1.0))
            }
            Region::Shoes => [0.12, 0.1, 0.1],
        }
    }
}

/// Light direction (towards the light) and ambient share of the shading.
pub const LIGHT: [f64; 3] = [0.37, 0.65, 0.66];
pub const AMBIENT: f64 = 0.35;

/// Lambert shading of an albedo with unit normal n.
pub fn shade(albedo: [f64; 3], n: [f64; 3]) -> [f64; 3] {
    let d = (n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2]).max(0.0);
    albedo.map(|a| a * (AMBIENT + (1.0 - AMBIENT) * d))
}

/// A background: textured wall colour with long straight dark lines across the whole frame
/// (horizontal and vertical), linear RGB in 0..1, rows top to bottom.
pub fn background(width: usize, height: usize, rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    let base = colour(rng, 0.35, 0.8);
    let seed: u64 = rng.gen();
    let rows: Vec<f64> = (0..3)
        .map(|_| rng.gen_range(0.08..0.92) * height as f64)
        .collect();
    let cols: Vec<f64> = (0..4)
        .map(|_| rng.gen_range(0.05..0.95) * width as f64)
        .collect();
    let mut img = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let (fx, fy) = (x as f64, y as f64);
            let n = 0.7 * value_noise(fx / 23.0, fy / 23.0, seed)
                + 0.3 * value_noise(fx / 5.0, fy / 5.0, seed ^ 1);
            let on_line = rows.iter().any(|r| (fy + 0.5 - r).abs() < 1.0)
                || cols.iter().any(|c| (fx + 0.5 - c).abs() < 1.0);
            let k = if on_line { 0.15 } else { 0.7 + 0.5 * n };
            img.push(base.map(|b| (b * k).min(1.0) as f32));
        }
    }
    img
}
