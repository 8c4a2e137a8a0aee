//! The stable C ABI between a host and a device plugin.
//!
//! This module is the ABI: every type here is `#[repr(C)]` plain data and is emitted one-to-one into
//! `bindings-c/include/haptix.h`, so a plugin can be written in C against that header alone. The names
//! are the C names.
//!
//! # Rules
//! - A plugin is a shared library exporting one symbol, `haptix_entry`, of type
//!   [`haptix_plugin_entry`]. The host checks [`haptix_plugin_entry::abi`] (major equal, minor not newer
//!   than the host's) and `struct_size` before any call.
//! - A device is a [`haptix_device`]: a pointer to its [`haptix_device_vtable`] plus the plugin's data.
//!   Tables start with `struct_size` and only ever grow at the end. A role table (master, slave,
//!   cutaneous) is present (non-NULL) exactly when the device plays the role.
//! - Every function is tagged with its thread: `[main]` (open, configure; may allocate and block),
//!   `[servo]` (one tick; never blocks, allocates or panics) or `[any]`.
//! - Status codes are `uint32_t` ([`haptix_status`]); `HAPTIX_STATUS_OK` is 0. Outputs are written only
//!   on success, but for a string cut to fit a small buffer (the string rule of `last_error`).
//!   Strings are NUL-terminated UTF-8 owned by the side that made them.
//! - A Rust plugin built with [`export_plugin!`](crate::export_plugin) catches every panic and returns
//!   `HAPTIX_STATUS_PANIC`; the device is then latched faulted with zero output. A C plugin returning
//!   `HAPTIX_STATUS_PANIC` or `HAPTIX_STATUS_FAULTED` must have put its device in its safe state.
//! - Per tick a role is crossed once: `exchange(dev, in, out)` applies this tick's command (`in` may be
//!   NULL: keep the last command) and reads this tick's state, at one instant.
//! - New capabilities come as extensions looked up by id (`"org.haptix.gravity/1"`); the core never
//!   changes shape.
//!
//! A leaf module: it depends on nothing else in the crate. The conversions to and from the Rust
//! API's types live beside the device model (`crate::device`).

#![allow(non_camel_case_types)]

use std::ffi::{c_char, c_void};

/// A status code: `HAPTIX_STATUS_OK` (0) or one of the `HAPTIX_STATUS_*` errors.
pub type haptix_status = u32;

/// Success.
pub const HAPTIX_STATUS_OK: haptix_status = 0;
/// An argument was out of range, malformed or inconsistent.
pub const HAPTIX_STATUS_INVALID_ARGUMENT: haptix_status = 7001;
/// A required pointer was NULL.
pub const HAPTIX_STATUS_NULL_POINTER: haptix_status = 7002;
/// A string was not valid UTF-8.
pub const HAPTIX_STATUS_INVALID_UTF8: haptix_status = 7003;
/// A value was NaN or infinite; the command was not applied and the output went to its safe state.
pub const HAPTIX_STATUS_NOT_FINITE: haptix_status = 7004;
/// No such plugin, device or extension.
pub const HAPTIX_STATUS_NOT_FOUND: haptix_status = 7005;
/// The device does not support this role, mode or call.
pub const HAPTIX_STATUS_UNSUPPORTED: haptix_status = 7006;
/// The device is not started; forces are off.
pub const HAPTIX_STATUS_NOT_STARTED: haptix_status = 7007;
/// The device is latched faulted and outputs zero force.
pub const HAPTIX_STATUS_FAULTED: haptix_status = 7008;
/// The device or its driver reported an error; `last_error` says which.
pub const HAPTIX_STATUS_DEVICE_ERROR: haptix_status = 7009;
/// A caller-provided buffer was too small.
pub const HAPTIX_STATUS_BUFFER_TOO_SMALL: haptix_status = 7010;
/// A plugin file was refused by the loader.
pub const HAPTIX_STATUS_PLUGIN_REFUSED: haptix_status = 7011;
/// A configuration string was rejected.
pub const HAPTIX_STATUS_CONFIG: haptix_status = 7012;
/// Operating-system I/O failed.
pub const HAPTIX_STATUS_IO: haptix_status = 7013;
/// A timeout or watchdog expired.
pub const HAPTIX_STATUS_TIMEOUT: haptix_status = 7014;
/// A panic was caught at the boundary; the device is latched faulted with zero output.
pub const HAPTIX_STATUS_PANIC: haptix_status = 7099;

/// The ABI major version: a plugin of another major is refused.
pub const HAPTIX_ABI_VERSION_MAJOR: u32 = 1;
/// The ABI minor version: a plugin with a newer minor than the host's is refused.
pub const HAPTIX_ABI_VERSION_MINOR: u32 = 0;

