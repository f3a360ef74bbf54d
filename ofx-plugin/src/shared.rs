//! What both nodes share: the body model in the bundle's Resources, loaded once per process,
//! and a per-instance cache of the track file at a path. Hosts keep separate UI and render
//! instances, so the track file is the only state the nodes share.

use bodyreshape_core::model::BodyModel;
use bodyreshape_core::trackfile::Track;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::SystemTime;

/// Body model file inside `Contents/Resources`.
pub const MODEL_FILE: &str = "body-model.brm";

/// The body model of the bundle at `bundle` (kOfxPluginPropFilePath).
pub fn model(bundle: &Path) -> Result<&'static BodyModel, String> {
    static MODEL: OnceLock<Result<BodyModel, String>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let path = bundle.join("Contents").join("Resources").join(MODEL_FILE);
            BodyModel::load(&path)
                .map_err(|e| format!("cannot load the body model {}: {e}", path.display()))
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// Path, size, modification time and file identity: the track writer replaces the file by
/// renaming a new one over it, so two writes within the file system's clock tick still differ.
type TrackKey = (PathBuf, u64, SystemTime, u64);
#[cfg(unix)]
fn file_id(meta: &std::fs::Metadata) -> u64 {
    std::os::unix::fs::MetadataExt::ino(meta)
}

#[cfg(not(unix))]
fn file_id(_: &std::fs::Metadata) -> u64 {
    0
}

/// A read track, or why it could not be read.
pub type TrackResult = Arc<Result<Track, String>>;

/// The track at a path, read again only when the path, size, modification time or the file
/// (its inode, on Unix) change.
#[derive(Default)]
pub struct TrackCache(Mutex<Option<(TrackKey, TrackResult)>>);

impl TrackCache {
    /// The track at `path` for `model`; Err when there is no file to read.
    pub fn get(&self, model: &BodyModel, path: &Path) -> Result<TrackResult, String> {
        if path.as_os_str().is_empty() {
            return Err("no track file set: choose the file Body Track wrote for this clip".into());
        }
        let meta =
            std::fs::metadata(path).map_err(|e| format!("track file {}: {e}", path.display()))?;
        let key = (
            path.to_path_buf(),
            meta.len(),
            meta.modified().unwrap_or(SystemTime::UNIX_EPOCH),
            file_id(&meta),
        );
        let mut cache = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((k, t)) = cache.as_ref() {
            if *k == key {
                return Ok(t.clone());
            }
        }
        let t = Arc::new(
            Track::read(path, Some(model.hash()))
                .map_err(|e| format!("track file {}: {e}", path.display())),
        );
        *cache = Some((key, t.clone()));
        Ok(t)
    }
}
