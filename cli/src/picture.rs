//! The report picture: front and side silhouettes of the mean body and of ±2σ edits of several
//! attributes, rasterised orthographically (one row per attribute: −2σ, mean, +2σ, front then
//! side; the mean is drawn grey, the edits in the row's colour over the mean's outline).

use bodyreshape_core::model::{Attribute, BodyModel, Edit};
use image::{Rgb, RgbImage};

const TILE_W: u32 = 120;
const TILE_H: u32 = 220;
/// Metres per pixel: 2.2 m of height over the tile.
const SCALE: f64 = 2.2 / TILE_H as f64;

const ROWS: [(Attribute, [u8; 3]); 5] = [
    (Attribute::Height, [200, 60, 60]),
    (Attribute::Weight, [60, 140, 60]),
    (Attribute::WaistGirth, [60, 90, 200]),
    (Attribute::HipGirth, [170, 90, 180]),
    (Attribute::Muscularity, [210, 140, 40]),
];

/// Fill the body's orthographic silhouette into a tile; `axis` 0 projects onto x–y (front),
/// 2 onto z–y (side).
fn silhouette(model: &BodyModel, shape: &[f64], axis: usize) -> Vec<bool> {
    let rest = model.rest_shape(shape);
    let floor = rest.vertices.iter().map(|v| v[1]).fold(f32::MAX, f32::min) as f64;
    let to_px = |v: &[f32; 3]| {
        let h = if axis == 0 { v[0] } else { v[2] } as f64;
        [
            TILE_W as f64 / 2.0 + h / SCALE,
            TILE_H as f64 - 6.0 - (v[1] as f64 - floor) / SCALE,
        ]
    };
    let px: Vec<[f64; 2]> = rest.vertices.iter().map(to_px).collect();
    let mut mask = vec![false; (TILE_W * TILE_H) as usize];
    for t in &model.triangles {
        let [a, b, c] = t.map(|i| px[i as usize]);
        let (x0, x1) = (a[0].min(b[0]).min(c[0]), a[0].max(b[0]).max(c[0]));
        let (y0, y1) = (a[1].min(b[1]).min(c[1]), a[1].max(b[1]).max(c[1]));
        let edge = |p: [f64; 2], q: [f64; 2], x: f64, y: f64| {
            (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
        };
        let area = edge(a, b, c[0], c[1]);
        if area.abs() < 1e-12 {
            continue;
        }
        for y in (y0.floor().max(0.0) as u32)..=(y1.ceil().min((TILE_H - 1) as f64) as u32) {
            for x in (x0.floor().max(0.0) as u32)..=(x1.ceil().min((TILE_W - 1) as f64) as u32) {
                let (fx, fy) = (x as f64 + 0.5, y as f64 + 0.5);
                let w = [edge(b, c, fx, fy), edge(c, a, fx, fy), edge(a, b, fx, fy)];
                if w.iter().all(|&e| e * area >= 0.0) {
                    mask[(y * TILE_W + x) as usize] = true;
                }
            }
        }
    }
    mask
}

fn outline(mask: &[bool], x: u32, y: u32) -> bool {
    let at = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && x < TILE_W as i64
            && y < TILE_H as i64
            && mask[(y as u32 * TILE_W + x as u32) as usize]
    };
    let (x, y) = (x as i64, y as i64);
    at(x, y) && !(at(x - 1, y) && at(x + 1, y) && at(x, y - 1) && at(x, y + 1))
}

pub fn write_edit_sheet(model: &BodyModel, path: &std::path::Path) -> Result<(), String> {
    let m = model.shape_count();
    let mean = vec![0.0; m];
    let std = model.attributes.std_f();
    let mean_masks = [silhouette(model, &mean, 0), silhouette(model, &mean, 2)];
    let mut img = RgbImage::from_pixel(6 * TILE_W, ROWS.len() as u32 * TILE_H, Rgb([255; 3]));
    for (row, &(attr, colour)) in ROWS.iter().enumerate() {
        for (col, sign) in [-2.0, 0.0, 2.0].into_iter().enumerate() {
            let shape: Vec<f64> = if sign == 0.0 {
                mean.clone()
            } else {
                let e = Edit::single(attr, sign * std[attr.index()]);
                model.edit_linear(&e)
            };
            for (view, axis) in [0usize, 2].into_iter().enumerate() {
                let mask = silhouette(model, &shape, axis);
                let ox = (view as u32 * 3 + col as u32) * TILE_W;
                let oy = row as u32 * TILE_H;
                for y in 0..TILE_H {
                    for x in 0..TILE_W {
                        let i = (y * TILE_W + x) as usize;
                        let p = if outline(&mean_masks[view], x, y) && sign != 0.0 {
                            [40, 40, 40]
                        } else if mask[i] {
                            if sign == 0.0 {
                                [150, 150, 150]
                            } else {
                                colour
                            }
                        } else {
                            [255, 255, 255]
                        };
                        img.put_pixel(ox + x, oy + y, Rgb(p));
                    }
                }
            }
        }
    }
    img.save(path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}
