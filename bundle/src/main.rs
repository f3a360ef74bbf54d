//! `cargo run --release -p bundle -- [--install [DIR]] [--out DIR]`: builds the plugin
//! (release), assembles `BodyReshape.ofx.bundle` in the target directory (or `--out`), and
//! with `--install` copies it to DIR, by default `$OFX_PLUGIN_PATH` or `/usr/OFX/Plugins`.

use std::path::PathBuf;
use std::process::{exit, Command};

fn main() {
    let mut args = std::env::args().skip(1).peekable();
    let (mut install, mut out) = (None::<PathBuf>, None::<PathBuf>);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--install" => {
                let dir = match args.peek() {
                    Some(d) if !d.starts_with("--") => {
                        PathBuf::from(args.next().unwrap_or_default())
                    }
                    _ => std::env::var_os("OFX_PLUGIN_PATH")
                        .and_then(|p| std::env::split_paths(&p).next())
                        .unwrap_or_else(|| PathBuf::from("/usr/OFX/Plugins")),
                };
                install = Some(dir);
            }
            "--out" => out = args.next().map(PathBuf::from),
            _ => {
                eprintln!("usage: bundle [--install [DIR]] [--out DIR]");
                exit(2);
            }
        }
    }
    let root = bundle::workspace_root();
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .args([
            "build",
            "--release",
            "-p",
            "bodyreshape-ofx",
            "--target-dir",
        ])
        .arg(&target)
        .current_dir(&root)
        .status();
    if !matches!(status, Ok(s) if s.success()) {
        eprintln!("bundle: building bodyreshape-ofx failed");
        exit(1);
    }
    let release = target.join("release");
    let out = out.unwrap_or_else(|| release.clone());
    let run = || -> std::io::Result<()> {
        let b = bundle::assemble(
            &release.join(bundle::CDYLIB),
            &root.join("resources/body-model.brm"),
            &out,
        )?;
        println!("bundle: {}", b.display());
        if let Some(dir) = &install {
            println!("installed: {}", bundle::install(&b, dir)?.display());
        }
        Ok(())
    };
    if let Err(e) = run() {
        eprintln!("bundle: {e}");
        exit(1);
    }
}