/// The device is a master (haptic handle).
pub const HAPTIX_ROLE_MASTER: u32 = 1;
/// The device is a slave (robot or virtual tool).
pub const HAPTIX_ROLE_SLAVE: u32 = 2;
/// The device is a cutaneous (fingertip) display.
pub const HAPTIX_ROLE_CUTANEOUS: u32 = 4;

/// Renders force.
pub const HAPTIX_CAP_FORCE_OUTPUT: u32 = 1;
/// Has buttons.
pub const HAPTIX_CAP_BUTTONS: u32 = 2;
/// Measures contact force.
pub const HAPTIX_CAP_FORCE_SENSOR: u32 = 4;
/// Compensates its own gravity.
pub const HAPTIX_CAP_GRAVITY_COMPENSATION: u32 = 8;
/// Follows position set-points.
pub const HAPTIX_CAP_POSITION_CONTROL: u32 = 16;
/// Takes force (or current) commands.
pub const HAPTIX_CAP_FORCE_CONTROL: u32 = 32;
/// A simulation, not hardware.
pub const HAPTIX_CAP_SIMULATED: u32 = 0x8000_0000;

/// Device status: open, forces off.
pub const HAPTIX_DEVICE_IDLE: u32 = 0;
/// Device status: started, commands applied.
pub const HAPTIX_DEVICE_RUNNING: u32 = 1;
/// Device status: latched in its safe state after a fault.
pub const HAPTIX_DEVICE_FAULTED: u32 = 2;

/// Slave command mode: hold the current position (the safe command).
pub const HAPTIX_SLAVE_HOLD: u32 = 0;
/// Slave command mode: follow `position` with `velocity` feed-forward.
pub const HAPTIX_SLAVE_POSITION: u32 = 1;
/// Slave command mode: apply `force`.
pub const HAPTIX_SLAVE_FORCE: u32 = 2;

/// A 3-vector: position (m), velocity (m/s) or force (N), in the device's base frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_vec3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// An ABI version: major must match, minor may be older than the host's.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct haptix_abi_version {
    /// Incompatible changes.
    pub major: u32,
    /// Compatible additions.
    pub minor: u32,
}

/// The version a plugin built against this crate reports.
pub const HAPTIX_ABI_VERSION: haptix_abi_version = haptix_abi_version {
    major: HAPTIX_ABI_VERSION_MAJOR,
    minor: HAPTIX_ABI_VERSION_MINOR,
};

/// Physical limits of a device (SI).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_limits {
    /// Largest force norm rendered or commanded (N).
    pub max_force: f64,
    /// Largest speed (m/s).
    pub max_velocity: f64,
    /// Largest fingertip force (N); 0 without a cutaneous role.
    pub max_fingertip_force: f64,
    /// Workspace corner with the smallest coordinates (m).
    pub workspace_min: haptix_vec3,
    /// Workspace corner with the largest coordinates (m).
    pub workspace_max: haptix_vec3,
}

/// One device a plugin can open, as listed by `enumerate`. Strings are owned by the plugin and stay
/// valid until its next `enumerate` or `deinit`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct haptix_device_desc {
    /// The id to pass to `open`.
    pub id: *const c_char,
    /// A human-readable name.
    pub name: *const c_char,
    /// `HAPTIX_ROLE_*` bits.
    pub roles: u32,
}

/// What a device is. The caller sets `struct_size` to `sizeof(haptix_device_info)`; strings are owned
/// by the plugin and stay valid until the device is closed.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct haptix_device_info {
    /// Set by the caller: the size of the struct it passes.
    pub struct_size: u32,
    /// `HAPTIX_ROLE_*` bits.
    pub roles: u32,
    /// `HAPTIX_CAP_*` bits.
    pub capabilities: u32,
    /// Degrees of freedom.
    pub dof: u32,
    /// The id it was opened by.
    pub id: *const c_char,
    /// A human-readable name.
    pub name: *const c_char,
    /// The maker.
    pub vendor: *const c_char,
    /// The model.
    pub model: *const c_char,
    /// The serial number, or "".
    pub serial: *const c_char,
    /// Physical limits.
    pub limits: haptix_limits,
}

/// Command to a master for one tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_master_command {
    /// The force to render (N).
    pub force: haptix_vec3,
}

/// State of a master at one tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_master_state {
    /// Device time (s).
    pub t: f64,
    /// Handle position (m).
    pub position: haptix_vec3,
    /// Handle velocity (m/s).
    pub velocity: haptix_vec3,
    /// The force applied now, after the device's limits (N).
    pub force: haptix_vec3,
    /// Buttons, one bit each.
    pub buttons: u32,
}

