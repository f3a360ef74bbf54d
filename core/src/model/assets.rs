//! Readers for the MakeHuman assets the builder consumes (`../shared/makehuman`): the hm08 base
//! mesh (`3dobjs/base.obj`), shape targets (`*.target.gz`), the cmu_mb rig and its skinning weights.
//! Units stay as MakeHuman stores them (decimetres, y up); the builder converts to metres.

use super::ModelError;
use flate2::read::GzDecoder;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The hm08 base mesh: every vertex of the file, and the faces of each group as vertex indices.
pub struct BaseMesh {
    pub vertices: Vec<[f32; 3]>,
    pub groups: BTreeMap<String, Vec<Vec<u32>>>,
}

impl BaseMesh {
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let text = read_text(path)?;
        let mut vertices = Vec::new();
        let mut groups: BTreeMap<String, Vec<Vec<u32>>> = BTreeMap::new();
        let mut group = String::new();
        for (n, line) in text.lines().enumerate() {
            let bad = || ModelError::Asset(format!("{}:{}: malformed line", path.display(), n + 1));
            let mut it = line.split_ascii_whitespace();
            match it.next() {
                Some("v") => {
                    let mut p = [0f32; 3];
                    for c in &mut p {
                        *c = it.next().and_then(|s| s.parse().ok()).ok_or_else(bad)?;
                    }
                    vertices.push(p);
                }
                Some("g") => group = it.next().unwrap_or_default().to_string(),
                Some("f") => {
                    let face = it
                        .map(|t| t.split('/').next().and_then(|i| i.parse::<u32>().ok()))
                        .collect::<Option<Vec<u32>>>()
                        .filter(|f| f.len() >= 3 && f.iter().all(|&i| i >= 1))
                        .ok_or_else(bad)?;
                    let face = face.into_iter().map(|i| i - 1).collect();
                    groups.entry(group.clone()).or_default().push(face);
                }
                _ => {}
            }
        }
        let mesh = BaseMesh { vertices, groups };
        let n = mesh.vertices.len() as u32;
        if mesh.groups.values().flatten().flatten().any(|&i| i >= n) {
            return Err(ModelError::Asset(format!(
                "{}: face index out of range",
                path.display()
            )));
        }
        Ok(mesh)
    }

    pub fn group(&self, name: &str) -> Result<&[Vec<u32>], ModelError> {
        self.groups
            .get(name)
            .map(|g| g.as_slice())
            .ok_or_else(|| ModelError::Asset(format!("base.obj has no group `{name}`")))
    }

    /// Mean of the distinct vertices of a group (a joint cube's centre).
    pub fn group_vertices(&self, name: &str) -> Result<Vec<u32>, ModelError> {
        let mut v: Vec<u32> = self.group(name)?.iter().flatten().copied().collect();
        v.sort_unstable();
        v.dedup();
        Ok(v)
    }
}

/// A sparse shape target: vertex offsets in base-mesh units.
#[derive(Clone, Debug, Default)]
pub struct Target {
    pub offsets: Vec<(u32, [f32; 3])>,
}

impl Target {
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let file = std::fs::File::open(path)
            .map_err(|e| ModelError::Asset(format!("{}: {e}", path.display())))?;
        let mut text = String::new();
        GzDecoder::new(file)
            .read_to_string(&mut text)
            .map_err(|e| {
                ModelError::Asset(format!("{}: not a gzip target: {e}", path.display()))
            })?;
        let mut offsets = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut it = line.split_ascii_whitespace();
            let parsed = (|| {
                let i: u32 = it.next()?.parse().ok()?;
                let mut d = [0f32; 3];
                for c in &mut d {
                    *c = it.next()?.parse().ok()?;
                }
                Some((i, d))
            })();
            offsets.push(parsed.ok_or_else(|| {
                ModelError::Asset(format!(
                    "{}:{}: malformed target line",
                    path.display(),
                    n + 1
                ))
            })?);
        }
        Ok(Target { offsets })
    }

    /// `acc += w * self` over a dense per-vertex array.
    pub fn accumulate(&self, w: f32, acc: &mut [[f32; 3]]) {
        for &(i, d) in &self.offsets {
            if let Some(a) = acc.get_mut(i as usize) {
                for c in 0..3 {
                    a[c] += w * d[c];
                }
            }
        }
    }
}

/// One bone of the cmu_mb rig: its parent and the joint cube its head sits in.
pub struct RigBone {
    pub name: String,
    pub parent: String,
    pub head_cube: Option<String>,
}

pub fn read_rig(path: &Path) -> Result<Vec<RigBone>, ModelError> {
    let v: serde_json::Value = read_json(path)?;
    let obj = v
        .as_object()
        .ok_or_else(|| ModelError::Asset(format!("{}: not a rig object", path.display())))?;
    Ok(obj
        .iter()
        .map(|(name, b)| RigBone {
            name: name.clone(),
            parent: b["parent"].as_str().unwrap_or_default().to_string(),
            head_cube: b["head"]["cube_name"].as_str().map(str::to_string),
        })
        .collect())
}

/// Skinning weights of the rig: bone name → (vertex, weight) list.
pub fn read_weights(path: &Path) -> Result<BTreeMap<String, Vec<(u32, f32)>>, ModelError> {
    let v: serde_json::Value = read_json(path)?;
    let bad = || ModelError::Asset(format!("{}: malformed weights", path.display()));
    let w = v["weights"].as_object().ok_or_else(bad)?;
    w.iter()
        .map(|(bone, list)| {
            let list = list
                .as_array()
                .ok_or_else(bad)?
                .iter()
                .map(|p| Some((p[0].as_u64()? as u32, p[1].as_f64()? as f32)))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(bad)?;
            Ok((bone.clone(), list))
        })
        .collect()
}

pub fn read_json(path: &Path) -> Result<serde_json::Value, ModelError> {
    serde_json::from_str(&read_text(path)?)
        .map_err(|e| ModelError::Asset(format!("{}: {e}", path.display())))
}

fn read_text(path: &Path) -> Result<String, ModelError> {
    std::fs::read_to_string(path).map_err(|e| ModelError::Asset(format!("{}: {e}", path.display())))
}

/// The asset folder layout (`makehuman/` in `../shared`).
pub struct AssetDir(pub PathBuf);

impl AssetDir {
    pub fn open(root: &Path) -> Result<Self, ModelError> {
        let d = AssetDir(root.to_path_buf());
        for p in [
            "3dobjs/base.obj",
            "targets/target.json",
            "rigs/standard/rig.cmu_mb.json",
        ] {
            if !d.0.join(p).is_file() {
                return Err(ModelError::Asset(format!(
                    "{} is not a MakeHuman asset folder (missing {p})",
                    root.display()
                )));
            }
        }
        Ok(d)
    }
    pub fn path(&self, rel: &str) -> PathBuf {
        self.0.join(rel)
    }
    pub fn target_path(&self, rel: &str) -> PathBuf {
        self.0.join("targets").join(format!("{rel}.target.gz"))
    }
}
