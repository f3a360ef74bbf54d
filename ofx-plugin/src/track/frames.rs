//! Fetching the clip for tracking: the Source and matte image at every frame of the range
//! (clipGetImage at that time, allowed in kOfxActionInstanceChanged for a plugin with
//! temporal clip access), converted to the tracker's grey frames and mattes.

use crate::ofx::{self, Clip, Depth, Image, Progress};
use bodyreshape_core::track::image::Gray;
use bodyreshape_core::track::mask::Mask;
use bodyreshape_core::warp::image::Sample;
use bodyreshape_core::warp::Rect;

/// Alpha at or above this is inside the matte.
pub const MATTE_THRESHOLD: f32 = 0.5;

/// Where a view's matte comes from.
pub enum MatteSource {
    /// The footage's own alpha (the Filter context's Source, and the View inputs).
    SourceAlpha,
    /// The alpha of this clip (General context's Matte input).
    Clip(Clip),
}

/// One view's input: its footage clip, named as the user sees it, and where its matte is.
pub struct ViewInput {
    pub clip: Clip,
    pub name: String,
    pub matte: MatteSource,
}

impl ViewInput {
    /// Where the user fixes this view's matte.
    pub fn matte_name(&self) -> String {
        match (&self.matte, self.name.as_str()) {
            (MatteSource::Clip(_), _) => "the Matte input's alpha".into(),
            (MatteSource::SourceAlpha, "Source") => "the Source's alpha".into(),
            (MatteSource::SourceAlpha, name) => format!("{name}'s alpha"),
        }
    }
}

/// The frames `first..=last` of a view: grey footage and matte per frame, or None when the
/// user aborted. The fetch moves `bar` over `(start, share)` of the whole task.
pub fn fetch(
    view: &ViewInput,
    (first, last): (i64, i64),
    bar: &Progress,
    (start, share): (f64, f64),
) -> ofx::Result<Option<(Vec<Gray>, Vec<Mask>)>> {
    let name = &view.name;
    let rod = view.clip.region_of_definition(first as f64)?;
    // Track image coordinates start at the top-left of the frame (0, 0)–(x2, y2), as Body
    // Reshape assumes (core::edit).
    let frame = Rect::new(0, 0, rod[2].ceil() as i32, rod[3].ceil() as i32);
    if frame.is_empty() {
        return Err(ofx::Error::Msg(format!(
            "the {name} is empty at frame {first}"
        )));
    }
    let n = (last - first + 1) as usize;
    let (mut grays, mut mattes) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (i, f) in (first..=last).enumerate() {
        if !bar.update(start + share * i as f64 / n as f64) {
            return Ok(None);
        }
        let t = f as f64;
        let src = image(view.clip, t, frame, name)?;
        grays.push(gray(&src, frame)?);
        let m = match &view.matte {
            MatteSource::SourceAlpha => {
                if src.components == 3 {
                    return Err(ofx::Error::Msg(if name == "Source" {
                        "the Source has no alpha to use as the matte: give it one, or use the \
                         General context and connect a matte to Matte"
                            .into()
                    } else {
                        format!("{name} has no alpha: its alpha must be the actor's matte")
                    }));
                }
                alpha(&src, frame)?
            }
            MatteSource::Clip(c) => {
                let m = image(*c, t, frame, "Matte")?;
                if m.components == 3 {
                    return Err(ofx::Error::Msg(
                        "the Matte input has no alpha channel: connect an RGBA or Alpha matte"
                            .into(),
                    ));
                }
                alpha(&m, frame)?
            }
        };
        mattes.push(m);
    }
    Ok(Some((grays, mattes)))
}

/// The whole image of `clip` at `t`; it must cover `frame` at full resolution.
fn image(clip: Clip, t: f64, frame: Rect, what: &str) -> ofx::Result<Image> {
    let region = [0.0, 0.0, frame.x1 as f64, frame.y1 as f64];
    let img = clip
        .image(t, Some(region))?
        .ok_or_else(|| ofx::Error::Msg(format!("the host gave no {what} image at frame {t}")))?;
    let b = img.bounds;
    if b.x0 > frame.x0 || b.y0 > frame.y0 || b.x1 < frame.x1 || b.y1 < frame.y1 {
        return Err(ofx::Error::Msg(format!(
            "the {what} image at frame {t} covers ({}, {})–({}, {}), not the whole \
             {}×{} frame: track at full resolution",
            b.x0,
            b.y0,
            b.x1,
            b.y1,
            frame.width(),
            frame.height()
        )));
    }
    Ok(img)
}

/// Per pixel of `frame`, top row first (the tracker's image rows): `f(components)` in 0..1.
fn top_down<T: Sample, R>(
    img: &Image,
    frame: Rect,
    f: impl Fn(&[f32]) -> R,
) -> ofx::Result<Vec<R>> {
    let view = img.view::<T>()?;
    let c = img.components;
    let w = T::WHITE;
    let mut px = [0.0f32; 4];
    let mut out = Vec::with_capacity(frame.width() * frame.height());
    for y in (frame.y0..frame.y1).rev() {
        let row = view.row(y);
        for x in frame.x0..frame.x1 {
            let o = (x - img.bounds.x0) as usize * c;
            for (k, v) in row[o..o + c].iter().enumerate() {
                px[k] = v.to_f32() / w;
            }
            out.push(f(&px[..c]));
        }
    }
    Ok(out)
}

fn typed<R>(img: &Image, frame: Rect, f: impl Fn(&[f32]) -> R + Copy) -> ofx::Result<Vec<R>> {
    match img.depth {
        Depth::U8 => top_down::<u8, R>(img, frame, f),
        Depth::U16 => top_down::<u16, R>(img, frame, f),
        Depth::F32 => top_down::<f32, R>(img, frame, f),
    }
}

/// Rec. 601 luma of RGB(A); the alpha of an Alpha image.
fn gray(img: &Image, frame: Rect) -> ofx::Result<Gray> {
    let data = typed(img, frame, |p| match p.len() {
        1 => p[0],
        _ => 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2],
    })?;
    Ok(Gray {
        width: frame.width(),
        height: frame.height(),
        data,
    })
}

/// Inside where the last component (alpha) is at least [`MATTE_THRESHOLD`].
fn alpha(img: &Image, frame: Rect) -> ofx::Result<Mask> {
    let inside = typed(img, frame, |p| p[p.len() - 1] >= MATTE_THRESHOLD)?;
    Ok(Mask::from_inside(frame.width(), frame.height(), inside))
}
