//! The DHD library, loaded at run time: the symbols, their C signatures and the constants.
//!
//! Signatures and values follow Force Dimension's `dhdc.h` of DHD SDK 3.x (read as published in
//! public repositories that vendor it, e.g. the 3.7 header: every device call takes a trailing
//! `char ID`, -1 = the current device; `int` returns are 0 on success, -1 on error with the code in
//! `dhdErrorGetLast()` and a message in `dhdErrorGetLastStr()`, both for the calling thread; the
//! positive non-errors `DHD_TIMEGUARD = 1` and `DHD_MOTOR_SATURATED = 2`; `dhdSetWatchdog` under the
//! header's "expert SDK" heading, "added in release 3.3.2"), and on the SDK's documentation of
//! `dhdSetWatchdog` (period in multiples of 125 us; 0 disables it), of expert mode (expert calls "must
//! be enabled via" `dhdEnableExpertMode`) and of `dhdSetMaxForce` (a limit in N, newer releases only:
//! optional here). No vendor code is used.

use std::ffi::{CStr, c_char, c_double, c_int, c_uchar, c_uint, c_ushort};
use std::path::Path;

use haptix::plugin::VendorLibrary;
use haptix::{Error, Result};
use libloading::Library;

/// The environment variable that names the DHD library file.
pub const LIBRARY_VAR: &str = "HAPTIX_DHD_LIB";

/// The names tried on the library search path when neither the config nor [`LIBRARY_VAR`] names a file.
#[cfg(target_os = "linux")]
pub const DEFAULT_LIBRARIES: &[&str] = &["libdhd.so", "libdhd.so.3"];
/// The names tried on the library search path when neither the config nor [`LIBRARY_VAR`] names a file.
#[cfg(target_os = "macos")]
pub const DEFAULT_LIBRARIES: &[&str] = &["libdhd.dylib", "libdhd.3.dylib"];
/// The names tried on the library search path when neither the config nor [`LIBRARY_VAR`] names a file.
#[cfg(windows)]
pub const DEFAULT_LIBRARIES: &[&str] = &["dhd64.dll", "dhd.dll"];
/// The names tried on the library search path when neither the config nor [`LIBRARY_VAR`] names a file.
#[cfg(not(any(target_os = "linux", target_os = "macos", windows)))]
pub const DEFAULT_LIBRARIES: &[&str] = &["libdhd.so"];

/// `DHD_DEVICE_OMEGA3`: what `dhdGetSystemType` returns for an omega.3.
pub const DHD_DEVICE_OMEGA3: c_int = 33;
/// `DHD_ON`.
pub const DHD_ON: c_int = 1;
/// `DHD_OFF`.
pub const DHD_OFF: c_int = 0;
/// `DHD_TIMEGUARD`: not an error; the call came too soon and the last value stands.
pub const DHD_TIMEGUARD: c_int = 1;
/// `DHD_MOTOR_SATURATED`: not an error; the force was scaled down to what the motors give.
pub const DHD_MOTOR_SATURATED: c_int = 2;
/// Room for the status array (`DHD_MAX_STATUS` is 16 in SDK 3.7; later releases may add entries).
pub const STATUS_LEN: usize = 32;
/// `DHD_STATUS_CONNECTED`: the device is connected.
pub const DHD_STATUS_CONNECTED: usize = 1;
/// `DHD_STATUS_FORCE`: forces are on.
pub const DHD_STATUS_FORCE: usize = 5;
/// `DHD_STATUS_BRAKE`: BRAKE mode (forces off, electromagnetic brakes on).
pub const DHD_STATUS_BRAKE: usize = 6;
/// `DHD_STATUS_FORCEOFFCAUSE`: why forces went off (`DHD_FORCEOFF_*`).
pub const DHD_STATUS_FORCEOFFCAUSE: usize = 14;
/// `DHD_FORCEOFF_NONE` .. `DHD_FORCEOFF_DEADMAN`.
pub const DHD_FORCEOFF_NONE: c_int = 0;
/// The force button was pressed.
pub const DHD_FORCEOFF_BUTTON: c_int = 1;
/// The velocity safety threshold was exceeded.
pub const DHD_FORCEOFF_VELOCITY: c_int = 2;
/// The firmware watchdog expired.
pub const DHD_FORCEOFF_WATCHDOG: c_int = 3;
/// Software (`dhdEnableForce(DHD_OFF)`, another program).
pub const DHD_FORCEOFF_SOFTWARE: c_int = 4;
/// The USB cable was disconnected.
pub const DHD_FORCEOFF_USBDISCN: c_int = 5;
/// The dead-man switch was released.
pub const DHD_FORCEOFF_DEADMAN: c_int = 6;
/// `DHD_ERROR_COM` (`enum dhd_errors`): communication error between the host and the device.
pub const DHD_ERROR_COM: c_int = 2;
/// `DHD_ERROR_EXPERT_MODE_DISABLED` (`enum dhd_errors`, the tenth enumerator): an expert-SDK call
/// without `dhdEnableExpertMode`.
pub const DHD_ERROR_EXPERT_MODE_DISABLED: c_int = 9;
/// The default device id (`char ID = -1`).
pub const DEFAULT_ID: c_char = -1i8 as c_char;
/// The watchdog's unit (s).
pub const WATCHDOG_UNIT_S: f64 = 125e-6;

