//! The device model: one small trait per role.
//!
//! A [`Device`] is anything haptix drives. It plays one or more roles: [`Master`] (the haptic handle the
//! operator holds), [`Slave`] (the robot or virtual tool that touches the environment) and
//! [`Cutaneous`] (a wearable display pressing on the fingertip). One physical device may play several
//! roles; [`Device::as_master`] and friends give the role's interface when the device has it.
//!
//! On the servo thread every role has one primitive per tick, `exchange`: the command is applied and
//! the state read at the same instant, in one call (one FFI crossing for a plugin device). `read` and
//! `set_force` are conveniences over it for code outside the loop.
//!
//! Life cycle: a plugin opens a device (forces off), [`Device::start`] enables output at a servo rate,
//! [`Device::stop`] zeroes output and puts the device in its safe state, and dropping the device closes
//! it (a device zeroes its output on drop too). Every call returns a [`Result`]; a device that faults
//! goes to its safe state (zero force, brakes where it has them) before it reports the error.
//!
//! All values are SI in the device's base frame: m, m/s, N, s.

use crate::error::{Error, Result};
use crate::units::{Aabb, Vec3};

bitflags::bitflags! {
    /// The roles a device plays.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct Roles: u32 {
        /// A haptic handle: reads the operator's position, renders force.
        const MASTER = crate::abi::HAPTIX_ROLE_MASTER;
        /// A robot or virtual tool: follows set-points, measures contact force.
        const SLAVE = crate::abi::HAPTIX_ROLE_SLAVE;
        /// A fingertip display: presses on the finger pad.
        const CUTANEOUS = crate::abi::HAPTIX_ROLE_CUTANEOUS;
    }
}

bitflags::bitflags! {
    /// What a device can do beyond its roles.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct Capabilities: u32 {
        /// Renders force (masters, cutaneous displays).
        const FORCE_OUTPUT = crate::abi::HAPTIX_CAP_FORCE_OUTPUT;
        /// Has buttons, reported in `MasterState::buttons`.
        const BUTTONS = crate::abi::HAPTIX_CAP_BUTTONS;
        /// Measures contact force.
        const FORCE_SENSOR = crate::abi::HAPTIX_CAP_FORCE_SENSOR;
        /// Compensates its own gravity.
        const GRAVITY_COMPENSATION = crate::abi::HAPTIX_CAP_GRAVITY_COMPENSATION;
        /// Follows position set-points.
        const POSITION_CONTROL = crate::abi::HAPTIX_CAP_POSITION_CONTROL;
        /// Takes force (or current) commands.
        const FORCE_CONTROL = crate::abi::HAPTIX_CAP_FORCE_CONTROL;
        /// A simulation, not hardware.
        const SIMULATED = crate::abi::HAPTIX_CAP_SIMULATED;
    }
}

impl Roles {
    /// Lower-case role names, for listings: `["master", "cutaneous"]`.
    pub fn names(self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.contains(Roles::MASTER) {
            v.push("master");
        }
        if self.contains(Roles::SLAVE) {
            v.push("slave");
        }
        if self.contains(Roles::CUTANEOUS) {
            v.push("cutaneous");
        }
        v
    }
}

/// The physical limits of a device (SI). Safety layers clamp every command to these.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Largest force the device renders or may be commanded (N), as a vector norm.
    pub max_force: f64,
    /// Largest speed (m/s) the device may be driven at or is trusted to report.
    pub max_velocity: f64,
    /// Largest fingertip force (N) of the cutaneous role; 0 without that role.
    pub max_fingertip_force: f64,
    /// The reachable workspace in the device's base frame (m).
    pub workspace: Aabb,
}

impl Limits {
    /// Checks that every limit is finite and non-negative and the workspace is a real box.
    pub fn validate(&self) -> Result<()> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(self.max_force) || !ok(self.max_velocity) || !ok(self.max_fingertip_force) {
            return Err(Error::invalid(format!(
                "limits must be finite and >= 0: max_force {}, max_velocity {}, max_fingertip_force {}",
                self.max_force, self.max_velocity, self.max_fingertip_force
            )));
        }
        if !self.workspace.is_valid() {
            return Err(Error::invalid(
                "workspace min must be <= max on every axis, and finite",
            ));
        }
        Ok(())
    }
}

