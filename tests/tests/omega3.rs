//! The Omega 3 plugin FILE (`libhaptix_omega3_plugin.so`) against the stand-in DHD library
//! (`libhaptix_standin_dhd.so`): enumeration, the open/start/tick/close call sequences from the
//! stand-in's call log, SI units, the force clamp, the firmware watchdog, injected faults, and a whole
//! teleoperation run with the omega.3 as master and the simulated slave.
//!
//! Every test copies the stand-in to its own temporary file and passes it as `library = "..."` in
//! the device config: each copy is a separate library instance with its own device state, so the
//! tests run in parallel without sharing a device (and without setting environment variables).

use std::ffi::{c_char, c_double, c_int, c_uint};
use std::path::PathBuf;

use haptix::plugin::{LoadedPlugin, Plugin, Registry};
use haptix::{ErrorKind, MasterCommand, Vec3};

const INJECT_UNPLUG: c_int = 1;
const INJECT_COMM: c_int = 2;
const INJECT_VELOCITY: c_int = 3;
const INJECT_BUTTON: c_int = 4;

/// One private instance of the stand-in DHD library, with its control panel.
struct Dhd {
    lib: libloading::Library,
    path: PathBuf,
    _dir: tempfile::TempDir,
}

impl Dhd {
    fn new() -> Dhd {
        Dhd::of("haptix_standin_dhd")
    }

    fn of(lib_name: &str) -> Dhd {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("libdhd.so");
        std::fs::copy(haptix_tests::built_library(lib_name), &path).unwrap();
        // SAFETY: our own stand-in library; its initialisers do nothing.
        let lib = unsafe { libloading::Library::new(&path) }.unwrap();
        Dhd {
            lib,
            path,
            _dir: dir,
        }
    }

    fn config(&self, extra: &str) -> String {
        format!("library = \"{}\"\n{extra}", self.path.display())
    }

    fn f<T: Copy>(&self, name: &str) -> T {
        // SAFETY: the control functions' signatures as exported by the stand-in (standin/src/lib.rs).
        unsafe { *self.lib.get::<T>(name.as_bytes()).unwrap() }
    }

    fn reset(&self, count: c_int) {
        // SAFETY: `void standin_dhd_reset(int)`.
        unsafe { self.f::<unsafe extern "C" fn(c_int)>("standin_dhd_reset")(count) }
    }

    fn lockstep(&self, dt: f64) {
        // SAFETY: `void standin_dhd_set_lockstep(double)`.
        unsafe { self.f::<unsafe extern "C" fn(c_double)>("standin_dhd_set_lockstep")(dt) }
    }

    fn advance(&self, dt: f64) {
        // SAFETY: `void standin_dhd_advance(double)`.
        unsafe { self.f::<unsafe extern "C" fn(c_double)>("standin_dhd_advance")(dt) }
    }

    fn inject(&self, fault: c_int) {
        // SAFETY: `void standin_dhd_inject(int, int)`.
        unsafe { self.f::<unsafe extern "C" fn(c_int, c_int)>("standin_dhd_inject")(0, fault) }
    }

    fn set_system_type(&self, t: c_int) {
        // SAFETY: `void standin_dhd_set_system_type(int, int)`.
        unsafe { self.f::<unsafe extern "C" fn(c_int, c_int)>("standin_dhd_set_system_type")(0, t) }
    }

    fn set_position(&self, p: [f64; 3]) {
        type F = unsafe extern "C" fn(c_int, c_double, c_double, c_double);
        // SAFETY: `void standin_dhd_set_position(int, double, double, double)`.
        unsafe { self.f::<F>("standin_dhd_set_position")(0, p[0], p[1], p[2]) }
    }

    fn set_buttons(&self, mask: u32) {
        // SAFETY: `void standin_dhd_set_buttons(int, unsigned)`.
        unsafe { self.f::<unsafe extern "C" fn(c_int, c_uint)>("standin_dhd_set_buttons")(0, mask) }
    }

