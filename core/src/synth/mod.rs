//! Synthetic footage with exact ground truth: a random body from the model's population performs
//! a procedural motion in front of one scaled-orthographic camera or N calibrated perspective
//! cameras; every frame comes with its matte and the exact track. Deterministic for a seed.

pub mod appearance;
pub mod motion;

use crate::camera::Camera;
use crate::model::{BodyModel, Pose, RestShape};
use crate::render;
use crate::track::{image::Gray, mask::Mask};
use crate::trackfile::{FrameTrack, Track, ViewFit};
use appearance::{Appearance, Region};
use motion::{Motion, MotionParams};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub motion: Motion,
    pub views: usize,
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    pub seed: u64,
    pub fps: f64,
    /// Matte edge noise amplitude in pixels (0: exact mattes).
    pub mask_noise: f64,
    pub motion_blur: bool,
    /// Standard deviation of additive sensor noise (0..1 intensity units).
    pub sensor_noise: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            motion: Motion::Walk,
            views: 1,
            frames: 48,
            width: 640,
            height: 360,
            seed: 1,
            fps: 25.0,
            mask_noise: 0.0,
            motion_blur: false,
            sensor_noise: 0.0,
        }
    }
}

/// One rendered frame of one view: 8-bit RGB and the 0/255 matte, rows top to bottom.
pub struct Rendered {
    pub rgb: Vec<u8>,
    pub mask: Vec<u8>,
}

pub struct Scene<'m> {
    model: &'m BodyModel,
    opts: SynthOptions,
    pub shape: Vec<f64>,
    pub motion: MotionParams,
    pub cameras: Vec<Camera>,
    backgrounds: Vec<Vec<[f32; 3]>>,
    appearance: Appearance,
    rest: RestShape,
    /// +1 if the mesh's triangles wind outward, −1 if inward.
    orientation: f64,
}

/// Ring radius and eye height of the multi-view studio (metres).
const RING_RADIUS: f64 = 4.5;
const EYE_HEIGHT: f64 = 0.3;

