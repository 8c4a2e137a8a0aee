//! The EPOS2 plugin as a shared-library file: `libhaptix_epos2_plugin.so`.

haptix::export_plugin!(haptix_epos2::Epos2Plugin);
