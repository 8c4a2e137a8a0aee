//! The Omega 3 plugin as a shared-library file: `libhaptix_omega3_plugin.so`.
//!
//! A separate crate from `haptix-omega3` so that programs can link the driver as a built-in without
//! two `haptix_entry` symbols clashing.

haptix::export_plugin!(haptix_omega3::Omega3Plugin);