    fn set_hand(&self, center_z: f64, amplitude: f64, frequency: f64, k: f64, b: f64) {
        type F = unsafe extern "C" fn(c_int, c_double, c_double, c_double, c_double, c_double);
        // SAFETY: `void standin_dhd_set_hand(int, double x5)`.
        unsafe { self.f::<F>("standin_dhd_set_hand")(0, center_z, amplitude, frequency, k, b) }
    }

    /// (forces on, force rendered to the operator (N), handle position (m)).
    fn probe(&self) -> (bool, Vec3, Vec3) {
        type F = unsafe extern "C" fn(c_int, *mut c_double, *mut c_double) -> c_int;
        let (mut f, mut p) = ([0.0; 3], [0.0; 3]);
        // SAFETY: `int standin_dhd_probe(int, double[3], double[3])`, two live arrays.
        let on = unsafe { self.f::<F>("standin_dhd_probe")(0, f.as_mut_ptr(), p.as_mut_ptr()) };
        assert!(on >= 0);
        (on == 1, Vec3::from_array(f), Vec3::from_array(p))
    }

    fn log(&self) -> Vec<String> {
        type F = unsafe extern "C" fn(*mut c_char, usize) -> usize;
        // SAFETY: `size_t standin_dhd_log(char*, size_t)`; NULL asks for the length.
        let n = unsafe { self.f::<F>("standin_dhd_log")(std::ptr::null_mut(), 0) };
        let mut buf = vec![0u8; n + 1];
        // SAFETY: as above, with a buffer of n + 1 bytes.
        unsafe { self.f::<F>("standin_dhd_log")(buf.as_mut_ptr().cast(), buf.len()) };
        buf.truncate(n);
        String::from_utf8(buf)
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect()
    }

    fn clear_log(&self) {
        // SAFETY: `void standin_dhd_log_clear(void)`.
        unsafe { self.f::<unsafe extern "C" fn()>("standin_dhd_log_clear")() }
    }
}

fn plugin() -> LoadedPlugin {
    LoadedPlugin::load(haptix_tests::built_library("haptix_omega3_plugin")).unwrap()
}

fn close(a: Vec3, b: Vec3, tol: f64) -> bool {
    (a - b).length() <= tol
}

#[test]
fn enumerate_lists_serial_numbers_and_the_devices_example_reads_limits() {
    // In-process, with the library named explicitly.
    let dhd = Dhd::new();
    dhd.reset(2);
    let list = haptix_omega3::Omega3Plugin
        .enumerate_library(&dhd.path)
        .unwrap();
    let ids: Vec<&str> = list.iter().map(|d| d.id.as_str()).collect();
    assert_eq!(ids, ["11000", "11001"]);
    assert_eq!(list[1].name, "Force Dimension omega.3 (SN 11001)");
    // Every device opened for reading was closed again.
    let log = dhd.log();
    assert_eq!(log.iter().filter(|l| l.starts_with("dhdOpenID")).count(), 2);
    assert_eq!(log.iter().filter(|l| l.starts_with("dhdClose")).count(), 2);

    // Open by serial number.
    let plugin = plugin();
    let dev = plugin.open("11001", &dhd.config("")).unwrap();
    assert_eq!(dev.info().serial, "11001");
    assert_eq!(dev.info().model, "omega.3");
    assert_eq!(dev.info().limits.max_force, 12.0);
    let e = plugin.open("12345", &dhd.config("")).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotFound, "{e}");
    drop(dev);

    // Through discovery and HAPTIX_DHD_LIB, in a child process (the variable is set for it alone).
    let other = Dhd::new();
    let out = std::process::Command::new(haptix_tests::example_binary("devices"))
        .arg("--json")
        .env("HAPTIX_PLUGIN_PATH", haptix_tests::artifact_dir())
        .env("HAPTIX_DHD_LIB", &other.path)
        .env("HAPTIX_STANDIN_DHD_DEVICES", "2")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let omega = v["plugins"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "omega3")
        .expect("the omega3 plugin file was discovered");
    assert!(omega["error"].is_null(), "{omega}");
    let devices = omega["devices"].as_array().unwrap();
    assert_eq!(devices.len(), 2, "{omega}");
    assert_eq!(devices[0]["id"], "11000");
    assert_eq!(devices[0]["info"]["serial"], "11000");
    assert_eq!(devices[0]["info"]["max_force_n"], 12.0);
}

