//! A test-only stand-in for Force Dimension's DHD library (`libdhd.so`), so that the haptix Omega 3
//! plugin is tested without the hardware or the proprietary SDK.
//!
//! It exports the DHD C symbols the plugin uses, with the signatures of the SDK's `dhdc.h` (3.x:
//! every device call takes a trailing `char ID`, -1 = the current device), the same numeric constants
//! (`enum dhd_errors`, `DHD_STATUS_*`, `DHD_FORCEOFF_*`, `DHD_DEVICE_OMEGA3 = 33`, `DHD_TIMEGUARD = 1`,
//! `DHD_MOTOR_SATURATED = 2`) and the vendor's rules, each marked `Rule:` below with where it is
//! documented. "dhdc.h" is the SDK header (3.7 as published); "SDK doc" is Force Dimension's DHD
//! reference documentation, read as adapted in the forcedimension_core Python bindings' "DHD
//! Reference" (which states it follows the official C/C++ documentation) and their per-function
//! docstrings. None of the SDK's code is used.
//!
//! Behind the symbols is a point-mass model of an omega.3 handle (0.19 kg effector, gravity along -z,
//! 0.5 N s/m of friction, extra viscosity when braked, a box workspace, 12 N of force).
//!
//! Time is the wall clock by default. `standin_dhd_set_lockstep(dt)` (or `HAPTIX_STANDIN_DHD_LOCKSTEP`
//! = dt in s, read with the device count) switches to a test clock that advances by `dt` at every
//! `dhdSetForce` (one host tick) and by `standin_dhd_advance`.
//!
//! Built with the `old-sdk` feature (crate `haptix-omega3-standin-old`), it lacks the symbols that
//! SDKs before 3.3.2 do not have: `dhdSetMaxForce`, `dhdSetWatchdog`, `dhdGetWatchdog`,
//! `dhdOpenSerial` (dhdc.h marks the watchdog calls "added in release 3.3.2").
//!
//! The number of devices is 1, or `HAPTIX_STANDIN_DHD_DEVICES` when set at the first call.
//!
//! The `standin_dhd_*` functions are the test's control panel: device count, system type, hand model,
//! injected faults, failing calls, the applied force, the status array, and the log of every DHD
//! call in order.
//!
//! When `HAPTIX_STANDIN_DHD_LOG_FILE` names a file (read at the first call and at each
//! `standin_dhd_reset`), every DHD call is also appended to it as one line, the same text as the
//! in-memory log. The file is opened with `O_APPEND` and each line is one unbuffered `write(2)`, so
//! the log is complete up to the last call even when the process is killed by a signal.

use std::cell::Cell;
use std::ffi::{CStr, c_char, c_double, c_int, c_uchar, c_uint, c_ushort};
use std::fmt::Write as _;
use std::io::Write as _;
use std::sync::Mutex;
use std::time::Instant;

// `dhdc.h` constants (DHD SDK 3.x).
const DHD_DEVICE_OMEGA3: c_int = 33;
const DHD_ON: c_int = 1;
const DHD_TIMEGUARD: c_int = 1;
const DHD_MOTOR_SATURATED: c_int = 2;
const DHD_MAX_STATUS: usize = 16;
const DHD_STATUS_POWER: usize = 0;
const DHD_STATUS_CONNECTED: usize = 1;
const DHD_STATUS_STARTED: usize = 2;
const DHD_STATUS_IDLE: usize = 4;
const DHD_STATUS_FORCE: usize = 5;
const DHD_STATUS_BRAKE: usize = 6;
const DHD_STATUS_GRAVITY: usize = 10;
const DHD_STATUS_FORCEOFFCAUSE: usize = 14;
const DHD_FORCEOFF_NONE: c_int = 0;
const DHD_FORCEOFF_BUTTON: c_int = 1;
const DHD_FORCEOFF_VELOCITY: c_int = 2;
const DHD_FORCEOFF_WATCHDOG: c_int = 3;
const DHD_FORCEOFF_SOFTWARE: c_int = 4;
const DHD_FORCEOFF_USBDISCN: c_int = 5;
// `enum dhd_errors` (dhdc.h, "ERROR MANAGEMENT"): the values are the enumerators' positions.
const DHD_NO_ERROR: c_int = 0;
const DHD_ERROR: c_int = 1;
const DHD_ERROR_COM: c_int = 2;
const DHD_ERROR_NO_DEVICE_FOUND: c_int = 5;
const DHD_ERROR_TIMEOUT: c_int = 7;
const DHD_ERROR_EXPERT_MODE_DISABLED: c_int = 9;
const DHD_ERROR_INVALID_INDEX: c_int = 15;
const DHD_ERROR_NULL_ARGUMENT: c_int = 17;
const DHD_ERROR_DEVICE_IN_USE: c_int = 20;

/// Faults for [`standin_dhd_inject`].
pub const INJECT_CLEAR: c_int = 0;
/// The USB cable is pulled: forces off (cause USBDISCN), brakes on; every device call fails with
/// DHD_ERROR_COM except `dhdGetStatus` (the last status, CONNECTED = 0) and `dhdClose`.
pub const INJECT_UNPLUG: c_int = 1;
/// Communication fails: every call fails with DHD_ERROR_COM; forces stay at the last command until the
/// firmware watchdog switches them off.
pub const INJECT_COMM: c_int = 2;
/// The controller's velocity safety trips: forces off (cause VELOCITY).
pub const INJECT_VELOCITY: c_int = 3;
/// The operator presses the force button: forces off (cause BUTTON).
pub const INJECT_BUTTON: c_int = 4;

