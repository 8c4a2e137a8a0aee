//! The predictive pipeline (Batty et al., Sensors 2022; docs/predictive.md): the slave estimates a
//! contact model online and sends its parameters; the master renders the model at its own position
//! and velocity every tick, so the channel delay is out of the force loop.
//!
//! - Slave half ([`PredictiveSlave`]): follows the delayed master position like
//!   [`DirectSlave`]; filters its own position and measured force (5 Hz Butterworth; the velocity is
//!   the difference of the filtered position, so all three carry the same lag),
//!   latches the contact point when the filtered force first exceeds 0.05 N, updates an EWRLS
//!   estimate of a [`KelvinVoigt`] or [`HuntCrossley`] model on every sample that passes the gate
//!   (indentation > 0.1 mm and force > 0.1 N), and sends every tick a `SlaveState` and a
//!   `Message::Model` (parameters in SI, the accepted-update count, the contact point).
//! - Master half ([`PredictiveMaster`]): renders `F = K x^n + B x^n v` (Kelvin-Voigt: `K x + B v`)
//!   at `x = `the master's indentation past the contact point and `v = `its 5 Hz-filtered velocity,
//!   clipped to `[0, F_max]`; zero out of contact. Until the estimator has had `2 / (1 - lambda)`
//!   accepted updates (400 at lambda = 0.995) it renders the [`SpringAdaptorMaster`] instead (safe
//!   start).
//!
//! 1-DoF along a contact normal (default +z, the direction the environment pushes the tool).
//!
//! ```
//! use haptix::render::predictive::{
//!     HuntCrossleySlave, PredictiveMaster, PredictiveMasterConfig, EstimatorConfig,
//! };
//! use haptix::FrameMap;
//! let dt = 1.0 / 200.0;
//! let slave = HuntCrossleySlave::new(FrameMap::IDENTITY, EstimatorConfig::default(), dt)?;
//! let master = PredictiveMaster::new(PredictiveMasterConfig::default(), dt)?;
//! assert_eq!(master.safe_start_updates(), 400);
//! # let _ = slave;
//! # Ok::<(), haptix::Error>(())
//! ```

use crate::channel::Message;
use crate::error::{Error, Result};
use crate::frame::FrameMap;
use crate::render::direct::DirectSlave;
use crate::render::filter::LowPass;
use crate::render::{MasterContext, MasterHalf, SlaveContext, SlaveHalf, post};
use crate::units::{Vec3, clamp_norm};

pub mod baselines;
pub mod ewrls;
pub mod models;

pub use baselines::{SpringAdaptorConfig, SpringAdaptorMaster};
pub use ewrls::{Ewrls, EwrlsConfig, Forgetting};
pub use models::{
    Contact, ContactLatch, ContactModel, Estimator, EstimatorConfig, EstimatorStep, HuntCrossley,
    HuntCrossleyEstimator, KelvinVoigt, KelvinVoigtEstimator, LatchEvent, ModelKind, ModelParams,
};

/// Bit of `Message::Model::kind` set while the slave has a latched contact point; the low byte is
/// [`ModelKind::id`].
///
/// cbindgen:ignore
pub const MODEL_IN_CONTACT: u32 = 0x100;

/// The slave half of the predictive pipeline, estimating model `M`.
#[derive(Debug, Clone)]
pub struct PredictiveSlave<M: ContactModel<N>, const N: usize> {
    follow: DirectSlave,
    estimator: Estimator<M, N>,
}

/// The slave half with the Kelvin-Voigt model.
pub type KelvinVoigtSlave = PredictiveSlave<KelvinVoigt, 2>;
/// The slave half with the Hunt-Crossley model.
pub type HuntCrossleySlave = PredictiveSlave<HuntCrossley, 3>;

impl<M: ContactModel<N> + Default, const N: usize> PredictiveSlave<M, N> {
    /// With the map from master workspace to slave workspace, the estimator's settings and the
    /// loop's period `dt` (s).
    pub fn new(map: FrameMap, config: EstimatorConfig, dt: f64) -> Result<Self> {
        Ok(PredictiveSlave {
            follow: DirectSlave::new(map),
            estimator: Estimator::new(config, dt)?,
        })
    }
}

impl<M: ContactModel<N>, const N: usize> PredictiveSlave<M, N> {
    /// The estimator.
    pub fn estimator(&self) -> &Estimator<M, N> {
        &self.estimator
    }
}

impl<M: ContactModel<N>, const N: usize> SlaveHalf for PredictiveSlave<M, N> {
    fn tick(&mut self, ctx: &mut SlaveContext<'_>) {
        self.follow.tick(ctx);
        let s = self
            .estimator
            .step(ctx.t, ctx.dt, ctx.slave.position, ctx.slave.contact_force);
        let p = self.estimator.params();
        let (flag, contact) = match self.estimator.contact() {
            Some(c) => (MODEL_IN_CONTACT, c.point),
            None => (0, Vec3::ZERO),
        };
        post(
            ctx.outbox,
            Message::Model {
                t: ctx.t,
                kind: M::KIND.id() | flag,
                params: p.to_message(self.estimator.updates()),
                contact,
            },
        );
        ctx.aux = [p.stiffness, p.damping, p.exponent, s.depth];
    }

