//! A test-only stand-in for OpenHaptics' HD library (`libHD.so`), so that the haptix Phantom Omni
//! plugin is tested without the hardware, FireWire or the proprietary SDK.
//!
//! It exports the HD C symbols the plugin uses with the signatures of OpenHaptics 3.x (`hdDevice.h`,
//! `hdScheduler.h`) and the numeric values of its `hdDefines.h` (error codes `HD_*` 0x0100..0x0600,
//! parameters `HD_CURRENT_POSITION = 0x2050` in mm, `HD_CURRENT_VELOCITY = 0x2051` in mm/s,
//! `HD_CURRENT_FORCE = 0x2700` in N, `HD_FORCE_OUTPUT = 0x4000`, calibration codes 0x5000..0x5002,
//! `HD_INVALID_HANDLE = 0xFFFFFFFF`; `HD_CALLBACK_DONE = 0` / `CONTINUE = 1`). None of the SDK's code
//! is used. Behaviour it follows:
//!
//! - `hdStartScheduler` starts a real scheduler thread that runs every scheduled asynchronous callback
//!   once per millisecond (1 kHz) until it returns `HD_CALLBACK_DONE` or is unscheduled;
//!   `hdStopScheduler` stops and joins it.
//! - Frames: `hdSetDoublev(HD_CURRENT_FORCE)` and reads of `HD_CURRENT_*` outside
//!   `hdBeginFrame`/`hdEndFrame` are errors (`HD_INVALID_OPERATION`); a nested begin is
//!   `HD_ILLEGAL_BEGIN`, an end without begin `HD_ILLEGAL_END`. The force set in a frame reaches the
//!   motors at `hdEndFrame`, only while `HD_FORCE_OUTPUT` is enabled.
//! - Errors go on a stack; `hdGetError` pops the most recent first and returns `HD_SUCCESS` when empty.
//! - A force above the nominal maximum (3.3 N) is `HD_EXCEEDED_MAX_FORCE` and is not applied.
//! - The device's own safety: when no frame has ended for 50 ms, the motors are off.
//!
//! Behind the symbols: a point-mass model of an Omni stylus (45 g, 0.2 N s/m, a box workspace in
//! mm), optionally with an operator's hand. The `standin_hd_*` functions are the test's control panel:
//! device presence, calibration state, injected faults, the applied force, and the call log.
//!
//! The call log is kept in memory (`standin_hd_log`) and, when `HAPTIX_STANDIN_HD_LOG_FILE` names a
//! file at the first HD call, appended to that file too: the same line per call, written with one
//! `write(2)` on an `O_APPEND` descriptor, so a test that kills the process with a signal still reads
//! every call made before it.

use std::collections::VecDeque;
use std::ffi::{CStr, c_char, c_double, c_int, c_uint, c_ulong, c_ushort, c_void};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

type Hhd = c_uint;
type HDenum = c_uint;
type HDSchedulerHandle = c_ulong;
type HDCallbackCode = c_uint;
type HDSchedulerCallback = unsafe extern "C" fn(*mut c_void) -> HDCallbackCode;

/// `HDErrorInfo`, returned by value from `hdGetError`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HDErrorInfo {
    /// The `HD_*` error code.
    pub error_code: c_uint,
    /// The device's own code.
    pub internal_error_code: c_int,
    /// The device handle current when it happened.
    pub h_hd: Hhd,
}

const HD_SUCCESS: c_uint = 0x0000;
const HD_INVALID_ENUM: c_uint = 0x0100;
const HD_INVALID_VALUE: c_uint = 0x0101;
const HD_INVALID_OPERATION: c_uint = 0x0102;
const HD_BAD_HANDLE: c_uint = 0x0104;
const HD_EXCEEDED_MAX_FORCE: c_uint = 0x0201;
const HD_DEVICE_FAULT: c_uint = 0x0300;
const HD_DEVICE_ALREADY_INITIATED: c_uint = 0x0301;
const HD_COMM_ERROR: c_uint = 0x0302;
const HD_ILLEGAL_BEGIN: c_uint = 0x0400;
const HD_ILLEGAL_END: c_uint = 0x0401;

