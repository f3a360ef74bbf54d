//! OpenFX plugin for Body Reshape. The OFX layer and the two nodes land with issue 4;
//! until then this crate only links the core so the workspace layout is in place.
pub use bodyreshape_core as core;
