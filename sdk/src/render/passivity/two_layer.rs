//! The two halves of the passivity pipeline. See the [module docs](super).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::SlaveCommand;
use crate::channel::Message;
use crate::error::Result;
use crate::render::passivity::tank::{EnergyTank, TankProbe};
use crate::render::passivity::{Feedback, Layer, PassivityConfig, plan, tdpa};
use crate::render::{MasterContext, MasterHalf, Outbox, SlaveContext, SlaveHalf, post};
use crate::units::Vec3;

/// The forces of one tick of a half, published for tests and displays (no locks).
#[derive(Debug, Default)]
pub struct SplitProbe {
    slots: [AtomicU64; 12],
}

/// One tick's force split (N): transparency layer, passivity layer, tank-level controller, cut.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Split {
    /// The transparency layer's force.
    pub tau_tl: Vec3,
    /// What the passivity layer let through.
    pub tau_pl: Vec3,
    /// The tank-level controller's force (master only).
    pub tau_tlc: Vec3,
    /// The cut, `tau_tl - tau_pl` (master: what goes to the fingertip).
    pub tau_c: Vec3,
}

impl SplitProbe {
    fn publish(&self, s: &Split) {
        let vals = [s.tau_tl, s.tau_pl, s.tau_tlc, s.tau_c];
        for (i, v) in vals.iter().enumerate() {
            for (j, x) in v.to_array().into_iter().enumerate() {
                self.slots[3 * i + j].store(x.to_bits(), Ordering::Relaxed);
            }
        }
    }

    /// The last published split.
    pub fn read(&self) -> Split {
        let v = |i: usize| {
            Vec3::from_array(
                [0, 1, 2].map(|j| f64::from_bits(self.slots[3 * i + j].load(Ordering::Relaxed))),
            )
        };
        Split {
            tau_tl: v(0),
            tau_pl: v(1),
            tau_tlc: v(2),
            tau_c: v(3),
        }
    }
}

/// What both halves share: the tank and its probes, the exact work accounting, and the passivity
/// layer (DESIGN 8.1 steps 1-4 and 6 are the same on each side).
#[derive(Debug)]
struct SideEnergy {
    tank: EnergyTank,
    tank_probe: Arc<TankProbe>,
    split_probe: Arc<SplitProbe>,
    /// Position and applied force at the last tick.
    prev: Option<(Vec3, Vec3)>,
    /// False in mode C and without a passivity layer: the tank only keeps the books.
    uses_tank: bool,
    layer: Layer,
    mass: f64,
}

impl SideEnergy {
    fn new(cfg: &PassivityConfig, initial: f64, mass: f64) -> Result<Self> {
        Ok(SideEnergy {
            tank: EnergyTank::new(initial, cfg.beta, cfg.tank_max)?,
            tank_probe: Arc::new(TankProbe::default()),
            split_probe: Arc::new(SplitProbe::default()),
            prev: None,
            uses_tank: cfg.feedback != Feedback::C && !matches!(cfg.layer, Layer::Bypass),
            layer: cfg.layer,
            mass,
        })
    }

    /// Takes in an energy packet (ignored when the tank only keeps the books).
    fn receive(&mut self, seq: u64, joules: f64) {
        if self.uses_tank {
            self.tank.receive(seq, joules);
        }
    }

    /// Pays the exact work of the force applied over the last sample and sends this tick's packet;
    /// `applied` is the force the device applies from this tick on. Returns the tank's energy.
    fn account(&mut self, x: Vec3, applied: Vec3, t: f64, outbox: &mut Outbox) -> f64 {
        if let Some((x_prev, f_prev)) = self.prev {
            self.tank.pay(f_prev.dot(x - x_prev));
        }
        self.prev = Some((x, applied));
        if self.uses_tank
            && let Some(p) = self.tank.emit(t)
        {
            post(outbox, p);
        }
        self.tank.energy()
    }

    /// The passivity layer: what of `tau_tl` may act, and the layer's figure (gamma, or the TDPA
    /// damping), given the force `committed` for the current sample.
    fn limit(&self, tau_tl: Vec3, committed: Vec3, v: Vec3, h: f64, dt: f64) -> (Vec3, f64) {
        if !self.uses_tank {
            return (tau_tl, 1.0);
        }
        let (g, h_left) = plan(tau_tl, committed, v, h, dt, self.mass);
        match self.layer {
            Layer::TwoLayer => (g * tau_tl, g),
            Layer::Tdpa(c) => tdpa::correct(&c, tau_tl, v, h_left, dt),
            Layer::Bypass => (tau_tl, 1.0),
        }
    }

    fn publish(&self, split: &Split) {
        self.tank_probe.publish(&self.tank);
        self.split_probe.publish(split);
    }

    fn aux_names(&self) -> &'static str {
        if matches!(self.layer, Layer::Tdpa(_)) {
            "tdpa_damping"
        } else {
            "gamma"
        }
    }
}

/// The master half: renders the delayed slave force through the passivity layer and sends the cut to
/// the fingertip display.
#[derive(Debug)]
pub struct PassivityMaster {
    cfg: PassivityConfig,
    side: SideEnergy,
    feedback: Vec3,
}