/// Why forces went off, in words.
pub fn force_off_cause(cause: c_int) -> String {
    match cause {
        DHD_FORCEOFF_BUTTON => "the force button on the device was pressed".into(),
        DHD_FORCEOFF_VELOCITY => {
            "the controller's velocity safety threshold was exceeded (the handle moved too fast)".into()
        }
        DHD_FORCEOFF_WATCHDOG => {
            "the firmware watchdog expired: no force reached the device within its period (the host stopped feeding it)".into()
        }
        DHD_FORCEOFF_SOFTWARE => "forces were switched off by software (dhdEnableForce off, or another program)".into(),
        DHD_FORCEOFF_USBDISCN => "the USB cable was disconnected".into(),
        DHD_FORCEOFF_DEADMAN => "the dead-man switch was released".into(),
        other => format!("forces are off (DHD_STATUS_FORCEOFFCAUSE = {other})"),
    }
}

/// A DHD error as read from `dhdErrorGetLast` / `dhdErrorGetLastStr`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct DhdError {
    /// The `enum dhd_errors` code.
    pub(crate) code: c_int,
    /// The library's message for it.
    pub(crate) message: String,
}

impl std::fmt::Display for DhdError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (DHD error {})", self.message, self.code)
    }
}

type Triple = unsafe extern "C" fn(*mut c_double, *mut c_double, *mut c_double, c_char) -> c_int;

/// The resolved DHD symbols, kept with the library that owns them.
pub(crate) struct Dhd {
    path: String,
    get_device_count: unsafe extern "C" fn() -> c_int,
    open: unsafe extern "C" fn() -> c_int,
    open_id: unsafe extern "C" fn(c_char) -> c_int,
    open_serial: Option<unsafe extern "C" fn(c_int) -> c_int>,
    close: unsafe extern "C" fn(c_char) -> c_int,
    stop: unsafe extern "C" fn(c_char) -> c_int,
    get_system_type: unsafe extern "C" fn(c_char) -> c_int,
    get_serial_number: unsafe extern "C" fn(*mut c_ushort, c_char) -> c_int,
    enable_force: unsafe extern "C" fn(c_uchar, c_char) -> c_int,
    set_brakes: unsafe extern "C" fn(c_int, c_char) -> c_int,
    set_gravity_compensation: unsafe extern "C" fn(c_int, c_char) -> c_int,
    set_max_force: Option<unsafe extern "C" fn(c_double, c_char) -> c_int>,
    set_watchdog: Option<unsafe extern "C" fn(c_uchar, c_char) -> c_int>,
    enable_expert_mode: Option<unsafe extern "C" fn() -> c_int>,
    disable_expert_mode: Option<unsafe extern "C" fn() -> c_int>,
    get_position: Triple,
    get_linear_velocity: Triple,
    set_force: unsafe extern "C" fn(c_double, c_double, c_double, c_char) -> c_int,
    get_button_mask: unsafe extern "C" fn(c_char) -> c_uint,
    get_status: unsafe extern "C" fn(*mut c_int, c_char) -> c_int,
    error_get_last: unsafe extern "C" fn() -> c_int,
    error_get_last_str: unsafe extern "C" fn() -> *const c_char,
    // Last: the symbols above point into it.
    _lib: Library,
}

impl std::fmt::Debug for Dhd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dhd").field("path", &self.path).finish()
    }
}

/// Where the DHD library is looked for, and the error when it is missing.
const LIBRARY: VendorLibrary<'static> = VendorLibrary {
    plugin: crate::NAME,
    description: "Force Dimension's DHD library",
    env_var: LIBRARY_VAR,
    defaults: DEFAULT_LIBRARIES,
    install_hint: "Install the Force Dimension SDK",
};

impl Dhd {
    /// Loads the DHD library and resolves every symbol; a clear error when it is absent.
    pub(crate) fn load(explicit: Option<&Path>) -> Result<Dhd> {
        let (lib, path) = LIBRARY.load(explicit)?;
        Self::resolve(lib, path.display().to_string())
    }