const HD_CURRENT_BUTTONS: HDenum = 0x2000;
const HD_CURRENT_POSITION: HDenum = 0x2050;
const HD_CURRENT_VELOCITY: HDenum = 0x2051;
const HD_DEVICE_MODEL_TYPE: HDenum = 0x2501;
const HD_DEVICE_VENDOR: HDenum = 0x2503;
const HD_DEVICE_SERIAL_NUMBER: HDenum = 0x2504;
const HD_USABLE_WORKSPACE_DIMENSIONS: HDenum = 0x2551;
const HD_CALIBRATION_STYLE: HDenum = 0x2555;
const HD_UPDATE_RATE: HDenum = 0x2600;
const HD_NOMINAL_MAX_FORCE: HDenum = 0x2603;
const HD_NOMINAL_MAX_CONTINUOUS_FORCE: HDenum = 0x2604;
const HD_CURRENT_FORCE: HDenum = 0x2700;
const HD_FORCE_OUTPUT: HDenum = 0x4000;
const HD_CALIBRATION_OK: HDenum = 0x5000;
const HD_CALIBRATION_NEEDS_UPDATE: HDenum = 0x5001;
const HD_CALIBRATION_NEEDS_MANUAL_INPUT: HDenum = 0x5002;
const HD_CALIBRATION_INKWELL: c_int = 1 << 2;
const HD_INVALID_HANDLE: Hhd = 0xFFFF_FFFF;
const HD_CALLBACK_CONTINUE: HDCallbackCode = 1;

/// Faults for [`standin_hd_inject`].
pub const INJECT_CLEAR: c_int = 0;
/// No device: `hdInitDevice` fails with `HD_DEVICE_FAULT`.
pub const INJECT_MISSING: c_int = 1;
/// Communication fails: every frame end pushes `HD_COMM_ERROR` and nothing reaches the motors.
pub const INJECT_COMM: c_int = 2;
/// The amplifiers see too much force: the next frame end pushes `HD_EXCEEDED_MAX_FORCE`.
pub const INJECT_OVER_FORCE: c_int = 3;

const MASS: f64 = 0.045;
const FRICTION: f64 = 0.2;
const NOMINAL_MAX_FORCE: f64 = 3.3;
const NOMINAL_CONTINUOUS_FORCE: f64 = 0.88;
/// The Omni's usable workspace (mm): min x, y, z, max x, y, z.
const WORKSPACE_MM: [f64; 6] = [-80.0, -60.0, -35.0, 80.0, 60.0, 35.0];
const SAFETY_TIMEOUT_S: f64 = 0.05;

#[derive(Debug, Clone, Copy)]
struct Hand {
    target_mm: [f64; 3],
    stiffness: f64,
}

#[derive(Debug)]
struct Async {
    handle: HDSchedulerHandle,
    cb: HDSchedulerCallback,
    data: usize,
    priority: c_ushort,
}

#[derive(Debug)]
struct State {
    present: bool,
    calibration: HDenum,
    initialized: bool,
    handle: Hhd,
    in_frame: bool,
    force_output: bool,
    frame_force: [f64; 3],
    applied: [f64; 3],
    last_end: Option<Instant>,
    x_mm: [f64; 3],
    v_mm: [f64; 3],
    buttons: c_int,
    hand: Option<Hand>,
    errors: Vec<HDErrorInfo>,
    comm_error: bool,
    over_force: bool,
    callbacks: Vec<Async>,
    next_handle: HDSchedulerHandle,
    scheduler: Option<(Arc<AtomicBool>, std::thread::JoinHandle<()>)>,
    frames: u64,
    log: VecDeque<String>,
}

