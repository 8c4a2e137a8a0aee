//! One test per rule of the fingertip driver's start sequence and crash behaviour, against the
//! simulated firmware (which carries the protocol's rules, see `firmware.rs`). Each fails when the
//! driver (or the stand-in) breaks its rule; docs/fingertip-protocol.md has the table.

use std::sync::{Arc, Mutex};

use haptix::{Cutaneous, CutaneousCommand, Device, DeviceStatus, ErrorKind, Vec3};
use haptix_fingertip::firmware::{FirmwareConfig, SimFirmware, SimTransport, WriteFault};
use haptix_fingertip::protocol::{
    CMD_ENABLE, Command, FAULT_ENABLE_REFUSED, FAULT_WATCHDOG, STATUS_MOTORS_ON,
    STATUS_WATCHDOG_ARMED,
};
use haptix_fingertip::transport::HidTransport;
use haptix_fingertip::{DriverConfig, FingertipDisplay, FingertipPlugin};

fn opened() -> FingertipDisplay<SimTransport> {
    FingertipPlugin::open_sim(DriverConfig::default(), FirmwareConfig::default(), 1e-3).unwrap()
}

fn press(d: &mut FingertipDisplay<SimTransport>, newtons: f64, ticks: usize) {
    let c = CutaneousCommand {
        force: Vec3::new(0.0, 0.0, newtons),
    };
    d.exchange(Some(&c)).unwrap();
    for _ in 1..ticks {
        d.exchange(None).unwrap();
    }
}

#[test]
fn rule_start_arms_the_watchdog_with_the_motors_off_before_it_enables_them() {
    let mut d = opened();
    d.start(1000.0).unwrap();
    let fw = &d.transport_mut().firmware;
    assert!(fw.motors_on() && fw.armed());
    assert_eq!(fw.enable_before_armed(), 0);
    // The commands the firmware accepted: first motors off with the 50 ms watchdog, then enable.
    let acc = fw.accepted();
    assert_eq!(acc.len(), 2, "{acc:?}");
    assert_eq!((acc[0].1, acc[0].2), (0, 50));
    assert_eq!((acc[1].1, acc[1].2), (CMD_ENABLE, 50));
    let st = d.last_state();
    assert_eq!(st.status, STATUS_MOTORS_ON | STATUS_WATCHDOG_ARMED);
    assert_eq!(st.watchdog_ms, 50);
    press(&mut d, 1.0, 100);
    assert!((d.transport_mut().firmware.pad_force() - 1.0).abs() < 1e-2);
}

#[test]
fn rule_a_failure_at_any_start_step_is_reported_with_its_own_error_and_leaves_the_motors_off() {
    for (write, step) in [(0, "arming the watchdog"), (1, "enabling the motors")] {
        for fault in [
            WriteFault::Error,
            WriteFault::Lost,
            WriteFault::Unacknowledged,
        ] {
            let what = format!("output report {write} {fault:?}");
            let mut d = opened();
            let t = d.transport_mut();
            t.fail_write = Some((t.writes + write, fault));
            let e = d.start(1000.0).unwrap_err();
            let m = e.to_string();
            assert!(m.contains(step), "{what}: {m}");
            match fault {
                WriteFault::Error => {
                    assert_eq!(e.kind(), ErrorKind::Device, "{what}: {m}");
                    assert!(m.contains("simulated failure"), "{what}: {m}");
                }
                WriteFault::Lost | WriteFault::Unacknowledged => {
                    assert_eq!(e.kind(), ErrorKind::Timeout, "{what}: {m}");
                    assert!(m.contains("not acknowledged within 100 ms"), "{what}: {m}");
                }
            }
            if fault == WriteFault::Unacknowledged {
                // The display took the command but answers no more: the off command still goes.
                assert!(
                    m.contains("commanding the motors off failed as well"),
                    "{what}: {m}"
                );
                assert!(m.contains("watchdog retracts"), "{what}: {m}");
                d.transport_mut().silent = false;
            } else {
                assert!(
                    m.contains("motors commanded off (acknowledged)"),
                    "{what}: {m}"
                );
            }
            assert_eq!(d.status(), DeviceStatus::Idle, "{what}");
            let fw = &d.transport_mut().firmware;
            assert!(!fw.motors_on(), "{what}");
            assert_eq!(fw.enable_before_armed(), 0, "{what}");
            assert!(fw.pad_force() < 1e-9, "{what}");
            assert_eq!(
                d.exchange(None).unwrap_err().kind(),
                ErrorKind::NotStarted,
                "{what}"
            );
            // Nothing left behind: the next start works.
            d.start(1000.0).unwrap();
            press(&mut d, 1.0, 100);
            assert!((d.transport_mut().firmware.pad_force() - 1.0).abs() < 1e-2);
        }
    }
}

