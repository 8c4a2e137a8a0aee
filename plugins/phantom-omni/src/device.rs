//! [`OmniDevice`]: a Phantom Omni driven through OpenHaptics HD, bridged to the haptix servo loop.

use std::ffi::{CString, c_void};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, AtomicU64, Ordering, fence};
use std::time::{Duration, Instant};

use haptix::device::{Capabilities, DeviceStatus, Limits};
use haptix::units::{Aabb, clamp_norm, mm_to_m};
use haptix::{Device, DeviceInfo, Error, Master, MasterCommand, MasterState, Result, Roles, Vec3};

use crate::OmniConfig;
use crate::hd::{self, ErrorInfo, Hd, HdLibrary};

/// A single-writer sequence lock over `N` f64 values: the writer never waits, a reader retries
/// while a write is in progress. No allocation, no lock: usable from both servo threads.
struct Seq<const N: usize> {
    seq: AtomicU64,
    data: [AtomicU64; N],
}

impl<const N: usize> Seq<N> {
    fn new() -> Self {
        Seq {
            seq: AtomicU64::new(0),
            data: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }

    /// Only one thread writes a given `Seq`.
    fn write(&self, v: [f64; N]) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, x) in self.data.iter().zip(v) {
            slot.store(x.to_bits(), Ordering::Relaxed);
        }
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// A consistent snapshot; after many torn attempts (a writer preempted mid-write), the last one
    /// read, so a reader never spins unbounded.
    fn read(&self) -> [f64; N] {
        let mut v = [0.0; N];
        for _ in 0..1000 {
            let s1 = self.seq.load(Ordering::Acquire);
            v = std::array::from_fn(|i| f64::from_bits(self.data[i].load(Ordering::Relaxed)));
            fence(Ordering::Acquire);
            let s2 = self.seq.load(Ordering::Relaxed);
            if s1 == s2 && s1.is_multiple_of(2) {
                break;
            }
            std::hint::spin_loop();
        }
        v
    }
}

/// What the HD servo callback and the haptix servo thread share.
struct Shared {
    hd: Hd,
    handle: hd::Hhd,
    epoch: Instant,
    watchdog_ns: u64,
    /// The force to render (N), written by `exchange`.
    command: Seq<3>,
    /// When `exchange` last fed a command (ns since `epoch`).
    fed_ns: AtomicU64,
    /// Position (m), velocity (m/s), force sent (N), written by the callback.
    state: Seq<9>,
    buttons: AtomicU32,
    frames: AtomicU64,
    /// Forces wanted (started), and whether the callback has HD_FORCE_OUTPUT enabled.
    run: AtomicBool,
    enabled: AtomicBool,
    shutdown: AtomicBool,
    shutdown_ack: AtomicBool,
    /// The first HD error seen in a frame (0 = none) and its internal code; latches zero force.
    fault_code: AtomicU32,
    fault_internal: AtomicI32,
    watchdog_fired: AtomicBool,
}

