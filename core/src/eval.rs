//! Tracking accuracy against ground truth and mattes: 2D joint error (pixels and % of body
//! height), silhouette IoU per frame, and fit error; for calibrated views, 3D joint error and
//! body height.

use crate::camera::Camera;
use crate::model::{BodyModel, JOINT_COUNT};
use crate::render;
use crate::trackfile::Track;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct FrameEval {
    pub frame: i64,
    /// IoU of the re-projected model and the matte.
    pub iou: f64,
    /// IoU of the re-projected model and the true silhouette (with ground truth).
    pub iou_truth: Option<f64>,
    pub fit_error: f64,
    /// Mean and max 2D joint error (pixels); absent without ground truth.
    pub joint_mean_px: Option<f64>,
    pub joint_max_px: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrackEval {
    pub frames: Vec<FrameEval>,
    pub mean_iou: f64,
    pub min_iou: f64,
    pub mean_iou_truth: Option<f64>,
    pub min_iou_truth: Option<f64>,
    /// Share of frames with IoU ≥ 0.8.
    pub frames_iou_ge_080: f64,
    pub mean_fit_error: f64,
    pub body_height_px: Option<f64>,
    pub joint_mean_px: Option<f64>,
    pub joint_max_px: Option<f64>,
    pub joint_mean_pct_height: Option<f64>,
    pub joint_max_pct_height: Option<f64>,
}

fn project_joints(cam: &Camera, joints: &[[f64; 3]; JOINT_COUNT]) -> Vec<[f64; 2]> {
    joints
        .iter()
        .map(|j| {
            let p = cam.project(*j);
            [p[0], p[1]]
        })
        .collect()
}

/// Height of the truth body in pixels: rest height seen at the pelvis's depth.
fn height_px(model: &BodyModel, truth: &Track, cam: &Camera, pelvis: [f64; 3]) -> f64 {
    let tall = stature(model, &truth.shape);
    let a = cam.project(pelvis);
    let b = cam.project([pelvis[0], pelvis[1] + tall, pelvis[2]]);
    (a[1] - b[1]).abs()
}

/// Evaluate view `view` of a track against mattes (frame → 0/255 matte) and, when given, the
/// true track.
pub fn evaluate(
    model: &BodyModel,
    track: &Track,
    truth: Option<&Track>,
    mattes: &dyn Fn(i64) -> Option<Vec<u8>>,
    view: usize,
) -> TrackEval {
    let cam = &track.views[view];
    let mut frames = Vec::new();
    let mut heights = Vec::new();
    for f in &track.frames {
        let Some(matte) = mattes(f.frame) else {
            continue;
        };
        let sil = render::silhouette(model, &f.pose, &track.shape, cam);
        let iou = render::iou(&sil, &matte);
        let (mut jm, mut jx, mut it) = (None, None, None);
        if let Some(tf) = truth.and_then(|t| t.frame(f.frame)) {
            let truth = truth.expect("present");
            let tcam = &truth.views[view];
            let a = project_joints(cam, &model.pose(&f.pose, &track.shape).joints);
            let tj = model.pose(&tf.pose, &truth.shape).joints;
            let b = project_joints(tcam, &tj);
            let e: Vec<f64> = a
                .iter()
                .zip(&b)
                .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
                .collect();
            jm = Some(e.iter().sum::<f64>() / e.len() as f64);
            jx = Some(e.iter().copied().fold(0.0, f64::max));
            heights.push(height_px(model, truth, tcam, tj[0]));
            it = Some(render::iou(
                &sil,
                &render::silhouette(model, &tf.pose, &truth.shape, tcam),
            ));
        }
        frames.push(FrameEval {
            frame: f.frame,
            iou,
            iou_truth: it,
            fit_error: f.views[view].fit_error,
            joint_mean_px: jm,
            joint_max_px: jx,
        });
    }
    let n = frames.len().max(1) as f64;
    let mean = |v: &dyn Fn(&FrameEval) -> f64| frames.iter().map(v).sum::<f64>() / n;
    let with_truth: Vec<&FrameEval> = frames
        .iter()
        .filter(|f| f.joint_mean_px.is_some())
        .collect();
    let body_height_px =
        (!heights.is_empty()).then(|| heights.iter().sum::<f64>() / heights.len() as f64);
    let joint_mean_px = (!with_truth.is_empty()).then(|| {
        with_truth
            .iter()
            .map(|f| f.joint_mean_px.unwrap_or(0.0))
            .sum::<f64>()
            / with_truth.len() as f64
    });
    let joint_max_px = (!with_truth.is_empty()).then(|| {
        with_truth
            .iter()
            .map(|f| f.joint_max_px.unwrap_or(0.0))
            .fold(0.0, f64::max)
    });
    let pct = |v: Option<f64>| v.zip(body_height_px).map(|(a, h)| 100.0 * a / h);
    let truth_ious: Vec<f64> = frames.iter().filter_map(|f| f.iou_truth).collect();
    TrackEval {
        mean_iou_truth: (!truth_ious.is_empty())
            .then(|| truth_ious.iter().sum::<f64>() / truth_ious.len() as f64),
        min_iou_truth: (!truth_ious.is_empty())
            .then(|| truth_ious.iter().copied().fold(1.0, f64::min)),
        mean_iou: mean(&|f| f.iou),
        min_iou: frames.iter().map(|f| f.iou).fold(1.0, f64::min),
        frames_iou_ge_080: frames.iter().filter(|f| f.iou >= 0.8).count() as f64 / n,
        mean_fit_error: mean(&|f| f.fit_error),
        body_height_px,
        joint_mean_pct_height: pct(joint_mean_px),
        joint_max_pct_height: pct(joint_max_px),
        joint_mean_px,
        joint_max_px,
        frames,
    }
}

/// 3D accuracy of a metric track (calibrated views) against the truth: joint positions in
/// world coordinates and the body's height (the rest mesh's vertical extent).
#[derive(Clone, Debug, Serialize)]
pub struct Accuracy3d {
    pub frames: usize,
    pub joint_mean_cm: f64,
    pub joint_max_cm: f64,
    /// The worst frame's mean joint error.
    pub worst_frame_mean_cm: f64,
    pub height_cm: f64,
    pub height_truth_cm: f64,
    /// |height − true height|.
    pub height_error_cm: f64,
}

/// Rest height of a shape (metres).
fn stature(model: &BodyModel, shape: &[f64]) -> f64 {
    let (lo, hi) = crate::model::measure::vertical_extent(&model.rest_shape(shape).vertices);
    hi - lo
}

/// [`Accuracy3d`] of a track whose cameras are all perspective (None otherwise, or when no
/// frame has a truth).
pub fn accuracy_3d(model: &BodyModel, track: &Track, truth: &Track) -> Option<Accuracy3d> {
    let metric = |t: &Track| {
        t.views
            .iter()
            .all(|c| matches!(c, Camera::Perspective { .. }))
    };
    if !metric(track) || !metric(truth) {
        return None;
    }
    let (mut sum, mut n, mut max, mut worst) = (0.0, 0usize, 0.0f64, 0.0f64);
    let mut frames = 0;
    for f in &track.frames {
        let Some(tf) = truth.frame(f.frame) else {
            continue;
        };
        let a = model.pose(&f.pose, &track.shape).joints;
        let b = model.pose(&tf.pose, &truth.shape).joints;
        let e: Vec<f64> = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt())
            .collect();
        sum += e.iter().sum::<f64>();
        n += e.len();
        max = e.iter().copied().fold(max, f64::max);
        worst = worst.max(e.iter().sum::<f64>() / e.len() as f64);
        frames += 1;
    }
    let (h, ht) = (stature(model, &track.shape), stature(model, &truth.shape));
    (n > 0).then(|| Accuracy3d {
        frames,
        joint_mean_cm: 100.0 * sum / n as f64,
        joint_max_cm: 100.0 * max,
        worst_frame_mean_cm: 100.0 * worst,
        height_cm: 100.0 * h,
        height_truth_cm: 100.0 * ht,
        height_error_cm: 100.0 * (h - ht).abs(),
    })
}

