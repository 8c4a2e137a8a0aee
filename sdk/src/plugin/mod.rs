//! Plugins: the host side (loader, registry, safe wrappers of C vtables) and the plugin side
//! ([`export_plugin!`](crate::export_plugin), which turns Rust trait implementations into the C tables).
//!
//! A built-in plugin (linked into the program) and a plugin loaded from a file look the same to a host:
//! both are a [`Plugin`] in the [`Registry`], and both open devices as `Box<dyn Device>`.
//!
//! Devices opened through [`Registry::open`] or [`LoadedPlugin`]`::open` are registered for process-end
//! safety ([`crate::shutdown`]): a signal, `exit()` or the end of `main` zeroes, stops and closes them.
//! A [`PluginDevice`] also checks what the plugin sends back and latches the device faulted, with
//! zero force from then on, on a NaN or infinite state or a status outside the ABI.

use std::path::Path;

use crate::device::{Device, Roles};
use crate::error::Result;

pub mod export;
mod host_device;
mod loader;
mod registry;
mod vendor;

pub use host_device::PluginDevice;
pub use loader::LoadedPlugin;
pub use registry::{PLUGIN_PATH_VAR, PluginEntry, PluginSource, Refusal, Registry};
pub use vendor::VendorLibrary;

/// One device a plugin can open.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct DeviceDescriptor {
    /// The id to open it by.
    pub id: String,
    /// A human-readable name.
    pub name: String,
    /// The roles it plays.
    #[serde(serialize_with = "serialize_roles")]
    pub roles: Roles,
}

fn serialize_roles<S: serde::Serializer>(
    roles: &Roles,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    use serde::ser::SerializeSeq;
    let names = roles.names();
    let mut seq = s.serialize_seq(Some(names.len()))?;
    for n in names {
        seq.serialize_element(n)?;
    }
    seq.end()
}

/// A source of devices: a driver for one kind of hardware, or a simulation. `[main]` thread only.
pub trait Plugin: Send + Sync {
    /// The plugin's name (`"sim"`).
    fn name(&self) -> &str;

    /// The plugin's version (`"0.1.0"`).
    fn version(&self) -> &str;

    /// The devices it can open now.
    fn enumerate(&self) -> Result<Vec<DeviceDescriptor>>;

    /// Opens a device by id with a configuration string (TOML; `""` for defaults). Forces are off
    /// until [`Device::start`].
    fn open(&self, device_id: &str, config: &str) -> Result<Box<dyn Device>>;
}

/// A [`Plugin`] that can be exported from a shared library with
/// [`export_plugin!`](crate::export_plugin).
pub trait ExportPlugin: Plugin + Sized + 'static {
    /// The name written into `haptix_entry` (must equal [`Plugin::name`]).
    const NAME: &'static std::ffi::CStr;
    /// The version written into `haptix_entry` (must equal [`Plugin::version`]).
    const VERSION: &'static std::ffi::CStr;

    /// Creates the plugin when the host loads it; `plugin_dir` is the folder of the plugin file.
    fn init(plugin_dir: Option<&Path>) -> Result<Self>;

    /// A plugin extension table by id, or `None`.
    fn extension(_id: &str) -> Option<crate::device::Extension> {
        None
    }
}