impl Shared {
    fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    /// One HD frame, on the HD scheduler thread. Never allocates or blocks.
    fn frame(&self) {
        let hd = &self.hd;
        // SAFETY: `void hdMakeCurrentDevice(HHD)` and `void hdBeginFrame(HHD)` with the handle of
        // the initialised device.
        unsafe {
            (hd.make_current_device)(self.handle);
            (hd.begin_frame)(self.handle);
        }
        let p: [f64; 3] = hd.get_doubles(hd::HD_CURRENT_POSITION);
        let v: [f64; 3] = hd.get_doubles(hd::HD_CURRENT_VELOCITY);
        let buttons = hd.get_int(hd::HD_CURRENT_BUTTONS);
        let want = self.run.load(Ordering::Acquire)
            && !self.shutdown.load(Ordering::Acquire)
            && self.fault_code.load(Ordering::Acquire) == 0;
        if want != self.enabled.load(Ordering::Relaxed) {
            // SAFETY: `void hdEnable(HDenum)` / `hdDisable` with HD_FORCE_OUTPUT, inside a frame.
            unsafe {
                if want {
                    (hd.enable)(hd::HD_FORCE_OUTPUT)
                } else {
                    (hd.disable)(hd::HD_FORCE_OUTPUT)
                }
            };
            self.enabled.store(want, Ordering::Release);
        }
        let mut f = if want { self.command.read() } else { [0.0; 3] };
        if want
            && self
                .now_ns()
                .saturating_sub(self.fed_ns.load(Ordering::Acquire))
                > self.watchdog_ns
        {
            f = [0.0; 3];
            self.watchdog_fired.store(true, Ordering::Release);
        }
        // SAFETY: `void hdSetDoublev(HDenum, const HDdouble*)`; HD_CURRENT_FORCE takes 3 doubles.
        unsafe { (hd.set_doublev)(hd::HD_CURRENT_FORCE, f.as_ptr()) };
        // SAFETY: `void hdEndFrame(HHD)`, closing the frame begun above.
        unsafe { (hd.end_frame)(self.handle) };
        for _ in 0..16 {
            // SAFETY: `HDErrorInfo hdGetError(void)`.
            let e = unsafe { (hd.get_error)() };
            if e.error_code == hd::HD_SUCCESS {
                break;
            }
            if self.fault_code.load(Ordering::Relaxed) == 0 {
                self.fault_internal
                    .store(e.internal_error_code, Ordering::Relaxed);
                self.fault_code.store(e.error_code, Ordering::Release);
            }
        }
        self.state.write([
            mm_to_m(p[0]),
            mm_to_m(p[1]),
            mm_to_m(p[2]),
            mm_to_m(v[0]),
            mm_to_m(v[1]),
            mm_to_m(v[2]),
            f[0],
            f[1],
            f[2],
        ]);
        self.buttons.store(buttons as u32, Ordering::Relaxed);
        self.frames.fetch_add(1, Ordering::Release);
        if self.shutdown.load(Ordering::Acquire) {
            self.shutdown_ack.store(true, Ordering::Release);
        }
    }
}

/// The asynchronous servo callback given to `hdScheduleAsynchronous`.
unsafe extern "C" fn servo_callback(data: *mut c_void) -> hd::CallbackCode {
    if data.is_null() {
        return hd::HD_CALLBACK_DONE;
    }
    // SAFETY: `data` is the device's boxed `Shared`, which lives until after `hdStopScheduler` and
    // `hdUnschedule` have returned (OmniDevice::shutdown), so it is valid whenever HD calls us.
    let shared = unsafe { &*(data as *const Shared) };
    if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| shared.frame())).is_err() {
        // Never unwind into HD; latch zero force (the next frame disables output).
        shared.fault_code.store(u32::MAX, Ordering::Release);
    }
    hd::HD_CALLBACK_CONTINUE
}

/// Library files with a device open in this process: HD's scheduler and current device are
/// process-wide, so one device per HD library instance.
static OPEN: Mutex<Vec<String>> = Mutex::new(Vec::new());

fn wait_until(timeout: Duration, f: impl Fn() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    f()
}

/// A Phantom Omni opened through OpenHaptics HD.
///
/// HD's own scheduler runs the servo: `open` schedules an asynchronous callback
/// (`hdScheduleAsynchronous`, returning `HD_CALLBACK_CONTINUE`) and starts the scheduler. Each HD
/// tick the callback runs one frame — `hdBeginFrame`, `HD_CURRENT_POSITION` (mm),
/// `HD_CURRENT_VELOCITY` (mm/s), `HD_CURRENT_BUTTONS`, `hdSetDoublev(HD_CURRENT_FORCE)` (N),
/// `hdEndFrame`, then drains `hdGetError` — and trades values with `exchange` through lock-free
/// sequence locks. `start` / `stop` ask the callback to `hdEnable` / `hdDisable(HD_FORCE_OUTPUT)`.
/// If `exchange` stops feeding commands for `watchdog_ms`, the callback sends zero force.
/// Closing: zero force and output off in a last frame, `hdStopScheduler`, `hdUnschedule`,
/// `hdDisableDevice`.
pub struct OmniDevice {
    shared: Box<Shared>,
    scheduled: hd::SchedulerHandle,
    info: DeviceInfo,
    cfg: OmniConfig,
    status: DeviceStatus,
    dt: f64,
    ticks: u64,
    force: Vec3,
    closed: bool,
    key: String,
    // Last: every symbol points into it.
    lib: HdLibrary,
}

