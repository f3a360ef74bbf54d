//! The track file: what Body Track writes and Body Reshape reads. JSON (a 2000-frame track
//! loads in a few milliseconds; see `benches/trackfile.rs`), floats written so they read back
//! bit-exactly, strict on reading, atomic on writing.
//!
//! One pose per frame in world coordinates serves every view (calibrated views see one body);
//! each view has its own fit error and confidence. The shape Λ is constant over the sequence
//! (paper §4.2). Pins and links are what the user added; a re-track keeps them.

use crate::camera::Camera;
use crate::model::Pose;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const TRACK_FORMAT: &str = "bodyreshape-track";
pub const TRACK_VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Track {
    pub format: String,
    pub version: u32,
    /// Content hash of the body model the poses and shape refer to.
    pub model_hash: String,
    pub first_frame: i64,
    pub last_frame: i64,
    /// Frames per second.
    pub frame_rate: f64,
    /// Camera of each view (one for monocular footage).
    pub views: Vec<Camera>,
    /// Shape coefficients Λ.
    pub shape: Vec<f64>,
    /// Tracked frames, strictly increasing, inside the range (untracked frames are absent).
    pub frames: Vec<FrameTrack>,
    #[serde(default)]
    pub pins: Vec<Pin>,
    #[serde(default)]
    pub links: Vec<Link>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameTrack {
    pub frame: i64,
    pub pose: Pose,
    /// One entry per view.
    pub views: Vec<ViewFit>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewFit {
    /// Residual of the fit in this view (pixels RMS; 0 for ground truth).
    pub fit_error: f64,
    /// Whether the tracker trusts this frame in this view.
    pub confident: bool,
}

/// A user constraint: model vertex `vertex` projects to `image` (pixels) at `frame` in `view`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pin {
    pub frame: i64,
    pub view: u32,
    pub vertex: u32,
    pub image: [f64; 2],
}

/// A user link joining a broken feature trajectory to its continuation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    pub view: u32,
    pub from_frame: i64,
    pub from_feature: u32,
    pub to_frame: i64,
    pub to_feature: u32,
}

#[derive(Clone, Debug, PartialEq)]
pub enum TrackError {
    Io { path: PathBuf, message: String },
    Truncated(String),
    Corrupt(String),
    NotATrack(String),
    Version { found: u32, expected: u32 },
    ModelMismatch { file: String, expected: String },
    Invalid(String),
}

impl std::fmt::Display for TrackError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrackError::Io { path, message } => write!(f, "track file {}: {message}", path.display()),
            TrackError::Truncated(m) => write!(f, "track file is truncated: {m}"),
            TrackError::Corrupt(m) => write!(f, "track file is corrupt: {m}"),
            TrackError::NotATrack(m) => write!(f, "not a Body Reshape track file: {m}"),
            TrackError::Version { found, expected } => write!(
                f,
                "track file format version {found} is not supported (this build reads version {expected})"
            ),
            TrackError::ModelMismatch { file, expected } => write!(
                f,
                "track file was made with body model {} but the loaded model is {}; re-track with this model",
                short(file),
                short(expected)
            ),
            TrackError::Invalid(m) => write!(f, "track file is invalid: {m}"),
        }
    }
}

impl std::error::Error for TrackError {}

fn short(h: &str) -> &str {
    &h[..h.len().min(12)]
}

impl Track {
    /// An empty track for a model and views.
    pub fn new(model_hash: &str, views: Vec<Camera>, shape: Vec<f64>, frame_rate: f64) -> Track {
        Track {
            format: TRACK_FORMAT.into(),
            version: TRACK_VERSION,
            model_hash: model_hash.into(),
            first_frame: 0,
            last_frame: 0,
            frame_rate,
            views,
            shape,
            frames: Vec::new(),
            pins: Vec::new(),
            links: Vec::new(),
        }
    }

    /// The tracked pose of a frame, if any.
    pub fn frame(&self, frame: i64) -> Option<&FrameTrack> {
        self.frames
            .binary_search_by_key(&frame, |f| f.frame)
            .ok()
            .map(|i| &self.frames[i])
    }

    /// Parse and validate. `model_hash`, when given, must match the file's.
    pub fn from_json(text: &str, model_hash: Option<&str>) -> Result<Track, TrackError> {
        // Look at the header first so a wrong format or version is named as such rather than
        // as whatever field that version lacks.
        #[derive(Deserialize)]
        struct Header {
            format: Option<String>,
            version: Option<u32>,
        }
        let header: Header = serde_json::from_str(text).map_err(json_error)?;
        if header.format.as_deref() != Some(TRACK_FORMAT) {
            return Err(TrackError::NotATrack(format!(
                "\"format\" is {:?}, expected \"{TRACK_FORMAT}\"",
                header.format
            )));
        }
        match header.version {
            Some(TRACK_VERSION) => {}
            Some(v) => {
                return Err(TrackError::Version {
                    found: v,
                    expected: TRACK_VERSION,
                })
            }
            None => return Err(TrackError::NotATrack("no \"version\"".into())),
        }
        let track: Track = serde_json::from_str(text).map_err(json_error)?;
        if let Some(h) = model_hash {
            if track.model_hash != h {
                return Err(TrackError::ModelMismatch {
                    file: track.model_hash,
                    expected: h.into(),
                });
            }
        }
        track.validate()?;
        Ok(track)
    }