    fn aux_names(&self) -> [&'static str; 4] {
        ["stiffness", "damping", "exponent", "depth"]
    }
}

/// Settings of a [`PredictiveMaster`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictiveMasterConfig {
    /// The spring adaptor of the safe start; its `map`, `normal`, `max_force` and `cutoff_hz` are
    /// also the predictive renderer's.
    pub adaptor: SpringAdaptorConfig,
    /// The slave estimator's forgetting factor: the safe start lasts `2 / (1 - lambda)` accepted
    /// updates. Default 0.995.
    pub lambda: f64,
    /// Whether to render the spring adaptor until the estimate has settled. Default true.
    pub safe_start: bool,
}

impl Default for PredictiveMasterConfig {
    fn default() -> Self {
        PredictiveMasterConfig {
            adaptor: SpringAdaptorConfig::default(),
            lambda: 0.995,
            safe_start: true,
        }
    }
}

/// What the master half rendered in a tick (recorded as `aux0`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RenderMode {
    /// Zero force: no contact point latched (after the safe start).
    Free = 0,
    /// The spring-based adaptor (safe start).
    SafeStart = 1,
    /// The estimated model.
    Model = 2,
}

/// The master half of the predictive pipeline (either model: the kind travels in the messages).
#[derive(Debug, Clone, Copy)]
pub struct PredictiveMaster {
    config: PredictiveMasterConfig,
    normal: Vec3,
    adaptor: SpringAdaptorMaster,
    velocity: LowPass<Vec3>,
    model: Option<ModelParams>,
    contact: Option<Vec3>,
    updates: u64,
    safe_start_updates: u64,
    mode: RenderMode,
}

impl PredictiveMaster {
    /// A master half for a loop of period `dt` (s).
    pub fn new(config: PredictiveMasterConfig, dt: f64) -> Result<Self> {
        if !(config.lambda.is_finite() && config.lambda > 0.0 && config.lambda < 1.0) {
            return Err(Error::invalid(format!(
                "predictive master: lambda must be in (0, 1), got {}",
                config.lambda
            )));
        }
        let adaptor = SpringAdaptorMaster::new(config.adaptor, dt)?;
        // 2 / (1 - lambda), robust to the round-off of 1 - lambda (400 at 0.995, not 401).
        let safe = (2.0 / (1.0 - config.lambda) - 1e-6).ceil() as u64;
        Ok(PredictiveMaster {
            normal: config.adaptor.normal.normalize(),
            adaptor,
            velocity: LowPass::butterworth(config.adaptor.cutoff_hz, dt)?,
            model: None,
            contact: None,
            updates: 0,
            safe_start_updates: if config.safe_start { safe } else { 0 },
            mode: RenderMode::SafeStart,
            config,
        })
    }

    /// Accepted estimator updates after which the model is rendered.
    pub fn safe_start_updates(&self) -> u64 {
        self.safe_start_updates
    }

    /// The latest parameters received.
    pub fn model(&self) -> Option<&ModelParams> {
        self.model.as_ref()
    }

    /// The latest contact point received (slave frame, m), while the slave is in contact.
    pub fn contact(&self) -> Option<Vec3> {
        self.contact
    }

    /// What the last tick rendered.
    pub fn mode(&self) -> RenderMode {
        self.mode
    }
}

impl MasterHalf for PredictiveMaster {
    fn tick(&mut self, ctx: &mut MasterContext<'_>) {
        let adaptor = self
            .adaptor
            .feedback(ctx.t, ctx.dt, ctx.inbox, ctx.master.position);
        for m in ctx.inbox {
            if let Message::Model {
                kind,
                params,
                contact,
                ..
            } = *m
                && let Some((p, updates)) = ModelParams::from_message(kind, &params)
            {
                self.model = Some(p);
                self.updates = updates;
                self.contact = (kind & MODEL_IN_CONTACT != 0).then_some(contact);
            }
        }
        let _ = self.velocity.set_dt(ctx.dt);
        let v = self.velocity.step(ctx.master.velocity);
        let map = self.config.adaptor.map;
        let max = self.config.adaptor.max_force;
        let n = self.normal;
        let mut depth = 0.0;
        let mut rendered = 0.0;
        if self.updates < self.safe_start_updates {
            self.mode = RenderMode::SafeStart;
            ctx.force = adaptor;
        } else if let (Some(p), Some(c)) = (self.model, self.contact) {
            self.mode = RenderMode::Model;
            depth = -(map.position_to_slave(ctx.master.position) - c).dot(n);
            let rate = -map.velocity_to_slave(v).dot(n);
            let f = p.force(depth, rate);
            // NaN (a hostile message) renders nothing.
            rendered = if f > 0.0 { f.min(max) } else { 0.0 };
            ctx.force = clamp_norm(map.force_to_master(n * rendered), max);
        } else {
            self.mode = RenderMode::Free;
            ctx.force = Vec3::ZERO;
        }
        ctx.aux = [self.mode as u8 as f64, depth, rendered, self.adaptor.k1()];
        post(
            ctx.outbox,
            Message::MasterState {
                t: ctx.t,
                position: ctx.master.position,
                velocity: ctx.master.velocity,
            },
        );
    }