impl PassivityMaster {
    /// The master half for `cfg`.
    pub fn new(cfg: PassivityConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(PassivityMaster {
            side: SideEnergy::new(&cfg, cfg.master_tank, cfg.master_mass)?,
            cfg,
            feedback: Vec3::ZERO,
        })
    }

    /// The master tank, published every tick.
    pub fn tank_probe(&self) -> Arc<TankProbe> {
        self.side.tank_probe.clone()
    }

    /// The force split, published every tick.
    pub fn split_probe(&self) -> Arc<SplitProbe> {
        self.side.split_probe.clone()
    }
}

impl MasterHalf for PassivityMaster {
    fn tick(&mut self, ctx: &mut MasterContext<'_>) {
        for m in ctx.inbox {
            match *m {
                Message::SlaveState { force, .. } => {
                    self.feedback = self.cfg.map.force_to_master(force)
                }
                Message::Energy { seq, joules, .. } => self.side.receive(seq, joules),
                _ => {}
            }
        }
        let (x, v) = (ctx.master.position, ctx.master.velocity);
        let h = self.side.account(x, ctx.master.force, ctx.t, ctx.outbox);
        let tau_tl = self.feedback;
        let mut split = Split {
            tau_tl,
            ..Default::default()
        };
        let mut scale = 1.0;
        if self.cfg.feedback == Feedback::C {
            split.tau_c = tau_tl;
        } else {
            (split.tau_pl, scale) = self.side.limit(tau_tl, ctx.master.force, v, h, ctx.dt);
            if self.side.uses_tank && h < self.cfg.tank_desired {
                split.tau_tlc = -self.cfg.alpha * (self.cfg.tank_desired - h) * v;
            }
            split.tau_c = tau_tl - split.tau_pl;
            ctx.force = split.tau_pl + split.tau_tlc;
        }
        let mut clipped = 0.0;
        if self.cfg.feedback != Feedback::K {
            let (render, clip) = self.cfg.cutaneous.map(split.tau_c);
            ctx.fingertip_force = render;
            clipped = clip.length();
        }
        post(
            ctx.outbox,
            Message::MasterState {
                t: ctx.t,
                position: x,
                velocity: v,
            },
        );
        ctx.aux = [h, scale, split.tau_c.length(), clipped];
        self.side.publish(&split);
    }

    fn aux_names(&self) -> [&'static str; 4] {
        [
            "tank_energy",
            self.side.aux_names(),
            "tau_c_norm",
            "tau_c_clipped",
        ]
    }
}

/// The slave half: a force-position transparency layer (PD on the delayed master position) through
/// the passivity layer; the slave is force-driven.
#[derive(Debug)]
pub struct PassivitySlave {
    cfg: PassivityConfig,
    side: SideEnergy,
    target: Option<(Vec3, Vec3)>,
}

impl PassivitySlave {
    /// The slave half for `cfg`.
    pub fn new(cfg: PassivityConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(PassivitySlave {
            side: SideEnergy::new(&cfg, cfg.slave_tank, cfg.slave_mass)?,
            cfg,
            target: None,
        })
    }

    /// The slave tank, published every tick.
    pub fn tank_probe(&self) -> Arc<TankProbe> {
        self.side.tank_probe.clone()
    }

    /// The force split, published every tick.
    pub fn split_probe(&self) -> Arc<SplitProbe> {
        self.side.split_probe.clone()
    }
}

impl SlaveHalf for PassivitySlave {
    fn tick(&mut self, ctx: &mut SlaveContext<'_>) {
        for m in ctx.inbox {
            match *m {
                Message::MasterState {
                    position, velocity, ..
                } => {
                    self.target = Some((
                        self.cfg.map.position_to_slave(position),
                        self.cfg.map.velocity_to_slave(velocity),
                    ));
                }
                Message::Energy { seq, joules, .. } => self.side.receive(seq, joules),
                _ => {}
            }
        }
        let (x, v) = (ctx.slave.position, ctx.slave.velocity);
        // The slave is force-driven: the applied force is the command the device got. While the
        // safety layer holds it, its own position loop acts and no work is charged here.
        let applied = match ctx.applied {
            SlaveCommand::Force(f) => f,
            _ => Vec3::ZERO,
        };
        let h = self.side.account(x, applied, ctx.t, ctx.outbox);
        let mut split = Split::default();
        let mut scale = 1.0;
        match self.target {
            None => ctx.command = SlaveCommand::Hold,
            Some((xt, vt)) => {
                split.tau_tl = self.cfg.kp * (xt - x) + self.cfg.kd * (vt - v);
                (split.tau_pl, scale) = self.side.limit(split.tau_tl, applied, v, h, ctx.dt);
                split.tau_c = split.tau_tl - split.tau_pl;
                ctx.command = SlaveCommand::Force(split.tau_pl);
            }
        }
        post(
            ctx.outbox,
            Message::SlaveState {
                t: ctx.t,
                position: x,
                velocity: v,
                force: ctx.slave.contact_force,
            },
        );
        ctx.aux = [h, scale, split.tau_tl.length(), 0.0];
        self.side.publish(&split);
    }

    fn aux_names(&self) -> [&'static str; 4] {
        ["tank_energy", self.side.aux_names(), "tau_tl_norm", ""]
    }
}