const MASS: f64 = 0.19;
const G: f64 = 9.81;
const FRICTION: f64 = 0.5;
const BRAKE_DAMPING: f64 = 20.0;
const HW_MAX_FORCE: f64 = 12.0;
const HALF: [f64; 3] = [0.08, 0.08, 0.055];
const DEFAULT_TIMEGUARD_S: f64 = 1e-4;
/// Rule: the watchdog period is in multiples of 125 us (SDK doc of `dhdSetWatchdog`: "Set the
/// watchdog duration in multiples of 125 microseconds").
const WATCHDOG_UNIT_S: f64 = 125e-6;

#[derive(Debug, Clone, Copy)]
struct Hand {
    center: [f64; 3],
    axis: [f64; 3],
    amplitude: f64,
    frequency: f64,
    stiffness: f64,
    damping: f64,
}

#[derive(Debug, Clone)]
struct Dev {
    serial: u16,
    system_type: c_int,
    present: bool,
    open: bool,
    comm_error: bool,
    /// FORCE mode.
    force_on: bool,
    off_cause: c_int,
    /// With forces off: BRAKE mode when set, IDLE mode when not.
    brakes: bool,
    gravity: bool,
    max_force: f64,
    watchdog: u8,
    timeguard_s: f64,
    velocity_threshold: c_uint,
    last_force_t: f64,
    last_pos_read: Option<f64>,
    x: [f64; 3],
    v: [f64; 3],
    /// The force rendered to the operator (after the limit), and the motor force (with gravity).
    force: [f64; 3],
    motor: [f64; 3],
    buttons: c_uint,
    hand: Option<Hand>,
}

impl Dev {
    fn new(i: usize) -> Dev {
        Dev {
            serial: 11_000 + i as u16,
            system_type: DHD_DEVICE_OMEGA3,
            present: true,
            open: false,
            comm_error: false,
            force_on: false,
            off_cause: DHD_FORCEOFF_NONE,
            brakes: true,
            gravity: false,
            max_force: -1.0,
            watchdog: 0,
            timeguard_s: DEFAULT_TIMEGUARD_S,
            velocity_threshold: 0,
            last_force_t: 0.0,
            last_pos_read: None,
            x: [0.0; 3],
            v: [0.0; 3],
            force: [0.0; 3],
            motor: [0.0; 3],
            buttons: 0,
            hand: None,
        }
    }

    /// Leaves FORCE mode for BRAKE mode, remembering why.
    ///
    /// Rule: BRAKE mode "is entered when forces are disabled or if a safety feature triggers it"
    /// (SDK doc, "Device Modes"); the cause is `DHD_STATUS_FORCEOFFCAUSE` (dhdc.h "causes for device
    /// FORCE OFF state").
    fn switch_off(&mut self, cause: c_int) {
        if self.force_on {
            self.off_cause = cause;
        }
        self.force_on = false;
        self.brakes = true;
        self.force = [0.0; 3];
        self.motor = [0.0; 3];
    }

    /// Integrates the handle over `h` seconds ending at time `t`.
    fn step(&mut self, t: f64, h: f64) {
        if !self.open {
            return;
        }
        // Rule: "If the watchdog duration is exceeded before the device receives a new force
        // command, the device firmware will disable forces. A value of 0 disables the watchdog"
        // (SDK doc of dhdSetWatchdog).
        if self.force_on && self.watchdog > 0 {
            let period = f64::from(self.watchdog) * WATCHDOG_UNIT_S;
            if t - self.last_force_t > period + 1e-12 {
                self.switch_off(DHD_FORCEOFF_WATCHDOG);
            }
        }
        let motor = if self.force_on { self.motor } else { [0.0; 3] };
        // Rule: in BRAKE mode "the device motor circuits are shortcut to produce electromagnetic
        // viscosity"; in IDLE mode "no current is applied to the device motors" (SDK doc).
        let damping = if !self.force_on && self.brakes {
            FRICTION + BRAKE_DAMPING
        } else {
            FRICTION
        };
        for i in 0..3 {
            let mut f = motor[i] - damping * self.v[i];
            if i == 2 {
                f -= MASS * G;
            }
            if let Some(hd) = self.hand {
                let w = std::f64::consts::TAU * hd.frequency;
                let target = hd.center[i] + hd.axis[i] * hd.amplitude * (w * t).sin();
                let target_v = hd.axis[i] * hd.amplitude * w * (w * t).cos();
                f += hd.stiffness * (target - self.x[i]) + hd.damping * (target_v - self.v[i]);
            }
            self.v[i] += f / MASS * h;
            self.x[i] += self.v[i] * h;
            if self.x[i].abs() > HALF[i] {
                self.x[i] = self.x[i].clamp(-HALF[i], HALF[i]);
                self.v[i] = 0.0;
            }
        }
    }

    fn status(&self) -> [c_int; DHD_MAX_STATUS] {
        let mut a = [0 as c_int; DHD_MAX_STATUS];
        a[DHD_STATUS_POWER] = c_int::from(self.present);
        a[DHD_STATUS_CONNECTED] = c_int::from(self.present);
        a[DHD_STATUS_STARTED] = c_int::from(self.present);
        a[DHD_STATUS_IDLE] = c_int::from(!self.force_on && !self.brakes);
        a[DHD_STATUS_FORCE] = c_int::from(self.force_on);
        a[DHD_STATUS_BRAKE] = c_int::from(!self.force_on && self.brakes);
        a[DHD_STATUS_GRAVITY] = c_int::from(self.gravity);
        a[DHD_STATUS_FORCEOFFCAUSE] = self.off_cause;
        a
    }
}

