//! The simulated firmware of the fingertip display: the protocol's rules, the motors, the 3-cable
//! platform, a finger pad and three force sensors. The driver's tests run against it.
//!
//! Rules it enforces (docs/fingertip-protocol.md, the protocol haptix defines): a report with a bad
//! CRC is dropped and flagged; a command whose sequence number is not newer than the last accepted
//! one is dropped and flagged (RFC 1982 serial-number arithmetic); the first accepted command arms
//! the watchdog, and the motors are enabled only by a command that arrives while it is armed (an
//! earlier enable is refused with fault 64); when no valid command arrives for the watchdog time
//! the motors go off, the platform retracts and the watchdog disarms; an emergency stop latches
//! (platform retracted, motors off) until a command clears it with the motors disabled; targets
//! beyond the travel or force limits are clamped and flagged. Report ids and lengths follow USB
//! HID 1.11 (6.2.2.7: a report id byte first, id 0 reserved; 7.2.1 Get_Report for features).
//!
//! [`SimTransport`] can fail or lose the n-th output report ([`WriteFault`]) and stop sending
//! input reports, for the tests of the driver's start sequence.

use haptix::{Result, Vec3};

use crate::kinematics::{Geometry, Pose};
use crate::protocol::{
    self, CMD_CLEAR_ESTOP, CMD_ENABLE, CMD_ESTOP, Command, FAULT_BAD_CRC, FAULT_BAD_SEQUENCE,
    FAULT_ENABLE_REFUSED, FAULT_ESTOP, FAULT_OVER_FORCE, FAULT_OVER_TRAVEL, FAULT_WATCHDOG,
    ID_INFO, ID_LIMITS, Info, Limits, REPORT_LEN, STATUS_MOTORS_ON, STATUS_WATCHDOG_ARMED, State,
};
use crate::transport::HidTransport;

/// Parameters of the simulated display and finger.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareConfig {
    /// Geometry of the display.
    pub geometry: Geometry,
    /// The simulated user's finger-pad stiffness (N/m). 500 (0.5 N/mm).
    pub finger_stiffness: f64,
    /// The stiffness the firmware was calibrated to (N/m), reported in the info report. 500.
    pub calibrated_stiffness: f64,
    /// Force limit (N). 5.
    pub max_force: f64,
    /// Travel limit of each motor (rad). 3.
    pub max_motor: f64,
    /// Motor time constant (s). 10 ms.
    pub motor_tau: f64,
    /// Watchdog when a command gives 0 (ms). 50.
    pub default_watchdog_ms: u16,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        FirmwareConfig {
            geometry: Geometry::default(),
            finger_stiffness: 500.0,
            calibrated_stiffness: 500.0,
            max_force: 5.0,
            max_motor: 3.0,
            motor_tau: 0.010,
            default_watchdog_ms: 50,
        }
    }
}

/// How many accepted commands the simulated firmware keeps for the tests to read.
const ACCEPTED_KEPT: usize = 64;

/// The firmware's state.
#[derive(Debug, Clone)]
pub struct SimFirmware {
    cfg: FirmwareConfig,
    time: f64,
    last_command_time: f64,
    last_seq: Option<u16>,
    enabled: bool,
    estop: bool,
    faults: u16,
    targets: [f64; 3],
    motors: [f64; 3],
    pose: Pose,
    watchdog: f64,
    state_seq: u16,
    armed: bool,
    refuse_arm: bool,
    accepted: Vec<(u16, u8, u16)>,
    enable_before_armed: u32,
}

impl SimFirmware {
    /// The firmware at power-on: motors off, platform at rest.
    pub fn new(cfg: FirmwareConfig) -> SimFirmware {
        SimFirmware {
            cfg,
            time: 0.0,
            last_command_time: 0.0,
            last_seq: None,
            enabled: false,
            estop: false,
            faults: 0,
            targets: [0.0; 3],
            motors: [0.0; 3],
            pose: Pose::default(),
            watchdog: f64::from(cfg.default_watchdog_ms) * 1e-3,
            state_seq: 0,
            armed: false,
            refuse_arm: false,
            accepted: Vec::with_capacity(ACCEPTED_KEPT),
            enable_before_armed: 0,
        }
    }

    /// Whether the motors are enabled (following the targets).
    pub fn motors_on(&self) -> bool {
        self.enabled
    }

