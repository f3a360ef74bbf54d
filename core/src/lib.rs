//! Body Reshape core: all the maths of the pipeline, with no OFX.
//!
//! - [`model`]: the morphable body model (PCA shape, skeleton, skinning, semantic attributes).
//! - [`camera`]: scaled orthographic and calibrated perspective views.
//! - [`trackfile`]: the versioned track file Body Track writes and Body Reshape reads.
//! - [`render`]: projection, rasterisation and silhouettes of the posed body.
//! - [`synth`]: synthetic footage with exact ground truth for measuring tracking and reshaping.
//! - [`edit`]: warp constraints for a frame from a track and an attribute edit.
//! - [`warp`]: the moving-least-squares image warp (CPU and GPU).

pub mod camera;
pub mod edit;
pub mod model;
pub mod render;
pub mod synth;
pub mod trackfile;
pub mod warp;
