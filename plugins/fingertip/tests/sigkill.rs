//! A crash nothing can catch, for real: the host runs in a child process (this same program,
//! started with `HAPTIX_FINGERTIP_SIGKILL_HOST`) and drives the simulated firmware in this process
//! over a Unix datagram socket carrying the 64-byte reports; once the platform presses, the child
//! is killed with SIGKILL. No code of the host runs after that, yet the firmware's watchdog (armed
//! before the motors were enabled) switches the motors off and the platform retracts. The
//! firmware's time follows the wall clock here.

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use haptix::{Cutaneous, CutaneousCommand, Device, Result, Vec3};
use haptix_fingertip::firmware::{FirmwareConfig, SimFirmware};
use haptix_fingertip::protocol::{ID_INFO, ID_LIMITS, ID_STATE, Info, Limits, REPORT_LEN};
use haptix_fingertip::transport::HidTransport;
use haptix_fingertip::{DriverConfig, FingertipDisplay};

const HOST_ENV: &str = "HAPTIX_FINGERTIP_SIGKILL_HOST";
/// Long enough that a host stalled by this shared machine does not trip it before the kill.
const WATCHDOG_MS: u16 = 300;
/// A feature request on this socket: [FEATURE_REQUEST, id] (Get_Report in USB terms).
const FEATURE_REQUEST: u8 = 0xFE;

/// The host's end: output reports out, input and feature reports in.
struct Datagrams(UnixDatagram);

impl HidTransport for Datagrams {
    fn write(&mut self, report: &[u8; REPORT_LEN]) -> Result<()> {
        self.0.send(report)?;
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8; REPORT_LEN]) -> Result<bool> {
        let mut got = false;
        let mut tmp = [0u8; REPORT_LEN];
        loop {
            match self.0.recv(&mut tmp) {
                Ok(REPORT_LEN) if tmp[0] == ID_STATE => {
                    *buf = tmp;
                    got = true;
                }
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(got),
                Err(e) => return Err(e.into()),
            }
        }
    }

    fn get_feature(&mut self, id: u8, buf: &mut [u8; REPORT_LEN]) -> Result<()> {
        self.0.send(&[FEATURE_REQUEST, id])?;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(5) {
            match self.0.recv(buf) {
                Ok(REPORT_LEN) if buf[0] == id => return Ok(()),
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_micros(200));
                }
                Err(e) => return Err(e.into()),
            }
        }
        Err(haptix::Error::Timeout(format!("feature report {id}")))
    }
}

fn main() {
    match std::env::var_os(HOST_ENV) {
        Some(dir) => host(Path::new(&dir)),
        None => display(),
    }
}

/// The child: starts the display and presses 1.5 N, 1 kHz, until it is killed.
fn host(dir: &Path) {
    let sock = UnixDatagram::bind(dir.join("host.sock")).unwrap();
    sock.connect(dir.join("display.sock")).unwrap();
    sock.set_nonblocking(true).unwrap();
    let cfg = DriverConfig {
        watchdog_ms: WATCHDOG_MS,
        ack_timeout: Duration::from_secs(2),
        ..DriverConfig::default()
    };
    let mut d = FingertipDisplay::open(Datagrams(sock), "sigkill", cfg).unwrap();
    d.start(1000.0).unwrap();
    let press = CutaneousCommand {
        force: Vec3::new(0.0, 0.0, 1.5),
    };
    // Never outlive a parent that failed: at most a minute.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        let _ = d.exchange(Some(&press));
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A directory of its own for the two sockets, removed at the end.
struct TempDir(std::path::PathBuf);

impl TempDir {
    fn new() -> TempDir {
        let p =
            std::env::temp_dir().join(format!("haptix-fingertip-sigkill-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir(&p).unwrap();
        TempDir(p)
    }

    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Kills the child if the parent fails before it does.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The parent: the display's firmware, and the one who kills the host.
fn display() {
    let dir = TempDir::new();
    let sock = UnixDatagram::bind(dir.path().join("display.sock")).unwrap();
    let mut child = Child(
        Command::new(std::env::current_exe().unwrap())
            .env(HOST_ENV, dir.path())
            .spawn()
            .unwrap(),
    );
    let host = dir.path().join("host.sock");
    let t0 = Instant::now();
    while !host.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the host never bound"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    sock.connect(&host).unwrap();
    sock.set_nonblocking(true).unwrap();
    let cfg = FirmwareConfig::default();
    let mut fw = SimFirmware::new(cfg);
    let start = Instant::now();
    let mut last_report = 0.0;
    let mut killed: Option<Instant> = None;
    let mut pressing_for = 0;
    loop {
        let mut buf = [0u8; 72];
        while let Ok(n) = sock.recv(&mut buf) {
            if n == REPORT_LEN {
                fw.receive(buf[..REPORT_LEN].try_into().unwrap());
            } else if n == 2 && buf[0] == FEATURE_REQUEST {
                let r = match buf[1] {
                    ID_LIMITS => Limits {
                        max_force: cfg.max_force as f32,
                        max_motor: cfg.max_motor as f32,
                    }
                    .encode(),
                    ID_INFO => Info {
                        firmware: (1, 0),
                        serial: "FT-SIGKILL".into(),
                        finger_stiffness: cfg.calibrated_stiffness as f32,
                    }
                    .encode(),
                    other => panic!("feature report {other}"),
                };
                let _ = sock.send(&r);
            }
        }
        let now = start.elapsed().as_secs_f64();
        if now - fw.time() > 0.0005 {
            fw.advance(now - fw.time());
        }
        // An input report every millisecond (the interrupt IN pipe's interval).
        if now - last_report >= 1e-3 {
            last_report = now;
            let _ = sock.send(&fw.state().encode()); // fails once the host is gone
        }
        match killed {
            None => {
                assert!(
                    start.elapsed() < Duration::from_secs(30),
                    "the platform never pressed"
                );
                if pressing_for > 0 {
                    assert!(fw.motors_on(), "the watchdog tripped while the host ran");
                }
                if fw.motors_on() && fw.pad_force() > 1.4 {
                    pressing_for += 1;
                }
                // Pressing, fed for a while: SIGKILL.
                if pressing_for > 2000 {
                    child.0.kill().unwrap(); // SIGKILL
                    child.0.wait().unwrap();
                    killed = Some(Instant::now());
                }
            }
            Some(k) => {
                if !fw.motors_on() && fw.pad_force() < 0.01 {
                    let after = k.elapsed();
                    assert!(!fw.armed());
                    assert!(
                        after <= Duration::from_millis(u64::from(WATCHDOG_MS) + 500),
                        "retracted {after:?} after the kill"
                    );
                    println!(
                        "sigkill: motors off and the platform retracted {:.0} ms after the host \
                         was killed (watchdog {WATCHDOG_MS} ms)",
                        after.as_secs_f64() * 1e3
                    );
                    return;
                }
                assert!(
                    k.elapsed() < Duration::from_secs(10),
                    "still pressing {} N 10 s after the kill",
                    fw.pad_force()
                );
            }
        }
        std::thread::sleep(Duration::from_micros(100));
    }
}
