//! What the overlays draw in the viewer over a frame: the tracked model (its silhouette
//! outline, its skeleton and joints) and the frame's pins (a cross where each pin is, a line
//! from the model point it holds), in canonical coordinates.

use crate::ofx::sys::interact::{effect_of, Painter};
use crate::ofx::{self, stat, PropSet};
use bodyreshape_core::model::skeleton::PARENTS;
use bodyreshape_core::model::BodyModel;
use bodyreshape_core::render;
use bodyreshape_core::trackfile::Track;
use openfx_sys as k;

const OUTLINE: [f32; 4] = [1.0, 1.0, 0.0, 1.0];
const BONE: [f32; 4] = [0.2, 1.0, 0.4, 1.0];
const JOINT: [f32; 4] = [1.0, 0.2, 0.2, 1.0];
const PIN: [f32; 4] = [0.2, 0.9, 1.0, 1.0];
const DRAGGED: [f32; 4] = [1.0, 1.0, 1.0, 1.0];
/// Half-sizes of the markers, in screen pixels.
const JOINT_SIZE: f64 = 3.0;
const PIN_SIZE: f64 = 6.0;

/// Track image pixels (x right, y down from the top of the camera's image) against canonical
/// coordinates (x scaled by the pixel aspect ratio, y up from the bottom).
#[derive(Clone, Copy, Debug)]
pub struct Canvas {
    /// The track camera's image height.
    pub height: f64,
    pub pixel_aspect: f64,
}

impl Canvas {
    pub fn to_canonical(self, p: [f64; 2]) -> [f64; 2] {
        [p[0] * self.pixel_aspect, self.height - p[1]]
    }

    pub fn to_image(self, c: [f64; 2]) -> [f64; 2] {
        [c[0] / self.pixel_aspect, self.height - c[1]]
    }
}

/// The pixel aspect ratio of a clip (1 when the host does not say).
pub fn pixel_aspect(clip: &ofx::Clip) -> f64 {
    clip.props()
        .and_then(|p| p.get_double(k::kOfxImagePropPixelAspectRatio, 0))
        .ok()
        .filter(|v| v.is_finite() && *v > 0.0)
        .unwrap_or(1.0)
}

/// A pin in the viewer: where it holds its model point, and where that point is now.
#[derive(Clone, Copy, Debug)]
pub struct PinMark {
    pub at: [f64; 2],
    pub model: [f64; 2],
}

/// The drawing of one frame, in canonical coordinates.
#[derive(Debug, Default)]
pub struct Drawing {
    /// Silhouette outline segments (point pairs).
    pub outline: Vec<[f64; 2]>,
    /// Bone segments (point pairs).
    pub bones: Vec<[f64; 2]>,
    pub joints: Vec<[f64; 2]>,
    pub pins: Vec<PinMark>,
}

impl Drawing {
    /// Frame `frame` of view `view` of `track`; None when the track lacks the frame.
    pub fn new(
        model: &BodyModel,
        track: &Track,
        frame: i64,
        view: usize,
        canvas: Canvas,
    ) -> Option<Drawing> {
        let ft = track.frame(frame)?;
        let cam = track.views.get(view)?;
        let posed = model.pose(&ft.pose, &track.shape);
        let project = |p: [f64; 3]| {
            let q = cam.project(p);
            canvas.to_canonical([q[0], q[1]])
        };
        let [w, h] = cam.image_size().map(|v| v as usize);
        // The silhouette of the same posed vertices (not posed again for it).
        let uvz = render::project(cam, &posed.vertices);
        let sil = render::rasterize_view(cam, &uvz, &model.triangles).mask();
        let outline = outline(&sil, w, h)
            .into_iter()
            .map(|p| canvas.to_canonical(p))
            .collect();
        let joints: Vec<[f64; 2]> = posed.joints.iter().map(|&j| project(j)).collect();
        let bones = PARENTS
            .iter()
            .enumerate()
            .filter_map(|(j, p)| p.map(|p| [joints[p], joints[j]]))
            .flatten()
            .collect();
        let pins = track
            .pins
            .iter()
            .filter(|p| p.frame == frame && p.view as usize == view)
            .filter_map(|p| {
                let v = posed.vertices.get(p.vertex as usize)?;
                Some(PinMark {
                    at: canvas.to_canonical(p.image),
                    model: project(v.map(|c| c as f64)),
                })
            })
            .collect();
        Some(Drawing {
            outline,
            bones,
            joints,
            pins,
        })
    }

    /// Draw it (and the pin being dragged) with `painter`; `pixel_scale` is the canonical size
    /// of a screen pixel (kOfxInteractPropPixelScale).
    pub fn paint(
        &self,
        painter: &Painter,
        pixel_scale: [f64; 2],
        dragged: Option<PinMark>,
    ) -> ofx::Result<()> {
        painter.line_width(1.0)?;
        painter.colour(OUTLINE)?;
        painter.lines(&self.outline)?;
        painter.line_width(2.0)?;
        painter.colour(BONE)?;
        painter.lines(&self.bones)?;
        painter.colour(JOINT)?;
        for &j in &self.joints {
            painter.line_loop(&square(j, JOINT_SIZE, pixel_scale))?;
        }
        painter.colour(PIN)?;
        for p in &self.pins {
            pin(painter, p, pixel_scale)?;
        }
        if let Some(p) = dragged {
            painter.colour(DRAGGED)?;
            pin(painter, &p, pixel_scale)?;
        }
        Ok(())
    }
}

