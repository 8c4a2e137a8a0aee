//! The Phantom Omni plugin FILE (`libhaptix_phantom_omni_plugin.so`) against the stand-in HD library
//! (`libhaptix_standin_hd.so`, with a real 1 kHz scheduler thread): mm to m, velocity and buttons,
//! the clamp to the nominal continuous force, the bridge's watchdog, HD errors drained into clear
//! errors with zero force, calibration, and the open and shutdown sequences from the call log.
//!
//! Every test copies the stand-in to its own temporary file and passes it as `library = "..."`:
//! each copy is a separate library instance (its own scheduler and device), so tests run in
//! parallel. Waits poll with generous bounds: the machine is shared and the scheduler is real.

use std::ffi::{c_char, c_double, c_int, c_uint};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use haptix::plugin::{LoadedPlugin, Plugin, Registry};
use haptix::{ErrorKind, MasterCommand, Vec3};

const INJECT_MISSING: c_int = 1;
const INJECT_COMM: c_int = 2;
const INJECT_OVER_FORCE: c_int = 3;

/// One private instance of the stand-in HD library, with its control panel.
struct Hd {
    lib: libloading::Library,
    path: PathBuf,
    _dir: tempfile::TempDir,
}

impl Hd {
    fn new() -> Hd {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("libHD.so");
        std::fs::copy(haptix_tests::built_library("haptix_standin_hd"), &path).unwrap();
        // SAFETY: our own stand-in library; its initialisers do nothing.
        let lib = unsafe { libloading::Library::new(&path) }.unwrap();
        Hd {
            lib,
            path,
            _dir: dir,
        }
    }

    /// The device config; a relaxed 200 ms watchdog unless `extra` sets one, so that a test
    /// thread descheduled for a few ms on a loaded machine does not trip it.
    fn config(&self, extra: &str) -> String {
        let watchdog = if extra.contains("watchdog_ms") {
            ""
        } else {
            "watchdog_ms = 200.0\n"
        };
        format!("library = \"{}\"\n{watchdog}{extra}", self.path.display())
    }

    fn f<T: Copy>(&self, name: &str) -> T {
        // SAFETY: the signatures as exported by the stand-in (standin/src/lib.rs).
        unsafe { *self.lib.get::<T>(name.as_bytes()).unwrap() }
    }

    fn inject(&self, fault: c_int) {
        // SAFETY: `void standin_hd_inject(int)`.
        unsafe { self.f::<unsafe extern "C" fn(c_int)>("standin_hd_inject")(fault) }
    }

    fn set_calibration(&self, state: c_uint) {
        // SAFETY: `void standin_hd_set_calibration(unsigned)`.
        unsafe { self.f::<unsafe extern "C" fn(c_uint)>("standin_hd_set_calibration")(state) }
    }

    fn hold(&self, mm: [f64; 3], stiffness: f64) {
        type F = unsafe extern "C" fn(c_double, c_double, c_double, c_double);
        // SAFETY: `void standin_hd_hold(double x4)`.
        unsafe { self.f::<F>("standin_hd_hold")(mm[0], mm[1], mm[2], stiffness) }
    }

    fn set_velocity(&self, mm_s: [f64; 3]) {
        type F = unsafe extern "C" fn(c_double, c_double, c_double);
        // SAFETY: `void standin_hd_set_velocity(double x3)`.
        unsafe { self.f::<F>("standin_hd_set_velocity")(mm_s[0], mm_s[1], mm_s[2]) }
    }

    fn set_buttons(&self, mask: c_int) {
        // SAFETY: `void standin_hd_set_buttons(int)`.
        unsafe { self.f::<unsafe extern "C" fn(c_int)>("standin_hd_set_buttons")(mask) }
    }

    /// (the force the motors give (N), frames ended so far).
    fn probe(&self) -> (Vec3, u64) {
        let mut f = [0.0; 3];
        // SAFETY: `uint64_t standin_hd_probe(double[3])`, a live array.
        let frames = unsafe {
            self.f::<unsafe extern "C" fn(*mut c_double) -> u64>("standin_hd_probe")(f.as_mut_ptr())
        };
        (Vec3::from_array(f), frames)
    }