#[derive(Debug)]
struct State {
    devs: Vec<Dev>,
    current: Option<usize>,
    /// Rule: expert mode is one switch for the library (`dhdEnableExpertMode()` takes no device ID,
    /// dhdc.h "expert SDK").
    expert: bool,
    lockstep: Option<f64>,
    t: f64,
    epoch: Instant,
    log: Vec<String>,
    log_file: Option<std::fs::File>,
    /// Calls whose log line starts with the prefix fail with the code (`standin_dhd_fail_call`).
    failing: Vec<(String, c_int)>,
}

thread_local! {
    /// Rule: the last error is per thread: `dhdErrorGetLast` "returns the last error code
    /// encountered in the running thread", and DHD "uses a thread-safe global ... to store the last
    /// error that occurred in each running thread" (SDK doc, "Error Management"; older dhdc.h
    /// releases declare it as `dhdErrnoLocation`, "dhd_errno thread-safe global").
    static ERRNO: Cell<c_int> = const { Cell::new(DHD_NO_ERROR) };
}

fn set_errno(code: c_int) {
    ERRNO.with(|e| e.set(code));
}

fn errno() -> c_int {
    ERRNO.with(Cell::get)
}

/// Fails the call: -1 with the code in this thread's last error.
///
/// Rule: "0 on success, -1 otherwise", the code in `dhdErrorGetLast` (SDK doc, every call).
fn fail(code: c_int) -> c_int {
    set_errno(code);
    -1
}

impl State {
    fn new() -> State {
        let count = std::env::var("HAPTIX_STANDIN_DHD_DEVICES")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .unwrap_or(1);
        State {
            devs: (0..count).map(Dev::new).collect(),
            current: None,
            expert: false,
            lockstep: std::env::var("HAPTIX_STANDIN_DHD_LOCKSTEP")
                .ok()
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|dt| *dt > 0.0),
            t: 0.0,
            epoch: Instant::now(),
            log: Vec::new(),
            log_file: open_log_file(),
            failing: Vec::new(),
        }
    }

    fn advance_to(&mut self, t_end: f64) {
        while self.t < t_end {
            let h = (t_end - self.t).min(5e-4);
            self.t += h;
            let t = self.t;
            for d in &mut self.devs {
                d.step(t, h);
            }
        }
    }

    /// Brings the model up to now (wall clock), unless the test clock is in use.
    fn sync(&mut self) {
        if self.lockstep.is_none() {
            let now = self.epoch.elapsed().as_secs_f64();
            self.advance_to(now);
        }
    }

    /// The index of the device `id` names (-1: the current one), open and reachable.
    fn device(&mut self, id: c_char) -> Result<usize, c_int> {
        let i = self.index(id)?;
        match &self.devs[i] {
            d if d.open && d.present && !d.comm_error => Ok(i),
            d if d.open => Err(DHD_ERROR_COM),
            _ => Err(DHD_ERROR_NO_DEVICE_FOUND),
        }
    }

    /// The index of the device `id` names (-1: the current one), whatever its state.
    fn index(&self, id: c_char) -> Result<usize, c_int> {
        let id = sid(id);
        let i = if id < 0 {
            self.current.ok_or(DHD_ERROR_NO_DEVICE_FOUND)?
        } else {
            id as usize
        };
        if i < self.devs.len() {
            Ok(i)
        } else {
            Err(DHD_ERROR_INVALID_INDEX)
        }
    }

    /// Logs a call (memory and file) and returns its injected failure, if any.
    fn log(&mut self, entry: std::fmt::Arguments<'_>) -> Option<c_int> {
        let mut s = String::new();
        let _ = s.write_fmt(entry);
        if let Some(f) = &self.log_file {
            // One write(2) of the whole line on an unbuffered O_APPEND file: nothing waits in a
            // buffer for an exit that a signal never lets happen.
            let line = format!("{s}\n");
            let _ = (&*f).write_all(line.as_bytes());
        }
        let injected = self
            .failing
            .iter()
            .find(|(prefix, _)| s.starts_with(prefix.as_str()))
            .map(|&(_, code)| code);
        self.log.push(s);
        injected
    }

    /// Rule: the expert SDK's calls (dhdc.h "expert SDK": `dhdSetTimeGuard`,
    /// `dhdSetVelocityThreshold`, `dhdSetComMode`, `dhdSetWatchdog`, ...) "must be enabled via
    /// enableExpertMode()" (SDK doc, "Expert Mode"); otherwise they fail with
    /// DHD_ERROR_EXPERT_MODE_DISABLED.
    fn expert_gate(&self) -> Result<(), c_int> {
        if self.expert {
            Ok(())
        } else {
            Err(DHD_ERROR_EXPERT_MODE_DISABLED)
        }
    }
}

/// The variable that names the file call log.
const LOG_FILE_VAR: &str = "HAPTIX_STANDIN_DHD_LOG_FILE";

/// Opens the file call log for appending (created if absent), when the variable names one.
fn open_log_file() -> Option<std::fs::File> {
    let path = std::env::var_os(LOG_FILE_VAR).filter(|p| !p.is_empty())?;
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .ok()
}

