//! Body Reshape core