/// What a device is: identity, roles, capabilities and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceInfo {
    /// The id it was opened by, unique within its plugin (`"master"`, a serial number, ...).
    pub id: String,
    /// A human-readable name.
    pub name: String,
    /// The maker.
    pub vendor: String,
    /// The model.
    pub model: String,
    /// The serial number, or an empty string.
    pub serial: String,
    /// The roles it plays.
    pub roles: Roles,
    /// What else it can do.
    pub capabilities: Capabilities,
    /// Degrees of freedom of its force output (or of its motion, for slaves).
    pub dof: u32,
    /// Its physical limits.
    pub limits: Limits,
}

/// Where a device is in its life cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceStatus {
    /// Open, forces off.
    Idle,
    /// Started: commands are applied.
    Running,
    /// Latched in its safe state after a fault; stop and start again (or reopen) to clear it.
    Faulted,
}

/// The state of a master at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MasterState {
    /// Device time (s).
    pub t: f64,
    /// Handle position (m).
    pub position: Vec3,
    /// Handle velocity (m/s).
    pub velocity: Vec3,
    /// The force the device is applying now, after its own limits (N).
    pub force: Vec3,
    /// Buttons, one bit each (bit 0 = the first button).
    pub buttons: u32,
}

/// The command to a master for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MasterCommand {
    /// The force to render (N).
    pub force: Vec3,
}

impl MasterCommand {
    /// The safe command: zero force.
    pub const SAFE: MasterCommand = MasterCommand { force: Vec3::ZERO };

    /// Rejects NaN and infinite values.
    pub fn validate(&self) -> Result<()> {
        if self.force.is_finite() {
            Ok(())
        } else {
            Err(Error::NotFinite("master force"))
        }
    }
}

/// The state of a slave at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlaveState {
    /// Device time (s).
    pub t: f64,
    /// Tool position (m).
    pub position: Vec3,
    /// Tool velocity (m/s).
    pub velocity: Vec3,
    /// The contact force measured at the tool, exerted by the environment on the tool (N).
    pub contact_force: Vec3,
}

/// The command to a slave for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum SlaveCommand {
    /// Hold the current position (the safe command).
    #[default]
    Hold,
    /// Follow a position set-point (m) with a velocity feed-forward (m/s).
    Position {
        /// Set-point position (m).
        position: Vec3,
        /// Set-point velocity (m/s).
        velocity: Vec3,
    },
    /// Apply a force (N), for torque-driven axes.
    Force(Vec3),
}

impl SlaveCommand {
    /// The safe command: hold position.
    pub const SAFE: SlaveCommand = SlaveCommand::Hold;

    /// Rejects NaN and infinite values.
    pub fn validate(&self) -> Result<()> {
        let finite = match self {
            SlaveCommand::Hold => true,
            SlaveCommand::Position { position, velocity } => {
                position.is_finite() && velocity.is_finite()
            }
            SlaveCommand::Force(f) => f.is_finite(),
        };
        if finite {
            Ok(())
        } else {
            Err(Error::NotFinite("slave command"))
        }
    }
}

/// The state of a cutaneous display at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CutaneousState {
    /// Device time (s).
    pub t: f64,
    /// The force measured by the platform's sensors, in the fingertip frame (N); +z presses into the
    /// finger pad.
    pub force: Vec3,
    /// The force the device is rendering toward after its limits (push-only, tilt, max force) (N).
    pub target: Vec3,
}

/// The command to a cutaneous display for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CutaneousCommand {
    /// The desired fingertip force in the fingertip frame (N); +z presses into the finger pad. The
    /// display only pushes: a negative normal component is clipped by the device.
    pub force: Vec3,
}

impl CutaneousCommand {
    /// The safe command: zero force.
    pub const SAFE: CutaneousCommand = CutaneousCommand { force: Vec3::ZERO };

    /// Rejects NaN and infinite values.
    pub fn validate(&self) -> Result<()> {
        if self.force.is_finite() {
            Ok(())
        } else {
            Err(Error::NotFinite("fingertip force"))
        }
    }
}