    /// Waits (up to 2 s) until `n` more frames have ended.
    fn frames(&self, n: u64) {
        let start = self.probe().1;
        let end = Instant::now() + Duration::from_secs(2);
        while self.probe().1 < start + n {
            assert!(Instant::now() < end, "the stand-in's scheduler stalled");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn log(&self) -> Vec<String> {
        type F = unsafe extern "C" fn(*mut c_char, usize) -> usize;
        // SAFETY: `size_t standin_hd_log(char*, size_t)`; NULL asks for the length.
        let n = unsafe { self.f::<F>("standin_hd_log")(std::ptr::null_mut(), 0) };
        let mut buf = vec![0u8; n + 1];
        // SAFETY: as above, with a buffer of n + 1 bytes.
        unsafe { self.f::<F>("standin_hd_log")(buf.as_mut_ptr().cast(), buf.len()) };
        buf.truncate(n);
        String::from_utf8(buf)
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect()
    }

    fn clear_log(&self) {
        // SAFETY: `void standin_hd_log_clear(void)`.
        unsafe { self.f::<unsafe extern "C" fn()>("standin_hd_log_clear")() }
    }
}

fn plugin() -> LoadedPlugin {
    LoadedPlugin::load(haptix_tests::built_library("haptix_phantom_omni_plugin")).unwrap()
}

/// Set in a child process of these tests to the role it plays (see [`child`]).
const CHILD_VAR: &str = "HAPTIX_OMNI_TEST_CHILD";

/// The role of this process when a test re-ran this test binary as a child, else `None`.
fn child_role() -> Option<String> {
    std::env::var(CHILD_VAR).ok()
}

/// Re-runs this test binary for test `name` alone, as a child with `role`, its stdout piped.
fn spawn_child(name: &str, role: &str, env: &[(&str, &std::path::Path)]) -> std::process::Child {
    let mut cmd = std::process::Command::new(std::env::current_exe().unwrap());
    cmd.args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_VAR, role)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit());
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.spawn().unwrap()
}

/// Reads the child's stdout until a line ending in `line` (the test harness prints the test's
/// name before it on the same line); panics if the output ends first.
fn wait_for_line(child: &mut std::process::Child, line: &str) {
    use std::io::BufRead;
    let out = child.stdout.as_mut().unwrap();
    for l in std::io::BufReader::new(out).lines() {
        if l.unwrap().ends_with(line) {
            return;
        }
    }
    panic!("the child process ended before printing {line}");
}

fn is_frame_call(l: &str) -> bool {
    l == "hdBeginFrame" || l == "hdEndFrame" || l.starts_with("hdSetDoublev")
}

