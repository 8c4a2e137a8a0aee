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

#[cfg(test)]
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

thread_local! {
    /// The text for an unknown code, per thread: "unknown status 4294967295" and a NUL fit.
    static UNKNOWN: std::cell::RefCell<[u8; 32]> = const { std::cell::RefCell::new([0; 32]) };
}

/// "unknown status N" in this thread's buffer, valid until the next such call on the thread.
fn unknown_status(status: haptix_status) -> *const c_char {
    use std::io::Write as _;
    // `try_with`: never a panic, also while the thread's storage is being torn down.
    UNKNOWN
        .try_with(|b| match b.try_borrow_mut() {
            Ok(mut b) => {
                *b = [0; 32];
                // 15 + at most 10 digits + NUL fit in 32 bytes: the write cannot fail.
                let _ = write!(&mut b[..31], "unknown status {status}");
                b.as_ptr().cast()
            }
            Err(_) => c"unknown status".as_ptr(),
        })
        .unwrap_or(c"unknown status".as_ptr())
}

/// `[any]` A NUL-terminated description of a status code, from the one table of statuses that the
/// Rust API uses too (`haptix::error::STATUSES`). Never NULL. A known code's text is static;
/// an unknown code gives "unknown status N" (N in decimal) in a buffer of the calling thread that
/// stays valid until its next call with an unknown code.
#[unsafe(no_mangle)]
pub extern "C" fn haptix_status_describe(status: haptix_status) -> *const c_char {
    match haptix::error::status_info(status) {
        Some(r) => r.description.as_ptr(),
        None => unknown_status(status),
    }
}

/// `[any]` The name of a status code's constant (`"HAPTIX_STATUS_NOT_FOUND"`), static and
/// NUL-terminated, from the same table as `haptix_status_describe`; "unknown status N" (as there) for
/// a code the ABI does not define. Never NULL.
#[unsafe(no_mangle)]
pub extern "C" fn haptix_status_name(status: haptix_status) -> *const c_char {
    match haptix::error::status_info(status) {
        Some(r) => r.name.as_ptr(),
        None => unknown_status(status),
    }
}

/// `[any]` The message of the last failed call on this thread (every `haptix_*` function that
/// returns an error records one, naming what failed), under the string rule of the header (see
/// `haptix_registry_plugin_name`). When no call has failed on this thread the message is empty:
/// `HAPTIX_STATUS_OK`, `*out_len` = 0 and `buf` = `""` (when `len > 0`), also for
/// `haptix_last_error(NULL, 0, NULL)`. Errors of device calls are also kept on the device
/// (`haptix_device_last_error`), readable from another thread. Reading it never changes it.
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

    fn text(p: *const c_char) -> String {
        // SAFETY: the library's NUL-terminated strings.
        unsafe { CStr::from_ptr(p) }.to_str().unwrap().to_owned()
    }

    #[test]
    fn describe_and_name_come_from_the_one_table() {
        for r in haptix::error::STATUSES {
            assert_eq!(
                text(haptix_status_describe(r.status)),
                r.description.to_str().unwrap()
            );
            assert_eq!(text(haptix_status_name(r.status)), r.name.to_str().unwrap());
        }
        for k in ErrorKind::ALL {
            assert_eq!(text(haptix_status_describe(k.status())), k.describe());
        }
        assert_eq!(text(haptix_status_describe(0)), "ok");
        assert_eq!(text(haptix_status_describe(12345)), "unknown status 12345");
        assert_eq!(
            text(haptix_status_name(u32::MAX)),
            "unknown status 4294967295"
        );
    }

    #[test]
    fn last_error_with_nothing_failed_is_ok_and_empty() {
        let mut n = 99usize;
        // SAFETY: a length query with a valid `out_len`.
        let s = unsafe { haptix_last_error(std::ptr::null_mut(), 0, &mut n) };
        assert_eq!((s, n), (HAPTIX_STATUS_OK, 0));
        // SAFETY: a length query with NULL everywhere.
        let s = unsafe { haptix_last_error(std::ptr::null_mut(), 0, std::ptr::null_mut()) };
        assert_eq!(s, HAPTIX_STATUS_OK);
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