/// A pointer to an extension table returned by a plugin for an id such as `"org.haptix.gravity/1"`.
///
/// What it points to is defined by the extension's documentation; it stays valid while the plugin (or
/// the device, for a device extension) is loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Extension(pub *const std::ffi::c_void);

// SAFETY: an extension table is immutable plain data with `[any]`-thread functions, by the ABI's rules.
unsafe impl Send for Extension {}
// SAFETY: as above, it is never written after the plugin returns it.
unsafe impl Sync for Extension {}

/// A device haptix can drive. See the [module docs](self) for the life cycle.
pub trait Device: Send {
    /// Identity, roles and limits. `[any]`
    fn info(&self) -> &DeviceInfo;

    /// Enables output at the given servo rate (Hz); forces stay zero until the first command.
    /// May allocate. `[main]`
    fn start(&mut self, servo_rate_hz: f64) -> Result<()>;

    /// Zeroes output and puts the device in its safe state. `[main]`
    fn stop(&mut self) -> Result<()>;

    /// Where the device is in its life cycle. `[any]`
    fn status(&self) -> DeviceStatus;

    /// The master role, if the device plays it.
    fn as_master(&mut self) -> Option<&mut dyn Master> {
        None
    }

    /// The slave role, if the device plays it.
    fn as_slave(&mut self) -> Option<&mut dyn Slave> {
        None
    }

    /// The cutaneous role, if the device plays it.
    fn as_cutaneous(&mut self) -> Option<&mut dyn Cutaneous> {
        None
    }

    /// A device extension by id (`"org.haptix.x/1"`), if the device has it. `[any]`
    fn extension(&self, _id: &str) -> Option<Extension> {
        None
    }
}

/// A haptic handle held by the operator.
pub trait Master: Device {
    /// Applies `command` (or keeps the last one when `None`) and reads the state, at one instant.
    /// Never blocks, allocates or panics. `[servo]`
    fn exchange(&mut self, command: Option<&MasterCommand>) -> Result<MasterState>;

    /// Reads the state, keeping the last command. `[servo]`
    fn read(&mut self) -> Result<MasterState> {
        self.exchange(None)
    }

    /// Renders `force` (N). `[servo]`
    fn set_force(&mut self, force: Vec3) -> Result<()> {
        self.exchange(Some(&MasterCommand { force })).map(|_| ())
    }
}

/// A robot or virtual tool that touches the environment.
pub trait Slave: Device {
    /// Applies `command` (or keeps the last one when `None`) and reads the state, at one instant.
    /// Never blocks, allocates or panics. `[servo]`
    fn exchange(&mut self, command: Option<&SlaveCommand>) -> Result<SlaveState>;

    /// Reads the state, keeping the last command. `[servo]`
    fn read(&mut self) -> Result<SlaveState> {
        self.exchange(None)
    }

    /// Sends a command. `[servo]`
    fn command(&mut self, command: SlaveCommand) -> Result<()> {
        self.exchange(Some(&command)).map(|_| ())
    }
}

/// A wearable display that presses on the fingertip.
pub trait Cutaneous: Device {
    /// Applies `command` (or keeps the last one when `None`) and reads the state, at one instant.
    /// Never blocks, allocates or panics. `[servo]`
    fn exchange(&mut self, command: Option<&CutaneousCommand>) -> Result<CutaneousState>;

    /// Reads the platform's force sensors, keeping the last command. `[servo]`
    fn read_contact(&mut self) -> Result<CutaneousState> {
        self.exchange(None)
    }

    /// Renders a fingertip force (N, fingertip frame). `[servo]`
    fn set_fingertip_force(&mut self, force: Vec3) -> Result<()> {
        self.exchange(Some(&CutaneousCommand { force })).map(|_| ())
    }
}

macro_rules! debug_by_info {
    ($($t:ident),*) => {$(
        impl std::fmt::Debug for dyn $t + '_ {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                let info = self.info();
                f.debug_struct(stringify!($t))
                    .field("id", &info.id)
                    .field("name", &info.name)
                    .field("roles", &info.roles)
                    .finish()
            }
        }
    )*};
}
debug_by_info!(Device, Master, Slave, Cutaneous);