/// A device id as a signed number (`char` is unsigned on some targets; -1 is the current device).
#[allow(clippy::unnecessary_cast)]
fn sid(id: c_char) -> i32 {
    id as i8 as i32
}

static STATE: Mutex<Option<State>> = Mutex::new(None);

/// Runs `f` on the library state, never letting a panic unwind into C.
fn with<R>(fallback: R, f: impl FnOnce(&mut State) -> R) -> R {
    let mut guard = STATE.lock().unwrap_or_else(|e| e.into_inner());
    let state = guard.get_or_insert_with(State::new);
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(state))).unwrap_or(fallback)
}

/// Runs one DHD call: logs it, syncs the clock, applies an injected failure, and maps the result
/// to the return value and this thread's last error.
///
/// Rule: a successful call leaves DHD_NO_ERROR as the last error, so the code of a failure must be
/// read right after the failing call (the user report this stand-in follows: a later successful
/// call turned the failure's message into "no error").
fn call(
    entry: std::fmt::Arguments<'_>,
    f: impl FnOnce(&mut State) -> Result<c_int, c_int>,
) -> c_int {
    with(-1, |s| {
        let injected = s.log(entry);
        s.sync();
        let r = match injected {
            Some(code) => Err(code),
            None => f(s),
        };
        match r {
            Ok(v) => {
                set_errno(DHD_NO_ERROR);
                v
            }
            Err(code) => fail(code),
        }
    })
}

/// A device call: as [`call`], on the open, reachable device `id` names.
fn device_call(
    entry: std::fmt::Arguments<'_>,
    id: c_char,
    f: impl FnOnce(&mut State, usize) -> Result<c_int, c_int>,
) -> c_int {
    call(entry, |s| s.device(id).and_then(|i| f(s, i)))
}

/// An expert-SDK device call: as [`device_call`], refused unless expert mode is on.
fn expert_call(
    entry: std::fmt::Arguments<'_>,
    id: c_char,
    f: impl FnOnce(&mut State, usize) -> Result<c_int, c_int>,
) -> c_int {
    call(entry, |s| {
        s.expert_gate()?;
        s.device(id).and_then(|i| f(s, i))
    })
}

/// Writes a triple through three out-pointers.
///
/// # Safety
/// Each pointer is NULL or valid for a write of one `double`.
unsafe fn write3(px: *mut c_double, py: *mut c_double, pz: *mut c_double, v: [f64; 3]) -> bool {
    if px.is_null() || py.is_null() || pz.is_null() {
        return false;
    }
    // SAFETY: non-NULL, and valid for writes by the caller's contract (the DHD API's).
    unsafe {
        *px = v[0];
        *py = v[1];
        *pz = v[2];
    }
    true
}

// ---------------------------------------------------------------------------------------------
// The DHD API: standard SDK.

/// `int dhdGetDeviceCount()`: the number of devices connected (none is opened).
#[unsafe(no_mangle)]
pub extern "C" fn dhdGetDeviceCount() -> c_int {
    call(format_args!("dhdGetDeviceCount()"), |s| {
        Ok(s.devs.iter().filter(|d| d.present).count() as c_int)
    })
}

fn open_index(s: &mut State, i: usize) -> Result<c_int, c_int> {
    match s.devs.get_mut(i) {
        Some(d) if d.present && d.open => Err(DHD_ERROR_DEVICE_IN_USE),
        Some(d) if d.present => {
            d.open = true;
            d.force_on = false;
            d.off_cause = DHD_FORCEOFF_NONE;
            d.brakes = true;
            d.gravity = false;
            d.max_force = -1.0;
            d.watchdog = 0;
            d.timeguard_s = DEFAULT_TIMEGUARD_S;
            d.force = [0.0; 3];
            d.motor = [0.0; 3];
            // Rule: "Calls to open() and friends change the default device ID to the last
            // successfully opened device" (SDK doc, "Default Device").
            s.current = Some(i);
            Ok(i as c_int)
        }
        _ => Err(DHD_ERROR_NO_DEVICE_FOUND),
    }
}

/// `int dhdOpen()`: opens the first available device; returns its ID or -1.
#[unsafe(no_mangle)]
pub extern "C" fn dhdOpen() -> c_int {
    call(format_args!("dhdOpen()"), |s| {
        match s.devs.iter().position(|d| d.present && !d.open) {
            Some(i) => open_index(s, i),
            None => Err(DHD_ERROR_NO_DEVICE_FOUND),
        }
    })
}

/// `int dhdOpenID(char ID)`: opens the device with this index; returns the ID or -1.
#[unsafe(no_mangle)]
pub extern "C" fn dhdOpenID(id: c_char) -> c_int {
    call(format_args!("dhdOpenID({})", sid(id)), |s| {
        if sid(id) < 0 {
            return Err(DHD_ERROR_INVALID_INDEX);
        }
        open_index(s, sid(id) as usize)
    })
}

#[cfg(not(feature = "old-sdk"))]
/// `int dhdOpenSerial(int serial)`: opens the device with this serial number; returns its ID or -1.
#[unsafe(no_mangle)]
pub extern "C" fn dhdOpenSerial(serial: c_int) -> c_int {
    call(format_args!("dhdOpenSerial({serial})"), |s| {
        match s
            .devs
            .iter()
            .position(|d| d.present && c_int::from(d.serial) == serial)
        {
            Some(i) => open_index(s, i),
            None => Err(DHD_ERROR_NO_DEVICE_FOUND),
        }
    })
}