    fn resolve(lib: Library, path: String) -> Result<Dhd> {
        macro_rules! sym {
            ($name:literal) => {{
                // SAFETY: the type is the symbol's C signature in dhdc.h (see the module docs); the
                // pointer is kept next to the library, which outlives it.
                match unsafe { lib.get(concat!($name, "\0").as_bytes()) } {
                    Ok(s) => *s,
                    Err(e) => {
                        return Err(Error::Unsupported(format!(
                            "omega3: {path} is not a usable DHD library: it lacks `{}` ({e})",
                            $name
                        )));
                    }
                }
            }};
        }
        macro_rules! optional {
            ($name:literal) => {
                // SAFETY: as for `sym!`; a missing optional symbol (older SDKs) is `None`.
                unsafe { lib.get(concat!($name, "\0").as_bytes()) }
                    .ok()
                    .map(|s| *s)
            };
        }
        Ok(Dhd {
            get_device_count: sym!("dhdGetDeviceCount"),
            open: sym!("dhdOpen"),
            open_id: sym!("dhdOpenID"),
            open_serial: optional!("dhdOpenSerial"),
            close: sym!("dhdClose"),
            stop: sym!("dhdStop"),
            get_system_type: sym!("dhdGetSystemType"),
            get_serial_number: sym!("dhdGetSerialNumber"),
            enable_force: sym!("dhdEnableForce"),
            set_brakes: sym!("dhdSetBrakes"),
            set_gravity_compensation: sym!("dhdSetGravityCompensation"),
            set_max_force: optional!("dhdSetMaxForce"),
            set_watchdog: optional!("dhdSetWatchdog"),
            enable_expert_mode: optional!("dhdEnableExpertMode"),
            disable_expert_mode: optional!("dhdDisableExpertMode"),
            get_position: sym!("dhdGetPosition"),
            get_linear_velocity: sym!("dhdGetLinearVelocity"),
            set_force: sym!("dhdSetForce"),
            get_button_mask: sym!("dhdGetButtonMask"),
            get_status: sym!("dhdGetStatus"),
            error_get_last: sym!("dhdErrorGetLast"),
            error_get_last_str: sym!("dhdErrorGetLastStr"),
            path,
            _lib: lib,
        })
    }

    /// The file it was loaded from.
    pub(crate) fn path(&self) -> &str {
        &self.path
    }

    /// Identifies this loaded library (the same file loaded twice is one library, one device state).
    pub(crate) fn instance(&self) -> usize {
        self.get_device_count as usize
    }