/// The master role of `device`, or a clear error naming the device.
pub fn master_of(device: &mut dyn Device) -> Result<&mut dyn Master> {
    let id = device.info().id.clone();
    device
        .as_master()
        .ok_or_else(|| Error::Unsupported(format!("device {id} has no master role")))
}

/// The slave role of `device`, or a clear error naming the device.
pub fn slave_of(device: &mut dyn Device) -> Result<&mut dyn Slave> {
    let id = device.info().id.clone();
    device
        .as_slave()
        .ok_or_else(|| Error::Unsupported(format!("device {id} has no slave role")))
}

/// The cutaneous role of `device`, or a clear error naming the device.
pub fn cutaneous_of(device: &mut dyn Device) -> Result<&mut dyn Cutaneous> {
    let id = device.info().id.clone();
    device
        .as_cutaneous()
        .ok_or_else(|| Error::Unsupported(format!("device {id} has no cutaneous role")))
}

// --- conversions between the Rust types and the C ABI's plain data (crate::abi) --------------------

mod abi_conversions {
    use super::{
        CutaneousCommand, CutaneousState, Limits, MasterCommand, MasterState, SlaveCommand,
        SlaveState,
    };
    use crate::abi::*;
    use crate::units::{Aabb, Vec3};
    impl From<Vec3> for haptix_vec3 {
        fn from(v: Vec3) -> Self {
            haptix_vec3 {
                x: v.x,
                y: v.y,
                z: v.z,
            }
        }
    }

    impl From<haptix_vec3> for Vec3 {
        fn from(v: haptix_vec3) -> Self {
            Vec3::new(v.x, v.y, v.z)
        }
    }

    impl From<Limits> for haptix_limits {
        fn from(l: Limits) -> Self {
            haptix_limits {
                max_force: l.max_force,
                max_velocity: l.max_velocity,
                max_fingertip_force: l.max_fingertip_force,
                workspace_min: l.workspace.min.into(),
                workspace_max: l.workspace.max.into(),
            }
        }
    }

    impl From<haptix_limits> for Limits {
        fn from(l: haptix_limits) -> Self {
            Limits {
                max_force: l.max_force,
                max_velocity: l.max_velocity,
                max_fingertip_force: l.max_fingertip_force,
                workspace: Aabb {
                    min: l.workspace_min.into(),
                    max: l.workspace_max.into(),
                },
            }
        }
    }

    impl From<MasterCommand> for haptix_master_command {
        fn from(c: MasterCommand) -> Self {
            haptix_master_command {
                force: c.force.into(),
            }
        }
    }

    impl From<haptix_master_command> for MasterCommand {
        fn from(c: haptix_master_command) -> Self {
            MasterCommand {
                force: c.force.into(),
            }
        }
    }

    impl From<MasterState> for haptix_master_state {
        fn from(s: MasterState) -> Self {
            haptix_master_state {
                t: s.t,
                position: s.position.into(),
                velocity: s.velocity.into(),
                force: s.force.into(),
                buttons: s.buttons,
            }
        }
    }

    impl From<haptix_master_state> for MasterState {
        fn from(s: haptix_master_state) -> Self {
            MasterState {
                t: s.t,
                position: s.position.into(),
                velocity: s.velocity.into(),
                force: s.force.into(),
                buttons: s.buttons,
            }
        }
    }

    impl From<SlaveCommand> for haptix_slave_command {
        fn from(c: SlaveCommand) -> Self {
            let mut out = haptix_slave_command::default();
            match c {
                SlaveCommand::Hold => out.mode = HAPTIX_SLAVE_HOLD,
                SlaveCommand::Position { position, velocity } => {
                    out.mode = HAPTIX_SLAVE_POSITION;
                    out.position = position.into();
                    out.velocity = velocity.into();
                }
                SlaveCommand::Force(f) => {
                    out.mode = HAPTIX_SLAVE_FORCE;
                    out.force = f.into();
                }
            }
            out
        }
    }

    impl TryFrom<haptix_slave_command> for SlaveCommand {
        type Error = crate::Error;

