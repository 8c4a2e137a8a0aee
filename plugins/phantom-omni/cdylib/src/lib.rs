//! The Phantom Omni plugin as a shared-library file: `libhaptix_phantom_omni_plugin.so`.
//!
//! A separate crate from `haptix-phantom-omni` so that programs can link the driver as a built-in
//! without two `haptix_entry` symbols clashing.

haptix::export_plugin!(haptix_phantom_omni::OmniPlugin);
