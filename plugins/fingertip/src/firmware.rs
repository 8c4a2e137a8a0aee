//! The simulated firmware of the fingertip display: the protocol's rules, the motors, the 3-cable
//! platform, a finger pad and three force sensors. The driver's tests run against it.
//!
//! Rules it enforces (docs/fingertip-protocol.md): a report with a bad CRC is dropped and flagged; a
//! command whose sequence number is not newer than the last accepted one is dropped and flagged; when
//! no valid command arrives for the watchdog time the platform retracts; an emergency stop latches
//! (platform retracted, motors off) until a command clears it with the motors disabled; targets beyond
//! the travel or force limits are clamped and flagged.

use haptix::{Result, Vec3};

use crate::kinematics::{Geometry, Pose};
use crate::protocol::{
    self, CMD_CLEAR_ESTOP, CMD_ENABLE, CMD_ESTOP, Command, FAULT_BAD_CRC, FAULT_BAD_SEQUENCE,
    FAULT_ESTOP, FAULT_OVER_FORCE, FAULT_OVER_TRAVEL, FAULT_WATCHDOG, ID_INFO, ID_LIMITS, Info,
    Limits, REPORT_LEN, State,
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
        }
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
        self.faults &= !(FAULT_BAD_CRC
            | FAULT_BAD_SEQUENCE
            | FAULT_WATCHDOG
            | FAULT_OVER_FORCE
            | FAULT_OVER_TRAVEL);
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
        self.enabled = cmd.flags & CMD_ENABLE != 0 && !self.estop;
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
        if self.time - self.last_command_time > self.watchdog && self.last_seq.is_some() {
            self.faults |= FAULT_WATCHDOG;
            self.enabled = false;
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
}

impl SimTransport {
    /// A transport to a fresh firmware.
    pub fn new(cfg: FirmwareConfig, period: f64) -> SimTransport {
        SimTransport {
            firmware: SimFirmware::new(cfg),
            period,
            corrupt_next_write: false,
        }
    }
}

impl HidTransport for SimTransport {
    fn write(&mut self, report: &[u8; REPORT_LEN]) -> Result<()> {
        let mut r = *report;
        if std::mem::take(&mut self.corrupt_next_write) {
            r[5] ^= 0x01;
        }
        self.firmware.receive(&r);
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8; REPORT_LEN]) -> Result<bool> {
        self.firmware.advance(self.period);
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