    pub fn read(path: &Path, model_hash: Option<&str>) -> Result<Track, TrackError> {
        let text = std::fs::read_to_string(path).map_err(|e| TrackError::Io {
            path: path.into(),
            message: e.to_string(),
        })?;
        Track::from_json(&text, model_hash)
    }

    pub fn to_json(&self) -> Result<String, TrackError> {
        self.validate()?;
        serde_json::to_string(self).map_err(|e| TrackError::Invalid(e.to_string()))
    }

    /// Write atomically: a temporary file beside the target, flushed, then renamed over it, so
    /// a crash leaves either the old track or the new one.
    pub fn write(&self, path: &Path) -> Result<(), TrackError> {
        use std::io::Write;
        let text = self.to_json()?;
        let io = |e: std::io::Error| TrackError::Io {
            path: path.into(),
            message: e.to_string(),
        };
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(text.as_bytes()).map_err(io)?;
        f.sync_all().map_err(io)?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            io(e)
        })
    }

    /// Every structural rule a reader relies on.
    pub fn validate(&self) -> Result<(), TrackError> {
        let bad = |m: String| Err(TrackError::Invalid(m));
        if self.format != TRACK_FORMAT {
            return Err(TrackError::NotATrack(format!(
                "format is {:?}",
                self.format
            )));
        }
        if self.version != TRACK_VERSION {
            return Err(TrackError::Version {
                found: self.version,
                expected: TRACK_VERSION,
            });
        }
        if self.model_hash.len() != 64 || !self.model_hash.bytes().all(|b| b.is_ascii_hexdigit()) {
            return bad("model_hash is not a SHA-256 hex digest".into());
        }
        if self.first_frame > self.last_frame {
            return bad(format!(
                "frame range {}..{} is empty",
                self.first_frame, self.last_frame
            ));
        }
        if !(self.frame_rate.is_finite() && self.frame_rate > 0.0) {
            return bad(format!("frame rate {} is not positive", self.frame_rate));
        }
        if self.views.is_empty() {
            return bad("no views".into());
        }
        for (i, c) in self.views.iter().enumerate() {
            if let Some(p) = c.problem() {
                return bad(format!("view {i}: {p}"));
            }
        }
        if let Some(k) = self.shape.iter().position(|v| !v.is_finite()) {
            return bad(format!("shape coefficient {k} is not finite"));
        }
        let mut previous: Option<i64> = None;
        for (i, f) in self.frames.iter().enumerate() {
            if let Some(p) = previous {
                if f.frame <= p {
                    return bad(format!(
                        "frames out of order: entry {i} is frame {} after frame {p}",
                        f.frame
                    ));
                }
            }
            previous = Some(f.frame);
            if f.frame < self.first_frame || f.frame > self.last_frame {
                return bad(format!(
                    "frame {} lies outside the range {}..{}",
                    f.frame, self.first_frame, self.last_frame
                ));
            }
            if let Some(k) = f.pose.0.iter().position(|v| !v.is_finite()) {
                return bad(format!(
                    "frame {}: pose parameter {k} ({}) is not finite",
                    f.frame,
                    crate::model::DOFS[k].name
                ));
            }
            if f.views.len() != self.views.len() {
                return bad(format!(
                    "frame {} has fits for {} views, the track has {}",
                    f.frame,
                    f.views.len(),
                    self.views.len()
                ));
            }
            if f.views
                .iter()
                .any(|v| !(v.fit_error.is_finite() && v.fit_error >= 0.0))
            {
                return bad(format!(
                    "frame {}: fit error is not a finite non-negative number",
                    f.frame
                ));
            }
        }
        for p in &self.pins {
            if p.view as usize >= self.views.len() || !p.image.iter().all(|v| v.is_finite()) {
                return bad(format!(
                    "pin at frame {} has a bad view or image point",
                    p.frame
                ));
            }
        }
        if self
            .links
            .iter()
            .any(|l| l.view as usize >= self.views.len())
        {
            return bad("a link refers to a view the track does not have".into());
        }
        Ok(())
    }
}

fn json_error(e: serde_json::Error) -> TrackError {
    use serde_json::error::Category;
    let at = format!("line {} column {}: {e}", e.line(), e.column());
    match e.classify() {
        Category::Eof => TrackError::Truncated(at),
        Category::Io => TrackError::Corrupt(at),
        Category::Syntax | Category::Data => TrackError::Corrupt(at),
    }
}