impl<'m> Scene<'m> {
    pub fn new(model: &'m BodyModel, opts: &SynthOptions) -> Result<Scene<'m>, String> {
        if opts.views == 0 || opts.frames == 0 || opts.width < 16 || opts.height < 16 {
            return Err("synth needs at least one view, one frame and 16×16 pixels".into());
        }
        let valid = opts.fps.is_finite()
            && opts.fps > 0.0
            && opts.mask_noise >= 0.0
            && opts.sensor_noise >= 0.0;
        if !valid {
            return Err("frame rate must be positive and noise amplitudes non-negative".into());
        }
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        let shape: Vec<f64> = (0..model.shape_count())
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut rng);
                z.clamp(-2.0, 2.0)
            })
            .collect();
        let (w, h) = (opts.width, opts.height);
        let size = [w as u32, h as u32];
        let duration = (opts.frames - 1) as f64 / opts.fps;
        let (cameras, room) = if opts.views == 1 {
            let scale = 0.78 * h as f64 / 1.9;
            let cam = Camera::ScaledOrthographic {
                scale,
                principal: [w as f64 / 2.0, 0.58 * h as f64],
                image_size: size,
            };
            (vec![cam], (w as f64 / (2.0 * scale) - 0.45).max(0.0))
        } else {
            let focal = 0.8 * h as f64 * RING_RADIUS / 2.0;
            let offset = 0.3;
            let cams = (0..opts.views)
                .map(|i| {
                    let a = offset + std::f64::consts::TAU * i as f64 / opts.views as f64;
                    let eye = [RING_RADIUS * a.sin(), EYE_HEIGHT, RING_RADIUS * a.cos()];
                    Camera::look_at(eye, [0.0, -0.05, 0.0], [0.0, 1.0, 0.0], focal, size)
                })
                .collect();
            (cams, 0.6)
        };
        let motion = MotionParams::sample(opts.motion, &mut rng, duration, room);
        let rest = model.rest_shape(&shape);
        let appearance = Appearance::new(model, &rest.vertices, &mut rng);
        let backgrounds = (0..opts.views)
            .map(|_| appearance::background(w, h, &mut rng))
            .collect();
        let signed: f64 = model
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| rest.vertices[i as usize].map(|v| v as f64));
                a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0])
            })
            .sum();
        Ok(Scene {
            model,
            opts: opts.clone(),
            shape,
            motion,
            cameras,
            backgrounds,
            appearance,
            rest,
            orientation: signed.signum(),
        })
    }

    /// File and track frame number of frame index i (1-based, like footage on disk).
    pub fn frame_number(i: usize) -> i64 {
        i as i64 + 1
    }

    pub fn pose(&self, i: usize) -> Pose {
        self.motion.pose(i as f64 / self.opts.fps)
    }

    /// The exact track of the clip.
    pub fn track(&self) -> Track {
        let mut t = Track::new(
            self.model.hash(),
            self.cameras.clone(),
            self.shape.clone(),
            self.opts.fps,
        );
        t.first_frame = Self::frame_number(0);
        t.last_frame = Self::frame_number(self.opts.frames - 1);
        t.frames = (0..self.opts.frames)
            .map(|i| FrameTrack {
                frame: Self::frame_number(i),
                pose: self.pose(i),
                views: vec![
                    ViewFit {
                        fit_error: 0.0,
                        confident: true,
                    };
                    self.cameras.len()
                ],
            })
            .collect();
        t
    }

    /// Shaded body over the background at time t in one view, and its visibility.
    fn shade(&self, pose: &Pose, view: usize) -> (Vec<[f32; 3]>, render::Visibility) {
        let cam = &self.cameras[view];
        let mut posed = Vec::new();
        self.model.pose_rest(pose, &self.rest, &mut posed);
        let uvz = render::project(cam, &posed);
        let vis = render::rasterize_view(cam, &uvz, &self.model.triangles);
        let normals = vertex_normals(&posed, &self.model.triangles, self.orientation);
        let mut img = self.backgrounds[view].clone();
        for (i, t) in vis.covered() {
            let tri = self.model.triangles[t as usize];
            let [b1, b2] = vis.bary(i).map(|b| b as f64);
            let w = [1.0 - b1 - b2, b1, b2];
            let lerp = |a: &dyn Fn(usize) -> [f64; 3]| {
                let mut o = [0.0; 3];
                for k in 0..3 {
                    let v = a(tri[k] as usize);
                    (0..3).for_each(|c| o[c] += w[k] * v[c]);
                }
                o
            };
            let p = lerp(&|v| self.rest.vertices[v].map(|x| x as f64));
            let n = lerp(&|v| normals[v]);
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-12);
            let main = (0..3).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap_or(0);
            let region: Region = self.appearance.region[tri[main] as usize];
            let c = appearance::shade(self.appearance.albedo(region, p), n.map(|x| x / len));
            img[i] = c.map(|v| v as f32);
        }
        (img, vis)
    }

    /// Every frame of a view as the tracker takes it: grey frames and their mattes.
    pub fn tracker_inputs(&self, view: usize) -> (Vec<Gray>, Vec<Mask>) {
        let (w, h) = (self.opts.width, self.opts.height);
        (0..self.opts.frames)
            .map(|i| {
                let r = self.render(i, view);
                (
                    Gray::from_rgb8(w, h, &r.rgb),
                    Mask::from_alpha(w, h, &r.mask),
                )
            })
            .unzip()
    }

    /// Render frame index i of a view.
    pub fn render(&self, i: usize, view: usize) -> Rendered {
        let t = i as f64 / self.opts.fps;
        let (mut img, vis) = self.shade(&self.motion.pose(t), view);
        if self.opts.motion_blur {
            // Average five instants over a half-frame shutter centred on the frame time.
            let shutter = 0.5 / self.opts.fps;
            let subs = [-0.5, -0.25, 0.25, 0.5];
            for s in subs {
                let (sub, _) = self.shade(&self.motion.pose(t + s * shutter), view);
                img.iter_mut().zip(sub).for_each(|(a, b)| {
                    (0..3).for_each(|c| a[c] += b[c]);
                });
            }
            let n = (subs.len() + 1) as f32;
            img.iter_mut()
                .for_each(|a| a.iter_mut().for_each(|v| *v /= n));
        }
        let frame_seed = self.opts.seed ^ ((i as u64 + 1) << 20) ^ (view as u64 + 1);
        let mut rng = ChaCha8Rng::seed_from_u64(frame_seed);
        let noise = Normal::new(0.0, self.opts.sensor_noise.max(1e-12)).expect("valid normal");
        let rgb = img
            .iter()
            .flat_map(|p| *p)
            .map(|v| {
                let n = if self.opts.sensor_noise > 0.0 {
                    noise.sample(&mut rng)
                } else {
                    0.0
                };
                ((v as f64 + n).clamp(0.0, 1.0) * 255.0).round() as u8
            })
            .collect();
        let mask = if self.opts.mask_noise > 0.0 {
            noisy_mask(
                &vis.mask(),
                self.opts.width,
                self.opts.height,
                self.opts.mask_noise,
                frame_seed,
            )
        } else {
            vis.mask()
        };
        Rendered { rgb, mask }
    }
}