    fn aux_names(&self) -> [&'static str; 4] {
        ["mode", "depth", "model_force", "k1"]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::MasterState;
    use crate::render::Outbox;

    fn model_message(updates: f64, in_contact: bool, k: f64) -> Message {
        Message::Model {
            t: 0.0,
            kind: ModelKind::HuntCrossley.id() | if in_contact { MODEL_IN_CONTACT } else { 0 },
            params: [k, 30.0 * k, 1.5, updates],
            contact: Vec3::new(0.0, 0.0, -0.002),
        }
    }

    fn tick(m: &mut PredictiveMaster, z: f64, vz: f64, inbox: &[Message]) -> (Vec3, [f64; 4]) {
        let master = MasterState {
            position: Vec3::new(0.0, 0.0, z),
            velocity: Vec3::new(0.0, 0.0, vz),
            ..Default::default()
        };
        let mut outbox = Outbox::new();
        let mut ctx = MasterContext {
            t: 0.0,
            dt: 5e-3,
            master: &master,
            cutaneous: None,
            inbox,
            outbox: &mut outbox,
            force: Vec3::ZERO,
            fingertip_force: Vec3::ZERO,
            aux: [0.0; 4],
            safety: None,
        };
        m.tick(&mut ctx);
        let out = (ctx.force, ctx.aux);
        assert_eq!(outbox.len(), 1);
        out
    }

    #[test]
    fn renders_the_model_at_its_own_kinematics_after_the_safe_start() {
        let mut m = PredictiveMaster::new(PredictiveMasterConfig::default(), 5e-3).unwrap();
        assert_eq!(m.safe_start_updates(), 400);
        let k = 0.1 * 1000f64.powf(1.5); // 0.1 N/mm^1.5
        // 399 updates: still the spring adaptor, which has no slave state yet: zero.
        let (f, aux) = tick(&mut m, -0.006, 0.0, &[model_message(399.0, true, k)]);
        assert_eq!((f, aux[0]), (Vec3::ZERO, 1.0));
        // 400: the model at the master's own depth past the contact point, 4 mm: 0.1 * 4^1.5 N.
        let (f, aux) = tick(&mut m, -0.006, 0.0, &[model_message(400.0, true, k)]);
        assert_eq!(aux[0], 2.0);
        assert!((aux[1] - 0.004).abs() < 1e-12);
        assert!((f.z - 0.1 * 4f64.powf(1.5)).abs() < 1e-9, "{f}");
        // Clipped to F_max = 3 N (12 mm would be 4.2 N), never negative, zero above the contact.
        let (f, _) = tick(&mut m, -0.014, 0.0, &[]);
        assert!((f.z - 3.0).abs() < 1e-12);
        let (f, _) = tick(&mut m, 0.01, 0.0, &[]);
        assert_eq!(f, Vec3::ZERO);
        // Out of contact at the slave: zero, whatever the master's depth.
        let (f, aux) = tick(&mut m, -0.006, 0.0, &[model_message(900.0, false, k)]);
        assert_eq!((f, aux[0]), (Vec3::ZERO, 0.0));
        // A hostile message is ignored.
        let mut bad = model_message(900.0, true, f64::NAN);
        let (f, _) = tick(&mut m, -0.006, 0.0, &[bad]);
        assert_eq!(f, Vec3::ZERO);
        if let Message::Model { kind, .. } = &mut bad {
            *kind = 77;
        }
        assert_eq!(tick(&mut m, -0.006, 0.0, &[bad]).0, Vec3::ZERO);
    }

    #[test]
    fn velocity_is_filtered_at_5_hz() {
        let mut m = PredictiveMaster::new(PredictiveMasterConfig::default(), 5e-3).unwrap();
        let k = 0.1 * 1000f64.powf(1.5);
        // Moving deeper at 10 mm/s for a long time: the filtered velocity is the true one.
        let mut f = Vec3::ZERO;
        for _ in 0..400 {
            f = tick(&mut m, -0.006, -0.01, &[model_message(1000.0, true, k)]).0;
        }
        // F = K x^n (1 + (B/K) v), B/K = 0.03 s/mm = 30 s/m, v = 0.01 m/s.
        let expected = 0.1 * 4f64.powf(1.5) * (1.0 + 30.0 * 0.01);
        assert!((f.z - expected).abs() < 1e-9, "{} vs {expected}", f.z);
        // A velocity step is not passed at once.
        let f2 = tick(&mut m, -0.006, 0.0, &[]).0;
        assert!(f2.z > 0.9 * expected && f2.z < expected);
    }
}
