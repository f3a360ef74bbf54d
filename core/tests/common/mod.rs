//! Shared helpers for the core integration tests.
#![allow(dead_code)] // each test binary uses a different subset

use bodyreshape_core::model::{BodyModel, DEFAULT_MODEL_FILE};
use std::path::PathBuf;
use std::sync::OnceLock;

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("core sits in the repository")
        .to_path_buf()
}

/// The committed default model, loaded once per test binary.
pub fn model() -> &'static BodyModel {
    static M: OnceLock<BodyModel> = OnceLock::new();
    M.get_or_init(|| {
        BodyModel::load(&repo_root().join(DEFAULT_MODEL_FILE)).expect("committed model loads")
    })
}

/// `../shared/makehuman` beside the repository; tests that need it fail with a clear message.
pub fn makehuman() -> PathBuf {
    let p = repo_root().join("../shared/makehuman");
    assert!(
        p.join("3dobjs/base.obj").is_file(),
        "these tests need the MakeHuman assets at {} (../shared beside the repository)",
        p.display()
    );
    p
}