impl State {
    fn new() -> State {
        State {
            present: true,
            calibration: HD_CALIBRATION_OK,
            initialized: false,
            handle: HD_INVALID_HANDLE,
            in_frame: false,
            force_output: false,
            frame_force: [0.0; 3],
            applied: [0.0; 3],
            last_end: None,
            x_mm: [0.0; 3],
            v_mm: [0.0; 3],
            buttons: 0,
            hand: None,
            errors: Vec::new(),
            comm_error: false,
            over_force: false,
            callbacks: Vec::new(),
            next_handle: 1,
            scheduler: None,
            frames: 0,
            log: VecDeque::new(),
        }
    }

    fn push(&mut self, code: c_uint, internal: c_int) {
        self.errors.push(HDErrorInfo {
            error_code: code,
            internal_error_code: internal,
            h_hd: self.handle,
        });
    }

    /// Records one call: in memory (the oldest lines dropped past `LOG_CAP`), and, when
    /// `HAPTIX_STANDIN_HD_LOG_FILE` is set, appended to that file at once.
    fn log(&mut self, s: String) {
        log_to_file(&s);
        if self.log.len() >= LOG_CAP {
            self.log.pop_front();
        }
        self.log.push_back(s);
    }

    /// The force the motors give now (N): zero without output, or when frames stopped coming.
    fn motor_force(&self) -> [f64; 3] {
        let fresh = self
            .last_end
            .is_some_and(|t| t.elapsed().as_secs_f64() < SAFETY_TIMEOUT_S);
        if self.force_output && fresh {
            self.applied
        } else {
            [0.0; 3]
        }
    }

    /// One millisecond of the stylus.
    fn step(&mut self, h: f64) {
        let f = self.motor_force();
        for i in 0..3 {
            let mut force = f[i] - FRICTION * self.v_mm[i] * 1e-3;
            if let Some(hand) = self.hand {
                force += hand.stiffness * (hand.target_mm[i] - self.x_mm[i]) * 1e-3;
            }
            self.v_mm[i] += force / MASS * h * 1e3;
            self.x_mm[i] += self.v_mm[i] * h;
            let (lo, hi) = (WORKSPACE_MM[i], WORKSPACE_MM[i + 3]);
            if self.x_mm[i] < lo || self.x_mm[i] > hi {
                self.x_mm[i] = self.x_mm[i].clamp(lo, hi);
                self.v_mm[i] = 0.0;
            }
        }
    }
}

static STATE: Mutex<Option<State>> = Mutex::new(None);

/// Lines kept in memory; a long run keeps its latest calls (the close sequence included).
const LOG_CAP: usize = 200_000;

/// The variable naming a file that gets every logged call, one line each.
const LOG_FILE_VAR: &str = "HAPTIX_STANDIN_HD_LOG_FILE";

/// The log file, opened at the first call with `O_APPEND` (std's append mode) and no user-space
/// buffer: each line is one `write(2)`, so it is in the file even when a signal kills the process
/// right after.
static LOG_FILE: OnceLock<Option<File>> = OnceLock::new();

fn log_to_file(line: &str) {
    let file = LOG_FILE.get_or_init(|| {
        let path = std::env::var_os(LOG_FILE_VAR)?;
        OpenOptions::new().create(true).append(true).open(path).ok()
    });
    if let Some(mut f) = file.as_ref() {
        let mut buf = Vec::with_capacity(line.len() + 1);
        buf.extend_from_slice(line.as_bytes());
        buf.push(b'\n');
        // One write of the whole line: a regular file takes it whole, and O_APPEND places it
        // after whatever another process appended.
        let _ = f.write(&buf);
    }
}

/// Runs `f` on the library state, never letting a panic unwind into C.
fn with<R>(fallback: R, f: impl FnOnce(&mut State) -> R) -> R {
    let mut guard = STATE.lock().unwrap_or_else(|e| e.into_inner());
    let state = guard.get_or_insert_with(State::new);
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(state))).unwrap_or(fallback)
}