/// `int dhdClose(char ID)`: releases the host's handle; forces off. It succeeds for an unplugged
/// device too (only the host side is left to release).
#[unsafe(no_mangle)]
pub extern "C" fn dhdClose(id: c_char) -> c_int {
    call(format_args!("dhdClose({})", sid(id)), |s| {
        let i = s.index(id)?;
        let d = &mut s.devs[i];
        if !d.open {
            return Err(DHD_ERROR_INVALID_INDEX);
        }
        d.switch_off(DHD_FORCEOFF_SOFTWARE);
        d.open = false;
        if s.current == Some(i) {
            s.current = None;
        }
        Ok(0)
    })
}

/// `int dhdStop(char ID)`: forces off, brakes on (BRAKE mode).
#[unsafe(no_mangle)]
pub extern "C" fn dhdStop(id: c_char) -> c_int {
    device_call(format_args!("dhdStop({})", sid(id)), id, |s, i| {
        s.devs[i].switch_off(DHD_FORCEOFF_SOFTWARE);
        Ok(0)
    })
}

/// `int dhdGetSystemType(char ID)`: `DHD_DEVICE_*`, or -1.
#[unsafe(no_mangle)]
pub extern "C" fn dhdGetSystemType(id: c_char) -> c_int {
    device_call(format_args!("dhdGetSystemType({})", sid(id)), id, |s, i| {
        Ok(s.devs[i].system_type)
    })
}

/// `int dhdGetSerialNumber(ushort *sn, char ID)`.
///
/// # Safety
/// `sn` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dhdGetSerialNumber(sn: *mut c_ushort, id: c_char) -> c_int {
    device_call(
        format_args!("dhdGetSerialNumber({})", sid(id)),
        id,
        |s, i| {
            if sn.is_null() {
                return Err(DHD_ERROR_NULL_ARGUMENT);
            }
            // SAFETY: non-NULL and valid for a write by the caller's contract.
            unsafe { *sn = s.devs[i].serial };
            Ok(0)
        },
    )
}

/// `int dhdEnableForce(uchar val, char ID)`: DHD_ON enters FORCE mode (clearing a force-off);
/// DHD_OFF enters BRAKE mode.
#[unsafe(no_mangle)]
pub extern "C" fn dhdEnableForce(val: c_uchar, id: c_char) -> c_int {
    device_call(
        format_args!("dhdEnableForce({val},{})", sid(id)),
        id,
        |s, i| {
            let t = s.t;
            let d = &mut s.devs[i];
            if c_int::from(val) == DHD_ON {
                d.force_on = true;
                d.off_cause = DHD_FORCEOFF_NONE;
                // Rule: force commands are ignored until forces are enabled: FORCE mode starts
                // from zero, not from a force sent while forces were off.
                d.force = [0.0; 3];
                d.motor = [0.0; 3];
                d.last_force_t = t;
            } else {
                d.switch_off(DHD_FORCEOFF_SOFTWARE);
            }
            Ok(0)
        },
    )
}

/// `int dhdSetBrakes(int val, char ID)`: DHD_ON enters BRAKE mode, DHD_OFF IDLE mode; either way
/// forces are off.
///
/// Rule: "The device can be forced into IDLE mode by disabling the brakes" (SDK doc, "Device
/// Modes": IDLE is a mode apart from FORCE, "no current is applied to the device motors").
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetBrakes(val: c_int, id: c_char) -> c_int {
    device_call(
        format_args!("dhdSetBrakes({val},{})", sid(id)),
        id,
        |s, i| {
            let d = &mut s.devs[i];
            d.switch_off(DHD_FORCEOFF_SOFTWARE);
            d.brakes = val == DHD_ON;
            Ok(0)
        },
    )
}

/// `int dhdSetGravityCompensation(int val, char ID)`.
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetGravityCompensation(val: c_int, id: c_char) -> c_int {
    device_call(
        format_args!("dhdSetGravityCompensation({val},{})", sid(id)),
        id,
        |s, i| {
            s.devs[i].gravity = val == DHD_ON;
            Ok(0)
        },
    )
}

#[cfg(not(feature = "old-sdk"))]
/// `int dhdSetMaxForce(double f, char ID)`: a negative limit removes it.
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetMaxForce(f: c_double, id: c_char) -> c_int {
    device_call(
        format_args!("dhdSetMaxForce({f},{})", sid(id)),
        id,
        |s, i| {
            s.devs[i].max_force = f;
            Ok(0)
        },
    )
}

/// `int dhdGetPosition(double *px, double *py, double *pz, char ID)` (m).
///
/// Rule: "The SDK calls that trigger the TimeGuard feature will return TIMEGUARD if communication
/// with the device was deemed unnecessary and 0 otherwise" (SDK doc, "TimeGuard"); dhdc.h lists
/// DHD_TIMEGUARD among the "useful non-error, positive return values". The value is the last one
/// read.
///
/// # Safety
/// Each pointer is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dhdGetPosition(
    px: *mut c_double,
    py: *mut c_double,
    pz: *mut c_double,
    id: c_char,
) -> c_int {
    device_call(format_args!("dhdGetPosition({})", sid(id)), id, |s, i| {
        let t = s.t;
        let d = &mut s.devs[i];
        // SAFETY: the pointers come from the caller with the DHD API's contract.
        if !unsafe { write3(px, py, pz, d.x) } {
            return Err(DHD_ERROR_NULL_ARGUMENT);
        }
        let guard = d.last_pos_read.is_some_and(|r| t - r < d.timeguard_s);
        if !guard {
            d.last_pos_read = Some(t);
        }
        Ok(if guard { DHD_TIMEGUARD } else { 0 })
    })
}