    /// Whether the watchdog is armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The first commands accepted (at most 64, so that a long run neither grows nor allocates):
    /// sequence number, flags, watchdog field (ms).
    pub fn accepted(&self) -> &[(u16, u8, u16)] {
        &self.accepted
    }

    /// Commands that asked to enable the motors while the watchdog was not armed (refused).
    pub fn enable_before_armed(&self) -> u32 {
        self.enable_before_armed
    }

    /// A broken firmware for tests: its watchdog never arms (so it never enables the motors).
    pub fn set_refuse_arm(&mut self, refuse: bool) {
        self.refuse_arm = refuse;
    }

    /// Latches the emergency stop as the device's own button would.
    pub fn latch_estop(&mut self) {
        self.estop = true;
        self.enabled = false;
        self.faults |= FAULT_ESTOP;
    }

    /// Device time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The platform's pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The force the finger pad feels (N, along the platform normal).
    pub fn pad_force(&self) -> f64 {
        self.cfg.finger_stiffness * self.pose.d.max(0.0)
    }

    /// Takes an output report from the host.
    pub fn receive(&mut self, report: &[u8; REPORT_LEN]) {
        let cmd = match Command::decode(report) {
            Ok(c) => c,
            Err(_) => {
                self.faults |= FAULT_BAD_CRC;
                return;
            }
        };
        if self
            .last_seq
            .is_some_and(|last| !protocol::newer(cmd.seq, last))
        {
            self.faults |= FAULT_BAD_SEQUENCE;
            return;
        }
        self.last_seq = Some(cmd.seq);
        self.last_command_time = self.time;
        if self.accepted.len() < ACCEPTED_KEPT {
            self.accepted.push((cmd.seq, cmd.flags, cmd.watchdog_ms));
        }
        self.faults &= !(FAULT_BAD_CRC
            | FAULT_BAD_SEQUENCE
            | FAULT_WATCHDOG
            | FAULT_OVER_FORCE
            | FAULT_OVER_TRAVEL
            | FAULT_ENABLE_REFUSED);
        // The watchdog arms with this command; only a later one may enable the motors.
        let was_armed = self.armed;
        self.armed = !self.refuse_arm;
        self.watchdog = f64::from(if cmd.watchdog_ms == 0 {
            self.cfg.default_watchdog_ms
        } else {
            cmd.watchdog_ms
        }) * 1e-3;
        if cmd.flags & CMD_ESTOP != 0 {
            self.estop = true;
        }
        if cmd.flags & CMD_CLEAR_ESTOP != 0 && cmd.flags & CMD_ENABLE == 0 {
            self.estop = false;
        }
        let enable = cmd.flags & CMD_ENABLE != 0;
        if enable && !was_armed {
            self.faults |= FAULT_ENABLE_REFUSED;
            self.enable_before_armed += 1;
        }
        self.enabled = enable && was_armed && !self.estop;
        let max = self.cfg.max_motor;
        if cmd.targets.iter().any(|v| f64::from(*v).abs() > max) {
            self.faults |= FAULT_OVER_TRAVEL;
        }
        let mut t = cmd.targets.map(|v| f64::from(v).clamp(-max, max));
        // The force limit, through the calibration: the approach the targets ask for, at most
        // max_force / k_cal.
        let g = self.cfg.geometry;
        if let Ok(p) = g.pose_of_lengths_from(g.lengths_of_motors(t), self.pose) {
            let max_d = self.cfg.max_force / self.cfg.calibrated_stiffness;
            if p.d > max_d {
                self.faults |= FAULT_OVER_FORCE;
                t = g.motor_angles(&Pose { d: max_d, ..p });
            }
        }
        self.targets = t;
    }

    /// Advances the firmware by `dt` seconds.
    pub fn advance(&mut self, dt: f64) {
        self.time += dt;
        if self.armed && self.time - self.last_command_time > self.watchdog {
            self.faults |= FAULT_WATCHDOG;
            self.enabled = false;
            self.armed = false;
        }
        if self.estop {
            self.faults |= FAULT_ESTOP;
        } else {
            self.faults &= !FAULT_ESTOP;
        }
        // Disabled, stopped or starved: the platform retracts to rest.
        let goal = if self.enabled { self.targets } else { [0.0; 3] };
        let a = 1.0 - (-dt / self.cfg.motor_tau).exp();
        for (m, g) in self.motors.iter_mut().zip(goal) {
            *m += a * (g - *m);
        }
        let g = self.cfg.geometry;
        if let Ok(p) = g.pose_of_lengths_from(g.lengths_of_motors(self.motors), self.pose) {
            self.pose = p;
        }
    }

