//! The two-layer passivity pipeline (Franken et al., IEEE T-RO 2011) with cutaneous compensation
//! (docs/passivity.md), and TDPA as an alternative passivity layer.
//!
//! Each side runs, every tick:
//! 1. the **energy accounting**: pay the exact work of the force applied over the last sample into
//!    the side's tank, take in the energy packets that arrived, send `beta` of the tank to the other
//!    side;
//! 2. the **transparency layer** (force-position): master `tau_TL,m` = the delayed measured slave
//!    contact force; slave `tau_TL,s = K_p (x_m(k-d) - x_s) + K_d (v_m(k-d) - v_s)`;
//! 3. the **passivity layer**: over the command latency ([`plan`]: the force decided now acts from
//!    the next exchange on), with the work predicted by [`WorkModel`] (effective mass plus an
//!    external force estimated from the last sample), scale `tau_TL` by [`gamma`] to the tank's budget
//!    above its floor (two-layer), or add TDPA damping when the balance predicted after the new force
//!    is negative (TDPA); then make the force the safety layer will really apply agree with the
//!    books ([`guard`]);
//! 4. on the master, the **tank-level controller** `tau_TLC = -alpha (H_D - H_m) v_m` while
//!    `H_m < H_D`, and the **cutaneous compensation** `tau_C = tau_TL,m - tau_PL,m`, mapped to the
//!    fingertip frame, push-only, for the fingertip display.
//!
//! Feedback modes: `K` kinesthetic only (tau_C discarded), `C` cutaneous only (no force on the master,
//! the loop is open, no passivity layer on either side, `tau_C = tau_TL,m`), `KC` both.
//!
//! Sign convention: the slave's `contact_force` is the force the environment exerts on the tool, so the
//! master renders it as it is (the operator feels the tissue push back). Forces on each side are the
//! forces its device applies; positive work empties that side's tank.
//!
//! Results depend on `K_p`, `K_d` and the tank sizes: say so wherever results are shown.

use crate::error::{Error, Result};
use crate::frame::FrameMap;
use crate::units::Rotation;

pub mod cutaneous;
pub(crate) mod energy;
pub mod tank;
pub mod tdpa;
mod two_layer;

pub use cutaneous::CutaneousMap;
pub use tank::{EnergyTank, TankProbe, TankTotals};
pub use tdpa::{TdpaConfig, TdpaObserver};
pub use two_layer::{PassivityMaster, PassivitySlave, Split, SplitProbe};

/// What the operator feels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feedback {
    /// Kinesthetic only: the force the passivity layer cuts off is discarded.
    K,
    /// Cutaneous only: no force on the master; the whole transparency-layer force goes to the
    /// fingertip display.
    C,
    /// Both: the passivity layer's cut goes to the fingertip display.
    KC,
}

impl Feedback {
    /// "K", "C" or "KC".
    pub fn name(self) -> &'static str {
        match self {
            Feedback::K => "K",
            Feedback::C => "C",
            Feedback::KC => "KC",
        }
    }
}

/// Which passivity layer runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Layer {
    /// Energy tanks with the scaling law [`gamma`].
    TwoLayer,
    /// Energy tanks as TDPA observers with the damping controller of [`tdpa`].
    Tdpa(TdpaConfig),
    /// None: the transparency layer's force goes straight through (for showing what the layer
    /// prevents; never for a real device).
    Bypass,
}

/// Parameters of the passivity pipeline. Defaults as in docs/passivity.md.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassivityConfig {
    /// Feedback mode. Default KC.
    pub feedback: Feedback,
    /// Passivity layer. Default two-layer.
    pub layer: Layer,
    /// Fraction of a tank sent per tick. Default 0.1.
    pub beta: f64,
    /// Initial master tank (J). Default 10 mJ.
    pub master_tank: f64,
    /// Initial slave tank (J). Default 10 mJ.
    pub slave_tank: f64,
    /// Tank ceiling (J), on every path energy enters a tank (packets and harvested work). Default
    /// 50 mJ.
    pub tank_max: Option<f64>,
    /// Floor of each tank, `H_min` (J): a tank never sends energy below it, and the passivity layer
    /// plans so that the tank still holds it after the next sample; the work prediction's error
    /// (the device is not exactly a point mass under a held force) is paid from it. Default 0.5 mJ.
    pub tank_min: f64,
    /// Master tank level the tank-level controller restores (J). Default 5 mJ.
    pub tank_desired: f64,
    /// Gain of the tank-level controller (N s/m per J). Default 200 (at most 1 N s/m at an empty
    /// master tank).
    pub alpha: f64,
    /// Effective mass of the master for the work prediction (kg). Default 0.2.
    pub master_mass: f64,
    /// Effective mass of the slave for the work prediction (kg). Default 0.2 (the virtual needle).
    pub slave_mass: f64,
    /// Slave position gain K_p (N/m). Default 1000.
    pub kp: f64,
    /// Slave velocity gain K_d (N s/m). Default 20.
    pub kd: f64,
    /// Master workspace to slave workspace.
    pub map: FrameMap,
    /// Master frame to fingertip frame, for the cutaneous force.
    pub cutaneous: CutaneousMap,
}