/// Area-weighted vertex normals, pointing out of the body.
fn vertex_normals(v: &[[f32; 3]], triangles: &[[u32; 3]], orientation: f64) -> Vec<[f64; 3]> {
    let mut n = vec![[0.0f64; 3]; v.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| v[i as usize].map(|x| x as f64));
        let (e1, e2) = (
            [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
            [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
        );
        let f = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for &i in t {
            (0..3).for_each(|k| n[i as usize][k] += orientation * f[k]);
        }
    }
    n
}

/// A matte with realistic edge errors: the exact matte is box-blurred over about `amp` pixels
/// and re-thresholded against smooth spatial noise plus a per-frame bias, so edges erode,
/// dilate and go blobby by up to about `amp` pixels.
pub fn noisy_mask(mask: &[u8], w: usize, h: usize, amp: f64, seed: u64) -> Vec<u8> {
    let r = amp.ceil().max(1.0) as usize;
    let blur_rows = |src: &[f32]| -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r).min(w - 1));
                let s: f32 = src[y * w + x0..=y * w + x1].iter().sum();
                out[y * w + x] = s / (2 * r + 1) as f32;
            }
        }
        out
    };
    let transpose = |src: &[f32], w: usize, h: usize| -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                out[x * h + y] = src[y * w + x];
            }
        }
        out
    };
    let m: Vec<f32> = mask
        .iter()
        .map(|&v| if v != 0 { 1.0 } else { 0.0 })
        .collect();
    let rows = blur_rows(&m);
    // Blur columns by blurring the transposed image's rows.
    let t = transpose(&rows, w, h);
    let mut cols = vec![0.0; t.len()];
    for x in 0..w {
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r).min(h - 1));
            let s: f32 = t[x * h + y0..=x * h + y1].iter().sum();
            cols[x * h + y] = s / (2 * r + 1) as f32;
        }
    }
    let blurred = transpose(&cols, h, w);
    let bias = 0.2 * (appearance::hash01(seed as i64, 7, 7, seed) - 0.5);
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let n = appearance::value_noise(x / 9.0, y / 9.0, seed) - 0.5;
            let threshold = 0.5 + 0.8 * n + bias;
            if (blurred[i] as f64) > threshold.clamp(0.05, 0.95) {
                255
            } else {
                0
            }
        })
        .collect()
}
