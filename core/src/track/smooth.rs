//! Temporal smoothing of a pose track, so the warp does not jitter with per-frame fitting noise:
//! a zero-phase Gaussian filter over each run of consecutive tracked frames.
//!
//! Each frame's value is a Gaussian-weighted local quadratic fit over ±3σ frames ([`kernel`]),
//! one-sided at the ends of the run. It has no phase lag and reproduces motion of constant
//! acceleration exactly, at the ends too. The root rotation is filtered as
//! rotation vectors relative to the frame's own rotation (a steady turn is linear there, and a
//! full turn does not wrap); every other DOF (translations, Euler and hinge angles) is filtered
//! component-wise and kept within its joint range (the quadratic's weights are not all
//! positive). The shape Λ is constant over a track and untouched.
//!
//! Frames the user pinned are held: they keep their poses, and the filter of the frames around
//! them passes through those poses (see [`HELD_WEIGHT`]), so smoothing never undoes a pin.

use crate::model::skeleton::DofKind;
use crate::model::{Pose, DOFS};
use crate::trackfile::Track;
use nalgebra::{UnitQuaternion, Vector3};

/// Default σ (frames) of the tracker's smoothing (`TrackOptions::smoothing`, which refits the
/// frames between this filter and a lighter one) and of `bodyreshape smooth`. This filter
/// alone, against the local line at σ = 1 that it replaced, on 42 synthetic clips (walk /
/// jog / turn, seeds 1–14, 1.5 px matte noise): mean joint error 1.133 → 1.106 % of the
/// height, IoU against the true silhouette 0.908 → 0.918, error jitter 1.476 → 1.466 px; on
/// 21 others (seeds 15–21) 1.254 → 1.234 %, 0.921 → 0.928, 1.433 → 1.418 px. σ = 1.5 fits
/// closer (1.089 %, 0.924) but jitters more (1.511 px).
pub const DEFAULT_SMOOTHING: f64 = 1.75;

/// Whether σ = `sigma` smooths at all (0, negative and NaN do not).
pub fn smooths(sigma: f64) -> bool {
    sigma > 0.0
}

/// Smooth the poses of `track` with a Gaussian of `sigma` frames (0 leaves them as they are).
pub fn smooth_track(track: &mut Track, sigma: f64) {
    smooth_frames(track, i64::MIN..=i64::MAX, sigma);
}

/// Weight of a held (pinned) frame in the local fits around it, against 1 for the others: the
/// filtered track passes through its pose to within a few thousandths of the neighbours'
/// differences from it. Unheld, the filter took a pinned tennis frame's legs back towards its
/// neighbours' (a lunge the pins had spread, crossed again: its IoU against the mask 0.67
/// unsmoothed, 0.56 smoothed).
const HELD_WEIGHT: f64 = 1000.0;

/// Smooth the poses of the frames of `track` in `range` (a re-tracked part), from those
/// frames only; the others keep theirs. Pinned frames are held.
pub fn smooth_frames(track: &mut Track, range: std::ops::RangeInclusive<i64>, sigma: f64) {
    if !smooths(sigma) {
        return;
    }
    let n = track.frames.len();
    let inside: Vec<bool> = track
        .frames
        .iter()
        .map(|f| range.contains(&f.frame))
        .collect();
    let mut start = 0;
    while start < n {
        if !inside[start] {
            start += 1;
            continue;
        }
        let mut end = start + 1;
        while end < n && inside[end] && track.frames[end].frame == track.frames[end - 1].frame + 1 {
            end += 1;
        }
        let poses: Vec<Pose> = track.frames[start..end].iter().map(|f| f.pose).collect();
        let held: Vec<bool> = track.frames[start..end]
            .iter()
            .map(|f| track.pins.iter().any(|p| p.frame == f.frame))
            .collect();
        for (f, p) in track.frames[start..end]
            .iter_mut()
            .zip(smooth_run(&poses, sigma, &held))
        {
            f.pose = p;
        }
        start = end;
    }
}

/// Root rotation-vector DOF indices (x, y, z).
fn root_rotation() -> [usize; 3] {
    let mut r = [0; 3];
    for (i, d) in DOFS.iter().enumerate() {
        if let DofKind::RootRotation(axis) = d.kind {
            r[axis] = i;
        }
    }
    r
}

