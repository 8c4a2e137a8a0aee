//! [`Omega3Device`]: one omega.3 driven through DHD.

use std::ffi::{c_char, c_int};

use haptix::device::{Capabilities, DeviceStatus, Limits};
use haptix::units::{Aabb, clamp_norm};
use haptix::{Device, DeviceInfo, Error, Master, MasterCommand, MasterState, Result, Roles, Vec3};

use crate::Omega3Config;
use crate::dhd::{self, Dhd};

/// An omega.3 opened through the DHD library.
///
/// - `open`: `dhdOpen` (id `default`) or `dhdOpenSerial` / a scan with `dhdOpenID` (id = serial
///   number), check `dhdGetSystemType == DHD_DEVICE_OMEGA3`, read the serial, `dhdSetMaxForce`.
///   Forces stay off.
/// - `start`: `dhdSetWatchdog`, `dhdSetBrakes(OFF)`, `dhdSetGravityCompensation(ON)`,
///   `dhdEnableForce(ON)`, then a zero force.
/// - every `exchange`: `dhdGetPosition`, `dhdGetLinearVelocity`, `dhdGetButtonMask`, `dhdGetStatus`
///   (forces off is decoded into an error saying why), then `dhdSetForce` with this tick's force, zero
///   included: DHD adds the gravity compensation inside `dhdSetForce`, and the watchdog needs feeding.
/// - `stop`: zero force, `dhdEnableForce(OFF)`, brakes on. Drop: zero force, `dhdStop`, `dhdClose`.
pub struct Omega3Device {
    dhd: Dhd,
    id: c_char,
    info: DeviceInfo,
    cfg: Omega3Config,
    status: DeviceStatus,
    dt: f64,
    ticks: u64,
    force: Vec3,
    saturated: u64,
    closed: bool,
}

impl std::fmt::Debug for Omega3Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Omega3Device")
            .field("info", &self.info)
            .field("dhd", &self.dhd)
            .field("status", &self.status)
            .finish()
    }
}

/// The omega.3's workspace: a cylinder of 160 mm diameter and 110 mm height (Force Dimension's data
/// sheet), as its bounding box.
const WORKSPACE_HALF: Vec3 = Vec3::new(0.08, 0.08, 0.055);
/// The omega.3's continuous force (N), Force Dimension's data sheet.
pub const OMEGA3_MAX_FORCE: f64 = 12.0;

impl Omega3Device {
    /// Opens device `device_id` (`""`/`"default"`: the first device; else its serial number).
    pub fn open(device_id: &str, cfg: &Omega3Config) -> Result<Omega3Device> {
        cfg.validate()?;
        let dhd = Dhd::load(cfg.library.as_deref())?;
        let raw = match device_id {
            "" | "default" => dhd.open(),
            s => {
                let serial: u16 = s.parse().map_err(|_| {
                    Error::NotFound(format!(
                        "omega3: no device `{s}`: ids are `default` or a serial number (see enumerate)"
                    ))
                })?;
                match dhd.open_serial(c_int::from(serial)) {
                    Some(r) => r,
                    None => scan_for_serial(&dhd, serial),
                }
            }
        };
        if raw < 0 {
            return Err(Error::NotFound(format!(
                "omega3: cannot open device `{}` with {}: {}",
                if device_id.is_empty() {
                    "default"
                } else {
                    device_id
                },
                dhd.path(),
                dhd.last_error()
            )));
        }
        let id = raw as c_char;
        let system_type = dhd.system_type(id);
        if system_type != dhd::DHD_DEVICE_OMEGA3 {
            let why = if system_type < 0 {
                format!("dhdGetSystemType failed: {}", dhd.last_error())
            } else {
                format!(
                    "it is DHD system type {system_type}, not an omega.3 ({})",
                    dhd::DHD_DEVICE_OMEGA3
                )
            };
            dhd.close(id);
            return Err(Error::Unsupported(format!("omega3: device {raw}: {why}")));
        }
        let serial = dhd
            .serial_number(id)
            .map(|s| s.to_string())
            .unwrap_or_default();
        if let Some(rc) = dhd.set_max_force(cfg.max_force, id)
            && rc < 0
        {
            let e = dhd.last_error();
            dhd.close(id);
            return Err(Error::Device {
                device: serial,
                message: format!("dhdSetMaxForce({}) failed: {e}", cfg.max_force),
            });
        }
        let info = DeviceInfo {
            id: if serial.is_empty() {
                "default".into()
            } else {
                serial.clone()
            },
            name: format!("Force Dimension omega.3 (SN {serial})"),
            vendor: "Force Dimension".into(),
            model: "omega.3".into(),
            serial,
            roles: Roles::MASTER,
            capabilities: Capabilities::FORCE_OUTPUT
                | Capabilities::BUTTONS
                | Capabilities::GRAVITY_COMPENSATION,
            dof: 3,
            limits: Limits {
                max_force: cfg.max_force,
                max_velocity: cfg.max_velocity,
                max_fingertip_force: 0.0,
                workspace: Aabb::centered(WORKSPACE_HALF),
            },
        };
        Ok(Omega3Device {
            dhd,
            id,
            info,
            cfg: cfg.clone(),
            status: DeviceStatus::Idle,
            dt: 1e-3,
            ticks: 0,
            force: Vec3::ZERO,
            saturated: 0,
            closed: false,
        })
    }