/// A pin: a cross at its point and a line from the model point it holds.
fn pin(painter: &Painter, p: &PinMark, s: [f64; 2]) -> ofx::Result<()> {
    let [x, y] = p.at;
    let (dx, dy) = (PIN_SIZE * s[0], PIN_SIZE * s[1]);
    painter.lines(&[
        [x - dx, y],
        [x + dx, y],
        [x, y - dy],
        [x, y + dy],
        p.model,
        p.at,
    ])
}

fn square(c: [f64; 2], half: f64, s: [f64; 2]) -> [[f64; 2]; 4] {
    let (dx, dy) = (half * s[0], half * s[1]);
    [
        [c[0] - dx, c[1] - dy],
        [c[0] + dx, c[1] - dy],
        [c[0] + dx, c[1] + dy],
        [c[0] - dx, c[1] + dy],
    ]
}

/// Whether pixel (x, y) of a binary mask (`w`×`h`, rows down) is set; outside it is not.
pub fn inside(mask: &[u8], w: usize, h: usize) -> impl Fn(i64, i64) -> bool + '_ {
    move |x, y| {
        x >= 0
            && y >= 0
            && (x as usize) < w
            && (y as usize) < h
            && mask[y as usize * w + x as usize] != 0
    }
}

/// The boundary of a binary mask (`w`×`h`, rows down) as segment point pairs along pixel
/// edges, in image coordinates; collinear unit edges are merged into runs.
pub fn outline(mask: &[u8], w: usize, h: usize) -> Vec<[f64; 2]> {
    let inside = inside(mask, w, h);
    let mut out = Vec::new();
    // Runs of edges where `edge(i)` holds along one line; `point(i)` is the edge's start.
    let mut runs = |len: i64, edge: &dyn Fn(i64) -> bool, point: &dyn Fn(i64) -> [f64; 2]| {
        let mut start = None;
        for i in 0..=len {
            match (start, i < len && edge(i)) {
                (None, true) => start = Some(i),
                (Some(s), false) => {
                    out.push(point(s));
                    out.push(point(i));
                    start = None;
                }
                _ => {}
            }
        }
    };
    for y in 0..=h as i64 {
        runs(w as i64, &|x| inside(x, y - 1) != inside(x, y), &|x| {
            [x as f64, y as f64]
        });
    }
    for x in 0..=w as i64 {
        runs(h as i64, &|y| inside(x - 1, y) != inside(x, y), &|y| {
            [x as f64, y as f64]
        });
    }
    out
}

/// What an overlay's draw action needs to know about its frame.
pub struct Frame {
    pub effect: ofx::Effect,
    pub time: f64,
    /// kOfxInteractPropPixelScale.
    pub pixel_scale: [f64; 2],
}

impl Frame {
    /// The frame of an interact action with arguments `in_args`.
    pub fn of(in_args: &PropSet) -> ofx::Result<Frame> {
        Ok(Frame {
            effect: effect_of(in_args)?,
            time: in_args.get_double(k::kOfxPropTime, 0)?,
            pixel_scale: pixel_scale(in_args),
        })
    }

    /// The track frame shown (the nearest whole frame).
    pub fn number(&self) -> i64 {
        self.time.round() as i64
    }

    /// The canvas of view `view` of `track` over the Source clip.
    pub fn canvas(&self, track: &Track, view: usize) -> ofx::Result<Option<Canvas>> {
        let Some(cam) = track.views.get(view) else {
            return Ok(None);
        };
        let source = self.effect.clip(k::kOfxImageEffectSimpleSourceClipName)?;
        Ok(Some(Canvas {
            height: cam.image_size()[1] as f64,
            pixel_aspect: pixel_aspect(&source),
        }))
    }
}

/// The draw action of a read-only overlay: view `view` of `track` at the action's frame;
/// nothing where the track lacks it.
pub fn draw(in_args: &PropSet, model: &BodyModel, track: &Track, view: usize) -> ofx::Result<i32> {
    let f = Frame::of(in_args)?;
    let Some(canvas) = f.canvas(track, view)? else {
        return Ok(stat::OK);
    };
    if let Some(d) = Drawing::new(model, track, f.number(), view, canvas) {
        d.paint(&Painter::new(in_args)?, f.pixel_scale, None)?;
    }
    Ok(stat::OK)
}

/// kOfxInteractPropPixelScale of an interact action (1, 1 when absent).
pub fn pixel_scale(in_args: &PropSet) -> [f64; 2] {
    in_args
        .get_doubles::<2>(k::kOfxInteractPropPixelScale)
        .ok()
        .filter(|s| s.iter().all(|v| v.is_finite() && *v > 0.0))
        .unwrap_or([1.0, 1.0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outline_of_a_rectangle_is_its_four_sides() {
        // A 3×2 block at (1, 1) in a 5×4 mask.
        let (w, h) = (5, 4);
        let mut m = vec![0u8; w * h];
        for y in 1..3 {
            for x in 1..4 {
                m[y * w + x] = 255;
            }
        }
        let mut segs: Vec<[[f64; 2]; 2]> =
            outline(&m, w, h).chunks(2).map(|c| [c[0], c[1]]).collect();
        segs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(
            segs,
            [
                [[1.0, 1.0], [1.0, 3.0]],
                [[1.0, 1.0], [4.0, 1.0]],
                [[1.0, 3.0], [4.0, 3.0]],
                [[4.0, 1.0], [4.0, 3.0]],
            ]
        );
    }

    #[test]
    fn canvas_round_trips_and_flips_y() {
        let c = Canvas {
            height: 180.0,
            pixel_aspect: 2.0,
        };
        assert_eq!(c.to_canonical([10.0, 20.0]), [20.0, 160.0]);
        assert_eq!(c.to_image(c.to_canonical([10.5, 20.25])), [10.5, 20.25]);
    }
}