fn scheduler_loop(stop: Arc<AtomicBool>) {
    let period = Duration::from_millis(1);
    let mut next = Instant::now() + period;
    while !stop.load(Ordering::Acquire) {
        // The callbacks run without the state lock held: they call back into the API.
        let due: Vec<(HDSchedulerHandle, HDSchedulerCallback, usize)> = with(Vec::new(), |s| {
            s.step(1e-3);
            s.callbacks.sort_by_key(|a| std::cmp::Reverse(a.priority));
            s.callbacks
                .iter()
                .map(|a| (a.handle, a.cb, a.data))
                .collect()
        });
        for (handle, cb, data) in due {
            // SAFETY: the callback and its data were given to hdScheduleAsynchronous by the client,
            // which keeps them valid until it unschedules them or stops the scheduler.
            let code = unsafe { cb(data as *mut c_void) };
            if code != HD_CALLBACK_CONTINUE {
                with((), |s| s.callbacks.retain(|a| a.handle != handle));
            }
        }
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        next += period;
        if next < Instant::now() {
            next = Instant::now() + period;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The HD API.

/// `Hhd hdInitDevice(HDstring pConfigName)`: NULL (`HD_DEFAULT_DEVICE`) or a configuration name.
///
/// # Safety
/// `name` is NULL or a NUL-terminated string.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hdInitDevice(name: *const c_char) -> Hhd {
    let name = if name.is_null() {
        "HD_DEFAULT_DEVICE".to_owned()
    } else {
        // SAFETY: NUL-terminated by the caller's contract.
        unsafe { CStr::from_ptr(name) }
            .to_string_lossy()
            .into_owned()
    };
    with(HD_INVALID_HANDLE, |s| {
        s.log(format!("hdInitDevice({name})"));
        if !s.present || !(name == "HD_DEFAULT_DEVICE" || name == "Default PHANToM") {
            s.push(HD_DEVICE_FAULT, -1);
            return HD_INVALID_HANDLE;
        }
        if s.initialized {
            s.push(HD_DEVICE_ALREADY_INITIATED, 0);
            return HD_INVALID_HANDLE;
        }
        s.initialized = true;
        s.handle = 1;
        s.handle
    })
}

/// `void hdDisableDevice(Hhd hHD)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdDisableDevice(h: Hhd) {
    with((), |s| {
        s.log(format!("hdDisableDevice({h})"));
        if !s.initialized || h != s.handle {
            s.push(HD_BAD_HANDLE, 0);
            return;
        }
        s.initialized = false;
        s.force_output = false;
        s.applied = [0.0; 3];
        s.handle = HD_INVALID_HANDLE;
    })
}

/// `void hdMakeCurrentDevice(Hhd hHD)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdMakeCurrentDevice(h: Hhd) {
    with((), |s| {
        if !s.initialized || h != s.handle {
            s.push(HD_BAD_HANDLE, 0);
        }
    })
}

/// `void hdBeginFrame(Hhd hHD)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdBeginFrame(h: Hhd) {
    with((), |s| {
        s.log("hdBeginFrame".into());
        if !s.initialized || h != s.handle {
            s.push(HD_BAD_HANDLE, 0);
        } else if s.in_frame {
            s.push(HD_ILLEGAL_BEGIN, 0);
        } else {
            s.in_frame = true;
            s.frame_force = s.applied;
        }
    })
}

/// `void hdEndFrame(Hhd hHD)`: the frame's force goes to the motors.
#[unsafe(no_mangle)]
pub extern "C" fn hdEndFrame(h: Hhd) {
    with((), |s| {
        s.log("hdEndFrame".into());
        if !s.initialized || h != s.handle {
            s.push(HD_BAD_HANDLE, 0);
            return;
        }
        if !s.in_frame {
            s.push(HD_ILLEGAL_END, 0);
            return;
        }
        s.in_frame = false;
        s.frames += 1;
        if s.comm_error {
            s.push(HD_COMM_ERROR, 3);
            s.applied = [0.0; 3];
            return;
        }
        let f = s.frame_force;
        let n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        if s.over_force || n > NOMINAL_MAX_FORCE {
            s.over_force = false;
            s.push(HD_EXCEEDED_MAX_FORCE, 0);
            s.applied = [0.0; 3];
        } else {
            s.applied = f;
        }
        s.last_end = Some(Instant::now());
    })
}

