//! One side's energy books and passivity layer (docs/passivity.md), shared by the two halves of the
//! passivity pipeline and by the predictive master's energy bound.

use std::sync::Arc;

use crate::render::passivity::tank::{EnergyTank, TankProbe};
use crate::render::passivity::{Budget, Layer, WorkModel, gamma, guard, plan, tdpa};
use crate::render::{MasterContext, Outbox, post};
use crate::units::Vec3;

/// One side's energy books and passivity layer: the tank and its probe, the exact work accounting,
/// the external-force estimate, the budget and the layer's decision (the per-tick steps of
/// docs/passivity.md, the same on each side of the passivity pipeline, and the energy bound of the
/// predictive master).
#[derive(Debug)]
pub(crate) struct SideEnergy {
    tank: EnergyTank,
    tank_probe: Arc<TankProbe>,
    /// Position, velocity and applied force at the last tick.
    prev: Option<(Vec3, Vec3, Vec3)>,
    /// The work model of this tick (external force estimated from the last sample).
    model: WorkModel,
    /// False in mode C and without a passivity layer: the tank only keeps the books.
    enforced: bool,
    layer: Layer,
    beta: f64,
    h_min: f64,
}

/// The passivity layer's decision for one tick.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Decision {
    /// What of `tau_TL` may act.
    pub(crate) tau_pl: Vec3,
    /// gamma (two-layer) or the TDPA damping (N s/m).
    pub(crate) figure: f64,
    budget: Budget,
}

impl SideEnergy {
    /// Books on `tank` for a device of effective mass `mass` (kg); `enforced` false keeps the books
    /// only (the force passes unchanged).
    pub(crate) fn new(tank: EnergyTank, layer: Layer, enforced: bool, mass: f64) -> Self {
        SideEnergy {
            beta: tank.beta(),
            h_min: tank.floor(),
            tank,
            tank_probe: Arc::new(TankProbe::default()),
            prev: None,
            model: WorkModel {
                mass,
                dt: 1e-3,
                external: Vec3::ZERO,
            },
            enforced,
            layer,
        }
    }

    /// Whether the layer acts (else the tank only keeps the books).
    pub(crate) fn enforced(&self) -> bool {
        self.enforced
    }

    /// The tank's probe, published by [`Self::publish`].
    pub(crate) fn tank_probe(&self) -> Arc<TankProbe> {
        self.tank_probe.clone()
    }

    /// Takes in an energy packet (ignored when the tank only keeps the books).
    pub(crate) fn receive(&mut self, seq: u64, joules: f64) {
        if self.enforced {
            self.tank.receive(seq, joules);
        }
    }

    /// Pays the exact work of the force applied over the last sample, sends this tick's packet and
    /// estimates the external force from the last sample; `applied` is the force the device applies
    /// from this tick on. Returns the tank's energy.
    pub(crate) fn account(
        &mut self,
        x: Vec3,
        v: Vec3,
        applied: Vec3,
        t: f64,
        dt: f64,
        outbox: &mut Outbox,
    ) -> f64 {
        self.model.dt = dt;
        self.model.external = Vec3::ZERO;
        if let Some((x_prev, v_prev, f_prev)) = self.prev {
            self.tank.pay(f_prev.dot(x - x_prev));
            let external = (v - v_prev) * (self.model.mass / dt) - f_prev;
            if external.is_finite() {
                self.model.external = external;
            }
        }
        self.prev = Some((x, v, applied));
        if self.enforced
            && let Some(p) = self.tank.emit(t)
        {
            post(outbox, p);
        }
        self.tank.energy()
    }

    /// The passivity layer: what of `tau_tl` may act given the force `committed` for the current
    /// sample, with the budget it was decided against.
    pub(crate) fn limit(&self, tau_tl: Vec3, committed: Vec3, v: Vec3, h: f64) -> Decision {
        let budget = plan(committed, v, h, self.beta, self.h_min, &self.model);
        // A state that is not a number (never from a checked device) lets nothing pass, whichever
        // the layer.
        if self.enforced && !(budget.energy.is_finite() && budget.velocity.is_finite()) {
            return Decision {
                tau_pl: Vec3::ZERO,
                figure: 0.0,
                budget: Budget {
                    energy: 0.0,
                    velocity: Vec3::ZERO,
                },
            };
        }
        let (tau_pl, figure) = if !self.enforced {
            (tau_tl, 1.0)
        } else {
            match self.layer {
                Layer::TwoLayer => {
                    let g = gamma(tau_tl, &budget, &self.model);
                    (g * tau_tl, g)
                }
                // The controller acts on the balance predicted after the new force's work.
                Layer::Tdpa(c) => {
                    let e = budget.energy - self.model.work(tau_tl, budget.velocity);
                    tdpa::correct(&c, tau_tl, budget.velocity, e, self.model.dt)
                }
                Layer::Bypass => (tau_tl, 1.0),
            }
        };
        Decision {
            tau_pl,
            figure,
            budget,
        }
    }

    /// The force to command for `out` (the layer's `tau_pl` plus any force of the side's own, such as
    /// the tank-level controller), given the safety layer the master's force goes through: what it
    /// would apply and what it let through last (see [`guard`]). The allowance is the budget, or the
    /// work of what the layer itself approved when that is larger (TDPA's capped damping), never
    /// more for the extra force.
    pub(crate) fn command(&self, ctx: &MasterContext<'_>, out: Vec3, d: &Decision) -> Vec3 {
        if !self.enforced {
            return out;
        }
        let last = ctx.safety.map_or(ctx.master.force, |s| s.last());
        let allowed = d
            .budget
            .energy
            .max(self.model.work(d.tau_pl, d.budget.velocity));
        guard(
            out,
            ctx.applied_force(out),
            last,
            allowed,
            &d.budget,
            &self.model,
        )
    }

    /// Predicted velocity at the start of the sample the decided force acts in (m/s).
    pub(crate) fn velocity_ahead(d: &Decision) -> Vec3 {
        d.budget.velocity
    }

    /// Publishes the tank for other threads. `[servo]`
    pub(crate) fn publish(&self) {
        self.tank_probe.publish(&self.tank);
    }

    pub(crate) fn aux_names(&self) -> &'static str {
        if matches!(self.layer, Layer::Tdpa(_)) {
            "tdpa_damping"
        } else {
            "gamma"
        }
    }
}