        /// Reads the mode as a number, never as a Rust enum: an unknown mode is an error.
        fn try_from(c: haptix_slave_command) -> crate::Result<Self> {
            match c.mode {
                HAPTIX_SLAVE_HOLD => Ok(SlaveCommand::Hold),
                HAPTIX_SLAVE_POSITION => Ok(SlaveCommand::Position {
                    position: c.position.into(),
                    velocity: c.velocity.into(),
                }),
                HAPTIX_SLAVE_FORCE => Ok(SlaveCommand::Force(c.force.into())),
                m => Err(crate::Error::invalid(format!(
                    "unknown slave command mode {m}"
                ))),
            }
        }
    }

    impl From<SlaveState> for haptix_slave_state {
        fn from(s: SlaveState) -> Self {
            haptix_slave_state {
                t: s.t,
                position: s.position.into(),
                velocity: s.velocity.into(),
                contact_force: s.contact_force.into(),
            }
        }
    }

    impl From<haptix_slave_state> for SlaveState {
        fn from(s: haptix_slave_state) -> Self {
            SlaveState {
                t: s.t,
                position: s.position.into(),
                velocity: s.velocity.into(),
                contact_force: s.contact_force.into(),
            }
        }
    }

    impl From<CutaneousCommand> for haptix_cutaneous_command {
        fn from(c: CutaneousCommand) -> Self {
            haptix_cutaneous_command {
                force: c.force.into(),
            }
        }
    }

    impl From<haptix_cutaneous_command> for CutaneousCommand {
        fn from(c: haptix_cutaneous_command) -> Self {
            CutaneousCommand {
                force: c.force.into(),
            }
        }
    }

    impl From<CutaneousState> for haptix_cutaneous_state {
        fn from(s: CutaneousState) -> Self {
            haptix_cutaneous_state {
                t: s.t,
                force: s.force.into(),
                target: s.target.into(),
            }
        }
    }

    impl From<haptix_cutaneous_state> for CutaneousState {
        fn from(s: haptix_cutaneous_state) -> Self {
            CutaneousState {
                t: s.t,
                force: s.force.into(),
                target: s.target.into(),
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn slave_command_round_trip_and_unknown_mode() {
            for c in [
                SlaveCommand::Hold,
                SlaveCommand::Position {
                    position: Vec3::X,
                    velocity: Vec3::Y,
                },
                SlaveCommand::Force(Vec3::Z),
            ] {
                assert_eq!(
                    SlaveCommand::try_from(haptix_slave_command::from(c)).unwrap(),
                    c
                );
            }
            let bad = haptix_slave_command {
                mode: 42,
                ..Default::default()
            };
            assert_eq!(
                SlaveCommand::try_from(bad).unwrap_err().kind(),
                crate::ErrorKind::InvalidArgument
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_reject_non_finite() {
        assert!(
            MasterCommand {
                force: Vec3::new(0.0, f64::NAN, 0.0)
            }
            .validate()
            .is_err()
        );
        assert!(
            MasterCommand {
                force: Vec3::new(f64::INFINITY, 0.0, 0.0)
            }
            .validate()
            .is_err()
        );
        assert!(MasterCommand { force: Vec3::ONE }.validate().is_ok());
        let bad = SlaveCommand::Position {
            position: Vec3::ZERO,
            velocity: Vec3::splat(f64::NEG_INFINITY),
        };
        assert_eq!(
            bad.validate().unwrap_err().kind(),
            crate::ErrorKind::NotFinite
        );
        assert!(
            SlaveCommand::Force(Vec3::splat(f64::NAN))
                .validate()
                .is_err()
        );
        assert!(SlaveCommand::Hold.validate().is_ok());
        assert!(
            CutaneousCommand {
                force: Vec3::new(0.0, 0.0, f64::NAN)
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn limits_validate() {
        let mut l = Limits {
            max_force: 3.0,
            max_velocity: 1.0,
            max_fingertip_force: 0.0,
            workspace: Aabb::centered(Vec3::splat(0.1)),
        };
        assert!(l.validate().is_ok());
        l.max_force = f64::NAN;
        assert!(l.validate().is_err());
        l.max_force = -1.0;
        assert!(l.validate().is_err());
    }

    #[test]
    fn role_names() {
        assert_eq!(
            (Roles::MASTER | Roles::CUTANEOUS).names(),
            ["master", "cutaneous"]
        );
        assert!(Roles::empty().names().is_empty());
    }
}
