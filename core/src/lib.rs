//! Body Reshape core: all the maths of the pipeline, with no OFX.
//!
//! - [`model`]: the morphable body model (PCA shape, skeleton, skinning, semantic attributes).
//! - [`camera`]: scaled orthographic and calibrated perspective views.
//! - [`trackfile`]: the versioned track file Body Track writes and Body Reshape reads.
//! - [`render`]: projection, rasterisation and silhouettes of the posed body.
//! - [`synth`]: synthetic footage with exact ground truth for measuring tracking and reshaping.
//! - [`edit`]: warp constraints for a frame from a track and an attribute edit.
//! - [`eval`]: tracking accuracy against ground truth and mattes.
//! - [`track`]: the body tracker (features, silhouette fitting, local and global optimisation).
//! - [`warp`]: moving-least-squares image warping on the CPU and the GPU.

pub mod camera;
pub mod edit;
pub mod eval;
pub mod model;
pub mod render;
pub mod synth;
pub mod track;
pub mod trackfile;
pub mod warp;
