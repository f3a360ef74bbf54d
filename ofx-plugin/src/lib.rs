//! OpenFX plugin for Body Reshape: a safe OFX layer ([`ofx`], with all `unsafe` in
//! [`ofx::sys`]) and the nodes built on it. A node is a [`ofx::sys::PluginRecord`] plus a
//! dispatch function, listed in `export_plugins!`.

pub mod ofx;
pub mod reshape;
mod shared;
pub mod track;
mod viewer;

export_plugins!(reshape::RECORD, track::RECORD);