#[test]
fn an_absent_library_fails_clearly_but_the_plugin_file_loads() {
    let mut registry = Registry::new();
    registry
        .load_file(haptix_tests::built_library("haptix_omega3_plugin"))
        .unwrap();
    let e = registry
        .open(
            "omega3",
            "default",
            "library = \"/nonexistent/dir/libdhd.so\"",
        )
        .unwrap_err();
    let msg = e.to_string();
    assert_eq!(e.kind(), ErrorKind::NotFound, "{msg}");
    for part in [
        "DHD library (libdhd.so)",
        "/nonexistent/dir/libdhd.so",
        "HAPTIX_DHD_LIB",
        "LD_LIBRARY_PATH",
    ] {
        assert!(msg.contains(part), "`{part}` missing from: {msg}");
    }
    // A library that is not DHD (the sim plugin file) is refused naming the first missing symbol.
    let sim = haptix_tests::sim_plugin();
    let e = registry
        .open(
            "omega3",
            "default",
            &format!("library = \"{}\"", sim.display()),
        )
        .unwrap_err();
    assert!(e.to_string().contains("lacks `dhdGetDeviceCount`"), "{e}");
}

#[test]
fn an_older_sdk_without_the_optional_symbols_still_works() {
    // SDKs before 3.3.2: no dhdSetMaxForce, dhdSetWatchdog or dhdOpenSerial.
    let dhd = Dhd::of("haptix_standin_dhd_old");
    dhd.reset(2);
    dhd.lockstep(1e-3);
    let mut dev = plugin()
        .open("11001", &dhd.config("max_force = 5.0"))
        .unwrap();
    assert_eq!(dev.info().serial, "11001");
    assert_eq!(
        dhd.log(),
        [
            // The serial is found by a scan with dhdOpenID.
            "dhdGetDeviceCount()",
            "dhdOpenID(0)",
            "dhdGetSerialNumber(0)",
            "dhdClose(0)",
            "dhdOpenID(1)",
            "dhdGetSerialNumber(1)",
            "dhdGetSystemType(1)",
            "dhdGetSerialNumber(1)",
        ]
    );
    dhd.clear_log();
    dev.start(1000.0).unwrap();
    assert_eq!(
        dhd.log(),
        [
            "dhdSetBrakes(0,1)",
            "dhdSetGravityCompensation(1,1)",
            "dhdEnableForce(1,1)",
            "dhdSetForce(0,0,0,1)"
        ]
    );
    // Without dhdSetMaxForce the host's clamp alone keeps the limit.
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let s = m
        .exchange(Some(&MasterCommand {
            force: Vec3::new(10.0, 0.0, 0.0),
        }))
        .unwrap();
    assert_eq!(s.force, Vec3::new(5.0, 0.0, 0.0));
}

#[test]
fn missing_device_and_wrong_system_type_are_clear_errors() {
    let dhd = Dhd::new();
    dhd.reset(0);
    let e = plugin().open("default", &dhd.config("")).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotFound);
    assert!(
        e.to_string().contains("no device found (DHD error 5)"),
        "{e}"
    );

    dhd.reset(1);
    dhd.set_system_type(63); // a delta.3
    let e = plugin().open("default", &dhd.config("")).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(
        e.to_string()
            .contains("DHD system type 63, not an omega.3 (33)"),
        "{e}"
    );
    assert_eq!(dhd.log().last().unwrap(), "dhdClose(0)");
}