#[test]
fn rule_a_display_that_sends_no_state_fails_the_handshake_and_is_never_enabled() {
    let mut d = opened();
    d.transport_mut().silent = true;
    let e = d.start(1000.0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    assert!(e.to_string().contains("handshake: no state report"), "{e}");
    let fw = &d.transport_mut().firmware;
    assert!(!fw.motors_on());
    assert!(fw.accepted().iter().all(|c| c.1 & CMD_ENABLE == 0));
}

#[test]
fn rule_start_refuses_a_display_whose_watchdog_does_not_arm_and_never_asks_for_the_motors() {
    let mut d = opened();
    d.transport_mut().firmware.set_refuse_arm(true);
    let e = d.start(1000.0).unwrap_err();
    let m = e.to_string();
    assert_eq!(e.kind(), ErrorKind::Device, "{m}");
    assert!(
        m.contains("arming the watchdog") && m.contains("not armed"),
        "{m}"
    );
    let fw = &d.transport_mut().firmware;
    assert!(!fw.motors_on());
    assert_eq!(fw.enable_before_armed(), 0, "no enable was sent");
    assert!(fw.accepted().iter().all(|c| c.1 & CMD_ENABLE == 0));
}

#[test]
fn rule_a_latched_emergency_stop_found_at_start_is_reported_and_the_motors_stay_off() {
    let mut d = opened();
    d.transport_mut().firmware.latch_estop();
    let e = d.start(1000.0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Faulted, "{e}");
    assert!(e.to_string().contains("emergency stop is latched"), "{e}");
    assert_eq!(d.status(), DeviceStatus::Faulted);
    assert!(!d.transport_mut().firmware.motors_on());
    assert!(
        d.transport_mut()
            .firmware
            .accepted()
            .iter()
            .all(|c| c.1 & CMD_ENABLE == 0)
    );
    d.clear_estop().unwrap();
    d.start(1000.0).unwrap();
    assert!(d.transport_mut().firmware.motors_on());
}

#[test]
fn rule_start_continues_the_sequence_numbers_the_display_already_accepted() {
    // A previous session left the firmware at sequence 40000: a driver starting again from 1
    // would have every command dropped as old (RFC 1982).
    let mut t = SimTransport::new(FirmwareConfig::default(), 1e-3);
    let old = Command {
        seq: 40_000,
        flags: 0,
        targets: [0.0; 3],
        watchdog_ms: 50,
    };
    t.write(&old.encode()).unwrap();
    let mut d = FingertipDisplay::open(t, "sim", DriverConfig::default()).unwrap();
    d.start(1000.0).unwrap();
    let acc = d.transport_mut().firmware.accepted().to_vec();
    assert_eq!(
        acc[1..].iter().map(|c| c.0).collect::<Vec<_>>(),
        [40_001, 40_002]
    );
    press(&mut d, 1.0, 100);
    assert!((d.transport_mut().firmware.pad_force() - 1.0).abs() < 1e-2);
}

#[test]
fn rule_a_host_killed_without_any_cleanup_is_retracted_by_the_firmware_watchdog() {
    let shared = Arc::new(Mutex::new(SimTransport::new(
        FirmwareConfig::default(),
        1e-3,
    )));
    let mut d = FingertipDisplay::open(shared.clone(), "sim", DriverConfig::default()).unwrap();
    d.start(1000.0).unwrap();
    let c = CutaneousCommand {
        force: Vec3::new(0.0, 0.0, 1.5),
    };
    d.exchange(Some(&c)).unwrap();
    for _ in 0..100 {
        d.exchange(None).unwrap();
    }
    // SIGKILL: no drop, no stop, no further report from the host.
    std::mem::forget(d);
    let mut t = shared.lock().unwrap();
    assert!(t.firmware.pad_force() > 1.4);
    t.firmware.advance(0.045);
    assert!(t.firmware.motors_on(), "within the 50 ms watchdog");
    t.firmware.advance(0.010);
    assert!(!t.firmware.motors_on() && !t.firmware.armed());
    t.firmware.advance(0.1); // ten motor time constants
    assert!(t.firmware.pad_force() < 0.01, "{}", t.firmware.pad_force());
    let st = t.firmware.state();
    assert_ne!(st.faults & FAULT_WATCHDOG, 0);
    assert_eq!((st.status, st.watchdog_ms), (0, 0));
}

#[test]
fn stand_in_rule_an_enable_before_the_watchdog_is_armed_is_refused() {
    let mut fw = SimFirmware::new(FirmwareConfig::default());
    let cmd = |seq, flags| {
        Command {
            seq,
            flags,
            targets: [0.5; 3],
            watchdog_ms: 20,
        }
        .encode()
    };
    fw.receive(&cmd(1, CMD_ENABLE));
    let st = fw.state();
    assert!(!fw.motors_on());
    assert_ne!(st.faults & FAULT_ENABLE_REFUSED, 0);
    assert_eq!((st.status, st.watchdog_ms), (STATUS_WATCHDOG_ARMED, 20));
    fw.receive(&cmd(2, CMD_ENABLE));
    assert!(fw.motors_on());
    assert_eq!(fw.state().faults & FAULT_ENABLE_REFUSED, 0);
    // Expiry disarms: the next command re-arms, and only the one after enables.
    fw.advance(0.021);
    assert!(!fw.motors_on() && !fw.armed());
    fw.receive(&cmd(3, CMD_ENABLE));
    assert!(!fw.motors_on() && fw.armed());
    fw.receive(&cmd(4, CMD_ENABLE));
    assert!(fw.motors_on());
    assert_eq!(fw.enable_before_armed(), 2);
}