impl Default for PassivityConfig {
    fn default() -> Self {
        PassivityConfig {
            feedback: Feedback::KC,
            layer: Layer::TwoLayer,
            beta: 0.1,
            master_tank: 0.010,
            slave_tank: 0.010,
            tank_max: Some(0.050),
            tank_min: 0.0005,
            tank_desired: 0.005,
            alpha: 200.0,
            master_mass: 0.2,
            slave_mass: 0.2,
            kp: 1000.0,
            kd: 20.0,
            map: FrameMap::IDENTITY,
            cutaneous: CutaneousMap::default(),
        }
    }
}

impl PassivityConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(format!(
                    "passivity: {n} must be finite and > 0, got {v}"
                )))
            }
        };
        let nonneg = |n: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(format!(
                    "passivity: {n} must be finite and >= 0, got {v}"
                )))
            }
        };
        nonneg("master_tank", self.master_tank)?;
        nonneg("slave_tank", self.slave_tank)?;
        nonneg("tank_desired", self.tank_desired)?;
        nonneg("tank_min", self.tank_min)?;
        nonneg("alpha", self.alpha)?;
        nonneg("kp", self.kp)?;
        nonneg("kd", self.kd)?;
        pos("master_mass", self.master_mass)?;
        pos("slave_mass", self.slave_mass)?;
        if !(self.beta.is_finite() && self.beta > 0.0 && self.beta <= 1.0) {
            return Err(Error::invalid(format!(
                "passivity: beta must be in (0, 1], got {}",
                self.beta
            )));
        }
        if let Some(m) = self.tank_max
            && !(m.is_finite() && m >= self.master_tank.max(self.slave_tank).max(self.tank_min))
        {
            return Err(Error::invalid(
                "passivity: tank_max must be finite and >= both initial tanks and tank_min",
            ));
        }
        if let Layer::Tdpa(t) = self.layer {
            nonneg("tdpa.v_min", t.v_min)?;
            nonneg("tdpa.a_max", t.a_max)?;
        }
        Ok(())
    }

    /// The two halves for this configuration.
    pub fn halves(&self) -> Result<(PassivityMaster, PassivitySlave)> {
        self.validate()?;
        Ok((PassivityMaster::new(*self)?, PassivitySlave::new(*self)?))
    }
}

/// The work model of the passivity layer: one side's device as its effective mass `m`, moved by the
/// force `F` it applies and by an external force `F_ext` (the operator's hand on a master, the
/// environment on a slave). Over a sample of `Ts` that starts at velocity `v`, a held force does the
/// work `W(F) = F . (v Ts + (F + F_ext) Ts^2 / (2 m))` (J; positive empties the tank).
///
/// `F_ext` is estimated from the last sample's measured velocity change,
/// `F_ext = m (v(k) - v(k-1)) / Ts - F(k-1)`: without it the prediction treats the device as a free
/// mass, over-reserving while the hand balances the force and under-predicting while the hand pushes
/// along it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkModel {
    /// Effective mass (kg).
    pub mass: f64,
    /// Sample period (s).
    pub dt: f64,
    /// Estimated external force (N).
    pub external: crate::Vec3,
}

impl WorkModel {
    /// Predicted work of the force `f` held over one sample starting at velocity `v` (J).
    #[inline]
    pub fn work(&self, f: crate::Vec3, v: crate::Vec3) -> f64 {
        let dt = self.dt;
        f.dot(v * dt + (f + self.external) * (dt * dt / (2.0 * self.mass)))
    }

    /// Velocity at the end of a sample of the force `f` starting at velocity `v` (m/s).
    #[inline]
    pub fn velocity_after(&self, f: crate::Vec3, v: crate::Vec3) -> crate::Vec3 {
        v + (f + self.external) * (self.dt / self.mass)
    }
}

