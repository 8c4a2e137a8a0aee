//! The physics of the simulated devices. Each model is stepped by its device's `exchange`: the state
//! is advanced over the last sample with the command held (zero-order hold), sampled, and then the new
//! command is latched, as on hardware.

use haptix::Vec3;
use haptix::env::Environment;
use haptix::units::{Aabb, clamp_norm, flush_tiny};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::config::{FingertipConfig, MasterConfig, OperatorConfig, SlaveConfig};

/// Longest integration step (s): a 1 kHz tick is split in four, a 200 Hz tick in twenty, so stiff
/// environments and fast position loops stay well inside the explicit integrator's stability region.
const MAX_SUBSTEP: f64 = 2.5e-4;

/// What the operator's hand can sense at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HandInput {
    /// Time since the device started (s).
    pub t: f64,
    /// Handle position (m).
    pub position: Vec3,
    /// Handle velocity (m/s).
    pub velocity: Vec3,
    /// The force the device applies to the handle now (N): the kinesthetic percept.
    pub device_force: Vec3,
    /// The force a fingertip display on the same device renders now (N, fingertip frame): the
    /// cutaneous percept. Zero without one.
    pub fingertip_force: Vec3,
}

/// The operator's hand on a simulated master: returns the force the hand applies to the handle.
///
/// Implement it for operators that react to what they feel; the configured [`OperatorConfig`] is an
/// impedance-coupled hand on a scripted path. Called at every integration substep on the servo
/// thread: it must not allocate or block.
pub trait Operator: Send {
    /// The hand force (N) for what the hand senses now.
    fn hand_force(&mut self, input: &HandInput) -> Vec3;
}

impl Operator for OperatorConfig {
    fn hand_force(&mut self, input: &HandInput) -> Vec3 {
        match self {
            OperatorConfig::None => Vec3::ZERO,
            OperatorConfig::Hand {
                stiffness,
                damping,
                path,
            } => {
                let (x, v) = path.at(input.t);
                *stiffness * (x - input.position) + *damping * (v - input.velocity)
            }
        }
    }
}

/// Moves `x` back into `workspace`, stopping the velocity components that pushed it out.
fn hard_stop(workspace: &Aabb, x: &mut Vec3, v: &mut Vec3) {
    let clamped = workspace.clamp(*x);
    for axis in 0..3 {
        if clamped[axis] != x[axis] {
            v[axis] = 0.0;
        }
    }
    *x = clamped;
}

fn substeps(dt: f64) -> (usize, f64) {
    let n = (dt / MAX_SUBSTEP).ceil().max(1.0) as usize;
    (n, dt / n as f64)
}

fn gaussian(rng: &mut ChaCha8Rng, sigma: f64) -> Vec3 {
    if sigma == 0.0 {
        return Vec3::ZERO;
    }
    // `sigma` is validated finite and positive, so Normal::new cannot fail here.
    let n = Normal::new(0.0, sigma).unwrap_or_else(|_| Normal::new(0.0, 1.0).expect("unit normal"));
    Vec3::new(n.sample(rng), n.sample(rng), n.sample(rng))
}

/// A handle: point mass with damping, in a box, pushed by the device and the operator's hand.
pub(crate) struct MasterModel {
    pub(crate) cfg: MasterConfig,
    pub(crate) operator: Box<dyn Operator>,
    pub(crate) t: f64,
    pub(crate) x: Vec3,
    pub(crate) v: Vec3,
    /// The force applied over the coming sample (N), already clamped.
    pub(crate) force: Vec3,
    /// The fingertip display's rendered force on the same hand (N), for the operator's percept.
    pub(crate) fingertip: Vec3,
}

impl MasterModel {
    pub(crate) fn new(cfg: MasterConfig) -> Self {
        let operator = Box::new(cfg.operator.clone());
        let x = cfg.start;
        MasterModel {
            cfg,
            operator,
            t: 0.0,
            x,
            v: Vec3::ZERO,
            force: Vec3::ZERO,
            fingertip: Vec3::ZERO,
        }
    }

    pub(crate) fn reset(&mut self) {
        self.t = 0.0;
        self.x = self.cfg.start;
        self.v = Vec3::ZERO;
        self.force = Vec3::ZERO;
    }

    pub(crate) fn step(&mut self, dt: f64) {
        let (n, h) = substeps(dt);
        for _ in 0..n {
            let hand = self.operator.hand_force(&HandInput {
                t: self.t,
                position: self.x,
                velocity: self.v,
                device_force: self.force,
                fingertip_force: self.fingertip,
            });
            let a = (self.force + hand - self.cfg.damping * self.v) / self.cfg.mass;
            self.v = flush_tiny(self.v + a * h);
            self.x = flush_tiny(self.x + self.v * h);
            hard_stop(&self.cfg.workspace, &mut self.x, &mut self.v);
            self.t += h;
        }
    }

    pub(crate) fn latch(&mut self, force: Vec3) {
        self.force = clamp_norm(force, self.cfg.max_force);
    }

    pub(crate) fn buttons(&self) -> u32 {
        self.cfg
            .buttons
            .iter()
            .filter(|b| self.t >= b.press && self.t < b.release)
            .fold(0, |acc, b| acc | (1 << b.button))
    }
}

