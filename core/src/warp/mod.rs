//! Moving-least-squares image warp (paper §5.2; Schaefer et al. 2006).
//!
//! Given deformation constraints s_i → t_i (projected model vertices in the
//! tracked and in the edited shape), the renderer needs, for every *output*
//! pixel, where to sample the *source* frame: a backward map. The forward MLS
//! map s → t has no closed-form inverse, so we evaluate MLS with the roles
//! swapped (constraints t_i → s_i). That map is interpolating (t_i ↦ s_i
//! exactly), as smooth as the forward one, and approximates its inverse; it
//! also needs no hole filling, unlike forward splatting.
//!
//! Pipeline: [`prepare`] validates the constraints into an [`MlsField`],
//! [`grid::NodeGrid`] evaluates it on a node lattice (k = 1 in exact mode),
//! [`resample`] interpolates the displacement per pixel and samples the
//! source. [`gpu`] runs the same steps in WGSL; [`Warper`] picks a backend
//! and falls back to the CPU.

pub mod grid;
pub mod image;
pub mod mls;
pub mod protect;
pub mod resample;
pub mod synth;

#[cfg(feature = "gpu")]
pub mod gpu;

use self::grid::{NodeGrid, RowCache};
use self::image::{ImageView, ImageViewMut, Sample};
pub use self::mls::{FieldKind, MlsField};
use rayon::prelude::*;
use std::fmt;

/// Default grid spacing in pixels (at render scale 1). Chosen from the
/// measured grid-vs-exact deviation on the synthetic 1080p body scenes
/// (`grid_deviation` test; with refinement): k = 8 gives ≤ 0.15 px without
/// and ≤ 0.24 px with background protection, all three variants; k = 12
/// already exceeds 0.25 px with protection, while k = 4 and 6 cost more
/// without being needed.
pub const DEFAULT_GRID_K: u32 = 8;

/// Coordinates beyond this magnitude (px) are rejected as out of range.
pub const MAX_COORD: f32 = 1.0e7;

/// Half-open pixel rectangle `[x0, x1) × [y0, y1)` (OFX `OfxRectI`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Rect {
    /// Left.
    pub x0: i32,
    /// Bottom (first row).
    pub y0: i32,
    /// Right, exclusive.
    pub x1: i32,
    /// Top, exclusive.
    pub y1: i32,
}

impl Rect {
    /// `[x0, x1) × [y0, y1)`.
    pub const fn new(x0: i32, y0: i32, x1: i32, y1: i32) -> Self {
        Self { x0, y0, x1, y1 }
    }
    /// Width in pixels (0 if empty).
    #[inline(always)]
    pub fn width(&self) -> usize {
        (self.x1 - self.x0).max(0) as usize
    }
    /// Height in pixels (0 if empty).
    #[inline(always)]
    pub fn height(&self) -> usize {
        (self.y1 - self.y0).max(0) as usize
    }
    /// No pixels.
    pub fn is_empty(&self) -> bool {
        self.x1 <= self.x0 || self.y1 <= self.y0
    }
    /// `other` lies inside `self`.
    pub fn contains(&self, other: &Rect) -> bool {
        other.x0 >= self.x0 && other.y0 >= self.y0 && other.x1 <= self.x1 && other.y1 <= self.y1
    }
}

/// MLS transform class (Schaefer et al. §2.1–2.3).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Mls {
    /// Affine: may shear and scale non-uniformly.
    Affine,
    /// Similarity: rotation and uniform scale.
    Similarity,
    /// Rigid: rotation only; least distortion (default).
    #[default]
    Rigid,
}

/// Where MLS is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quality {
    /// At lattice nodes every `k` px, bilinear displacement in between.
    Grid {
        /// Node spacing in px at render scale 1 (scaled with it, ≥ 1).
        k: u32,
    },
    /// At every pixel.
    Exact,
}

impl Default for Quality {
    fn default() -> Self {
        Quality::Grid { k: DEFAULT_GRID_K }
    }
}

/// Source reconstruction filter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Filter {
    /// 2×2 taps (default).
    #[default]
    Bilinear,
    /// 4×4 Catmull-Rom taps.
    Bicubic,
}