/// `int dhdGetLinearVelocity(double *vx, double *vy, double *vz, char ID)` (m/s).
///
/// # Safety
/// Each pointer is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dhdGetLinearVelocity(
    vx: *mut c_double,
    vy: *mut c_double,
    vz: *mut c_double,
    id: c_char,
) -> c_int {
    device_call(
        format_args!("dhdGetLinearVelocity({})", sid(id)),
        id,
        |s, i| {
            // SAFETY: the pointers come from the caller with the DHD API's contract.
            if unsafe { write3(vx, vy, vz, s.devs[i].v) } {
                Ok(0)
            } else {
                Err(DHD_ERROR_NULL_ARGUMENT)
            }
        },
    )
}

/// `int dhdSetForce(double fx, double fy, double fz, char ID)` (N): 0, DHD_MOTOR_SATURATED when the
/// force was scaled down to the limit, or -1. In lockstep mode, one host tick passes after it.
///
/// Rule: DHD_MOTOR_SATURATED is one of the "useful non-error, positive return values" (dhdc.h).
/// Rule: "gravity compensation is computed on the host computer, and therefore only gets applied
/// whenever a force command is sent to the device" (SDK doc, "Gravity Compensation").
/// Rule: outside FORCE mode the command changes nothing on the motors (FORCE is the only mode in
/// which "the device motors are enabled", SDK doc, "Device Modes").
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetForce(fx: c_double, fy: c_double, fz: c_double, id: c_char) -> c_int {
    let r = device_call(
        format_args!("dhdSetForce({fx},{fy},{fz},{})", sid(id)),
        id,
        |s, i| {
            let t = s.t;
            let d = &mut s.devs[i];
            let mut f = [fx, fy, fz];
            let mut rc = 0;
            if !f.iter().all(|v| v.is_finite()) {
                f = [0.0; 3];
            }
            let limit = if d.max_force >= 0.0 {
                d.max_force.min(HW_MAX_FORCE)
            } else {
                HW_MAX_FORCE
            };
            let n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            if n > limit {
                for c in &mut f {
                    *c *= limit / n;
                }
                rc = DHD_MOTOR_SATURATED;
            }
            d.last_force_t = t;
            if d.force_on {
                d.force = f;
                d.motor = f;
                if d.gravity {
                    d.motor[2] += MASS * G;
                }
            }
            Ok(rc)
        },
    );
    with((), |s| {
        if let Some(dt) = s.lockstep {
            let end = s.t + dt;
            s.advance_to(end);
        }
    });
    r
}

/// `uint dhdGetButtonMask(char ID)`: bit n = button n (0 on error).
#[unsafe(no_mangle)]
pub extern "C" fn dhdGetButtonMask(id: c_char) -> c_uint {
    let r = device_call(format_args!("dhdGetButtonMask({})", sid(id)), id, |s, i| {
        Ok(s.devs[i].buttons as c_int)
    });
    if r < 0 { 0 } else { r as c_uint }
}

/// `int dhdGetStatus(int status[DHD_MAX_STATUS], char ID)`.
///
/// After a USB disconnect it still answers for the open handle, with the last status the host
/// had: CONNECTED = 0, forces off, `DHD_STATUS_FORCEOFFCAUSE = DHD_FORCEOFF_USBDISCN` (the SDK names
/// this cause in dhdc.h; this stand-in models it as readable after the unplug).
///
/// # Safety
/// `status` is NULL or valid for writes of DHD_MAX_STATUS ints.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dhdGetStatus(status: *mut c_int, id: c_char) -> c_int {
    call(format_args!("dhdGetStatus({})", sid(id)), |s| {
        let i = s.index(id)?;
        let d = &s.devs[i];
        if !d.open {
            return Err(DHD_ERROR_NO_DEVICE_FOUND);
        }
        if d.comm_error && d.present {
            return Err(DHD_ERROR_COM);
        }
        if status.is_null() {
            return Err(DHD_ERROR_NULL_ARGUMENT);
        }
        let a = d.status();
        // SAFETY: valid for DHD_MAX_STATUS ints by the caller's contract.
        unsafe { std::ptr::copy_nonoverlapping(a.as_ptr(), status, DHD_MAX_STATUS) };
        Ok(0)
    })
}

/// `int dhdErrorGetLast()`: this thread's last error.
#[unsafe(no_mangle)]
pub extern "C" fn dhdErrorGetLast() -> c_int {
    with(DHD_ERROR, |s| {
        let _ = s.log(format_args!("dhdErrorGetLast()"));
        errno()
    })
}

fn error_str(code: c_int) -> &'static CStr {
    match code {
        DHD_NO_ERROR => c"no error",
        DHD_ERROR => c"undocumented error",
        DHD_ERROR_COM => c"communication error between the host and the device",
        DHD_ERROR_NO_DEVICE_FOUND => c"no device found",
        DHD_ERROR_TIMEOUT => c"timeout",
        DHD_ERROR_EXPERT_MODE_DISABLED => c"expert mode is disabled",
        DHD_ERROR_INVALID_INDEX => c"invalid device index",
        DHD_ERROR_NULL_ARGUMENT => c"NULL argument",
        DHD_ERROR_DEVICE_IN_USE => c"the device is already in use",
        _ => c"error",
    }
}