impl std::fmt::Debug for OmniDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OmniDevice")
            .field("info", &self.info)
            .field("lib", &self.lib)
            .field("status", &self.status)
            .finish()
    }
}

fn first_error(hd: &Hd) -> Option<String> {
    let errs: Vec<ErrorInfo> = hd.drain_errors();
    // The most recent error is first; report the oldest, the cause.
    errs.last().map(|e| hd.describe(e))
}

impl OmniDevice {
    /// Opens device `device_id`: `""`/`"default"` is `HD_DEFAULT_DEVICE`; anything else is the name
    /// of a device configuration (e.g. `"Default PHANToM"`) set up with PHANToM Configuration.
    pub fn open(device_id: &str, cfg: &OmniConfig) -> Result<OmniDevice> {
        cfg.validate()?;
        let lib = HdLibrary::load(cfg.library.as_deref())?;
        let key = lib.path.clone();
        {
            let mut open = OPEN.lock().unwrap_or_else(|e| e.into_inner());
            if open.contains(&key) {
                return Err(Error::Unsupported(format!(
                    "phantom-omni: a device is already open through {key} in this process \
                     (OpenHaptics' scheduler is process-wide: one Omni per process)"
                )));
            }
            open.push(key.clone());
        }
        let release = |key: &str| {
            OPEN.lock()
                .unwrap_or_else(|e| e.into_inner())
                .retain(|k| k != key)
        };
        match Self::init(device_id, cfg, lib, key.clone()) {
            Ok(d) => Ok(d),
            Err(e) => {
                release(&key);
                Err(e)
            }
        }
    }