/// Command to a slave for one tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_slave_command {
    /// `HAPTIX_SLAVE_HOLD`, `HAPTIX_SLAVE_POSITION` or `HAPTIX_SLAVE_FORCE`.
    pub mode: u32,
    /// Set-point position (m), for `HAPTIX_SLAVE_POSITION`.
    pub position: haptix_vec3,
    /// Set-point velocity (m/s), for `HAPTIX_SLAVE_POSITION`.
    pub velocity: haptix_vec3,
    /// Force (N), for `HAPTIX_SLAVE_FORCE`.
    pub force: haptix_vec3,
}

/// State of a slave at one tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_slave_state {
    /// Device time (s).
    pub t: f64,
    /// Tool position (m).
    pub position: haptix_vec3,
    /// Tool velocity (m/s).
    pub velocity: haptix_vec3,
    /// Measured contact force exerted by the environment on the tool (N).
    pub contact_force: haptix_vec3,
}

/// Command to a cutaneous display for one tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_cutaneous_command {
    /// Desired fingertip force, fingertip frame, +z into the finger pad (N).
    pub force: haptix_vec3,
}

/// State of a cutaneous display at one tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_cutaneous_state {
    /// Device time (s).
    pub t: f64,
    /// Force measured by the platform sensors, fingertip frame (N).
    pub force: haptix_vec3,
    /// The force being rendered toward after the device's limits (N).
    pub target: haptix_vec3,
}

/// A device opened by a plugin: its table of functions and the plugin's own data.
#[repr(C)]
#[derive(Debug)]
pub struct haptix_device {
    /// The device's functions; valid until `close`.
    pub vtable: *const haptix_device_vtable,
    /// The plugin's data; the host never touches it.
    pub data: *mut c_void,
}

/// The master role: one exchange per tick.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct haptix_master_vtable {
    /// `sizeof(haptix_master_vtable)` as the plugin was built.
    pub struct_size: u32,
    /// `[servo]` Applies `command` (NULL: keep the last) and writes this tick's state to `out`.
    pub exchange: Option<
        unsafe extern "C" fn(
            device: *mut haptix_device,
            command: *const haptix_master_command,
            out: *mut haptix_master_state,
        ) -> haptix_status,
    >,
}

/// The slave role: one exchange per tick.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct haptix_slave_vtable {
    /// `sizeof(haptix_slave_vtable)` as the plugin was built.
    pub struct_size: u32,
    /// `[servo]` Applies `command` (NULL: keep the last) and writes this tick's state to `out`.
    pub exchange: Option<
        unsafe extern "C" fn(
            device: *mut haptix_device,
            command: *const haptix_slave_command,
            out: *mut haptix_slave_state,
        ) -> haptix_status,
    >,
}

/// The cutaneous role: one exchange per tick.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct haptix_cutaneous_vtable {
    /// `sizeof(haptix_cutaneous_vtable)` as the plugin was built.
    pub struct_size: u32,
    /// `[servo]` Applies `command` (NULL: keep the last) and writes this tick's state to `out`.
    pub exchange: Option<
        unsafe extern "C" fn(
            device: *mut haptix_device,
            command: *const haptix_cutaneous_command,
            out: *mut haptix_cutaneous_state,
        ) -> haptix_status,
    >,
}

