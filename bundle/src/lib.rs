//! Assembles `BodyReshape.ofx.bundle` per the OFX packaging spec:
//!
//! ```text
//! BodyReshape.ofx.bundle/Contents/Info.plist
//! BodyReshape.ofx.bundle/Contents/Linux-x86-64/BodyReshape.ofx   (the cdylib, renamed)
//! BodyReshape.ofx.bundle/Contents/Resources/body-model.brm
//! BodyReshape.ofx.bundle/Contents/Resources/<plugin id>.png       (node icon)
//! ```

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// Bundle directory name.
pub const BUNDLE_NAME: &str = "BodyReshape.ofx.bundle";
/// Plugin identifiers in the binary; each gets an icon named after it.
pub const PLUGIN_IDS: &[&str] = &["org.bodyreshape.BodyReshape", "org.bodyreshape.BodyTrack"];
/// The OFX architecture directory for this platform.
pub const ARCH_DIR: &str = "Linux-x86-64";
/// Built library file name (cargo's cdylib output).
pub const CDYLIB: &str = "libbodyreshape_ofx.so";

/// Workspace root (this crate's parent directory).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("bundle/ has a parent")
        .to_path_buf()
}

/// Build the bundle in `out_dir` from the built `cdylib` and the workspace's body model;
/// replaces an existing bundle there. Returns the bundle path.
pub fn assemble(cdylib: &Path, model: &Path, out_dir: &Path) -> io::Result<PathBuf> {
    let bundle = out_dir.join(BUNDLE_NAME);
    if bundle.exists() {
        fs::remove_dir_all(&bundle)?;
    }
    let contents = bundle.join("Contents");
    let bin = contents.join(ARCH_DIR);
    let res = contents.join("Resources");
    fs::create_dir_all(&bin)?;
    fs::create_dir_all(&res)?;
    fs::write(contents.join("Info.plist"), info_plist())?;
    fs::copy(cdylib, bin.join("BodyReshape.ofx"))?;
    fs::copy(model, res.join("body-model.brm"))?;
    for id in PLUGIN_IDS {
        icon(id)
            .save(res.join(format!("{id}.png")))
            .map_err(io::Error::other)?;
    }
    Ok(bundle)
}

/// Copy `bundle` into `dir` (created if needed), replacing an installed copy.
pub fn install(bundle: &Path, dir: &Path) -> io::Result<PathBuf> {
    let dest = dir.join(BUNDLE_NAME);
    if dest.exists() {
        fs::remove_dir_all(&dest)?;
    }
    copy_dir(bundle, &dest)?;
    Ok(dest)
}

fn copy_dir(from: &Path, to: &Path) -> io::Result<()> {
    fs::create_dir_all(to)?;
    for e in fs::read_dir(from)? {
        let e = e?;
        let target = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &target)?;
        } else {
            fs::copy(e.path(), target)?;
        }
    }
    Ok(())
}

fn info_plist() -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE plist PUBLIC "-//Apple//DTD PLIST 1.0//EN" "http://www.apple.com/DTDs/PropertyList-1.0.dtd">
<plist version="1.0">
<dict>
	<key>CFBundleDevelopmentRegion</key>
	<string>English</string>
	<key>CFBundleExecutable</key>
	<string>BodyReshape.ofx</string>
	<key>CFBundleIdentifier</key>
	<string>{id}</string>
	<key>CFBundleInfoDictionaryVersion</key>
	<string>6.0</string>
	<key>CFBundleName</key>
	<string>Body Reshape</string>
	<key>CFBundlePackageType</key>
	<string>BNDL</string>
	<key>CFBundleShortVersionString</key>
	<string>{version}</string>
	<key>CFBundleVersion</key>
	<string>{version}</string>
</dict>
</plist>
"#,
        id = PLUGIN_IDS[0],
        version = env!("CARGO_PKG_VERSION"),
    )
}

/// The 128×128 icon of node `id`, drawn in code: a body in green over a dark tile, with red
/// arrows pointing outwards at the waist (Body Reshape) or red joint markers (Body Track).
pub fn icon(id: &str) -> image::RgbaImage {
    const JOINTS: [(f32, f32); 7] = [
        (0.0, 24.0),
        (0.0, 40.0),
        (-16.0, 44.0),
        (16.0, 44.0),
        (0.0, 70.0),
        (-9.0, 92.0),
        (9.0, 92.0),
    ];
    let track = id.ends_with("BodyTrack");
    const N: u32 = 128;
    image::RgbaImage::from_fn(N, N, |x, y| {
        let (fx, fy) = (x as f32 - 64.0, y as f32);
        // Body: head circle and a torso/legs shape whose half-width varies with height.
        let head = (fx * fx + (fy - 24.0).powi(2)).sqrt() < 11.0;
        let half = match y {
            38..=70 => 18.0 + 6.0 * ((fy - 54.0) / 16.0).powi(2),
            71..=116 => 14.0 - (fy - 71.0) * 0.08,
            _ => -1.0,
        };
        let body =
            head || (y >= 71 && fx.abs() < half && fx.abs() > 2.0) || (y < 71 && fx.abs() < half);
        let joint = track
            && JOINTS
                .iter()
                .any(|(jx, jy)| (fx - jx).abs() <= 3.0 && (fy - jy).abs() <= 3.0);
        let arrow = !track
            && (50..=58).contains(&y)
            && (40.0..=58.0).contains(&fx.abs())
            && (fy - 54.0).abs() <= (58.0 - fx.abs()).max(1.0) * 0.5;
        if arrow || joint {
            image::Rgba([230, 50, 40, 255])
        } else if body {
            image::Rgba([60, 200, 90, 255])
        } else {
            image::Rgba([36, 40, 48, 255])
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assembles_the_bundle_layout() {
        let tmp = std::env::temp_dir().join(format!("bundle-test-{}", std::process::id()));
        fs::create_dir_all(&tmp).unwrap();
        let lib = tmp.join("lib.so");
        fs::write(&lib, b"not really a library").unwrap();
        let model = workspace_root().join("resources/body-model.brm");
        let b = assemble(&lib, &model, &tmp).unwrap();
        let c = b.join("Contents");
        assert_eq!(
            fs::read(c.join("Linux-x86-64/BodyReshape.ofx")).unwrap(),
            b"not really a library"
        );
        assert!(fs::read_to_string(c.join("Info.plist"))
            .unwrap()
            .contains("<string>BodyReshape.ofx</string>"));
        assert_eq!(
            fs::metadata(c.join("Resources/body-model.brm"))
                .unwrap()
                .len(),
            fs::metadata(&model).unwrap().len()
        );
        for id in PLUGIN_IDS {
            let icon = image::open(c.join(format!("Resources/{id}.png"))).unwrap();
            assert_eq!((icon.width(), icon.height()), (128, 128));
        }
        assert_ne!(icon(PLUGIN_IDS[0]), icon(PLUGIN_IDS[1]));
        let inst = install(&b, &tmp.join("plugins")).unwrap();
        assert!(inst.join("Contents/Info.plist").is_file());
        fs::remove_dir_all(&tmp).unwrap();
    }
}