/// Warp settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WarpParams {
    /// Transform class.
    pub variant: Mls,
    /// Grid or exact evaluation.
    pub quality: Quality,
    /// Resampling filter.
    pub filter: Filter,
    /// Weight exponent α in w = 1/|x − p|^(2α) (paper: 1).
    pub alpha: f32,
    /// OFX render scale: constraints (full-resolution px) are multiplied by it.
    pub render_scale: [f32; 2],
}

impl Default for WarpParams {
    fn default() -> Self {
        Self {
            variant: Mls::Rigid,
            quality: Quality::default(),
            filter: Filter::Bilinear,
            alpha: 1.0,
            render_scale: [1.0, 1.0],
        }
    }
}

impl WarpParams {
    /// Node spacing actually used at this render scale (1 in exact mode).
    pub fn grid_k(&self) -> u32 {
        match self.quality {
            Quality::Exact => 1,
            Quality::Grid { k } => {
                let s = self.render_scale[0].max(self.render_scale[1]).min(1.0);
                ((k as f32 * s).round() as u32).max(1)
            }
        }
    }
}

/// Deformation constraints in full-resolution pixel coordinates: `src[i]`
/// (tracked shape) moves to `dst[i]` (edited shape).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Constraints {
    /// Points in the source frame (s_i).
    pub src: Vec<[f32; 2]>,
    /// Where they go in the output (t_i).
    pub dst: Vec<[f32; 2]>,
}

impl Constraints {
    /// These constraints plus zero-displacement `anchors` (see [`protect`]).
    pub fn with_anchors(&self, anchors: &[[f32; 2]]) -> Constraints {
        let mut c = self.clone();
        c.src.extend_from_slice(anchors);
        c.dst.extend_from_slice(anchors);
        c
    }
}

/// Why a warp was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum WarpError {
    /// `src` and `dst` have different lengths.
    LengthMismatch {
        /// `src.len()`.
        src: usize,
        /// `dst.len()`.
        dst: usize,
    },
    /// Constraint `index` has a NaN or infinite coordinate.
    NonFinite {
        /// Offending constraint.
        index: usize,
    },
    /// Constraint `index` lies beyond ±[`MAX_COORD`] px.
    OutOfRange {
        /// Offending constraint.
        index: usize,
    },
    /// Constraints `first` and `second` sit at the same output point but ask
    /// for different source points.
    Conflicting {
        /// Earlier constraint.
        first: usize,
        /// Later constraint.
        second: usize,
    },
    /// Affine MLS needs three non-collinear constraints.
    CollinearAffine,
    /// A parameter is out of its domain.
    Param(&'static str),
    /// An image view is malformed or does not fit the request.
    Image(&'static str),
    /// The GPU backend failed (no adapter, device lost, ...).
    Gpu(String),
}

impl fmt::Display for WarpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WarpError::LengthMismatch { src, dst } => {
                write!(
                    f,
                    "constraint lists differ in length: {src} sources, {dst} targets"
                )
            }
            WarpError::NonFinite { index } => {
                write!(f, "constraint {index} has a non-finite coordinate")
            }
            WarpError::OutOfRange { index } => {
                write!(f, "constraint {index} lies beyond ±{MAX_COORD} px")
            }
            WarpError::Conflicting { first, second } => write!(
                f,
                "constraints {first} and {second} share a target point but differ in source point"
            ),
            WarpError::CollinearAffine => {
                write!(
                    f,
                    "affine MLS needs at least three non-collinear constraints"
                )
            }
            WarpError::Param(what) => write!(f, "invalid warp parameter: {what}"),
            WarpError::Image(what) => write!(f, "invalid image: {what}"),
            WarpError::Gpu(what) => write!(f, "GPU warp failed: {what}"),
        }
    }
}

impl std::error::Error for WarpError {}