fn current_param(p: HDenum) -> bool {
    matches!(
        p,
        HD_CURRENT_BUTTONS | HD_CURRENT_POSITION | HD_CURRENT_VELOCITY | HD_CURRENT_FORCE
    )
}

/// `void hdGetDoublev(HDenum pname, HDdouble *params)`.
///
/// # Safety
/// `params` is valid for as many doubles as the parameter has (3 for vectors, 6 for workspaces).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hdGetDoublev(pname: HDenum, params: *mut c_double) {
    let values: Option<Vec<f64>> = with(None, |s| {
        if !s.initialized {
            s.push(HD_INVALID_OPERATION, 0);
            return None;
        }
        if current_param(pname) && !s.in_frame {
            s.push(HD_INVALID_OPERATION, 0);
            return None;
        }
        Some(match pname {
            HD_CURRENT_POSITION => s.x_mm.to_vec(),
            HD_CURRENT_VELOCITY => s.v_mm.to_vec(),
            HD_CURRENT_FORCE => s.frame_force.to_vec(),
            HD_NOMINAL_MAX_FORCE => vec![NOMINAL_MAX_FORCE],
            HD_NOMINAL_MAX_CONTINUOUS_FORCE => vec![NOMINAL_CONTINUOUS_FORCE],
            HD_USABLE_WORKSPACE_DIMENSIONS => WORKSPACE_MM.to_vec(),
            HD_UPDATE_RATE => vec![1000.0],
            _ => {
                s.push(HD_INVALID_ENUM, 0);
                return None;
            }
        })
    });
    if let Some(v) = values
        && !params.is_null()
    {
        // SAFETY: valid for this parameter's count by the caller's contract.
        unsafe { std::ptr::copy_nonoverlapping(v.as_ptr(), params, v.len()) };
    }
}

/// `void hdGetIntegerv(HDenum pname, HDint *params)`.
///
/// # Safety
/// `params` is valid for as many ints as the parameter has.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hdGetIntegerv(pname: HDenum, params: *mut c_int) {
    let value: Option<c_int> = with(None, |s| {
        if !s.initialized || (current_param(pname) && !s.in_frame) {
            s.push(HD_INVALID_OPERATION, 0);
            return None;
        }
        match pname {
            HD_CURRENT_BUTTONS => Some(s.buttons),
            HD_CALIBRATION_STYLE => Some(HD_CALIBRATION_INKWELL),
            HD_UPDATE_RATE => Some(1000),
            _ => {
                s.push(HD_INVALID_ENUM, 0);
                None
            }
        }
    });
    if let Some(v) = value
        && !params.is_null()
    {
        // SAFETY: valid for one int by the caller's contract.
        unsafe { *params = v };
    }
}

/// `HDstring hdGetString(HDenum pname)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdGetString(pname: HDenum) -> *const c_char {
    with(std::ptr::null(), |s| match pname {
        HD_DEVICE_MODEL_TYPE => c"PHANToM Omni".as_ptr(),
        HD_DEVICE_VENDOR => c"SensAble Technologies".as_ptr(),
        HD_DEVICE_SERIAL_NUMBER => c"11129900001".as_ptr(),
        _ => {
            s.push(HD_INVALID_ENUM, 0);
            std::ptr::null()
        }
    })
}

/// `void hdSetDoublev(HDenum pname, const HDdouble *params)`: only `HD_CURRENT_FORCE`, in a frame.
///
/// # Safety
/// `params` is valid for 3 doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hdSetDoublev(pname: HDenum, params: *const c_double) {
    let mut f = [0.0; 3];
    if !params.is_null() {
        // SAFETY: valid for 3 doubles by the caller's contract.
        unsafe { std::ptr::copy_nonoverlapping(params, f.as_mut_ptr(), 3) };
    }
    with((), |s| {
        s.log(format!(
            "hdSetDoublev(HD_CURRENT_FORCE,{},{},{})",
            f[0], f[1], f[2]
        ));
        if pname != HD_CURRENT_FORCE {
            s.push(HD_INVALID_ENUM, 0);
        } else if params.is_null() || !f.iter().all(|v| v.is_finite()) {
            s.push(HD_INVALID_VALUE, 0);
        } else if !s.in_frame {
            s.push(HD_INVALID_OPERATION, 0);
        } else {
            s.frame_force = f;
        }
    })
}

