//! A crash nothing can catch, for real: the host runs in a child process (this same program,
//! started with `HAPTIX_EPOS2_SIGKILL_HOST`) and drives a simulated EPOS2 in this process over a
//! Unix datagram socket carrying `struct can_frame` records; once the drive is enabled the child
//! is killed with SIGKILL. No code of the host runs after that, yet the drive's consumer heartbeat
//! (armed before torque) faults it with EMCY 0x8130 and switches its power stage off. The drive's
//! time follows the wall clock here.

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use haptix::{Device, Slave, SlaveCommand};
use haptix_epos2::bus::{CanBus, DatagramBus};
use haptix_epos2::cia402::State;
use haptix_epos2::sim::{SimNode, SimParams};
use haptix_epos2::{Epos2Slave, SlaveConfig};

const HOST_ENV: &str = "HAPTIX_EPOS2_SIGKILL_HOST";
/// Long enough that a host stalled by this shared machine does not trip it before the kill.
const CONSUMER_MS: u16 = 600;

fn main() {
    match std::env::var_os(HOST_ENV) {
        Some(dir) => host(Path::new(&dir)),
        None => drive(),
    }
}

/// The child: brings the axis up and holds it, 1 kHz, until it is killed.
fn host(dir: &Path) {
    let sock = UnixDatagram::bind(dir.join("host.sock")).unwrap();
    sock.connect(dir.join("drive.sock")).unwrap();
    let mut cfg = SlaveConfig::palpation();
    cfg.consumer_ms = CONSUMER_MS;
    cfg.node_heartbeat_ms = 0;
    cfg.sdo_timeout = Duration::from_secs(2);
    cfg.max_missed_tpdo = u32::MAX;
    let mut s = Epos2Slave::open(DatagramBus::new(sock).unwrap(), "slave", cfg).unwrap();
    s.start(1000.0).unwrap();
    // Never outlive a parent that failed: at most a minute.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        let _ = s.exchange(Some(&SlaveCommand::Hold));
        std::thread::sleep(Duration::from_millis(1));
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

/// The parent: the drive, and the one who kills the host.
fn drive() {
    let dir = tempfile::tempdir().unwrap();
    let sock = UnixDatagram::bind(dir.path().join("drive.sock")).unwrap();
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
    let mut bus = DatagramBus::new(sock).unwrap();
    let mut out = Vec::new();
    let mut node = SimNode::new(SimParams::re25(1), &mut out);
    let start = Instant::now();
    let mut killed: Option<Instant> = None;
    let mut enabled_for = 0;
    let mut stopped_after = None;
    loop {
        let mut busy = false;
        while let Ok(Some(f)) = bus.recv() {
            busy = true;
            node.on_frame(&f, &mut out);
        }
        // Time passes at the drive whether the host sends SYNC or not.
        let lag = start.elapsed().as_secs_f64() - node.time();
        if lag > 0.002 {
            node.advance(lag, &mut out);
        }
        for f in out.drain(..) {
            let _ = bus.send(&f); // fails once the host is gone
        }
        match killed {
            None => {
                assert!(
                    start.elapsed() < Duration::from_secs(30),
                    "the drive was never enabled ({:?})",
                    node.state()
                );
                assert!(
                    !node.heartbeat_lost(),
                    "the host's heartbeat lapsed while it ran"
                );
                if node.state() == State::OperationEnabled && node.guarded() {
                    enabled_for += 1;
                }
                // Enabled and fed for a while: SIGKILL.
                if enabled_for > 200 {
                    child.0.kill().unwrap(); // SIGKILL
                    child.0.wait().unwrap();
                    killed = Some(Instant::now());
                }
            }
            Some(k) => {
                if node.heartbeat_lost() && stopped_after.is_none() {
                    stopped_after = Some(k.elapsed());
                }
                if let Some(after) = stopped_after
                    && !node.torque_possible()
                    && node.current() == 0.0
                {
                    assert_eq!(node.error_code(), 0x8130);
                    assert_eq!(node.state(), State::Fault);
                    assert!(
                        after <= Duration::from_millis(u64::from(CONSUMER_MS) + 500),
                        "stopped {after:?} after the kill"
                    );
                    println!(
                        "sigkill: the drive faulted 0x8130 {:.0} ms after the host was killed \
                         (consumer {CONSUMER_MS} ms) and has no current",
                        after.as_secs_f64() * 1e3
                    );
                    return;
                }
                assert!(
                    k.elapsed() < Duration::from_secs(10),
                    "still {:?} 10 s after the kill",
                    node.state()
                );
            }
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}