/// Validate `params` and `constraints` into the backward MLS field at the
/// render scale: positions t_i·scale, displacements (s_i − t_i)·scale.
/// Exact duplicates are merged; 0 constraints give the identity and 1 a
/// translation.
pub fn prepare(params: &WarpParams, constraints: &Constraints) -> Result<MlsField, WarpError> {
    if !(params.alpha > 0.0 && params.alpha <= 8.0) {
        return Err(WarpError::Param("alpha must be in (0, 8]"));
    }
    let [sx, sy] = params.render_scale;
    if !(sx > 0.0 && sy > 0.0 && sx.is_finite() && sy.is_finite()) {
        return Err(WarpError::Param("render scale must be positive and finite"));
    }
    if let Quality::Grid { k } = params.quality {
        if !(1..=1024).contains(&k) {
            return Err(WarpError::Param("grid spacing k must be in 1..=1024"));
        }
    }
    let (s, t) = (&constraints.src, &constraints.dst);
    if s.len() != t.len() {
        return Err(WarpError::LengthMismatch {
            src: s.len(),
            dst: t.len(),
        });
    }
    for (index, (a, b)) in s.iter().zip(t).enumerate() {
        let all = [a[0], a[1], b[0], b[1]];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(WarpError::NonFinite { index });
        }
        if all.iter().any(|v| v.abs() > MAX_COORD) {
            return Err(WarpError::OutOfRange { index });
        }
    }
    // Backward map: position t_i, displacement s_i − t_i (scaled).
    let pts: Vec<[f32; 4]> = s
        .iter()
        .zip(t)
        .map(|(a, b)| [b[0] * sx, b[1] * sy, (a[0] - b[0]) * sx, (a[1] - b[1]) * sy])
        .collect();
    let mut order: Vec<usize> = (0..pts.len()).collect();
    order.sort_by(|&i, &j| {
        (pts[i][0], pts[i][1], i)
            .partial_cmp(&(pts[j][0], pts[j][1], j))
            .expect("finite")
    });
    let mut keep = vec![true; pts.len()];
    for w in order.windows(2) {
        let (a, b) = (&pts[w[0]], &pts[w[1]]);
        if a[0] == b[0] && a[1] == b[1] {
            if a[2] != b[2] || a[3] != b[3] {
                return Err(WarpError::Conflicting {
                    first: w[0].min(w[1]),
                    second: w[0].max(w[1]),
                });
            }
            keep[w[1]] = false;
        }
    }
    let points: Vec<[f32; 4]> = pts
        .into_iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(p))
        .collect();
    let kind = match points.len() {
        0 => FieldKind::Identity,
        1 => FieldKind::Translation,
        _ => {
            if params.variant == Mls::Affine && collinear(&points) {
                return Err(WarpError::CollinearAffine);
            }
            FieldKind::Mls(params.variant)
        }
    };
    Ok(MlsField {
        kind,
        alpha: params.alpha,
        points,
    })
}

/// All positions on one line (relative test on the covariance, in f64).
fn collinear(points: &[[f32; 4]]) -> bool {
    let n = points.len() as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |(x, y), p| {
        (x + p[0] as f64 / n, y + p[1] as f64 / n)
    });
    let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p[0] as f64 - mx, p[1] as f64 - my);
        xx += dx * dx;
        xy += dx * dy;
        yy += dy * dy;
    }
    xx * yy - xy * xy <= 1e-9 * (xx + yy) * (xx + yy)
}

/// Check that source and destination agree on components and that the
/// render window lies inside the destination.
fn check_views(src: image::Layout, dst: image::Layout, window: Rect) -> Result<(), WarpError> {
    if src.components != dst.components {
        return Err(WarpError::Image(
            "source and destination component counts differ",
        ));
    }
    if window.is_empty() {
        return Err(WarpError::Image("empty render window"));
    }
    if !dst.bounds.contains(&window) {
        return Err(WarpError::Image(
            "render window not inside the destination bounds",
        ));
    }
    Ok(())
}

/// Warp `src` into `dst` over `window` on the CPU (rows in parallel).
pub fn warp_cpu<T: Sample>(
    params: &WarpParams,
    constraints: &Constraints,
    src: &ImageView<T>,
    dst: &mut ImageViewMut<T>,
    window: Rect,
) -> Result<(), WarpError> {
    let field = prepare(params, constraints)?;
    check_views(src.layout(), dst.layout(), window)?;
    let grid = NodeGrid::build(&field, window, params.grid_k());
    match src.components() {
        1 => render_any::<T, 1>(params.filter, &grid, src, dst, window),
        3 => render_any::<T, 3>(params.filter, &grid, src, dst, window),
        _ => render_any::<T, 4>(params.filter, &grid, src, dst, window),
    }
    Ok(())
}