/// What the slave's drive is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SlaveMode {
    /// Position loop on (target, velocity feed-forward).
    Position(Vec3, Vec3),
    /// Position loop holding the position latched when the hold began.
    Hold(Vec3),
    /// Force (current) mode.
    Force(Vec3),
}

/// A tool: a mass on a second-order position loop (or force-driven), touching an environment.
pub(crate) struct SlaveModel {
    pub(crate) cfg: SlaveConfig,
    pub(crate) environment: Box<dyn Environment>,
    pub(crate) t: f64,
    pub(crate) x: Vec3,
    pub(crate) v: Vec3,
    pub(crate) mode: SlaveMode,
    /// Force of the environment on the tool at the last substep (N), before sensor noise.
    pub(crate) contact: Vec3,
}

impl SlaveModel {
    pub(crate) fn new(cfg: SlaveConfig, environment: Box<dyn Environment>) -> Self {
        let x = cfg.start;
        SlaveModel {
            cfg,
            environment,
            t: 0.0,
            x,
            v: Vec3::ZERO,
            mode: SlaveMode::Hold(x),
            contact: Vec3::ZERO,
        }
    }

    pub(crate) fn reset(&mut self) {
        self.t = 0.0;
        self.x = self.cfg.start;
        self.v = Vec3::ZERO;
        self.mode = SlaveMode::Hold(self.x);
        self.contact = Vec3::ZERO;
        self.environment.reset();
    }

    fn drive_force(&self) -> Vec3 {
        let f = match self.mode {
            SlaveMode::Position(target, feed_forward) => self.position_loop(target, feed_forward),
            SlaveMode::Hold(target) => self.position_loop(target, Vec3::ZERO),
            SlaveMode::Force(f) => f,
        };
        clamp_norm(f, self.cfg.max_force)
    }

    fn position_loop(&self, target: Vec3, feed_forward: Vec3) -> Vec3 {
        let wn = std::f64::consts::TAU * self.cfg.bandwidth;
        let kp = self.cfg.mass * wn * wn;
        let kd = 2.0 * self.cfg.damping_ratio * wn * self.cfg.mass;
        kp * (target - self.x) + kd * (feed_forward - self.v)
    }

    pub(crate) fn step(&mut self, dt: f64) {
        let (n, h) = substeps(dt);
        for _ in 0..n {
            self.contact = self.environment.step(h, self.x, self.v);
            let a = (self.drive_force() + self.contact) / self.cfg.mass;
            self.v = flush_tiny(self.v + a * h);
            self.x = flush_tiny(self.x + self.v * h);
            hard_stop(&self.cfg.workspace, &mut self.x, &mut self.v);
            self.t += h;
        }
    }

    /// Holds the current position; a hold already in force keeps its position (repeated holds under
    /// a load must not creep).
    pub(crate) fn hold(&mut self) {
        if !matches!(self.mode, SlaveMode::Hold(_)) {
            self.mode = SlaveMode::Hold(self.x);
        }
    }

    pub(crate) fn measured_contact(&self, rng: &mut ChaCha8Rng) -> Vec3 {
        self.contact + gaussian(rng, self.cfg.sensor_noise)
    }
}

/// A fingertip display: the force limits of the platform, then a first-order actuator lag.
pub(crate) struct FingertipModel {
    pub(crate) cfg: FingertipConfig,
    pub(crate) t: f64,
    /// The force the actuators are producing (N).
    pub(crate) rendered: Vec3,
    /// The force they are heading for (N), after the limits.
    pub(crate) target: Vec3,
}

impl FingertipModel {
    pub(crate) fn new(cfg: FingertipConfig) -> Self {
        FingertipModel {
            cfg,
            t: 0.0,
            rendered: Vec3::ZERO,
            target: Vec3::ZERO,
        }
    }

    pub(crate) fn reset(&mut self) {
        self.t = 0.0;
        self.rendered = Vec3::ZERO;
        self.target = Vec3::ZERO;
    }

    /// What the platform can render of a desired force: it only pushes (normal `z >= 0`), it tilts at
    /// most `max_tilt_deg` (tangential part at most `z tan(tilt)`), and the norm is at most `max_force`.
    pub(crate) fn limit(&self, desired: Vec3) -> Vec3 {
        let normal = desired.z.max(0.0);
        let tangential = Vec3::new(desired.x, desired.y, 0.0);
        let max_tangential = normal * self.cfg.max_tilt_deg.to_radians().tan();
        let tangential = clamp_norm(tangential, max_tangential);
        clamp_norm(tangential + Vec3::Z * normal, self.cfg.max_force)
    }

    pub(crate) fn step(&mut self, dt: f64) {
        let tau = 1.0 / (std::f64::consts::TAU * self.cfg.bandwidth);
        let alpha = 1.0 - (-dt / tau).exp();
        self.rendered += alpha * (self.target - self.rendered);
        self.t += dt;
    }

    pub(crate) fn measured(&self, rng: &mut ChaCha8Rng) -> Vec3 {
        self.rendered + gaussian(rng, self.cfg.sensor_noise)
    }
}

/// A deterministic generator for a seed and a stream (one stream per device role).
pub(crate) fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}