/// What the passivity layer may spend on the force it decides now (docs/passivity.md, step 3, over the command
/// latency). See [`plan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// Energy the new force may take over its sample (J); `<= 0`: nothing.
    pub energy: f64,
    /// Predicted velocity at the start of the new force's sample (m/s).
    pub velocity: crate::Vec3,
}

/// The budget of the new force. A force decided at tick k is applied from the next exchange on, so
/// before it acts the tank pays the force `committed` for the current sample (`W_c`, reserved when
/// positive) and sends `beta` of what it then holds above its floor `h_min` to the other side. What
/// the new force may take and leave the tank at its floor: `(1 - beta) (H - max(W_c, 0) - H_min)`,
/// starting from the velocity the committed force leads to.
#[inline]
pub fn plan(
    committed: crate::Vec3,
    velocity: crate::Vec3,
    h: f64,
    beta: f64,
    h_min: f64,
    model: &WorkModel,
) -> Budget {
    let w_committed = model.work(committed, velocity).max(0.0);
    Budget {
        energy: (1.0 - beta) * (h - w_committed - h_min),
        velocity: model.velocity_after(committed, velocity),
    }
}

/// The scaling factor of the two-layer passivity layer (docs/passivity.md, step 3): 0 when the budget is spent,
/// `min(1, E / W)` when the force would take `W > 0` J over its sample, 1 when it would put energy
/// in. Because `W(s F) <= s W(F)` for `s` in [0, 1] when `W(F) > 0` (the quadratic term is never
/// negative), the scaled force never takes more than the budget.
#[inline]
pub fn gamma(tau: crate::Vec3, budget: &Budget, model: &WorkModel) -> f64 {
    // A budget or a prediction that is not a number lets nothing pass.
    if budget.energy.is_nan() || budget.energy <= 0.0 {
        return 0.0;
    }
    let w = model.work(tau, budget.velocity);
    if w.is_nan() {
        0.0
    } else if w > 0.0 {
        (budget.energy / w).min(1.0)
    } else {
        1.0
    }
}

/// Makes the force the device will really apply agree with the books. `out` is the force to
/// command, `applied` what the safety layer would make of it (its rate limit may hold a force the
/// layer has already cut), `last` the force the safety layer let through last, `allowed` the work
/// the applied force may take (J). When the applied force would take more, the command becomes
/// `s last` with `W(s last) <= allowed` (a step toward zero along the last force, which the rate limit
/// always lets through) if the last force is what takes too much, else `s out` with
/// `W(s out) <= allowed`. (The applied force lies between `last` and `out` clamped, and `W` is convex
/// with `W(0) = 0`, so whatever the safety layer makes of either replacement takes at most
/// `allowed`.)
#[inline]
pub fn guard(
    out: crate::Vec3,
    applied: crate::Vec3,
    last: crate::Vec3,
    allowed: f64,
    budget: &Budget,
    model: &WorkModel,
) -> crate::Vec3 {
    let allowed = allowed.max(0.0);
    if model.work(applied, budget.velocity) <= allowed {
        return out;
    }
    let w_last = model.work(last, budget.velocity);
    if w_last > allowed {
        return (allowed / w_last) * last;
    }
    // Here W(out) > allowed >= 0 (else the applied force could not take more than allowed).
    let w_out = model.work(out, budget.velocity);
    if w_out > allowed {
        (allowed / w_out) * out
    } else {
        out
    }
}

