//! The fingertip display plugin as a shared-library file: `libhaptix_fingertip_plugin.so`.

haptix::export_plugin!(haptix_fingertip::FingertipPlugin);