/// `void hdEnable(HDenum cap)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdEnable(cap: HDenum) {
    with((), |s| {
        s.log(format!("hdEnable({cap:#x})"));
        if cap == HD_FORCE_OUTPUT && s.initialized {
            s.force_output = true;
        } else {
            s.push(HD_INVALID_ENUM, 0);
        }
    })
}

/// `void hdDisable(HDenum cap)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdDisable(cap: HDenum) {
    with((), |s| {
        s.log(format!("hdDisable({cap:#x})"));
        if cap == HD_FORCE_OUTPUT && s.initialized {
            s.force_output = false;
            s.applied = [0.0; 3];
        } else {
            s.push(HD_INVALID_ENUM, 0);
        }
    })
}

/// `HDErrorInfo hdGetError(void)`: the most recent error first; `HD_SUCCESS` when none.
#[unsafe(no_mangle)]
pub extern "C" fn hdGetError() -> HDErrorInfo {
    let none = HDErrorInfo {
        error_code: HD_SUCCESS,
        internal_error_code: 0,
        h_hd: HD_INVALID_HANDLE,
    };
    with(none, |s| s.errors.pop().unwrap_or(none))
}

/// `HDstring hdGetErrorString(HDerror errorCode)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdGetErrorString(code: c_uint) -> *const c_char {
    let s: &'static CStr = match code {
        HD_SUCCESS => c"no error",
        HD_INVALID_ENUM => c"invalid enumerant",
        HD_INVALID_VALUE => c"invalid value",
        HD_INVALID_OPERATION => c"invalid operation (outside a frame?)",
        HD_BAD_HANDLE => c"invalid device handle",
        HD_EXCEEDED_MAX_FORCE => c"the force exceeded the device's maximum",
        HD_DEVICE_FAULT => c"device fault: no device responded",
        HD_DEVICE_ALREADY_INITIATED => c"the device is already initialized",
        HD_COMM_ERROR => c"communication error with the device",
        HD_ILLEGAL_BEGIN => c"hdBeginFrame inside a frame",
        HD_ILLEGAL_END => c"hdEndFrame without hdBeginFrame",
        _ => c"error",
    };
    s.as_ptr()
}

/// `HDenum hdCheckCalibration(void)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdCheckCalibration() -> HDenum {
    with(HD_CALIBRATION_NEEDS_MANUAL_INPUT, |s| {
        s.log("hdCheckCalibration".into());
        s.calibration
    })
}

/// `void hdUpdateCalibration(HDenum style)`: inkwell or auto calibration completes here.
#[unsafe(no_mangle)]
pub extern "C" fn hdUpdateCalibration(style: HDenum) {
    with((), |s| {
        s.log(format!("hdUpdateCalibration({style})"));
        if s.calibration == HD_CALIBRATION_NEEDS_UPDATE {
            s.calibration = HD_CALIBRATION_OK;
        }
    })
}

/// `void hdStartScheduler(void)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdStartScheduler() {
    with((), |s| {
        s.log("hdStartScheduler".into());
        if s.scheduler.is_none() {
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            match std::thread::Builder::new()
                .name("hd-scheduler".into())
                .spawn(move || scheduler_loop(flag))
            {
                Ok(t) => s.scheduler = Some((stop, t)),
                Err(_) => s.push(HD_INVALID_OPERATION, 0),
            }
        }
    })
}

/// `void hdStopScheduler(void)`: stops and joins the scheduler thread.
#[unsafe(no_mangle)]
pub extern "C" fn hdStopScheduler() {
    let thread = with(None, |s| {
        s.log("hdStopScheduler".into());
        s.scheduler.take()
    });
    if let Some((stop, t)) = thread {
        stop.store(true, Ordering::Release);
        let _ = t.join();
    }
}

