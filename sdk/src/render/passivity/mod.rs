//! The two-layer passivity pipeline (Franken et al., IEEE T-RO 2011) with cutaneous compensation
//! (DESIGN 8.1), and TDPA as an alternative passivity layer (8.2).
//!
//! Each side runs, every tick:
//! 1. the **energy accounting**: pay the exact work of the force applied over the last sample into
//!    the side's tank, take in the energy packets that arrived, send `beta` of the tank to the other
//!    side;
//! 2. the **transparency layer** (force-position): master `tau_TL,m` = the delayed measured slave
//!    contact force; slave `tau_TL,s = K_p (x_m(k-d) - x_s) + K_d (v_m(k-d) - v_s)`;
//! 3. the **passivity layer**: scale `tau_TL` by `gamma` so the predicted work over the next sample,
//!    `W = tau_TL . (v Ts + tau_TL Ts^2 / (2 m))`, is what the tank can pay (two-layer), or add TDPA
//!    damping when the tank is overdrawn (TDPA). The force decided now is applied from the next
//!    exchange on (`exchange` takes this tick's command and returns this tick's state), so the
//!    prediction first reserves the work of the force already committed for the current sample and
//!    starts from the velocity it leads to ([`plan`]);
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
    /// Energy tanks with the scaling law of 8.1.
    TwoLayer,
    /// Energy tanks as TDPA observers with the damping controller of 8.2.
    Tdpa(TdpaConfig),
    /// None: the transparency layer's force goes straight through (for showing what the layer
    /// prevents; never for a real device).
    Bypass,
}

/// Parameters of the passivity pipeline. Defaults are DESIGN 8.1's.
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
    /// Tank ceiling (J). Default 50 mJ.
    pub tank_max: Option<f64>,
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
            && !(m.is_finite() && m >= self.master_tank.max(self.slave_tank))
        {
            return Err(Error::invalid(
                "passivity: tank_max must be finite and >= both initial tanks",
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

/// The scaling factor of the passivity layer (8.1 step 6): 0 with an empty tank, `min(1, H / W)` when
/// the action would take `W > 0` J over the next sample, 1 when it would put energy in.
///
/// A force decided at tick k is applied from the next exchange on (one tick of command latency), so
/// the halves call this through [`plan`], which first reserves the work of the force already
/// committed for the current sample.
#[inline]
pub fn gamma(tau: crate::Vec3, velocity: crate::Vec3, h: f64, dt: f64, mass: f64) -> f64 {
    if h <= 0.0 {
        return 0.0;
    }
    let w = tau.dot(velocity * dt + tau * (dt * dt / (2.0 * mass)));
    if w > 0.0 { (h / w).min(1.0) } else { 1.0 }
}

/// The passivity layer over the command latency: the force `committed` (applied over the current
/// sample) will take `W_c = F_c . (v Ts + F_c Ts^2 / (2 m))`; what is left of the tank pays for the new
/// action, predicted from the velocity the committed force leads to. Returns (gamma, energy left
/// for the new action).
#[inline]
pub fn plan(
    tau: crate::Vec3,
    committed: crate::Vec3,
    velocity: crate::Vec3,
    h: f64,
    dt: f64,
    mass: f64,
) -> (f64, f64) {
    let w_committed = committed.dot(velocity * dt + committed * (dt * dt / (2.0 * mass)));
    let h_left = h - w_committed.max(0.0);
    let v_next = velocity + committed * (dt / mass);
    (gamma(tau, v_next, h_left, dt, mass), h_left)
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

    #[test]
    fn gamma_cases() {
        let dt = 1e-3;
        // Empty tank: nothing passes.
        assert_eq!(gamma(Vec3::Z, Vec3::Z, 0.0, dt, 0.2), 0.0);
        assert_eq!(gamma(Vec3::Z, Vec3::Z, -1e-4, dt, 0.2), 0.0);
        // Force against the motion puts energy in: passes.
        assert_eq!(gamma(Vec3::Z, -Vec3::Z, 1e-6, dt, 0.2), 1.0);
        // 2 N along a 0.1 m/s motion: W = 2 (0.1e-3 + 2e-6 / 0.4) = 2.1e-4 J.
        let w = 2.0 * (0.1 * dt + 2.0 * dt * dt / 0.4);
        assert!((gamma(Vec3::Z * 2.0, Vec3::Z * 0.1, w / 4.0, dt, 0.2) - 0.25).abs() < 1e-12);
        assert_eq!(gamma(Vec3::Z * 2.0, Vec3::Z * 0.1, w * 2.0, dt, 0.2), 1.0);
        // The second-order term: at rest a force still does work on a free mass.
        assert!(gamma(Vec3::Z * 2.0, Vec3::ZERO, 1e-9, dt, 0.2) < 1.0);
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