    fn init(device_id: &str, cfg: &OmniConfig, lib: HdLibrary, key: String) -> Result<OmniDevice> {
        let hd = lib.hd;
        hd.drain_errors();
        let name = match device_id {
            "" | "default" => None,
            n => Some(
                CString::new(n)
                    .map_err(|_| Error::invalid("phantom-omni: device id contains NUL"))?,
            ),
        };
        let shown = name.as_ref().map_or("HD_DEFAULT_DEVICE".to_owned(), |n| {
            format!("\"{}\"", n.to_string_lossy())
        });
        // SAFETY: `HHD hdInitDevice(HDstring)`; NULL is HD_DEFAULT_DEVICE, else a live C string.
        let handle =
            unsafe { (hd.init_device)(name.as_ref().map_or(std::ptr::null(), |n| n.as_ptr())) };
        let err = first_error(&hd);
        if handle == hd::HD_INVALID_HANDLE || err.is_some() {
            if handle != hd::HD_INVALID_HANDLE {
                // SAFETY: `void hdDisableDevice(HHD)` on the handle just returned.
                unsafe { (hd.disable_device)(handle) };
            }
            return Err(Error::NotFound(format!(
                "phantom-omni: hdInitDevice({shown}) with {} failed: {}. Check that the Omni is \
                 plugged in and powered, the FireWire device permissions (docs/devices.md) and the \
                 device's PHANToM Configuration",
                lib.path,
                err.unwrap_or_else(|| "HD_INVALID_HANDLE".into())
            )));
        }
        let fail = |message: String| {
            // SAFETY: `void hdDisableDevice(HHD)` on the initialised handle.
            unsafe { (hd.disable_device)(handle) };
            hd.drain_errors();
            Error::Device {
                device: device_id.to_owned(),
                message,
            }
        };
        let model = hd.get_string(hd::HD_DEVICE_MODEL_TYPE);
        let serial = hd.get_string(hd::HD_DEVICE_SERIAL_NUMBER);
        let [continuous] = hd.get_doubles::<1>(hd::HD_NOMINAL_MAX_CONTINUOUS_FORCE);
        let ws = hd.get_doubles::<6>(hd::HD_USABLE_WORKSPACE_DIMENSIONS);
        if let Some(e) = first_error(&hd) {
            return Err(fail(format!(
                "phantom-omni: reading the device's properties: {e}"
            )));
        }
        // Calibration (hdCheckCalibration / hdUpdateCalibration with the device's style).
        // SAFETY: `HDenum hdCheckCalibration(void)`.
        let mut calibration = unsafe { (hd.check_calibration)() };
        if calibration == hd::HD_CALIBRATION_NEEDS_UPDATE {
            let styles = hd.get_int(hd::HD_CALIBRATION_STYLE);
            let style = [
                hd::HD_CALIBRATION_AUTO,
                hd::HD_CALIBRATION_INKWELL,
                hd::HD_CALIBRATION_ENCODER_RESET,
            ]
            .into_iter()
            .find(|s| styles & s != 0)
            .unwrap_or(hd::HD_CALIBRATION_INKWELL);
            // SAFETY: `void hdUpdateCalibration(HDenum)` with a style the device supports.
            unsafe { (hd.update_calibration)(style as u32) };
            // SAFETY: as above.
            calibration = unsafe { (hd.check_calibration)() };
        }
        match calibration {
            hd::HD_CALIBRATION_OK => {}
            hd::HD_CALIBRATION_NEEDS_MANUAL_INPUT => {
                return Err(fail(
                    "phantom-omni: the Omni needs calibrating: put the stylus into the inkwell and \
                     open it again (HD_CALIBRATION_NEEDS_MANUAL_INPUT)"
                        .into(),
                ));
            }
            other => {
                return Err(fail(format!(
                    "phantom-omni: calibration did not complete (hdCheckCalibration = {other:#x})"
                )));
            }
        }
        if !(continuous.is_finite() && continuous > 0.0) {
            return Err(fail(format!(
                "phantom-omni: HD_NOMINAL_MAX_CONTINUOUS_FORCE is {continuous} N"
            )));
        }
        let max_force = cfg.max_force.map_or(continuous, |m| m.min(continuous));
        let min = Vec3::new(ws[0], ws[1], ws[2]) * 1e-3;
        let max = Vec3::new(ws[3], ws[4], ws[5]) * 1e-3;
        let workspace = if min.cmple(max).all() && min.is_finite() && max.is_finite() {
            Aabb { min, max }
        } else {
            Aabb::centered(Vec3::new(0.08, 0.06, 0.035))
        };
        let shared = Box::new(Shared {
            hd,
            handle,
            epoch: Instant::now(),
            watchdog_ns: (cfg.watchdog_ms * 1e6) as u64,
            command: Seq::new(),
            fed_ns: AtomicU64::new(0),
            state: Seq::new(),
            buttons: AtomicU32::new(0),
            frames: AtomicU64::new(0),
            run: AtomicBool::new(false),
            enabled: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
            shutdown_ack: AtomicBool::new(false),
            fault_code: AtomicU32::new(0),
            fault_internal: AtomicI32::new(0),
            watchdog_fired: AtomicBool::new(false),
        });
        let data = &*shared as *const Shared as *mut c_void;
        // SAFETY: `HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback, void*, HDushort)`;
        // the callback has the HDSchedulerCallback signature and `data` outlives the schedule.
        let scheduled = unsafe {
            (hd.schedule_asynchronous)(
                Some(servo_callback),
                data,
                hd::HD_DEFAULT_SCHEDULER_PRIORITY,
            )
        };
        // SAFETY: `void hdStartScheduler(void)`.
        unsafe { (hd.start_scheduler)() };
        let id = if device_id.is_empty() {
            "default".to_owned()
        } else {
            device_id.to_owned()
        };
        let mut dev = OmniDevice {
            shared,
            scheduled,
            info: DeviceInfo {
                id: id.clone(),
                name: format!(
                    "{} ({})",
                    if model.is_empty() {
                        "Phantom Omni"
                    } else {
                        &model
                    },
                    id
                ),
                vendor: "SensAble / 3D Systems".into(),
                model: if model.is_empty() {
                    "PHANToM Omni".into()
                } else {
                    model
                },
                serial,
                roles: Roles::MASTER,
                capabilities: Capabilities::FORCE_OUTPUT | Capabilities::BUTTONS,
                dof: 3,
                limits: Limits {
                    max_force,
                    max_velocity: cfg.max_velocity,
                    max_fingertip_force: 0.0,
                    workspace,
                },
            },
            cfg: cfg.clone(),
            status: DeviceStatus::Idle,
            dt: 1e-3,
            ticks: 0,
            force: Vec3::ZERO,
            closed: false,
            key,
            lib,
        };
        if let Some(e) = first_error(&hd) {
            dev.shutdown();
            return Err(Error::Device {
                device: id,
                message: format!("phantom-omni: starting the HD scheduler: {e}"),
            });
        }
        let sh = &dev.shared;
        if !wait_until(Duration::from_millis(500), || {
            sh.frames.load(Ordering::Acquire) > 0
        }) {
            dev.shutdown();
            return Err(Error::Timeout(format!(
                "phantom-omni: the HD scheduler ran no servo frame within 500 ms ({})",
                dev.lib.path
            )));
        }
        Ok(dev)
    }

