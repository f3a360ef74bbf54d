//! Synthetic test clips: rendered frames, their exact track written to a file, and host images.

use crate::host::{Depth, Img};
use bodyreshape_core::model::BodyModel;
use bodyreshape_core::synth::{Scene, SynthOptions};
use bodyreshape_core::trackfile::Track;
use std::path::PathBuf;
use std::sync::OnceLock;

/// The committed body model.
pub fn model() -> &'static BodyModel {
    static M: OnceLock<BodyModel> = OnceLock::new();
    M.get_or_init(|| {
        BodyModel::load(&bundle::workspace_root().join("resources/body-model.brm")).expect("model")
    })
}

/// A rendered clip (one view) with its true track on disk.
pub struct Clip {
    pub width: usize,
    pub height: usize,
    /// RGB8 top-down frames (index i is frame `Scene::frame_number(i)`).
    pub rgb: Vec<Vec<u8>>,
    /// 0/255 mattes.
    pub mask: Vec<Vec<u8>>,
    pub track: Track,
    pub track_path: PathBuf,
    /// The track view (camera) these frames show.
    pub view: usize,
}

/// Render `frames` frames of a `width`×`height` walk and write the track to a unique file.
pub fn clip(name: &str, width: usize, height: usize, frames: usize) -> Clip {
    let opts = SynthOptions {
        frames,
        width,
        height,
        ..SynthOptions::default()
    };
    views(name, &opts).swap_remove(0)
}

/// Every view of the synthetic scene `opts` (`opts.views` calibrated cameras), sharing one
/// track file.
pub fn views(name: &str, opts: &SynthOptions) -> Vec<Clip> {
    let scene = Scene::new(model(), opts).expect("scene");
    let track = scene.track();
    let track_path = temp_dir().join(format!("{name}.brtrack"));
    track.write(&track_path).expect("write track");
    (0..opts.views)
        .map(|view| {
            let (mut rgb, mut mask) = (Vec::new(), Vec::new());
            for i in 0..opts.frames {
                let r = scene.render(i, view);
                rgb.push(r.rgb);
                mask.push(r.mask);
            }
            Clip {
                width: opts.width,
                height: opts.height,
                rgb,
                mask,
                track: track.clone(),
                track_path: track_path.clone(),
                view,
            }
        })
        .collect()
}

/// A per-process scratch directory.
pub fn temp_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("bodyreshape-tests-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

impl Clip {
    /// Frame `i` as an OFX image (rows bottom-up, y up): RGBA (alpha = 1), RGB or Alpha
    /// (the matte).
    pub fn image(&self, i: usize, depth: Depth, components: usize) -> Img {
        let (w, h) = (self.width, self.height);
        let mut img = Img::new(Depth::F32, components, [0, 0, w as i32, h as i32]);
        for y in 0..h {
            let v = h - 1 - y;
            for x in 0..w {
                let p = v * w + x;
                if components == 1 {
                    img.set(x as i32, y as i32, 0, self.mask[i][p] as f32 / 255.0);
                    continue;
                }
                for c in 0..3 {
                    img.set(x as i32, y as i32, c, self.rgb[i][p * 3 + c] as f32 / 255.0);
                }
                if components == 4 {
                    img.set(x as i32, y as i32, 3, 1.0);
                }
            }
        }
        img.convert(depth)
    }

    /// Frame `i` as premultiplied RGBA whose alpha is the matte (a keyed plate).
    pub fn keyed(&self, i: usize, depth: Depth) -> Img {
        let mut img = self.image(i, Depth::F32, 4);
        let m = self.image(i, Depth::F32, 1);
        for y in 0..self.height as i32 {
            for x in 0..self.width as i32 {
                let a = m.get(x, y, 0);
                for c in 0..3 {
                    img.set(x, y, c, img.get(x, y, c) * a);
                }
                img.set(x, y, 3, a);
            }
        }
        img.convert(depth)
    }

    /// Full frame in canonical coordinates.
    pub fn rod(&self) -> [f64; 4] {
        [0.0, 0.0, self.width as f64, self.height as f64]
    }

    /// Pixel window of the whole frame at `scale`.
    pub fn window(&self, scale: f64) -> [i32; 4] {
        [
            0,
            0,
            (self.width as f64 * scale).ceil() as i32,
            (self.height as f64 * scale).ceil() as i32,
        ]
    }
}

/// Box-downscale an image by 2 (even sizes).
pub fn half(img: &Img) -> Img {
    let b = img.bounds;
    let nb = [b[0] / 2, b[1] / 2, b[2] / 2, b[3] / 2];
    let mut o = Img::new(img.depth, img.components, nb);
    for y in nb[1]..nb[3] {
        for x in nb[0]..nb[2] {
            for c in 0..img.components {
                let s = img.get(2 * x, 2 * y, c)
                    + img.get(2 * x + 1, 2 * y, c)
                    + img.get(2 * x, 2 * y + 1, c)
                    + img.get(2 * x + 1, 2 * y + 1, c);
                o.set(x, y, c, s / 4.0);
            }
        }
    }
    o
}

/// Largest absolute component difference (0..1 units) over the common bounds.
pub fn max_diff(a: &Img, b: &Img) -> f32 {
    assert_eq!(a.bounds, b.bounds);
    let mut m = 0.0f32;
    for y in a.bounds[1]..a.bounds[3] {
        for x in a.bounds[0]..a.bounds[2] {
            for c in 0..a.components {
                m = m.max((a.get(x, y, c) - b.get(x, y, c)).abs());
            }
        }
    }
    m
}
