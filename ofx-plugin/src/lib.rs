//! OpenFX plugin for Body Reshape: a safe OFX layer ([`ofx`], with all `unsafe` in
//! [`ofx::sys`]) and the nodes built on it. A node is a [`ofx::sys::PluginRecord`] plus a
//! dispatch function; adding one (Body Track) means adding its record to `export_plugins!`.

pub mod ofx;
pub mod reshape;

export_plugins!(reshape::RECORD);