#[test]
fn an_absent_library_fails_clearly_and_discovery_lists_the_default_device() {
    let mut registry = Registry::new();
    registry
        .load_file(haptix_tests::built_library("haptix_phantom_omni_plugin"))
        .unwrap();
    let e = registry
        .open(
            "phantom-omni",
            "default",
            "library = \"/nonexistent/libHD.so\"",
        )
        .unwrap_err();
    let msg = e.to_string();
    assert_eq!(e.kind(), ErrorKind::NotFound, "{msg}");
    for part in [
        "HD library (libHD.so)",
        "/nonexistent/libHD.so",
        "HAPTIX_HD_LIB",
        "LD_LIBRARY_PATH",
    ] {
        assert!(msg.contains(part), "`{part}` missing from: {msg}");
    }

    // Discovery with HAPTIX_HD_LIB, in a child process (the variable is set for it alone); the
    // devices example opens the device to read its limits.
    let hd = Hd::new();
    let out = std::process::Command::new(haptix_tests::example_binary("devices"))
        .arg("--json")
        .env("HAPTIX_PLUGIN_PATH", haptix_tests::artifact_dir())
        .env("HAPTIX_HD_LIB", &hd.path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let omni = v["plugins"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "phantom-omni")
        .expect("the phantom-omni plugin file was discovered");
    assert!(omni["error"].is_null(), "{omni}");
    let d = &omni["devices"][0];
    assert_eq!(d["id"], "default");
    assert!(d["error"].is_null(), "{d}");
    assert_eq!(d["info"]["model"], "PHANToM Omni");
    assert_eq!(d["info"]["max_force_n"], 0.88);
}

#[test]
fn millimetres_become_metres_and_velocity_and_buttons_come_through() {
    let hd = Hd::new();
    hd.hold([10.0, -20.0, 30.0], 0.0);
    hd.set_buttons(0b11);
    let mut dev = plugin().open("default", &hd.config("")).unwrap();
    let ws = dev.info().limits.workspace;
    assert_eq!(ws.min, Vec3::new(-0.08, -0.06, -0.035));
    assert_eq!(ws.max, Vec3::new(0.08, 0.06, 0.035));
    dev.start(1000.0).unwrap();
    hd.frames(2);
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let s = m.exchange(Some(&MasterCommand::SAFE)).unwrap();
    assert!(
        (s.position - Vec3::new(0.010, -0.020, 0.030)).length() < 1e-9,
        "{:?}",
        s.position
    );
    assert_eq!(s.buttons, 0b11);
    // 100 mm/s along x: 0.1 m/s, decaying slowly under the stylus' friction (0.2 N s/m on 45 g).
    hd.set_velocity([100.0, 0.0, 0.0]);
    hd.frames(2);
    let s = m.exchange(Some(&MasterCommand::SAFE)).unwrap();
    assert!(
        s.velocity.x > 0.07 && s.velocity.x <= 0.1 && s.velocity.y == 0.0,
        "{:?}",
        s.velocity
    );
    assert!(s.position.x > 0.010, "{:?}", s.position);
}

#[test]
fn force_is_clamped_to_the_nominal_continuous_force() {
    let hd = Hd::new();
    hd.hold([0.0, 0.0, 0.0], 2000.0);
    let mut dev = plugin().open("default", &hd.config("")).unwrap();
    assert_eq!(dev.info().limits.max_force, 0.88);
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let s = m
        .exchange(Some(&MasterCommand {
            force: Vec3::new(0.0, 3.0, 4.0),
        }))
        .unwrap();
    let expect = Vec3::new(0.0, 0.6, 0.8) * 0.88;
    assert!((s.force - expect).length() < 1e-12, "{:?}", s.force);
    hd.frames(3);
    let (applied, _) = hd.probe();
    assert!((applied - expect).length() < 1e-12, "{applied:?}");
    drop(dev);

    // A lower configured limit wins.
    let hd = Hd::new();
    let mut dev = plugin()
        .open("default", &hd.config("max_force = 0.5"))
        .unwrap();
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let s = m
        .exchange(Some(&MasterCommand {
            force: Vec3::new(2.0, 0.0, 0.0),
        }))
        .unwrap();
    assert_eq!(s.force, Vec3::new(0.5, 0.0, 0.0));
}

#[test]
fn the_watchdog_zeroes_force_when_the_servo_loop_stops_feeding() {
    let hd = Hd::new();
    hd.hold([0.0, 0.0, 0.0], 2000.0);
    let mut dev = plugin()
        .open("default", &hd.config("watchdog_ms = 30.0"))
        .unwrap();
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let push = MasterCommand {
        force: Vec3::new(0.0, 0.0, 0.5),
    };
    m.exchange(Some(&push)).unwrap();
    hd.frames(2);
    assert_eq!(hd.probe().0, push.force);
    // The servo loop goes silent: within ~30 ms the callback renders zero.
    std::thread::sleep(Duration::from_millis(100));
    hd.frames(2);
    assert_eq!(hd.probe().0, Vec3::ZERO, "the watchdog zeroed the force");
    let e = m.exchange(Some(&push)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(
        e.to_string().contains("sent no force for more than 30 ms"),
        "{e}"
    );
    // Fed again, it renders again.
    m.exchange(Some(&push)).unwrap();
    hd.frames(2);
    assert_eq!(hd.probe().0, push.force);
}

#[test]
fn hd_errors_become_clear_errors_and_zero_force() {
    // No device.
    let hd = Hd::new();
    hd.inject(INJECT_MISSING);
    let e = plugin().open("default", &hd.config("")).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotFound);
    let msg = e.to_string();
    assert!(
        msg.contains("hdInitDevice(HD_DEFAULT_DEVICE)")
            && msg.contains("HD_DEVICE_FAULT (0x0300")
            && msg.contains("FireWire"),
        "{msg}"
    );
    // A named configuration that does not exist.
    let e = plugin().open("Omni2", &Hd::new().config("")).unwrap_err();
    assert!(e.to_string().contains("hdInitDevice(\"Omni2\")"), "{e}");

    for (fault, name) in [
        (INJECT_COMM, "HD_COMM_ERROR (0x0302"),
        (INJECT_OVER_FORCE, "HD_EXCEEDED_MAX_FORCE (0x0201"),
    ] {
        let hd = Hd::new();
        hd.hold([0.0, 0.0, 0.0], 2000.0);
        let mut dev = plugin().open("default", &hd.config("")).unwrap();
        dev.start(1000.0).unwrap();
        let m = haptix::device::master_of(dev.as_mut()).unwrap();
        let push = MasterCommand {
            force: Vec3::new(0.4, 0.0, 0.0),
        };
        m.exchange(Some(&push)).unwrap();
        hd.frames(2);
        assert_eq!(hd.probe().0, push.force);
        hd.inject(fault);
        hd.frames(3);
        let e = m.exchange(Some(&push)).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Faulted, "{e}");
        assert!(
            e.to_string().contains(name) && e.to_string().contains("forces are off"),
            "{e}"
        );
        hd.inject(0);
        hd.frames(3);
        assert_eq!(
            hd.probe().0,
            Vec3::ZERO,
            "{name}: zero force after the error"
        );
        // Latched until restarted.
        assert_eq!(
            m.exchange(Some(&push)).unwrap_err().kind(),
            ErrorKind::Faulted
        );
        hd.frames(3);
        assert_eq!(hd.probe().0, Vec3::ZERO);
        dev.stop().unwrap();
        dev.start(1000.0).unwrap();
        let m = haptix::device::master_of(dev.as_mut()).unwrap();
        m.exchange(Some(&push)).unwrap();
        hd.frames(3);
        assert_eq!(
            hd.probe().0,
            push.force,
            "{name}: recovered after stop/start"
        );
    }
}

