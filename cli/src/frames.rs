//! Image sequences on disk: PNG (8 or 16 bit), TIFF (8, 16 bit or float) and OpenEXR (float),
//! read as RGBA in their own depth. Values are copied as they are: no colour-space conversion,
//! so an EXR written from an 8-bit PNG holds the PNG's code values divided by 255.

use image::{DynamicImage, ImageBuffer, Rgba};
use std::path::{Path, PathBuf};

/// File formats of a sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Png,
    Tiff,
    Exr,
}

impl Format {
    /// The format of a file name's extension.
    pub fn of(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "png" => Some(Format::Png),
            "tif" | "tiff" => Some(Format::Tiff),
            "exr" => Some(Format::Exr),
            _ => None,
        }
    }

    fn extension(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Tiff => "tif",
            Format::Exr => "exr",
        }
    }
}

/// RGBA pixels, top row first, in the file's depth.
pub enum Pixels {
    U8(Vec<u8>),
    U16(Vec<u16>),
    F32(Vec<f32>),
}

/// One frame of a sequence.
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub pixels: Pixels,
}

/// The image files of a folder (PNG, TIFF, EXR), sorted by name; an error names the folder
/// when it is missing or holds none.
pub fn list(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| format!("cannot read the frames folder {}: {e}", dir.display()))?;
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| Format::of(p).is_some())
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(format!(
            "{} holds no frames (expected PNG, TIFF or EXR files)",
            dir.display()
        ));
    }
    Ok(v)
}

/// Read a frame in its own depth: 8-bit stays u8, 16-bit u16, float f32.
pub fn read(path: &Path) -> Result<Frame, String> {
    let img =
        image::open(path).map_err(|e| format!("cannot read frame {}: {e}", path.display()))?;
    let (width, height) = (img.width(), img.height());
    let pixels = match img {
        DynamicImage::ImageLuma8(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageRgb8(_)
        | DynamicImage::ImageRgba8(_) => Pixels::U8(img.to_rgba8().into_raw()),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_)
        | DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_) => Pixels::U16(img.to_rgba16().into_raw()),
        _ => Pixels::F32(img.to_rgba32f().into_raw()),
    };
    Ok(Frame {
        width,
        height,
        pixels,
    })
}

/// `name`'s stem with the format's extension, in `dir`.
pub fn output_path(dir: &Path, name: &Path, format: Format) -> PathBuf {
    let stem = name.file_stem().unwrap_or(name.as_os_str());
    dir.join(stem).with_extension(format.extension())
}

/// Write a frame as `format`, converting the depth where the format needs it (PNG holds at
/// most 16 bit, EXR is float; TIFF keeps the depth).
pub fn write(path: &Path, f: &Frame, format: Format) -> Result<(), String> {
    let (w, h) = (f.width, f.height);
    let img: DynamicImage = match &f.pixels {
        Pixels::U8(p) => ImageBuffer::<Rgba<u8>, _>::from_raw(w, h, p.clone())
            .expect("frame size")
            .into(),
        Pixels::U16(p) => ImageBuffer::<Rgba<u16>, _>::from_raw(w, h, p.clone())
            .expect("frame size")
            .into(),
        Pixels::F32(p) => ImageBuffer::<Rgba<f32>, _>::from_raw(w, h, p.clone())
            .expect("frame size")
            .into(),
    };
    let img = match (format, &f.pixels) {
        (Format::Exr, Pixels::U8(_) | Pixels::U16(_)) => img.to_rgba32f().into(),
        (Format::Png, Pixels::F32(_)) => img.to_rgba16().into(),
        _ => img,
    };
    img.save(path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}