/// `HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback, void *pUserData, HDushort nPriority)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdScheduleAsynchronous(
    cb: Option<HDSchedulerCallback>,
    data: *mut c_void,
    priority: c_ushort,
) -> HDSchedulerHandle {
    with(0, |s| {
        s.log(format!("hdScheduleAsynchronous({priority})"));
        let Some(cb) = cb else {
            s.push(HD_INVALID_VALUE, 0);
            return 0;
        };
        let handle = s.next_handle;
        s.next_handle += 1;
        s.callbacks.push(Async {
            handle,
            cb,
            data: data as usize,
            priority,
        });
        handle
    })
}

/// `void hdUnschedule(HDSchedulerHandle)`.
#[unsafe(no_mangle)]
pub extern "C" fn hdUnschedule(handle: HDSchedulerHandle) {
    with((), |s| {
        s.log(format!("hdUnschedule({handle})"));
        let before = s.callbacks.len();
        s.callbacks.retain(|a| a.handle != handle);
        if s.callbacks.len() == before {
            s.push(HD_INVALID_OPERATION, 0);
        }
    })
}

// ---------------------------------------------------------------------------------------------
// The test's control panel (not part of HD).

/// Injects a fault (`INJECT_*`); `INJECT_CLEAR` clears them.
#[unsafe(no_mangle)]
pub extern "C" fn standin_hd_inject(fault: c_int) {
    with((), |s| match fault {
        INJECT_MISSING => s.present = false,
        INJECT_COMM => s.comm_error = true,
        INJECT_OVER_FORCE => s.over_force = true,
        _ => {
            s.present = true;
            s.comm_error = false;
            s.over_force = false;
        }
    })
}

/// Sets what `hdCheckCalibration` returns (0x5000 OK, 0x5001 needs update, 0x5002 needs the inkwell).
#[unsafe(no_mangle)]
pub extern "C" fn standin_hd_set_calibration(state: c_uint) {
    with((), |s| s.calibration = state)
}

/// Places the stylus at rest at (x, y, z) mm, held there by a hand of `stiffness` N/m (0: no hand).
#[unsafe(no_mangle)]
pub extern "C" fn standin_hd_hold(x: c_double, y: c_double, z: c_double, stiffness: c_double) {
    with((), |s| {
        s.x_mm = [x, y, z];
        s.v_mm = [0.0; 3];
        s.hand = (stiffness > 0.0).then_some(Hand {
            target_mm: [x, y, z],
            stiffness,
        });
    })
}

/// Sets the stylus velocity (mm/s), for one instant (the model integrates on).
#[unsafe(no_mangle)]
pub extern "C" fn standin_hd_set_velocity(x: c_double, y: c_double, z: c_double) {
    with((), |s| s.v_mm = [x, y, z])
}

/// Sets the buttons pressed (`HD_DEVICE_BUTTON_1` = 1, `_2` = 2).
#[unsafe(no_mangle)]
pub extern "C" fn standin_hd_set_buttons(mask: c_int) {
    with((), |s| s.buttons = mask)
}

/// Reads the force the motors give now (N) into `force`; returns the frames ended so far.
///
/// # Safety
/// `force` is NULL or valid for 3 doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn standin_hd_probe(force: *mut c_double) -> u64 {
    with(0, |s| {
        let f = s.motor_force();
        if !force.is_null() {
            // SAFETY: valid for 3 doubles by the caller's contract.
            unsafe { std::ptr::copy_nonoverlapping(f.as_ptr(), force, 3) };
        }
        s.frames
    })
}

/// Copies the call log (one call per line; the scheduler's frames included) into `buf`
/// (NUL-terminated, truncated to `len`); returns the full length without the NUL.
///
/// # Safety
/// `buf` is NULL or valid for writes of `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn standin_hd_log(buf: *mut c_char, len: usize) -> usize {
    with(0, |s| {
        let text = s
            .log
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>()
            .join("\n");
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
pub extern "C" fn standin_hd_log_clear() {
    with((), |s| s.log.clear())
}