/// f32 frames are sampled in place; integer frames from a packed f32 copy
/// (same values as converting each tap, but the taps then vectorise: about
/// 2× faster for 8-bit RGB).
fn render_any<T: Sample, const C: usize>(
    filter: Filter,
    grid: &NodeGrid,
    src: &ImageView<T>,
    dst: &mut ImageViewMut<T>,
    window: Rect,
) {
    if T::FLOAT {
        render::<T, T, C>(filter, grid, src, dst, window);
    } else {
        let wide = src.to_f32();
        let view = ImageView::packed(&wide, src.bounds(), C).expect("same geometry as the source");
        render::<f32, T, C>(filter, grid, &view, dst, window);
    }
}

fn render<S: Sample, T: Sample, const C: usize>(
    filter: Filter,
    grid: &NodeGrid,
    src: &ImageView<S>,
    dst: &mut ImageViewMut<T>,
    window: Rect,
) {
    dst.rows_mut(window).into_par_iter().for_each_init(
        || (RowCache::default(), Vec::new()),
        |(cache, disp), (y, row)| {
            grid.row(y, window.x0, window.x1, cache, disp);
            resample::render_row::<S, T, C>(src, filter, disp, y, window.x0, row);
        },
    );
}

/// Which backend a [`Warper`] should use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    /// A hardware GPU if one is found, else the CPU (with a log line): a software Vulkan
    /// device such as lavapipe is slower than the CPU backend.
    #[default]
    Auto,
    /// Any Vulkan adapter, software ones included, or an error from [`Warper::new`].
    Gpu,
    /// CPU only.
    Cpu,
}

/// Backend facade: holds the GPU context across frames and falls back to
/// the CPU, with a log line on stderr, when the GPU is missing or fails.
pub struct Warper {
    #[cfg(feature = "gpu")]
    gpu: Option<gpu::GpuWarper>,
}

impl Warper {
    /// Create a warper; only [`Backend::Gpu`] can fail (no adapter).
    pub fn new(backend: Backend) -> Result<Self, WarpError> {
        #[cfg(feature = "gpu")]
        {
            let gpu = match backend {
                Backend::Cpu => None,
                Backend::Gpu => Some(gpu::GpuWarper::new(true)?),
                Backend::Auto => match gpu::GpuWarper::new(false) {
                    Ok(g) => Some(g),
                    Err(e) => {
                        eprintln!("bodyreshape warp: {e}; using the CPU backend");
                        None
                    }
                },
            };
            Ok(Self { gpu })
        }
        #[cfg(not(feature = "gpu"))]
        match backend {
            Backend::Gpu => Err(WarpError::Gpu("built without the `gpu` feature".into())),
            _ => Ok(Self {}),
        }
    }

    /// Name of the device in use: the GPU adapter or `"cpu"`.
    pub fn device_name(&self) -> String {
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            return g.adapter_name().to_string();
        }
        "cpu".to_string()
    }

    /// Destroy the GPU device as a driver reset would; the next warp logs
    /// and falls back to the CPU. Exercises the device-lost path.
    pub fn lose_device(&self) {
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            g.destroy_device();
        }
    }

    /// Warp with the current backend. Input errors are returned; a GPU
    /// failure drops the GPU context, logs, and renders on the CPU.
    pub fn warp<T: Sample>(
        &mut self,
        params: &WarpParams,
        constraints: &Constraints,
        src: &ImageView<T>,
        dst: &mut ImageViewMut<T>,
        window: Rect,
    ) -> Result<(), WarpError> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            match g.warp(params, constraints, src, dst, window) {
                Err(WarpError::Gpu(e)) => {
                    eprintln!(
                        "bodyreshape warp: GPU failed ({e}); falling back to the CPU backend"
                    );
                    self.gpu = None;
                }
                r => return r,
            }
        }
        warp_cpu(params, constraints, src, dst, window)
    }
}
