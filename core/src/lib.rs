//! Body Reshape core
pub mod warp;