/// Weights `c` of the Gaussian-weighted local quadratic fit at frame `t` of a run of `n`
/// frames: the smoothed value is Σ_s c_s p(s) over `lo..lo + c.len()`.
///
/// Weighted least squares of p(s) ≈ a₀ + a₁ u + a₂ u² (u = s − t) with w_s = exp(−u²/2σ²)
/// over |u| ≤ 3σ, evaluated at t (= a₀): c_s = w_s (b₀ + b₁ u + b₂ u²), where b is the first
/// column of M⁻¹, M_ij = Σ w u^(i+j), each w_s further multiplied by `weight(s)`. The
/// quadratic term keeps a motion's curvature, which a local average or a local line
/// flattens: a gait's swing loses amplitude under those (14 synthetic 48-frame jogs' IoU
/// against the true silhouette: 0.928 unsmoothed, 0.871 with the local line at σ = 1, 0.894
/// with this at the default σ). At the ends the window is one-sided and the fit
/// extrapolates, still without lag (a local line at the ends only was worse: 42 clips
/// 1.106 → 1.138 %, error jitter 1.466 → 1.618 px). Windows of fewer than three frames fall
/// back to a line or an average.
fn kernel(t: usize, n: usize, sigma: f64, weight: impl Fn(usize) -> f64) -> (usize, Vec<f64>) {
    let radius = (3.0 * sigma).ceil() as usize;
    let (lo, hi) = (
        t.saturating_sub(radius),
        t.saturating_add(radius).min(n - 1),
    );
    let taps: Vec<(f64, f64)> = (lo..=hi)
        .map(|s| {
            let u = s as f64 - t as f64;
            (u, weight(s) * (-0.5 * (u / sigma).powi(2)).exp())
        })
        .collect();
    let m = |k: i32| taps.iter().map(|(u, w)| w * u.powi(k)).sum::<f64>();
    let degree = taps.len().min(3) - 1;
    let moments = nalgebra::Matrix3::from_fn(|i, j| {
        if i.max(j) <= degree {
            m((i + j) as i32)
        } else {
            f64::from(u8::from(i == j))
        }
    });
    let b = moments
        .try_inverse()
        .map(|inv| inv.column(0).into_owned())
        .unwrap_or_else(|| nalgebra::Vector3::new(1.0 / m(0), 0.0, 0.0));
    let c = taps
        .iter()
        .map(|(u, w)| w * (b[0] + b[1] * u + b[2] * u * u))
        .collect();
    (lo, c)
}

/// One run of consecutive poses, smoothed, with the frames marked in `held` (none where it is
/// empty) held: kept as they are, and passed through by the filter around them.
pub fn smooth_run(poses: &[Pose], sigma: f64, held: &[bool]) -> Vec<Pose> {
    smooth_run_at(poses, |_| sigma, held)
}

/// [`smooth_run`] with σ chosen per frame: frame t's local fit is at `sigma(t)`; a frame at
/// σ = 0 keeps its pose.
pub fn smooth_run_at(poses: &[Pose], sigma: impl Fn(usize) -> f64, held: &[bool]) -> Vec<Pose> {
    let n = poses.len();
    let is_held = |s: usize| held.get(s).copied().unwrap_or(false);
    let rot = root_rotation();
    let root = |p: &Pose| Vector3::new(p.0[rot[0]], p.0[rot[1]], p.0[rot[2]]);
    let quats: Vec<UnitQuaternion<f64>> = poses
        .iter()
        .map(|p| UnitQuaternion::from_scaled_axis(root(p)))
        .collect();
    (0..n)
        .map(|t| {
            let sigma = sigma(t);
            if is_held(t) || !smooths(sigma) {
                return poses[t];
            }
            let (lo, c) = kernel(t, n, sigma, |s| if is_held(s) { HELD_WEIGHT } else { 1.0 });
            let mut sum = [0.0; crate::model::POSE_DOFS];
            // The root rotation in the tangent space at frame t: rotation vectors of
            // q_t⁻¹ q_s, linear in s for a steady turn, so the fit keeps it.
            let (mut r, inv) = (Vector3::zeros(), quats[t].inverse());
            for (s, &w) in (lo..).zip(&c) {
                for (a, v) in sum.iter_mut().zip(poses[s].0) {
                    *a += w * v;
                }
                r += (inv * quats[s]).scaled_axis() * w;
            }
            let mut p = Pose(sum);
            let v = nearest_turn(
                (quats[t] * UnitQuaternion::from_scaled_axis(r)).scaled_axis(),
                root(&poses[t]),
            );
            for (c, &i) in rot.iter().enumerate() {
                p.0[i] = v[c];
            }
            p.clamped()
        })
        .collect()
}

/// The pose a share `w` (0–1) of the way from `a` to `b`: every DOF linearly, the root
/// rotation along the shortest arc (kept on `a`'s side of full turns).
pub fn blend(a: &Pose, b: &Pose, w: f64) -> Pose {
    let rot = root_rotation();
    let root = |p: &Pose| Vector3::new(p.0[rot[0]], p.0[rot[1]], p.0[rot[2]]);
    let mut out = Pose(std::array::from_fn(|i| (1.0 - w) * a.0[i] + w * b.0[i]));
    let (qa, qb) = (
        UnitQuaternion::from_scaled_axis(root(a)),
        UnitQuaternion::from_scaled_axis(root(b)),
    );
    let q = qa.try_slerp(&qb, w, 1e-9).unwrap_or(qa);
    let v = nearest_turn(q.scaled_axis(), root(a));
    for (c, &i) in rot.iter().enumerate() {
        out.0[i] = v[c];
    }
    out
}

/// The rotation vector of the same rotation as `v` (angle ± 2π about its axis) nearest to `near`:
/// the track keeps its own unwrapped angles through full turns.
pub(crate) fn nearest_turn(v: Vector3<f64>, near: Vector3<f64>) -> Vector3<f64> {
    let angle = v.norm();
    if angle < 1e-12 {
        return v;
    }
    let axis = v / angle;
    [-1.0, 0.0, 1.0]
        .map(|k| axis * (angle + k * std::f64::consts::TAU))
        .into_iter()
        .min_by(|a, b| (a - near).norm().total_cmp(&(b - near).norm()))
        .expect("three candidates")
}