    /// The state report now.
    pub fn state(&mut self) -> State {
        self.state_seq = self.state_seq.wrapping_add(1);
        let f = self.pad_force() as f32 / 3.0;
        State {
            seq: self.state_seq,
            ack: self.last_seq.unwrap_or(0),
            time_us: (self.time * 1e6) as u32,
            faults: self.faults,
            motors: self.motors.map(|m| m as f32),
            forces: [f, f, f],
            watchdog_ms: if self.armed {
                (self.watchdog * 1e3).round() as u16
            } else {
                0
            },
            status: if self.enabled { STATUS_MOTORS_ON } else { 0 }
                | if self.armed { STATUS_WATCHDOG_ARMED } else { 0 },
        }
    }

    /// The platform normal (unit, fingertip frame).
    pub fn normal(&self) -> Vec3 {
        Geometry::normal(&self.pose)
    }

    fn limits(&self) -> Limits {
        Limits {
            max_force: self.cfg.max_force as f32,
            max_motor: self.cfg.max_motor as f32,
        }
    }

    fn info(&self) -> Info {
        Info {
            firmware: (1, 0),
            serial: "FT-SIM-0001".into(),
            finger_stiffness: self.cfg.calibrated_stiffness as f32,
        }
    }
}

/// The simulated firmware behind the [`HidTransport`] interface: each `read` advances the firmware by
/// one host period (the host polls once per tick), so a host that keeps polling without commanding
/// trips the watchdog, as on the hardware.
#[derive(Debug, Clone)]
pub struct SimTransport {
    /// The firmware (public for tests: advance time, inspect the platform).
    pub firmware: SimFirmware,
    /// Host period (s) added per read.
    pub period: f64,
    /// Flip a bit in the next output report on its way (a corrupted transfer), for tests.
    pub corrupt_next_write: bool,
    /// Output reports written so far.
    pub writes: usize,
    /// The output report with this 0-based number (counted by `writes`) fails, for tests.
    pub fail_write: Option<(usize, WriteFault)>,
    /// No input report arrives (a firmware that does not answer), for tests.
    pub silent: bool,
}

/// How an injected output report failure looks to the host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteFault {
    /// The write returns an I/O error; the report does not arrive.
    Error,
    /// The write succeeds but the report is lost on the way.
    Lost,
    /// The report arrives, but from then on no input report does (`silent` is set).
    Unacknowledged,
}

impl SimTransport {
    /// A transport to a fresh firmware.
    pub fn new(cfg: FirmwareConfig, period: f64) -> SimTransport {
        SimTransport {
            firmware: SimFirmware::new(cfg),
            period,
            corrupt_next_write: false,
            writes: 0,
            fail_write: None,
            silent: false,
        }
    }
}

impl HidTransport for SimTransport {
    fn write(&mut self, report: &[u8; REPORT_LEN]) -> Result<()> {
        let n = self.writes;
        self.writes += 1;
        match self.fail_write {
            Some((at, WriteFault::Error)) if at == n => {
                return Err(haptix::Error::Io(std::io::Error::new(
                    std::io::ErrorKind::BrokenPipe,
                    format!("simulated failure of output report {n}"),
                )));
            }
            Some((at, WriteFault::Lost)) if at == n => return Ok(()),
            Some((at, WriteFault::Unacknowledged)) if at == n => self.silent = true,
            _ => {}
        }
        let mut r = *report;
        if std::mem::take(&mut self.corrupt_next_write) {
            r[5] ^= 0x01;
        }
        self.firmware.receive(&r);
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8; REPORT_LEN]) -> Result<bool> {
        self.firmware.advance(self.period);
        if self.silent {
            return Ok(false);
        }
        *buf = self.firmware.state().encode();
        Ok(true)
    }

    fn get_feature(&mut self, id: u8, buf: &mut [u8; REPORT_LEN]) -> Result<()> {
        *buf = match id {
            ID_LIMITS => self.firmware.limits().encode(),
            ID_INFO => self.firmware.info().encode(),
            other => return Err(haptix::Error::NotFound(format!("feature report {other}"))),
        };
        Ok(())
    }
}