    /// The HD library file in use.
    pub fn library(&self) -> &str {
        &self.lib.path
    }

    /// HD frames run by the servo callback so far.
    pub fn frames(&self) -> u64 {
        self.shared.frames.load(Ordering::Acquire)
    }

    fn fault_message(&self) -> Option<String> {
        let code = self.shared.fault_code.load(Ordering::Acquire);
        if code == 0 {
            return None;
        }
        if code == u32::MAX {
            return Some("the servo callback panicked".into());
        }
        let e = ErrorInfo {
            error_code: code,
            internal_error_code: self.shared.fault_internal.load(Ordering::Relaxed),
            h_hd: self.shared.handle,
        };
        Some(format!(
            "the device reported {}",
            self.shared.hd.describe(&e)
        ))
    }

    /// Zero force and output off in a last frame, then `hdStopScheduler`, `hdUnschedule`,
    /// `hdDisableDevice`.
    fn shutdown(&mut self) {
        if self.closed {
            return;
        }
        self.closed = true;
        let sh = &self.shared;
        sh.command.write([0.0; 3]);
        sh.run.store(false, Ordering::Release);
        sh.shutdown.store(true, Ordering::Release);
        wait_until(Duration::from_millis(200), || {
            sh.shutdown_ack.load(Ordering::Acquire) && !sh.enabled.load(Ordering::Acquire)
        });
        let hd = &self.lib.hd;
        // SAFETY: the HD shutdown calls on the device this struct initialised, in the order of the
        // OpenHaptics examples; after hdStopScheduler returns, the callback no longer runs.
        unsafe {
            (hd.stop_scheduler)();
            (hd.unschedule)(self.scheduled);
            (hd.disable_device)(self.shared.handle);
        }
        hd.drain_errors();
        OPEN.lock()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|k| *k != self.key);
    }
}