/// The default fingertip frame of the 1-DoF needle tasks: the master's -z (the force pushing the
/// needle back out) presses into the finger pad (+z of the fingertip frame).
pub fn needle_fingertip_rotation() -> Rotation {
    Rotation::from_rotation_x(std::f64::consts::PI)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    fn free(mass: f64, dt: f64) -> WorkModel {
        WorkModel {
            mass,
            dt,
            external: Vec3::ZERO,
        }
    }

    #[test]
    fn gamma_cases() {
        let dt = 1e-3;
        let m = free(0.2, dt);
        let b = |energy: f64, velocity: Vec3| Budget { energy, velocity };
        // Spent budget: nothing passes.
        assert_eq!(gamma(Vec3::Z, &b(0.0, Vec3::Z), &m), 0.0);
        assert_eq!(gamma(Vec3::Z, &b(-1e-4, Vec3::Z), &m), 0.0);
        // Force against the motion puts energy in: passes.
        assert_eq!(gamma(Vec3::Z, &b(1e-6, -Vec3::Z), &m), 1.0);
        // 2 N along a 0.1 m/s motion: W = 2 (0.1e-3 + 2e-6 / 0.4) = 2.1e-4 J.
        let w = 2.0 * (0.1 * dt + 2.0 * dt * dt / 0.4);
        let v = Vec3::Z * 0.1;
        assert!((gamma(Vec3::Z * 2.0, &b(w / 4.0, v), &m) - 0.25).abs() < 1e-12);
        assert_eq!(gamma(Vec3::Z * 2.0, &b(w * 2.0, v), &m), 1.0);
        // The second-order term: at rest a force still does work on a free mass...
        assert!(gamma(Vec3::Z * 2.0, &b(1e-9, Vec3::ZERO), &m) < 1.0);
        // A budget or velocity that is not a number lets nothing pass.
        assert_eq!(gamma(Vec3::Z, &b(f64::NAN, v), &m), 0.0);
        assert_eq!(gamma(Vec3::Z, &b(1e-3, Vec3::splat(f64::NAN)), &m), 0.0);
        // ...but none while a hand holds the device against it (F_ext = -F).
        let held = WorkModel {
            external: -Vec3::Z * 2.0,
            ..m
        };
        assert_eq!(held.work(Vec3::Z * 2.0, Vec3::ZERO), 0.0);
    }

    #[test]
    fn plan_reserves_the_committed_work_the_packet_and_the_margin() {
        let m = free(0.2, 1e-3);
        // 4 N committed along 0.05 m/s: W_c = 4 (0.05e-3 + 4e-6 / 0.4) = 0.24 mJ. From 2 mJ, with
        // beta = 0.1 and a 0.5 mJ floor: 0.9 (2 - 0.24 - 0.5) = 1.134 mJ for the new force.
        let b = plan(Vec3::Z * 4.0, Vec3::Z * 0.05, 2e-3, 0.1, 5e-4, &m);
        assert!((b.energy - 1.134e-3).abs() < 1e-15, "{}", b.energy);
        // The new force's sample starts 4 N * 1 ms / 0.2 kg = 0.02 m/s faster.
        assert!((b.velocity.z - 0.07).abs() < 1e-15);
        // A committed force that fills the tank reserves nothing.
        let b = plan(-Vec3::Z * 4.0, Vec3::Z * 0.05, 2e-3, 0.0, 0.0, &m);
        assert!((b.energy - 2e-3).abs() < 1e-15);
    }

    #[test]
    fn guard_replaces_a_rate_limited_force_the_tank_cannot_pay() {
        let m = free(0.2, 1e-3);
        let budget = Budget {
            energy: 1e-4,
            velocity: Vec3::Z * 0.1,
        };
        // The layer cut the force to -1 N, but the rate limit would hold 4.5 N along the motion:
        // W(4.5 N) = 4.5 (0.1e-3 + 4.5e-6 / 0.4) = 0.5006 mJ > 0.1 mJ.
        let last = Vec3::Z * 5.0;
        let out = guard(-Vec3::Z, Vec3::Z * 4.5, last, 1e-4, &budget, &m);
        assert_eq!(out.x, 0.0);
        assert!(out.z > 0.0 && out.z < 5.0, "{out}");
        assert!(m.work(out, budget.velocity) <= 1e-4 * (1.0 + 1e-12));
        // A rate-limited force the tank can pay stands.
        assert_eq!(
            guard(-Vec3::Z, Vec3::Z * 0.1, last, 1e-4, &budget, &m),
            -Vec3::Z
        );
        // A command that itself takes too much (the rate limit passes it unchanged, the last force
        // is affordable) is scaled to the allowance: W(4 N) = 4 (0.1e-3 + 4e-6 / 0.4) = 0.44 mJ.
        let out = guard(
            Vec3::Z * 4.0,
            Vec3::Z * 4.0,
            Vec3::Z * 0.2,
            1e-4,
            &budget,
            &m,
        );
        assert!((out.z - 4.0 * 1e-4 / 0.44e-3).abs() < 1e-9, "{out}");
        assert!(m.work(out, budget.velocity) <= 1e-4 * (1.0 + 1e-12));
    }

    #[test]
    fn bad_parameters_are_refused() {
        for bad in [
            PassivityConfig {
                beta: 0.0,
                ..Default::default()
            },
            PassivityConfig {
                beta: f64::NAN,
                ..Default::default()
            },
            PassivityConfig {
                master_tank: -1.0,
                ..Default::default()
            },
            PassivityConfig {
                slave_mass: 0.0,
                ..Default::default()
            },
            PassivityConfig {
                tank_max: Some(0.001),
                ..Default::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        assert!(PassivityConfig::default().validate().is_ok());
    }
}