    /// This thread's last error, to be read right after the failing call (a later successful call
    /// resets it). Allocates: error paths only.
    pub(crate) fn last_error(&self) -> DhdError {
        // SAFETY: resolved with the dhdc.h signature `int dhdErrorGetLast()`.
        let code = unsafe { (self.error_get_last)() };
        // SAFETY: resolved with the dhdc.h signature `const char* dhdErrorGetLastStr()`; it returns a
        // NUL-terminated string owned by the library (or NULL, handled).
        let p = unsafe { (self.error_get_last_str)() };
        let msg = if p.is_null() {
            "no message".to_owned()
        } else {
            // SAFETY: non-NULL and NUL-terminated by the DHD API's contract; copied at once.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        };
        DhdError { code, message: msg }
    }

    pub(crate) fn device_count(&self) -> c_int {
        // SAFETY: `int dhdGetDeviceCount()`.
        unsafe { (self.get_device_count)() }
    }

    pub(crate) fn open(&self) -> c_int {
        // SAFETY: `int dhdOpen()`.
        unsafe { (self.open)() }
    }

    pub(crate) fn open_id(&self, id: c_char) -> c_int {
        // SAFETY: `int dhdOpenID(char ID)`.
        unsafe { (self.open_id)(id) }
    }

    /// `dhdOpenSerial` when the library has it.
    pub(crate) fn open_serial(&self, serial: c_int) -> Option<c_int> {
        // SAFETY: `int dhdOpenSerial(int serial)`.
        self.open_serial.map(|f| unsafe { f(serial) })
    }

    pub(crate) fn close(&self, id: c_char) -> c_int {
        // SAFETY: `int dhdClose(char ID)`.
        unsafe { (self.close)(id) }
    }

    pub(crate) fn stop(&self, id: c_char) -> c_int {
        // SAFETY: `int dhdStop(char ID)`.
        unsafe { (self.stop)(id) }
    }

    pub(crate) fn system_type(&self, id: c_char) -> c_int {
        // SAFETY: `int dhdGetSystemType(char ID)`.
        unsafe { (self.get_system_type)(id) }
    }

    pub(crate) fn serial_number(&self, id: c_char) -> Option<u16> {
        let mut sn: c_ushort = 0;
        // SAFETY: `int dhdGetSerialNumber(ushort *sn, char ID)`; `sn` is a live local.
        let rc = unsafe { (self.get_serial_number)(&mut sn, id) };
        (rc >= 0).then_some(sn)
    }

    pub(crate) fn enable_force(&self, on: bool, id: c_char) -> c_int {
        // SAFETY: `int dhdEnableForce(uchar val, char ID)`.
        unsafe { (self.enable_force)(if on { DHD_ON } else { DHD_OFF } as c_uchar, id) }
    }

    pub(crate) fn set_brakes(&self, on: bool, id: c_char) -> c_int {
        // SAFETY: `int dhdSetBrakes(int val, char ID)`.
        unsafe { (self.set_brakes)(if on { DHD_ON } else { DHD_OFF }, id) }
    }

    pub(crate) fn set_gravity_compensation(&self, on: bool, id: c_char) -> c_int {
        // SAFETY: `int dhdSetGravityCompensation(int val, char ID)`.
        unsafe { (self.set_gravity_compensation)(if on { DHD_ON } else { DHD_OFF }, id) }
    }

    /// `dhdSetMaxForce` when the library has it.
    pub(crate) fn set_max_force(&self, newtons: f64, id: c_char) -> Option<c_int> {
        // SAFETY: `int dhdSetMaxForce(double f, char ID)`.
        self.set_max_force.map(|f| unsafe { f(newtons, id) })
    }

    /// Whether the library has the firmware watchdog (`dhdSetWatchdog`, SDK 3.3.2 and later).
    pub(crate) fn has_watchdog(&self) -> bool {
        self.set_watchdog.is_some()
    }

    /// `dhdSetWatchdog` when the library has it (an expert-SDK call: see [`Dhd::enable_expert_mode`]).
    pub(crate) fn set_watchdog(&self, units: u8, id: c_char) -> Option<c_int> {
        // SAFETY: `int dhdSetWatchdog(unsigned char val, char ID)`.
        self.set_watchdog.map(|f| unsafe { f(units, id) })
    }

    /// `dhdEnableExpertMode` when the library has it.
    pub(crate) fn enable_expert_mode(&self) -> Option<c_int> {
        // SAFETY: `int dhdEnableExpertMode()`.
        self.enable_expert_mode.map(|f| unsafe { f() })
    }

    /// `dhdDisableExpertMode` when the library has it.
    pub(crate) fn disable_expert_mode(&self) -> Option<c_int> {
        // SAFETY: `int dhdDisableExpertMode()`.
        self.disable_expert_mode.map(|f| unsafe { f() })
    }

    pub(crate) fn position(&self, id: c_char) -> (c_int, [f64; 3]) {
        let mut p = [0.0f64; 3];
        let [x, y, z] = &mut p;
        // SAFETY: `int dhdGetPosition(double*, double*, double*, char ID)`; three live locals.
        let rc = unsafe { (self.get_position)(x, y, z, id) };
        (rc, p)
    }

    pub(crate) fn linear_velocity(&self, id: c_char) -> (c_int, [f64; 3]) {
        let mut v = [0.0f64; 3];
        let [x, y, z] = &mut v;
        // SAFETY: `int dhdGetLinearVelocity(double*, double*, double*, char ID)`; three live locals.
        let rc = unsafe { (self.get_linear_velocity)(x, y, z, id) };
        (rc, v)
    }

    pub(crate) fn set_force(&self, f: [f64; 3], id: c_char) -> c_int {
        // SAFETY: `int dhdSetForce(double fx, double fy, double fz, char ID)`.
        unsafe { (self.set_force)(f[0], f[1], f[2], id) }
    }

    pub(crate) fn button_mask(&self, id: c_char) -> u32 {
        // SAFETY: `uint dhdGetButtonMask(char ID)`.
        unsafe { (self.get_button_mask)(id) }
    }

    pub(crate) fn status(&self, id: c_char) -> (c_int, [c_int; STATUS_LEN]) {
        let mut s = [0 as c_int; STATUS_LEN];
        // SAFETY: `int dhdGetStatus(int status[DHD_MAX_STATUS], char ID)`; the buffer holds
        // STATUS_LEN >= DHD_MAX_STATUS ints.
        let rc = unsafe { (self.get_status)(s.as_mut_ptr(), id) };
        (rc, s)
    }
}
