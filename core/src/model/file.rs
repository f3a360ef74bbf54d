//! The built model file: `MAGIC`, format version (u32 LE), payload length (u64 LE), SHA-256 of
//! the payload, then the payload (bincode of [`BodyModel`]). The payload's SHA-256, in hex, is
//! the model's content hash that track files record.

use super::{BodyModel, ModelError};
use sha2::{Digest, Sha256};

pub const MAGIC: &[u8; 8] = b"BRMODEL\0";
pub const FORMAT_VERSION: u32 = 1;
const HEADER: usize = 8 + 4 + 8 + 32;

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub fn encode(model: &BodyModel) -> Result<Vec<u8>, ModelError> {
    let payload = bincode::serialize(model).map_err(|e| ModelError::Decode(e.to_string()))?;
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&Sha256::digest(&payload));
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Check the header, length and checksum, decode, then validate the contents.
pub fn decode(bytes: &[u8]) -> Result<BodyModel, ModelError> {
    if bytes.len() < MAGIC.len() || &bytes[..8] != MAGIC {
        return Err(ModelError::NotAModel);
    }
    if bytes.len() < HEADER {
        return Err(ModelError::Truncated {
            expected: HEADER as u64,
            found: bytes.len() as u64,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(ModelError::Version {
            found: version,
            expected: FORMAT_VERSION,
        });
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let payload = &bytes[HEADER..];
    if payload.len() as u64 != len {
        return Err(ModelError::Truncated {
            expected: len,
            found: payload.len() as u64,
        });
    }
    let digest = Sha256::digest(payload);
    if digest.as_slice() != &bytes[20..52] {
        return Err(ModelError::Checksum);
    }
    let mut model: BodyModel =
        bincode::deserialize(payload).map_err(|e| ModelError::Decode(e.to_string()))?;
    model.hash = hex(&digest);
    model.validate()?;
    model.prepare();
    Ok(model)
}