/// Jitter of a track: the RMS second difference `p(t+1) − 2p(t) + p(t−1)` (pixels), over
/// consecutive frame triples, of the projected warp-constraint vertices (the points that drive
/// the warp, `edit::constraint_vertices`, posed with the track's shape).
#[derive(Clone, Debug, Serialize)]
pub struct Jitter {
    /// Of the tracked points themselves (includes the true motion's acceleration).
    pub raw_px: f64,
    /// Of their error against the truth's points: what the viewer sees as the warp wobbling
    /// relative to the body. Absent without ground truth.
    pub error_px: Option<f64>,
}

/// The [`Jitter`] of view `view` of `track`, with `truth` when given.
pub fn jitter(model: &BodyModel, track: &Track, truth: Option<&Track>, view: usize) -> Jitter {
    let vertices = crate::edit::constraint_vertices(model);
    let points = |t: &Track, pose: &crate::model::Pose| -> Vec<[f64; 2]> {
        let posed = model.pose(pose, &t.shape).vertices;
        let cam = &t.views[view];
        vertices
            .iter()
            .map(|&v| {
                let p = cam.project(posed[v as usize].map(|c| c as f64));
                [p[0], p[1]]
            })
            .collect()
    };
    let tracked: Vec<(i64, Vec<[f64; 2]>)> = track
        .frames
        .iter()
        .map(|f| (f.frame, points(track, &f.pose)))
        .collect();
    let errors: Option<Vec<(i64, Vec<[f64; 2]>)>> = truth.map(|tt| {
        tracked
            .iter()
            .filter_map(|(frame, p)| {
                let q = points(tt, &tt.frame(*frame)?.pose);
                let e = p.iter().zip(&q).map(|(a, b)| [a[0] - b[0], a[1] - b[1]]);
                Some((*frame, e.collect()))
            })
            .collect()
    });
    Jitter {
        raw_px: rms_second_difference(&tracked),
        error_px: errors.as_deref().map(rms_second_difference),
    }
}