#[test]
fn calibration_is_checked_and_updated() {
    let hd = Hd::new();
    hd.set_calibration(0x5002); // HD_CALIBRATION_NEEDS_MANUAL_INPUT
    let e = plugin().open("default", &hd.config("")).unwrap_err();
    assert!(e.to_string().contains("inkwell"), "{e}");
    hd.set_calibration(0x5001); // HD_CALIBRATION_NEEDS_UPDATE
    hd.clear_log();
    let dev = plugin().open("default", &hd.config("")).unwrap();
    // The Omni's style is the inkwell (HD_CALIBRATION_INKWELL = 4).
    assert!(hd.log().contains(&"hdUpdateCalibration(4)".to_owned()));
    drop(dev);
}

#[test]
fn open_and_shutdown_sequences_from_the_call_log() {
    let hd = Hd::new();
    let mut dev = plugin().open("default", &hd.config("")).unwrap();
    let log: Vec<String> = hd.log().into_iter().filter(|l| !is_frame_call(l)).collect();
    assert_eq!(
        log[..4],
        [
            "hdInitDevice(HD_DEFAULT_DEVICE)",
            "hdCheckCalibration",
            "hdScheduleAsynchronous(32767)",
            "hdStartScheduler"
        ]
    );
    assert!(
        !hd.log().iter().any(|l| l == "hdEnable(0x4000)"),
        "opening never enables force output"
    );
    dev.start(1000.0).unwrap();
    assert!(hd.log().iter().any(|l| l == "hdEnable(0x4000)"));
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    m.exchange(Some(&MasterCommand {
        force: Vec3::new(0.3, 0.0, 0.0),
    }))
    .unwrap();
    hd.frames(3);
    assert!(
        hd.log()
            .iter()
            .any(|l| l == "hdSetDoublev(HD_CURRENT_FORCE,0.3,0,0)")
    );
    hd.clear_log();
    drop(dev);
    let log = hd.log();
    let stop = log.iter().position(|l| l == "hdStopScheduler").unwrap();
    let last_force = log[..stop]
        .iter()
        .rev()
        .find(|l| l.starts_with("hdSetDoublev"))
        .unwrap();
    assert_eq!(last_force, "hdSetDoublev(HD_CURRENT_FORCE,0,0,0)");
    assert!(log[..stop].iter().any(|l| l == "hdDisable(0x4000)"));
    assert_eq!(
        log[stop..],
        ["hdStopScheduler", "hdUnschedule(1)", "hdDisableDevice(1)"],
        "{log:?}"
    );
    assert_eq!(hd.probe().0, Vec3::ZERO);
}