impl Device for OmniDevice {
    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    fn start(&mut self, servo_rate_hz: f64) -> Result<()> {
        if !(servo_rate_hz.is_finite() && servo_rate_hz > 0.0) {
            return Err(Error::invalid("servo rate must be finite and > 0"));
        }
        self.dt = 1.0 / servo_rate_hz;
        self.force = Vec3::ZERO;
        let sh = &self.shared;
        sh.command.write([0.0; 3]);
        sh.fault_code.store(0, Ordering::Release);
        sh.watchdog_fired.store(false, Ordering::Release);
        sh.fed_ns.store(sh.now_ns(), Ordering::Release);
        sh.run.store(true, Ordering::Release);
        let on = wait_until(Duration::from_millis(500), || {
            sh.enabled.load(Ordering::Acquire) || sh.fault_code.load(Ordering::Acquire) != 0
        });
        if let Some(m) = self.fault_message() {
            self.shared.run.store(false, Ordering::Release);
            return Err(Error::Device {
                device: self.info.id.clone(),
                message: format!("phantom-omni: enabling force output: {m}"),
            });
        }
        if !on {
            self.shared.run.store(false, Ordering::Release);
            return Err(Error::Timeout(
                "phantom-omni: the servo callback did not enable force output within 500 ms".into(),
            ));
        }
        self.status = DeviceStatus::Running;
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        self.force = Vec3::ZERO;
        let sh = &self.shared;
        sh.command.write([0.0; 3]);
        sh.run.store(false, Ordering::Release);
        self.status = DeviceStatus::Idle;
        if !wait_until(Duration::from_millis(200), || {
            !sh.enabled.load(Ordering::Acquire)
        }) {
            return Err(Error::Timeout(
                "phantom-omni: the servo callback did not disable force output within 200 ms"
                    .into(),
            ));
        }
        Ok(())
    }

    fn status(&self) -> DeviceStatus {
        self.status
    }

    fn as_master(&mut self) -> Option<&mut dyn Master> {
        Some(self)
    }
}

impl Master for OmniDevice {
    fn exchange(&mut self, command: Option<&MasterCommand>) -> Result<MasterState> {
        let sh = &self.shared;
        if let Some(c) = command
            && let Err(e) = c.validate()
        {
            self.force = Vec3::ZERO;
            sh.command.write([0.0; 3]);
            return Err(e);
        }
        match self.status {
            DeviceStatus::Running => {}
            DeviceStatus::Idle => return Err(Error::NotStarted(self.info.id.clone())),
            DeviceStatus::Faulted => {
                sh.command.write([0.0; 3]);
                return Err(Error::Faulted {
                    device: self.info.id.clone(),
                    reason: "phantom-omni: latched; stop and start again".into(),
                });
            }
        }
        if let Some(m) = self.fault_message() {
            self.status = DeviceStatus::Faulted;
            self.force = Vec3::ZERO;
            self.shared.command.write([0.0; 3]);
            return Err(Error::Faulted {
                device: self.info.id.clone(),
                reason: format!("phantom-omni: {m}; forces are off"),
            });
        }
        if let Some(c) = command {
            self.force = clamp_norm(c.force, self.info.limits.max_force);
            sh.command.write(self.force.to_array());
        }
        sh.fed_ns.store(sh.now_ns(), Ordering::Release);
        if sh.watchdog_fired.swap(false, Ordering::AcqRel) {
            return Err(Error::Timeout(format!(
                "phantom-omni: the servo loop sent no force for more than {} ms; the HD servo \
                 callback zeroed the force until it did",
                self.cfg.watchdog_ms
            )));
        }
        let s = sh.state.read();
        let t = self.ticks as f64 * self.dt;
        self.ticks += 1;
        Ok(MasterState {
            t,
            position: Vec3::new(s[0], s[1], s[2]),
            velocity: Vec3::new(s[3], s[4], s[5]),
            force: self.force,
            buttons: sh.buttons.load(Ordering::Relaxed),
        })
    }
}

impl Drop for OmniDevice {
    fn drop(&mut self) {
        self.shutdown();
    }
}
