//! The sim plugin as a shared-library file: `libhaptix_sim_plugin.so`.
//!
//! A separate crate from `haptix-sim` so that programs can link the simulated devices as a built-in
//! (with any number of other plugins) without two `haptix_entry` symbols clashing.

haptix::export_plugin!(haptix_sim::SimPlugin);
