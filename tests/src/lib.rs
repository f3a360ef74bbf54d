//! Helpers shared by the integration tests: the offline OFX host and synthetic clips.

pub mod clip;
pub mod host;