/// `const char* dhdErrorGetLastStr()`: this thread's last error, in words.
#[unsafe(no_mangle)]
pub extern "C" fn dhdErrorGetLastStr() -> *const c_char {
    with(c"error".as_ptr(), |s| {
        let _ = s.log(format_args!("dhdErrorGetLastStr()"));
        error_str(errno()).as_ptr()
    })
}

/// `const char* dhdErrorGetStr(int error)`.
#[unsafe(no_mangle)]
pub extern "C" fn dhdErrorGetStr(error: c_int) -> *const c_char {
    with(c"error".as_ptr(), |s| {
        let _ = s.log(format_args!("dhdErrorGetStr({error})"));
        error_str(error).as_ptr()
    })
}

// ---------------------------------------------------------------------------------------------
// The DHD API: expert SDK.

/// `int dhdEnableExpertMode()`.
#[unsafe(no_mangle)]
pub extern "C" fn dhdEnableExpertMode() -> c_int {
    call(format_args!("dhdEnableExpertMode()"), |s| {
        s.expert = true;
        Ok(0)
    })
}

/// `int dhdDisableExpertMode()`.
#[unsafe(no_mangle)]
pub extern "C" fn dhdDisableExpertMode() -> c_int {
    call(format_args!("dhdDisableExpertMode()"), |s| {
        s.expert = false;
        Ok(0)
    })
}

#[cfg(not(feature = "old-sdk"))]
/// `int dhdSetWatchdog(unsigned char val, char ID)` (expert): period in units of 125 us, 0 disables
/// it. The period counts from the last force command.
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetWatchdog(val: c_uchar, id: c_char) -> c_int {
    expert_call(
        format_args!("dhdSetWatchdog({val},{})", sid(id)),
        id,
        |s, i| {
            let t = s.t;
            s.devs[i].watchdog = val;
            s.devs[i].last_force_t = t;
            Ok(0)
        },
    )
}

#[cfg(not(feature = "old-sdk"))]
/// `int dhdGetWatchdog(unsigned char *val, char ID)` (expert).
///
/// # Safety
/// `val` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn dhdGetWatchdog(val: *mut c_uchar, id: c_char) -> c_int {
    expert_call(format_args!("dhdGetWatchdog({})", sid(id)), id, |s, i| {
        if val.is_null() {
            return Err(DHD_ERROR_NULL_ARGUMENT);
        }
        // SAFETY: non-NULL and valid for a write by the caller's contract.
        unsafe { *val = s.devs[i].watchdog };
        Ok(0)
    })
}

/// `int dhdSetTimeGuard(int us, char ID)` (expert): the TimeGuard period (us).
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetTimeGuard(us: c_int, id: c_char) -> c_int {
    expert_call(
        format_args!("dhdSetTimeGuard({us},{})", sid(id)),
        id,
        |s, i| {
            s.devs[i].timeguard_s = if us < 0 {
                DEFAULT_TIMEGUARD_S
            } else {
                f64::from(us) * 1e-6
            };
            Ok(0)
        },
    )
}

/// `int dhdSetVelocityThreshold(uint val, char ID)` (expert): stored, not modelled.
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetVelocityThreshold(val: c_uint, id: c_char) -> c_int {
    expert_call(
        format_args!("dhdSetVelocityThreshold({val},{})", sid(id)),
        id,
        |s, i| {
            s.devs[i].velocity_threshold = val;
            Ok(0)
        },
    )
}

/// `int dhdSetComMode(int mode, char ID)` (expert): accepted, not modelled.
#[unsafe(no_mangle)]
pub extern "C" fn dhdSetComMode(mode: c_int, id: c_char) -> c_int {
    expert_call(
        format_args!("dhdSetComMode({mode},{})", sid(id)),
        id,
        |_, _| Ok(0),
    )
}

// ---------------------------------------------------------------------------------------------
// The test's control panel (not part of DHD, not logged).

/// Resets everything: `count` omega.3 devices (serials 11000, 11001, ...), closed, wall clock, empty
/// log, expert mode off, no failing calls.
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_reset(count: c_int) {
    with((), |s| {
        *s = State::new();
        s.devs = (0..count.max(0) as usize).map(Dev::new).collect();
    })
}

/// Sets the system type a device reports (33 = omega.3).
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_set_system_type(index: c_int, system_type: c_int) {
    with((), |s| {
        if let Some(d) = s.devs.get_mut(index as usize) {
            d.system_type = system_type;
        }
    })
}

/// Switches to the test clock: `dt` s pass at each `dhdSetForce`; `dt <= 0` goes back to the wall clock.
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_set_lockstep(dt: c_double) {
    with((), |s| {
        if dt > 0.0 {
            s.lockstep = Some(dt);
        } else {
            s.lockstep = None;
            s.epoch = Instant::now() - std::time::Duration::from_secs_f64(s.t.max(0.0));
        }
    })
}

/// Lets `dt` s pass on the test clock (no host call meanwhile).
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_advance(dt: c_double) {
    with((), |s| {
        if s.lockstep.is_some() && dt > 0.0 {
            let end = s.t + dt;
            s.advance_to(end);
        }
    })
}