#[test]
fn open_start_tick_and_close_sequences_from_the_call_log() {
    let dhd = Dhd::new();
    dhd.lockstep(1e-3);
    let mut dev = plugin().open("default", &dhd.config("")).unwrap();
    assert_eq!(
        dhd.log(),
        [
            "dhdOpen()",
            "dhdGetSystemType(0)",
            "dhdGetSerialNumber(0)",
            "dhdSetMaxForce(12,0)"
        ]
    );
    assert!(!dhd.probe().0, "opening never enables forces");
    dhd.clear_log();
    dev.start(1000.0).unwrap();
    assert_eq!(
        dhd.log(),
        [
            "dhdSetWatchdog(80,0)", // 10 ms in 125 us units
            "dhdSetBrakes(0,0)",
            "dhdSetGravityCompensation(1,0)",
            "dhdEnableForce(1,0)",
            "dhdSetForce(0,0,0,0)"
        ]
    );
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    dhd.clear_log();
    m.exchange(Some(&MasterCommand {
        force: Vec3::new(0.5, 0.0, 0.0),
    }))
    .unwrap();
    m.exchange(None).unwrap(); // no new command: the last force is sent again
    let per_tick = [
        "dhdGetPosition(0)",
        "dhdGetLinearVelocity(0)",
        "dhdGetButtonMask(0)",
        "dhdGetStatus(0)",
    ];
    let log = dhd.log();
    assert_eq!(log[..4], per_tick);
    assert_eq!(log[4], "dhdSetForce(0.5,0,0,0)");
    assert_eq!(log[5..9], per_tick);
    assert_eq!(log[9], "dhdSetForce(0.5,0,0,0)");
    assert_eq!(log.len(), 10);

    dhd.clear_log();
    drop(dev);
    let log = dhd.log();
    // Whatever the host sends first, nothing but zero force goes out, and the end is the close
    // sequence of DESIGN section 9: zero force, dhdStop, dhdClose.
    for l in log.iter().filter(|l| l.starts_with("dhdSetForce")) {
        assert_eq!(l, "dhdSetForce(0,0,0,0)");
    }
    assert_eq!(
        log[log.len() - 3..],
        ["dhdSetForce(0,0,0,0)", "dhdStop(0)", "dhdClose(0)"],
        "{log:?}"
    );
    assert!(
        log.iter().any(|l| l == "dhdEnableForce(0,0)"),
        "stop switched forces off: {log:?}"
    );
    assert!(!dhd.probe().0);
}