/// RMS of the second difference over consecutive frame triples; 0 without any.
fn rms_second_difference(series: &[(i64, Vec<[f64; 2]>)]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for w in series.windows(3) {
        let [(fa, a), (fb, b), (fc, c)] = [&w[0], &w[1], &w[2]];
        if *fb != fa + 1 || *fc != fb + 1 {
            continue;
        }
        for ((p, q), r) in a.iter().zip(b).zip(c) {
            for k in 0..2 {
                sum += (r[k] - 2.0 * q[k] + p[k]).powi(2);
            }
            n += 1;
        }
    }
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Pins where a perfect user would put them: at `frame` of view `view`, for each joint in
/// `joints`, the model vertex nearest that joint of the `truth` pose, at its true projection.
/// For testing and measuring the pin workflow on synthetic clips.
pub fn pins_from_truth(
    model: &BodyModel,
    truth: &Track,
    frame: i64,
    view: usize,
    joints: &[usize],
) -> Option<Vec<crate::trackfile::Pin>> {
    let posed = model.pose(&truth.frame(frame)?.pose, &truth.shape);
    let cam = truth.views.get(view)?;
    Some(
        joints
            .iter()
            .map(|&j| {
                let at = posed.joints[j];
                let d2 = |p: &[f32; 3]| (0..3).map(|c| (p[c] as f64 - at[c]).powi(2)).sum::<f64>();
                let v = (0..posed.vertices.len())
                    .min_by(|&a, &b| d2(&posed.vertices[a]).total_cmp(&d2(&posed.vertices[b])))
                    .expect("the model has vertices");
                let uv = cam.project(posed.vertices[v].map(|c| c as f64));
                crate::trackfile::Pin {
                    frame,
                    view: view as u32,
                    vertex: v as u32,
                    image: [uv[0], uv[1]],
                }
            })
            .collect(),
    )
}