/// Injects a fault (`INJECT_*`) into a device; `INJECT_CLEAR` plugs it back and clears comm errors.
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_inject(index: c_int, fault: c_int) {
    with((), |s| {
        let Some(d) = s.devs.get_mut(index as usize) else {
            return;
        };
        match fault {
            INJECT_UNPLUG => {
                d.switch_off(DHD_FORCEOFF_USBDISCN);
                d.present = false;
            }
            INJECT_COMM => d.comm_error = true,
            INJECT_VELOCITY => d.switch_off(DHD_FORCEOFF_VELOCITY),
            INJECT_BUTTON => d.switch_off(DHD_FORCEOFF_BUTTON),
            _ => {
                d.present = true;
                d.comm_error = false;
            }
        }
    })
}

/// Makes every later call whose log line starts with `prefix` (e.g. `"dhdSetGravityCompensation"`,
/// `"dhdEnableForce(1,"`) fail with `code` in the caller's last error; `code == 0` removes the rule.
///
/// # Safety
/// `prefix` is a NUL-terminated string.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn standin_dhd_fail_call(prefix: *const c_char, code: c_int) {
    if prefix.is_null() {
        return;
    }
    // SAFETY: NUL-terminated by the caller's contract.
    let p = unsafe { CStr::from_ptr(prefix) }
        .to_string_lossy()
        .into_owned();
    with((), |s| {
        s.failing.retain(|(q, _)| *q != p);
        if code != 0 {
            s.failing.push((p, code));
        }
    })
}

/// 1 when expert mode is on, 0 when off.
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_expert_mode() -> c_int {
    with(-1, |s| c_int::from(s.expert))
}

/// The watchdog period a device has (units of 125 us; 0 = none), or -1 for a bad index.
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_watchdog(index: c_int) -> c_int {
    with(-1, |s| {
        s.devs
            .get(index as usize)
            .map_or(-1, |d| c_int::from(d.watchdog))
    })
}

/// Copies a device's status array (DHD_MAX_STATUS ints, as `dhdGetStatus` gives it) without a DHD
/// call; returns 0, or -1 for a bad index.
///
/// # Safety
/// `status` is NULL or valid for writes of DHD_MAX_STATUS ints.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn standin_dhd_status(index: c_int, status: *mut c_int) -> c_int {
    with(-1, |s| {
        s.sync();
        let Some(d) = s.devs.get(index as usize) else {
            return -1;
        };
        if !status.is_null() {
            let a = d.status();
            // SAFETY: valid for DHD_MAX_STATUS ints by the caller's contract.
            unsafe { std::ptr::copy_nonoverlapping(a.as_ptr(), status, DHD_MAX_STATUS) };
        }
        0
    })
}

/// Places the handle at rest at (x, y, z) (m).
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_set_position(index: c_int, x: c_double, y: c_double, z: c_double) {
    with((), |s| {
        if let Some(d) = s.devs.get_mut(index as usize) {
            d.x = [x, y, z];
            d.v = [0.0; 3];
        }
    })
}

/// Sets the buttons pressed (bit n = button n).
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_set_buttons(index: c_int, mask: c_uint) {
    with((), |s| {
        if let Some(d) = s.devs.get_mut(index as usize) {
            d.buttons = mask;
        }
    })
}

/// Puts an operator's hand on the handle: a spring-damper to `center + axis amplitude sin(2 pi f t)`.
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_set_hand(
    index: c_int,
    center_z: c_double,
    amplitude: c_double,
    frequency: c_double,
    stiffness: c_double,
    damping: c_double,
) {
    with((), |s| {
        if let Some(d) = s.devs.get_mut(index as usize) {
            d.hand = Some(Hand {
                center: [0.0, 0.0, center_z],
                axis: [0.0, 0.0, 1.0],
                amplitude,
                frequency,
                stiffness,
                damping,
            });
        }
    })
}

/// Reads the force the motors render to the operator now (N, without the gravity compensation) and
/// the position (m). Returns 1 when forces are on, 0 when off, -1 for a bad index.
///
/// # Safety
/// `force` and `position` are NULL or valid for writes of 3 doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn standin_dhd_probe(
    index: c_int,
    force: *mut c_double,
    position: *mut c_double,
) -> c_int {
    with(-1, |s| {
        s.sync();
        let Some(d) = s.devs.get(index as usize) else {
            return -1;
        };
        let f = if d.force_on { d.force } else { [0.0; 3] };
        if !force.is_null() {
            // SAFETY: valid for 3 doubles by the caller's contract.
            unsafe { std::ptr::copy_nonoverlapping(f.as_ptr(), force, 3) };
        }
        if !position.is_null() {
            // SAFETY: valid for 3 doubles by the caller's contract.
            unsafe { std::ptr::copy_nonoverlapping(d.x.as_ptr(), position, 3) };
        }
        c_int::from(d.force_on)
    })
}

/// Copies the call log (one call per line) into `buf` (NUL-terminated, truncated to `len`); returns
/// the full length without the NUL.
///
/// # Safety
/// `buf` is NULL or valid for writes of `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn standin_dhd_log(buf: *mut c_char, len: usize) -> usize {
    with(0, |s| {
        let text = s.log.join("\n");
        if !buf.is_null() && len > 0 {
            let n = text.len().min(len - 1);
            // SAFETY: `buf` is valid for `len` bytes by the caller's contract; n + 1 <= len.
            unsafe {
                std::ptr::copy_nonoverlapping(text.as_ptr().cast::<c_char>(), buf, n);
                *buf.add(n) = 0;
            }
        }
        text.len()
    })
}

/// Empties the call log.
#[unsafe(no_mangle)]
pub extern "C" fn standin_dhd_log_clear() {
    with((), |s| s.log.clear())
}