#[test]
fn units_are_si_and_buttons_and_timeguard_come_through() {
    let dhd = Dhd::new();
    dhd.lockstep(1e-3);
    dhd.set_position([0.01, -0.02, 0.03]);
    dhd.set_buttons(0b101);
    let mut dev = plugin().open("default", &dhd.config("")).unwrap();
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let s = m.exchange(Some(&MasterCommand::SAFE)).unwrap();
    // Gravity compensation holds the handle where it was put: metres, straight from DHD.
    assert!(
        close(s.position, Vec3::new(0.01, -0.02, 0.03), 1e-12),
        "{:?}",
        s.position
    );
    assert_eq!(s.velocity, Vec3::ZERO);
    assert_eq!(s.buttons, 0b101);
    // 0.19 N up on the 0.19 kg handle with 0.5 N s/m friction for 100 ms:
    // v = F/b (1 - exp(-b t / m)) = 0.38 * (1 - exp(-0.263)) = 0.0880 m/s.
    let f = Vec3::new(0.0, 0.0, 0.19);
    let mut last = s;
    for _ in 0..100 {
        last = m.exchange(Some(&MasterCommand { force: f })).unwrap();
    }
    let expect = 0.38 * (1.0 - (-0.5 * 0.1f64 / 0.19).exp());
    assert!(
        (last.velocity.z - expect).abs() < 0.02 * expect,
        "v = {} m/s, expected {expect}",
        last.velocity.z
    );
    assert!(last.position.z > 0.03 + 0.003, "{:?}", last.position);
    assert_eq!(last.force, f);
    let (on, applied, pos) = dhd.probe();
    assert!(on);
    assert_eq!(applied, f);
    assert!(close(pos, last.position, 1e-3));
    // Without gravity compensation the same handle falls.
    drop(dev);
    let dhd = Dhd::new();
    dhd.lockstep(1e-3);
    let mut dev = plugin()
        .open("default", &dhd.config("gravity_compensation = false"))
        .unwrap();
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let mut s = m.exchange(None).unwrap();
    for _ in 0..50 {
        s = m.exchange(Some(&MasterCommand::SAFE)).unwrap();
    }
    assert!(s.velocity.z < -0.1, "{:?}", s.velocity);
    drop(dev);

    // Ticks 50 us apart: every other dhdGetPosition comes within DHD's 100 us and returns
    // DHD_TIMEGUARD (1), which is not an error.
    let dhd = Dhd::new();
    dhd.lockstep(5e-5);
    let mut dev = plugin().open("default", &dhd.config("")).unwrap();
    dev.start(20_000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    for _ in 0..10 {
        m.exchange(Some(&MasterCommand::SAFE)).unwrap();
    }
}

#[test]
fn force_is_clamped_to_the_configured_limit_keeping_its_direction() {
    let dhd = Dhd::new();
    dhd.lockstep(1e-3);
    let mut dev = plugin()
        .open("default", &dhd.config("max_force = 5.0"))
        .unwrap();
    assert_eq!(dev.info().limits.max_force, 5.0);
    assert!(dhd.log().contains(&"dhdSetMaxForce(5,0)".to_owned()));
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let s = m
        .exchange(Some(&MasterCommand {
            force: Vec3::new(0.0, 6.0, 8.0),
        }))
        .unwrap();
    assert!(
        close(s.force, Vec3::new(0.0, 3.0, 4.0), 1e-12),
        "{:?}",
        s.force
    );
    let (_, applied, _) = dhd.probe();
    assert!(close(applied, Vec3::new(0.0, 3.0, 4.0), 1e-12));
    // NaN is refused and zeroes the output.
    let e = m
        .exchange(Some(&MasterCommand {
            force: Vec3::new(f64::NAN, 0.0, 0.0),
        }))
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotFinite);
    assert_eq!(dhd.probe().1, Vec3::ZERO);
}

#[test]
fn the_firmware_watchdog_switches_forces_off_when_the_host_stops_feeding() {
    let dhd = Dhd::new();
    dhd.lockstep(1e-3);
    let mut dev = plugin()
        .open("default", &dhd.config("watchdog_ms = 5.0"))
        .unwrap();
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    let up = MasterCommand {
        force: Vec3::new(0.0, 0.0, 1.0),
    };
    for _ in 0..10 {
        m.exchange(Some(&up)).unwrap();
    }
    assert_eq!(dhd.probe().1, up.force);
    dhd.advance(0.004); // 4 ms + the tick's 1 ms: still inside the 5 ms period
    assert!(dhd.probe().0);
    dhd.advance(0.0015);
    let (on, applied, _) = dhd.probe();
    assert!(!on, "the watchdog fired");
    assert_eq!(applied, Vec3::ZERO);
    let e = m.exchange(Some(&up)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Faulted);
    assert!(e.to_string().contains("firmware watchdog expired"), "{e}");
    assert_eq!(dev.status(), haptix::device::DeviceStatus::Faulted);
    // Stop and start again recover, with forces back on.
    dev.stop().unwrap();
    dev.start(1000.0).unwrap();
    let m = haptix::device::master_of(dev.as_mut()).unwrap();
    m.exchange(Some(&up)).unwrap();
    assert_eq!(dhd.probe(), (true, up.force, dhd.probe().2));
}