    /// The DHD library file in use.
    pub fn library(&self) -> &str {
        self.dhd.path()
    }

    /// How many ticks the device reported `DHD_MOTOR_SATURATED` (the force was scaled down).
    pub fn saturated_ticks(&self) -> u64 {
        self.saturated
    }

    /// Latches the fault, zeroes the output (best effort) and builds the error.
    fn fault(&mut self, reason: String) -> Error {
        self.status = DeviceStatus::Faulted;
        self.force = Vec3::ZERO;
        self.dhd.set_force([0.0; 3], self.id);
        self.dhd.enable_force(false, self.id);
        Error::Faulted {
            device: self.info.id.clone(),
            reason: format!("omega3: {reason}; forces are off"),
        }
    }

    fn check(&mut self, call: &str, rc: c_int) -> Result<()> {
        if rc < 0 {
            let e = self.dhd.last_error();
            return Err(self.fault(format!("{call} failed: {e}")));
        }
        Ok(())
    }
}

fn scan_for_serial(dhd: &Dhd, serial: u16) -> c_int {
    for i in 0..dhd.device_count().max(0) {
        let r = dhd.open_id(i as c_char);
        if r < 0 {
            continue;
        }
        if dhd.serial_number(r as c_char) == Some(serial) {
            return r;
        }
        dhd.close(r as c_char);
    }
    -1
}

impl Device for Omega3Device {
    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    fn start(&mut self, servo_rate_hz: f64) -> Result<()> {
        if !(servo_rate_hz.is_finite() && servo_rate_hz > 0.0) {
            return Err(Error::invalid("servo rate must be finite and > 0"));
        }
        self.dt = 1.0 / servo_rate_hz;
        self.force = Vec3::ZERO;
        let id = self.id;
        let steps: [(&str, c_int); 4] = [
            (
                "dhdSetWatchdog",
                self.dhd
                    .set_watchdog(self.cfg.watchdog_units(), id)
                    .unwrap_or(0),
            ),
            ("dhdSetBrakes(OFF)", self.dhd.set_brakes(false, id)),
            (
                "dhdSetGravityCompensation",
                self.dhd
                    .set_gravity_compensation(self.cfg.gravity_compensation, id),
            ),
            ("dhdEnableForce(ON)", self.dhd.enable_force(true, id)),
        ];
        for (call, rc) in steps {
            self.check(call, rc)?;
        }
        let rc = self.dhd.set_force([0.0; 3], id);
        self.check("dhdSetForce", rc)?;
        self.status = DeviceStatus::Running;
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        self.force = Vec3::ZERO;
        let zero = self.dhd.set_force([0.0; 3], self.id);
        let off = self.dhd.enable_force(false, self.id);
        let brakes = self.dhd.set_brakes(true, self.id);
        // Stop also clears a latched fault: start enables forces again.
        self.status = DeviceStatus::Idle;
        if zero < 0 || off < 0 || brakes < 0 {
            return Err(Error::Device {
                device: self.info.id.clone(),
                message: format!("omega3: stopping failed: {}", self.dhd.last_error()),
            });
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

impl Master for Omega3Device {
    fn exchange(&mut self, command: Option<&MasterCommand>) -> Result<MasterState> {
        if let Some(c) = command
            && let Err(e) = c.validate()
        {
            self.force = Vec3::ZERO;
            self.dhd.set_force([0.0; 3], self.id);
            return Err(e);
        }
        match self.status {
            DeviceStatus::Running => {}
            DeviceStatus::Idle => return Err(Error::NotStarted(self.info.id.clone())),
            DeviceStatus::Faulted => {
                self.dhd.set_force([0.0; 3], self.id);
                return Err(Error::Faulted {
                    device: self.info.id.clone(),
                    reason: "omega3: latched; stop and start again".into(),
                });
            }
        }
        let id = self.id;
        // Timeguard (1) is not an error: the last value stands.
        let (rc, p) = self.dhd.position(id);
        self.check("dhdGetPosition", rc)?;
        let (rc, v) = self.dhd.linear_velocity(id);
        self.check("dhdGetLinearVelocity", rc)?;
        let buttons = self.dhd.button_mask(id);
        let (rc, status) = self.dhd.status(id);
        self.check("dhdGetStatus", rc)?;
        if status[dhd::DHD_STATUS_FORCE] == 0 {
            let cause = dhd::force_off_cause(status[dhd::DHD_STATUS_FORCEOFFCAUSE]);
            return Err(self.fault(cause));
        }
        if let Some(c) = command {
            self.force = clamp_norm(c.force, self.info.limits.max_force);
        }
        let rc = self.dhd.set_force(self.force.to_array(), id);
        self.check("dhdSetForce", rc)?;
        if rc == dhd::DHD_MOTOR_SATURATED {
            self.saturated += 1;
        }
        let t = self.ticks as f64 * self.dt;
        self.ticks += 1;
        Ok(MasterState {
            t,
            position: Vec3::from_array(p),
            velocity: Vec3::from_array(v),
            force: self.force,
            buttons,
        })
    }
}

impl Drop for Omega3Device {
    fn drop(&mut self) {
        if !self.closed {
            self.closed = true;
            self.dhd.set_force([0.0; 3], self.id);
            self.dhd.stop(self.id);
            self.dhd.close(self.id);
        }
    }
}