#[test]
fn the_stand_in_enforces_frames_and_keeps_an_error_stack() {
    #[repr(C)]
    #[derive(Debug, Clone, Copy)]
    struct ErrorInfo {
        code: c_uint,
        internal: c_int,
        hhd: c_uint,
    }
    let hd = Hd::new();
    // SAFETY: the HD signatures, as the plugin uses them (hdDevice.h of OpenHaptics 3.x).
    unsafe {
        let init = hd.f::<unsafe extern "C" fn(*const c_char) -> c_uint>("hdInitDevice");
        let set = hd.f::<unsafe extern "C" fn(c_uint, *const c_double)>("hdSetDoublev");
        let end = hd.f::<unsafe extern "C" fn(c_uint)>("hdEndFrame");
        let get_error = hd.f::<unsafe extern "C" fn() -> ErrorInfo>("hdGetError");
        let disable = hd.f::<unsafe extern "C" fn(c_uint)>("hdDisableDevice");
        let h = init(std::ptr::null());
        assert_eq!(h, 1);
        set(0x2700, [0.1, 0.0, 0.0].as_ptr()); // outside a frame
        end(h); // without a begin
        let first = get_error();
        let second = get_error();
        let none = get_error();
        assert_eq!(
            (first.code, first.hhd),
            (0x0401, 1),
            "HD_ILLEGAL_END, the most recent"
        );
        assert_eq!(second.code, 0x0102, "HD_INVALID_OPERATION");
        assert_eq!(none.code, 0, "HD_SUCCESS when empty");
        disable(h);
    }
}

#[test]
fn the_stand_in_log_file_survives_sigkill() {
    const NAME: &str = "the_stand_in_log_file_survives_sigkill";
    if child_role().is_some() {
        // The child: a device pushing 0.3 N along x, fed until the parent kills the process.
        let lib = std::env::var("HAPTIX_OMNI_TEST_LIB").unwrap();
        let cfg = format!("library = \"{lib}\"\nwatchdog_ms = 1000.0");
        let mut dev = plugin().open("default", &cfg).unwrap();
        dev.start(1000.0).unwrap();
        let m = haptix::device::master_of(dev.as_mut()).unwrap();
        let push = MasterCommand {
            force: Vec3::new(0.3, 0.0, 0.0),
        };
        m.exchange(Some(&push)).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        println!("READY");
        loop {
            let _ = m.exchange(Some(&push));
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let hd = Hd::new();
    let log = hd._dir.path().join("hd.log");
    let mut child = spawn_child(
        NAME,
        "hold",
        &[
            ("HAPTIX_OMNI_TEST_LIB", hd.path.as_path()),
            ("HAPTIX_STANDIN_HD_LOG_FILE", log.as_path()),
        ],
    );
    wait_for_line(&mut child, "READY");
    std::thread::sleep(Duration::from_millis(30));
    child.kill().unwrap(); // SIGKILL: nothing in the child runs after it
    child.wait().unwrap();
    let text = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "hdInitDevice(HD_DEFAULT_DEVICE)", "{lines:?}");
    assert!(
        lines.contains(&"hdEnable(0x4000)"),
        "force output was enabled"
    );
    // Every line is whole (one write per line), and the last force written is the pushed one:
    // nobody zeroed it, disabled output or stopped the scheduler.
    let last_force = lines
        .iter()
        .rev()
        .find(|l| l.starts_with("hdSetDoublev"))
        .unwrap();
    assert_eq!(*last_force, "hdSetDoublev(HD_CURRENT_FORCE,0.3,0,0)");
    for l in ["hdStopScheduler", "hdDisableDevice(1)"] {
        assert!(!lines.contains(&l), "{l} after SIGKILL?");
    }
    assert!(text.ends_with('\n'), "the last line is complete");
}
