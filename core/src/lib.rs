//! Body Reshape core: all the maths of the pipeline, with no OFX.
//!
//! - [`model`]: the morphable body model (PCA shape, skeleton, skinning, semantic attributes).

pub mod model;
