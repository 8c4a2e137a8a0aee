//! The C API of haptix (`libhaptix`), and the header `include/haptix.h` that also carries the plugin
//! ABI, so that a device plugin can be written in C against that header alone.
//!
//! Conventions (after rustls-ffi): prefix `haptix_` / `HAPTIX_`; status codes are `uint32_t`
//! (`HAPTIX_STATUS_OK` = 0); outputs are written only on success; no panic crosses into C.
//!
//! The header is generated with a pinned cbindgen by the test `header_is_fresh`; CI fails when the
//! checked-in header is stale. Regenerate with `HAPTIX_BLESS=1 cargo test -p haptix-c --test header`.

#![allow(non_camel_case_types)]

use std::ffi::{CStr, c_char};

use haptix::ErrorKind;
pub use haptix::abi::*;

mod ffi;

pub mod channel;
pub mod device;
pub mod needle;
pub mod record;
pub mod registry;
pub mod servo;
pub mod shutdown;

pub use channel::*;
pub use device::*;
pub use needle::*;
pub use record::*;
pub use registry::*;
pub use servo::*;
pub use shutdown::*;

/// Major version of libhaptix.
pub const HAPTIX_VERSION_MAJOR: u32 = 0;
/// Minor version of libhaptix.
pub const HAPTIX_VERSION_MINOR: u32 = 1;
/// Patch version of libhaptix.
pub const HAPTIX_VERSION_PATCH: u32 = 0;

const VERSION: &CStr = {
    match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
        Ok(v) => v,
        Err(_) => panic!("version contains NUL"),
    }
};

/// `[any]` The library's version as a static string, `"MAJOR.MINOR.PATCH"`. Never NULL.
#[unsafe(no_mangle)]
pub extern "C" fn haptix_version() -> *const c_char {
    VERSION.as_ptr()
}

/// `[any]` A static, NUL-terminated description of a status code. Never NULL; unknown codes give
/// "unknown status".
#[unsafe(no_mangle)]
pub extern "C" fn haptix_status_describe(status: haptix_status) -> *const c_char {
    if status == HAPTIX_STATUS_OK {
        return c"ok".as_ptr();
    }
    let known = matches!(status, 7001..=7014 | 7099);
    if !known {
        return c"unknown status".as_ptr();
    }
    match ErrorKind::from_status(status) {
        Some(ErrorKind::InvalidArgument) => c"invalid argument".as_ptr(),
        Some(ErrorKind::NullPointer) => c"a required pointer was NULL".as_ptr(),
        Some(ErrorKind::InvalidUtf8) => c"a string was not valid UTF-8".as_ptr(),
        Some(ErrorKind::NotFinite) => c"a value was NaN or infinite and was not applied".as_ptr(),
        Some(ErrorKind::NotFound) => c"not found".as_ptr(),
        Some(ErrorKind::Unsupported) => c"not supported by this device".as_ptr(),
        Some(ErrorKind::NotStarted) => c"the device is not started; forces are off".as_ptr(),
        Some(ErrorKind::Faulted) => c"the device is faulted and outputs zero force".as_ptr(),
        Some(ErrorKind::Device) => c"the device reported an error".as_ptr(),
        Some(ErrorKind::BufferTooSmall) => c"the buffer is too small".as_ptr(),
        Some(ErrorKind::PluginRefused) => c"the plugin was refused by the loader".as_ptr(),
        Some(ErrorKind::Config) => c"the configuration was rejected".as_ptr(),
        Some(ErrorKind::Io) => c"I/O error".as_ptr(),
        Some(ErrorKind::Panic) => {
            c"a panic was caught at the boundary; the device is faulted".as_ptr()
        }
        Some(ErrorKind::Timeout) => c"a timeout or watchdog expired".as_ptr(),
        _ => c"unknown status".as_ptr(),
    }
}

/// `[any]` The message of the last failed call on this thread (every `haptix_*` function that
/// returns an error records one, naming what failed), with the `(buf, len, out_len)` convention of
/// `haptix_registry_plugin_name`; `""` when none failed yet. Errors of device calls are also kept on
/// the device (`haptix_device_last_error`), readable from another thread.
///
/// # Safety
/// `buf` is NULL or valid for `len` bytes of writes; `out_len` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_last_error(
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> haptix_status {
    let copied = ffi::with_last_error(|m| {
        // SAFETY: the caller's contract on `buf`, `len` and `out_len`.
        std::panic::catch_unwind(|| unsafe { ffi::copy_out(m, buf, len, out_len) })
    });
    match copied {
        Ok(Ok(())) => HAPTIX_STATUS_OK,
        // Not recorded as the last error: that would overwrite the message being asked for.
        Ok(Err(e)) => e.status(),
        Err(_) => HAPTIX_STATUS_PANIC,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describe_matches_the_rust_descriptions() {
        for s in (7001..=7014).chain([7099]) {
            let kind = ErrorKind::from_status(s).unwrap();
            // SAFETY: static NUL-terminated strings.
            let c = unsafe { CStr::from_ptr(haptix_status_describe(s)) };
            assert_eq!(c.to_str().unwrap(), kind.describe(), "status {s}");
        }
        // SAFETY: as above.
        let unknown = unsafe { CStr::from_ptr(haptix_status_describe(12345)) };
        assert_eq!(unknown.to_str().unwrap(), "unknown status");
    }

    #[test]
    fn version_string_matches_macros() {
        // SAFETY: static NUL-terminated string.
        let v = unsafe { CStr::from_ptr(haptix_version()) }
            .to_str()
            .unwrap();
        assert_eq!(
            v,
            format!("{HAPTIX_VERSION_MAJOR}.{HAPTIX_VERSION_MINOR}.{HAPTIX_VERSION_PATCH}")
        );
    }
}