#[test]
fn injected_faults_become_clear_errors_and_zero_force() {
    let cases = [
        (INJECT_COMM, "dhdGetPosition failed: communication error"),
        (INJECT_UNPLUG, "dhdGetPosition failed: communication error"),
        (INJECT_VELOCITY, "velocity safety threshold was exceeded"),
        (INJECT_BUTTON, "force button on the device was pressed"),
    ];
    for (fault, expect) in cases {
        let dhd = Dhd::new();
        dhd.lockstep(1e-3);
        let mut dev = plugin()
            .open("default", &dhd.config("watchdog_ms = 2.0"))
            .unwrap();
        dev.start(1000.0).unwrap();
        let m = haptix::device::master_of(dev.as_mut()).unwrap();
        let push = MasterCommand {
            force: Vec3::new(2.0, 0.0, 0.0),
        };
        m.exchange(Some(&push)).unwrap();
        assert_eq!(dhd.probe().1, push.force);
        dhd.inject(fault);
        let e = m.exchange(Some(&push)).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Faulted, "{fault}: {e}");
        assert!(e.to_string().contains(expect), "{fault}: {e}");
        assert!(e.to_string().contains("forces are off"), "{fault}: {e}");
        // Latched: later ticks do not drive the device.
        let again = m.exchange(Some(&push)).unwrap_err();
        assert_eq!(again.kind(), ErrorKind::Faulted);
        if fault == INJECT_COMM {
            // The host cannot reach the device to zero it: the firmware watchdog does, within
            // its period.
            dhd.advance(0.003);
        }
        let (on, applied, _) = dhd.probe();
        assert!(!on, "{fault}");
        assert_eq!(applied, Vec3::ZERO, "{fault}");
    }
}