/// The functions of a device. Required: every function up to `close`; `last_error` and
/// `get_extension` may be NULL. Role tables are NULL when the device does not play the role.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct haptix_device_vtable {
    /// `sizeof(haptix_device_vtable)` as the plugin was built; fields are only ever added at the end.
    pub struct_size: u32,
    /// `[main]` Writes what the device is into `out` (the caller sets `out->struct_size`).
    pub info: Option<
        unsafe extern "C" fn(
            device: *mut haptix_device,
            out: *mut haptix_device_info,
        ) -> haptix_status,
    >,
    /// `[main]` Enables output at `servo_rate_hz`; forces stay zero until the first command. May
    /// allocate.
    pub start: Option<
        unsafe extern "C" fn(device: *mut haptix_device, servo_rate_hz: f64) -> haptix_status,
    >,
    /// `[main]` Zeroes output, safe state.
    pub stop: Option<unsafe extern "C" fn(device: *mut haptix_device) -> haptix_status>,
    /// `[any]` `HAPTIX_DEVICE_IDLE`, `HAPTIX_DEVICE_RUNNING` or `HAPTIX_DEVICE_FAULTED`.
    pub status: Option<unsafe extern "C" fn(device: *mut haptix_device) -> u32>,
    /// `[main]` Zeroes output and frees the device; `device` is invalid afterwards.
    pub close: Option<unsafe extern "C" fn(device: *mut haptix_device)>,
    /// `[any]` Copies the last error message into `buf` by the string rule: UTF-8, always
    /// NUL-terminated when `len > 0` (cut to fit, then `HAPTIX_STATUS_BUFFER_TOO_SMALL`), the full
    /// length without NUL in `out_len` when it is not NULL; `buf` may be NULL only with `len == 0`.
    /// May be NULL.
    pub last_error: Option<
        unsafe extern "C" fn(
            device: *mut haptix_device,
            buf: *mut c_char,
            len: usize,
            out_len: *mut usize,
        ) -> haptix_status,
    >,
    /// `[any]` A device extension table by id, or NULL. May be NULL.
    pub get_extension: Option<
        unsafe extern "C" fn(device: *mut haptix_device, id: *const c_char) -> *const c_void,
    >,
    /// The master role, or NULL.
    pub master: *const haptix_master_vtable,
    /// The slave role, or NULL.
    pub slave: *const haptix_slave_vtable,
    /// The cutaneous role, or NULL.
    pub cutaneous: *const haptix_cutaneous_vtable,
}

/// The one symbol a plugin exports, named `haptix_entry`. Required: every function but
/// `get_extension` and `last_error`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct haptix_plugin_entry {
    /// The ABI the plugin was built against; checked before anything else.
    pub abi: haptix_abi_version,
    /// `sizeof(haptix_plugin_entry)` as the plugin was built.
    pub struct_size: u32,
    /// The plugin's name (`"sim"`), UTF-8, static.
    pub name: *const c_char,
    /// The plugin's version (`"0.1.0"`), UTF-8, static.
    pub version: *const c_char,
    /// `[main]` Called once after loading, with the folder the plugin file is in.
    pub init: Option<unsafe extern "C" fn(plugin_dir: *const c_char) -> haptix_status>,
    /// `[main]` Called once before unloading, after every device is closed; joins the plugin's threads.
    pub deinit: Option<unsafe extern "C" fn()>,
    /// `[main]` Writes up to `capacity` descriptions to `out` (NULL when `capacity` is 0) and the number
    /// of devices to `out_len`. Returns `HAPTIX_STATUS_BUFFER_TOO_SMALL` (with `out_len` written) when
    /// `capacity` is too small.
    pub enumerate: Option<
        unsafe extern "C" fn(
            out: *mut haptix_device_desc,
            capacity: usize,
            out_len: *mut usize,
        ) -> haptix_status,
    >,
    /// `[main]` Opens a device by id with a configuration string (TOML; NULL or "" for defaults).
    /// Forces are off until `start`.
    pub open: Option<
        unsafe extern "C" fn(
            device_id: *const c_char,
            config: *const c_char,
            out: *mut *mut haptix_device,
        ) -> haptix_status,
    >,
    /// `[any]` A plugin extension table by id (`"org.haptix.x/1"`), or NULL. May be NULL.
    pub get_extension: Option<unsafe extern "C" fn(id: *const c_char) -> *const c_void>,
    /// `[main]` Copies the message of the last failed `init`, `enumerate` or `open` into `buf` with
    /// the `(buf, len, out_len)` convention of `haptix_device_vtable.last_error`. May be NULL.
    pub last_error: Option<
        unsafe extern "C" fn(buf: *mut c_char, len: usize, out_len: *mut usize) -> haptix_status,
    >,
}

// SAFETY: the entry is immutable static data (string literals and function pointers).
unsafe impl Sync for haptix_plugin_entry {}
// SAFETY: as above; a copy of it points to the same immutable static data.
unsafe impl Send for haptix_plugin_entry {}
// SAFETY: as above; the tables are immutable once the plugin returns them.
unsafe impl Sync for haptix_device_vtable {}
// SAFETY: the tables are immutable once the plugin returns them.
unsafe impl Send for haptix_device_vtable {}

/// `size_of::<T>()` as the `u32` that `struct_size` fields hold.
pub const fn struct_size<T>() -> u32 {
    // Every ABI struct is far below 4 GiB.
    std::mem::size_of::<T>() as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_what_the_header_says() {
        // These sizes are part of the ABI: changing them is a major version.
        assert_eq!(std::mem::size_of::<haptix_vec3>(), 24);
        assert_eq!(std::mem::size_of::<haptix_master_state>(), 88);
        assert_eq!(std::mem::size_of::<haptix_slave_command>(), 80);
        assert_eq!(std::mem::size_of::<haptix_device>(), 16);
    }
}
