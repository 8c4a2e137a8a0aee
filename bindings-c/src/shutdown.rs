//! Process-end safety: `haptix_install_process_guards`, `haptix_disable_process_guards`,
//! `haptix_safe_shutdown`, `haptix_shutdown_requested` (see docs/c-api.md, "When the process ends").

use std::time::Duration;

use haptix::Error;

use crate::ffi::{guard, write_out};
use crate::haptix_status;

/// `[main]` Installs the process guards now; the first `haptix_registry_open` does it otherwise. They
/// are: a watcher of SIGINT, SIGTERM, SIGHUP and SIGQUIT (the library's handler only wakes a thread of
/// its own; that thread ends every servo loop, zeroes, stops and closes every open device, then
/// re-raises the signal with its default action, so the exit status stays 128+N) and an `atexit`
/// handler that zeroes, stops and closes every device still open when the process calls `exit()`
/// or returns from `main`. Idempotent. Writes 1 to `*out_installed` (may be NULL) when they are
/// installed, 0 when the host opted out (`HAPTIX_NO_PROCESS_GUARDS=1` in the environment, or
/// `haptix_disable_process_guards`).
///
/// # Safety
/// `out_installed` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_install_process_guards(out_installed: *mut u32) -> haptix_status {
    guard("haptix_install_process_guards", || {
        let installed = haptix::shutdown::install_guards()?;
        if !out_installed.is_null() {
            // SAFETY: not NULL, valid for a write by the contract.
            unsafe { write_out(out_installed, u32::from(installed)) };
        }
        Ok(())
    })
}

/// `[main]` Keeps the process guards from being installed, for a host with signal handlers of its
/// own: call it before the first `haptix_registry_open`. That host then calls
/// `haptix_safe_shutdown` itself when it ends (from its main loop, never from a signal handler).
/// `HAPTIX_STATUS_INVALID_ARGUMENT` when the guards are installed already.
#[unsafe(no_mangle)]
pub extern "C" fn haptix_disable_process_guards() -> haptix_status {
    guard(
        "haptix_disable_process_guards",
        haptix::shutdown::disable_guards,
    )
}

/// `[main]` Ends every servo loop of the process (each stops calling its callback after the current
/// tick), waits up to `grace_s` seconds for them, then zeroes, stops and closes every device opened
/// through the library that is still open. One-way: devices closed here answer every later call
/// with `HAPTIX_STATUS_FAULTED`, and a servo loop started afterwards ends at once; free the handles
/// as usual. Writes the number of devices it closed to `*out_closed` (may be NULL). Call it from an
/// ordinary thread, never from a signal handler (it takes locks and waits). `grace_s` must be finite
/// and in [0, 60].
///
/// # Safety
/// `out_closed` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_safe_shutdown(
    grace_s: f64,
    out_closed: *mut usize,
) -> haptix_status {
    guard("haptix_safe_shutdown", || {
        if !(grace_s.is_finite() && (0.0..=60.0).contains(&grace_s)) {
            return Err(Error::invalid(format!(
                "grace_s must be finite and in [0, 60] s, got {grace_s}"
            )));
        }
        let report = haptix::shutdown::safe_shutdown(Duration::from_secs_f64(grace_s));
        if !out_closed.is_null() {
            // SAFETY: not NULL, valid for a write by the contract.
            unsafe { write_out(out_closed, report.closed) };
        }
        Ok(())
    })
}

/// `[any]` 1 to `*out` once shutdown has been requested (a signal the guards caught, `exit()`, or
/// `haptix_safe_shutdown`), else 0: a host's own loop can poll it to end cleanly.
///
/// # Safety
/// `out` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_shutdown_requested(out: *mut u32) -> haptix_status {
    guard("haptix_shutdown_requested", || {
        crate::ffi::non_null(out, "out")?;
        // SAFETY: not NULL (checked), valid for a write by the contract.
        unsafe { write_out(out, u32::from(haptix::shutdown::requested())) };
        Ok(())
    })
}