#[test]
fn a_whole_teleop_run_with_an_omega3_master_and_the_sim_slave() {
    use haptix::FrameMap;
    use haptix::channel::{DelayLine, DelayLineConfig};
    use haptix::render::direct::{DirectMaster, DirectSlave};
    use haptix::servo::{MasterSide, MasterSideConfig, SlaveSide, SlaveSideConfig, simulate};
    use haptix::servo::{ServoTask, Tick, TickControl};

    let dhd = Dhd::new();
    dhd.lockstep(1e-3);
    dhd.set_position([0.0, 0.0, -0.005]);
    // The operator's hand: a 200 N/m, 10 N s/m grip moving the handle +-10 mm at 1 Hz around -5 mm.
    dhd.set_hand(-0.005, 0.01, 1.0, 200.0, 10.0);
    let mut master = plugin().open("default", &dhd.config("")).unwrap();
    let mut slave = haptix_sim::SimPlugin
        .open(
            "slave",
            "[slave]\nsensor_noise = 0.0\nenvironment = { kind = \"wall\", point = [0, 0, -0.01], normal = [0, 0, 1], stiffness = 500.0, damping = 2.0 }",
        )
        .unwrap();
    master.start(1000.0).unwrap();
    slave.start(1000.0).unwrap();
    let (m_end, s_end) = DelayLine::pair(DelayLineConfig::constant(0.002)).unwrap();
    let mut m = MasterSide::new(
        master,
        Box::new(DirectMaster::new(FrameMap::IDENTITY)),
        Box::new(m_end),
        MasterSideConfig::default(),
    )
    .unwrap();
    let mut s = SlaveSide::new(
        slave,
        Box::new(DirectSlave::new(FrameMap::IDENTITY)),
        Box::new(s_end),
        SlaveSideConfig::default(),
    )
    .unwrap();
    let (m_status, s_status) = (m.status(), s.status());

    struct Both<'a> {
        m: &'a mut MasterSide,
        s: &'a mut SlaveSide,
        m_status: std::sync::Arc<haptix::servo::SideStatus>,
        s_status: std::sync::Arc<haptix::servo::SideStatus>,
        lowest_master: f64,
        peak_force: f64,
        worst_tracking: f64,
    }
    impl ServoTask for Both<'_> {
        fn tick(&mut self, tick: &Tick) -> TickControl {
            let a = self.m.tick(tick);
            let b = self.s.tick(tick);
            let (pm, ps) = (self.m_status.position(), self.s_status.position());
            self.lowest_master = self.lowest_master.min(pm.z);
            self.peak_force = self.peak_force.max(self.m_status.force().z);
            if tick.t > 0.5 {
                self.worst_tracking = self.worst_tracking.max((pm - ps).length());
            }
            if a == TickControl::Stop || b == TickControl::Stop {
                TickControl::Stop
            } else {
                TickControl::Continue
            }
        }
        fn stop(&mut self) {
            self.m.stop();
            self.s.stop();
        }
    }
    let mut both = Both {
        m: &mut m,
        s: &mut s,
        m_status: m_status.clone(),
        s_status,
        lowest_master: f64::INFINITY,
        peak_force: 0.0,
        worst_tracking: 0.0,
    };
    let ran = simulate(&mut both, 1000.0, 3000).unwrap();
    let (lowest, peak, tracking) = (both.lowest_master, both.peak_force, both.worst_tracking);
    eprintln!("lowest master z {lowest} m, peak feedback {peak} N, worst tracking {tracking} m");
    assert_eq!(ran, 3000);
    assert!(m.error().is_none(), "{:?}", m.error());
    assert!(s.error().is_none(), "{:?}", s.error());
    // The hand pushed the handle through the wall's plane (-10 mm) and the operator felt it:
    // the wall's 500 N/m against a few mm of penetration, pushing up.
    assert!(lowest < -0.01, "lowest master z {lowest}");
    assert!(peak > 0.5 && peak < 12.0, "peak feedback {peak} N");
    // The slave followed the handle within the position loop's lag at 1 Hz and 2 ms of delay.
    assert!(tracking < 0.002, "worst master-slave distance {tracking} m");
    // The loop's end stopped the master: forces off, zero.
    let (on, applied, _) = dhd.probe();
    assert!(!on);
    assert_eq!(applied, Vec3::ZERO);
    assert!(m_status.ticks() >= 3000);
    let log = dhd.log();
    assert!(
        log.iter().filter(|l| l.starts_with("dhdSetForce")).count() >= 3000,
        "a force every tick"
    );
}

#[test]
fn the_file_call_log_has_every_call_of_a_child_process_in_order() {
    // HAPTIX_STANDIN_DHD_LOG_FILE: one line per DHD call, the in-memory log's text, appended as
    // the calls happen (a child process, so that the variable is set for it alone).
    let dhd = Dhd::new();
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("dhd.log");
    let out = std::process::Command::new(haptix_tests::example_binary("devices"))
        .arg("--json")
        .env("HAPTIX_PLUGIN_PATH", haptix_tests::artifact_dir())
        .env("HAPTIX_DHD_LIB", &dhd.path)
        .env("HAPTIX_STANDIN_DHD_LOG_FILE", &log_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&log_path).unwrap();
    assert!(text.ends_with('\n'), "every line is whole: {text:?}");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.first(), Some(&"dhdGetDeviceCount()"), "{lines:?}");
    // The devices example opened the one device to read its limits, and closed it again.
    let opens = lines.iter().filter(|l| l.starts_with("dhdOpen")).count();
    let closes = lines.iter().filter(|l| l.starts_with("dhdClose")).count();
    assert!(opens >= 1, "{lines:?}");
    assert_eq!(opens, closes, "{lines:?}");
    assert_eq!(lines.last(), Some(&"dhdClose(0)"), "{lines:?}");
}
