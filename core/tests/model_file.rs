//! The model file: strict loading, and the builder's determinism.

mod common;

use bodyreshape_core::model::assets::AssetDir;
use bodyreshape_core::model::build::{build, BuildOptions};
use bodyreshape_core::model::file::MAGIC;
use bodyreshape_core::model::{BodyModel, ModelError, DEFAULT_MODEL_FILE};
use proptest::prelude::*;
use sha2::{Digest, Sha256};

fn committed() -> Vec<u8> {
    std::fs::read(common::repo_root().join(DEFAULT_MODEL_FILE)).unwrap()
}

#[test]
fn a_corrupt_model_file_fails_cleanly() {
    let good = committed();
    assert!(BodyModel::from_bytes(&good).is_ok());

    let mut flipped = good.clone();
    let n = flipped.len();
    flipped[n / 2] ^= 0x40;
    assert_eq!(
        BodyModel::from_bytes(&flipped).unwrap_err(),
        ModelError::Checksum
    );

    let cut = &good[..good.len() - 1000];
    assert!(matches!(
        BodyModel::from_bytes(&good[..30]).unwrap_err(),
        ModelError::Truncated { .. }
    ));
    assert!(matches!(
        BodyModel::from_bytes(cut).unwrap_err(),
        ModelError::Truncated { .. }
    ));

    let mut version = good.clone();
    version[8] = 99;
    let e = BodyModel::from_bytes(&version).unwrap_err();
    assert_eq!(
        e,
        ModelError::Version {
            found: 99,
            expected: 1
        }
    );
    assert!(e.to_string().contains("version 99"));

    assert_eq!(
        BodyModel::from_bytes(b"hello").unwrap_err(),
        ModelError::NotAModel
    );
    let mut magic = good.clone();
    magic[0] = b'X';
    assert_eq!(
        BodyModel::from_bytes(&magic).unwrap_err(),
        ModelError::NotAModel
    );

    // A consistent header over a damaged payload: the decoder or the validator catches it.
    let mut payload = good[52..].to_vec();
    for b in payload.iter_mut().skip(16).take(64) {
        *b = 0xff;
    }
    let mut forged = good[..20].to_vec();
    forged.extend_from_slice(&Sha256::digest(&payload));
    forged.extend_from_slice(&payload);
    let e = BodyModel::from_bytes(&forged).unwrap_err();
    assert!(
        matches!(e, ModelError::Decode(_) | ModelError::Invalid(_)),
        "{e}"
    );

    let missing = BodyModel::load(std::path::Path::new("/nonexistent/model.brm")).unwrap_err();
    assert!(missing.to_string().contains("/nonexistent/model.brm"));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn arbitrary_bytes_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..512), v in 0u32..3) {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&v.to_le_bytes());
        bytes.extend_from_slice(&tail);
        prop_assert!(BodyModel::from_bytes(&bytes).is_err());
    }
}

#[test]
fn the_builder_is_deterministic() {
    let assets = AssetDir::open(&common::makehuman()).unwrap();
    let opts = BuildOptions {
        seed: 11,
        subjects: 40,
        heldout: 8,
        components: 8,
    };
    let a = build(&assets, &opts, &|_| {}).unwrap().to_bytes().unwrap();
    let b = build(&assets, &opts, &|_| {}).unwrap().to_bytes().unwrap();
    assert!(a == b, "two builds with one seed differ");
    let other = BuildOptions { seed: 12, ..opts };
    let c = build(&assets, &other, &|_| {}).unwrap().to_bytes().unwrap();
    assert!(a != c, "the seed changes the population");
}

#[test]
fn save_is_atomic_and_round_trips() {
    let m = common::model();
    let dir = std::env::temp_dir().join(format!("br-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("m.brm");
    m.save(&p).unwrap();
    assert!(!p.with_extension("tmp").exists());
    let back = BodyModel::load(&p).unwrap();
    assert_eq!(back.hash(), m.hash());
    std::fs::remove_dir_all(&dir).unwrap();
}
