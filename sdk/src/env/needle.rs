//! The needle-insertion environment (docs/passivity.md; Prattichizzo et al., IEEE ToH 2012; Pacchierotti
//! et al. 2013), one degree of freedom along z, positive = deeper.
//!
//! The published text leaves the topology open; this is the interpretation documented in
//! docs/passivity.md:
//!
//! | condition | what happens | force resisting the needle | leaves when |
//! |---|---|---|---|
//! | no contact | needle outside; the surface returns to rest (M_t on K_t, B_t) | 0 | needle reaches the surface |
//! | contact | the proxy held on the surface; the surface (M_t, K_t, B_t to rest) moves with the needle | F_t = M_t a_n + B_t v_n + K_t x_t | F_t > F_p: puncture; or the needle backs off |
//! | penetrated | needle inside; the surface relaxes back; viscous body beneath | V_t v_n (both ways) | needle pulled out above the surface (re-arms F_p) |
//! | stiff constraint | whenever x_n > x_sc, penetrated or not | + K_sc (x_n - x_sc), rendered by a god-object whose proxy never enters the forbidden region | x_n <= x_sc |
//!
//! Quasi-static puncture depth at speed v: (F_p - B_t v) / K_t: 37.5 mm at 5 mm/s, 12.5 mm at 15 mm/s,
//! so the needle always punctures before the constraint at 50 mm.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::env::Environment;
use crate::env::god_object::{GodObject, Plane};
use crate::error::Result;
use crate::render::filter::{Differentiator, LowPass};
use crate::units::Vec3;

/// The constants of the needle environment (docs/passivity.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeedleParams {
    /// Tissue stiffness K_t (N/m). 2.
    pub k_t: f64,
    /// Tissue damping B_t (N s/m). 5.
    pub b_t: f64,
    /// Tissue mass M_t at the contact point (kg). 1.
    pub m_t: f64,
    /// Viscosity of the body beneath, V_t (N s/m). 0.7.
    pub v_t: f64,
    /// Puncture threshold F_p (N). 0.1.
    pub f_p: f64,
    /// Depth of the stiff constraint x_sc (m). 0.050.
    pub x_sc: f64,
    /// Stiffness of the constraint K_sc (N/m). 2000 (2 N/mm).
    pub k_sc: f64,
    /// Cut-off (Hz) of the low-pass on the needle's acceleration in the inertial term `M_t a`. 10.
    /// The raw acceleration of a needle driven by a sampled controller spikes at every sample (m/s^2
    /// for a fraction of a millisecond); with M_t = 1 kg that alone would exceed F_p and puncture at
    /// first touch, which the quasi-static puncture depths of docs/passivity.md rule out.
    pub accel_cutoff_hz: f64,
}

impl Default for NeedleParams {
    fn default() -> Self {
        NeedleParams {
            k_t: 2.0,
            b_t: 5.0,
            m_t: 1.0,
            v_t: 0.7,
            f_p: 0.1,
            x_sc: 0.050,
            k_sc: 2000.0,
            accel_cutoff_hz: 10.0,
        }
    }
}

/// Where the needle is with respect to the tissue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NeedleCondition {
    /// Outside the tissue, not touching it.
    NoContact = 0,
    /// Pressing on the surface, not yet through.
    Contact = 1,
    /// Through the surface, in the safe area (or beyond, in the constraint).
    Penetrated = 2,
}

/// The environment's state published every step (no locks): for recording, plots and metrics.
#[derive(Debug, Default)]
pub struct NeedleProbe {
    surface: AtomicU64,
    condition: AtomicU64,
    punctures: AtomicU64,
    peak_penetration: AtomicU64,
}

impl NeedleProbe {
    /// Tissue surface position (m).
    pub fn surface(&self) -> f64 {
        f64::from_bits(self.surface.load(Ordering::Relaxed))
    }
    /// The current condition.
    pub fn condition(&self) -> NeedleCondition {
        match self.condition.load(Ordering::Relaxed) {
            1 => NeedleCondition::Contact,
            2 => NeedleCondition::Penetrated,
            _ => NeedleCondition::NoContact,
        }
    }
    /// How many times the needle punctured the surface.
    pub fn punctures(&self) -> u64 {
        self.punctures.load(Ordering::Relaxed)
    }
    /// The deepest penetration into the forbidden region so far, `max(0, x_n - x_sc)` (m).
    pub fn peak_penetration(&self) -> f64 {
        f64::from_bits(self.peak_penetration.load(Ordering::Relaxed))
    }
}

/// The needle-insertion environment. See the [module docs](self).
#[derive(Debug)]
pub struct NeedleInsertion {
    p: NeedleParams,
    condition: NeedleCondition,
    x_t: f64,
    v_t: f64,
    accel: Differentiator<f64>,
    accel_filter: Option<LowPass<f64>>,
    constraint: GodObject,
    peak: f64,
    probe: Arc<NeedleProbe>,
}

impl NeedleInsertion {
    /// The tissue at rest, the needle outside.
    pub fn new(p: NeedleParams) -> Result<NeedleInsertion> {
        for (n, v) in [
            ("k_t", p.k_t),
            ("b_t", p.b_t),
            ("v_t", p.v_t),
            ("f_p", p.f_p),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::Error::invalid(format!(
                    "needle: {n} must be finite and >= 0, got {v}"
                )));
            }
        }
        if !(p.m_t.is_finite() && p.m_t > 0.0 && p.x_sc.is_finite() && p.x_sc > 0.0) {
            return Err(crate::Error::invalid(
                "needle: m_t and x_sc must be finite and > 0",
            ));
        }
        if !(p.accel_cutoff_hz.is_finite() && p.accel_cutoff_hz > 0.0) {
            return Err(crate::Error::invalid(
                "needle: accel_cutoff_hz must be finite and > 0",
            ));
        }
        // The forbidden region z > x_sc: free space is on the -z side of the plane.
        let mut constraint = GodObject::new(Vec3::ZERO, p.k_sc, 0.0)?;
        constraint.set_planes(&[Plane::new(Vec3::new(0.0, 0.0, p.x_sc), -Vec3::Z)?])?;
        let probe = Arc::new(NeedleProbe::default());
        Ok(NeedleInsertion {
            p,
            condition: NeedleCondition::NoContact,
            x_t: 0.0,
            v_t: 0.0,
            accel: Differentiator::new(),
            accel_filter: None,
            constraint,
            peak: 0.0,
            probe,
        })
    }

    /// The published state.
    pub fn probe(&self) -> Arc<NeedleProbe> {
        self.probe.clone()
    }

    /// The current condition.
    pub fn condition(&self) -> NeedleCondition {
        self.condition
    }

    /// The tissue surface position (m).
    pub fn surface(&self) -> f64 {
        self.x_t
    }

    fn relax(&mut self, dt: f64, push: f64) {
        let a = (push - self.p.k_t * self.x_t - self.p.b_t * self.v_t) / self.p.m_t;
        self.v_t += a * dt;
        self.x_t += self.v_t * dt;
    }
}

impl Environment for NeedleInsertion {
    fn step(&mut self, dt: f64, position: Vec3, velocity: Vec3) -> Vec3 {
        let (x, v) = (position.z, velocity.z);
        // The needle's acceleration (low-passed): while in contact the surface moves with the needle.
        let raw = self.accel.step(v, dt);
        if self
            .accel_filter
            .as_mut()
            .is_none_or(|f| f.set_dt(dt).is_err())
        {
            self.accel_filter = LowPass::butterworth(self.p.accel_cutoff_hz, dt).ok();
        }
        let a = self.accel_filter.as_mut().map_or(0.0, |f| f.step(raw));
        let mut resist = 0.0;
        match self.condition {
            NeedleCondition::NoContact => {
                self.relax(dt, 0.0);
                if x >= self.x_t {
                    self.condition = NeedleCondition::Contact;
                }
            }
            NeedleCondition::Contact => {
                if x < self.x_t {
                    // Backed off: the surface stays where it is and relaxes from there.
                    self.condition = NeedleCondition::NoContact;
                    self.relax(dt, 0.0);
                } else {
                    // The proxy is held on the surface and the surface moves with the needle.
                    self.x_t = x;
                    self.v_t = v;
                    let f_t = self.p.m_t * a + self.p.b_t * v + self.p.k_t * self.x_t;
                    if f_t > self.p.f_p {
                        // Through: the surface lets go of the needle and starts relaxing back
                        // from rest (its momentum goes into the shaft).
                        self.v_t = 0.0;
                        self.condition = NeedleCondition::Penetrated;
                        self.probe.punctures.fetch_add(1, Ordering::Relaxed);
                    } else {
                        resist = f_t.max(0.0);
                    }
                }
            }
            NeedleCondition::Penetrated => {
                self.relax(dt, 0.0);
                if x <= self.x_t {
                    self.condition = NeedleCondition::NoContact;
                } else {
                    resist = self.p.v_t * v;
                }
            }
        }
        // The stiff constraint, through the god-object (zero force outside the region).
        resist -= self.constraint.update(position * Vec3::Z, Vec3::ZERO).z;
        self.peak = self.peak.max(x - self.p.x_sc);
        self.probe
            .surface
            .store(self.x_t.to_bits(), Ordering::Relaxed);
        self.probe
            .condition
            .store(self.condition as u64, Ordering::Relaxed);
        self.probe
            .peak_penetration
            .store(self.peak.max(0.0).to_bits(), Ordering::Relaxed);
        Vec3::new(0.0, 0.0, -resist)
    }

    fn reset(&mut self) {
        self.condition = NeedleCondition::NoContact;
        self.x_t = 0.0;
        self.v_t = 0.0;
        self.accel.reset();
        self.accel_filter = None;
        self.peak = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drives the needle at constant speed from 1 mm outside; returns (depth at puncture, force at
    /// 55 mm).
    fn drive(speed: f64) -> (f64, f64) {
        let mut n = NeedleInsertion::new(NeedleParams::default()).unwrap();
        let dt = 2.5e-4;
        let mut x = -0.001;
        let mut puncture = None;
        let mut at_55 = 0.0;
        while x < 0.056 {
            let f = n.step(dt, Vec3::new(0.0, 0.0, x), Vec3::new(0.0, 0.0, speed));
            if puncture.is_none() && n.condition() == NeedleCondition::Penetrated {
                puncture = Some(x);
            }
            if (x - 0.055).abs() < speed * dt / 2.0 {
                at_55 = -f.z;
            }
            x += speed * dt;
        }
        (puncture.unwrap(), at_55)
    }

    #[test]
    fn puncture_depth_at_constant_speed_is_quasi_static() {
        // (F_p - B_t v) / K_t: 37.5 mm at 5 mm/s, 12.5 mm at 15 mm/s.
        let (d5, _) = drive(0.005);
        let (d15, _) = drive(0.015);
        assert!((d5 - 0.0375).abs() < 0.01e-3, "5 mm/s: {d5}");
        assert!((d15 - 0.0125).abs() < 0.01e-3, "15 mm/s: {d15}");
    }

    #[test]
    fn force_at_the_constraint() {
        // 5 mm past x_sc at 10 mm/s: K_sc 5 mm + V_t v = 10 N + 0.007 N.
        let (_, f) = drive(0.010);
        assert!((f - (10.0 + 0.7 * 0.010)).abs() < 0.02, "{f}");
    }

    #[test]
    fn pulling_out_rearms_the_puncture() {
        let mut n = NeedleInsertion::new(NeedleParams::default()).unwrap();
        let dt = 2.5e-4;
        let mut x = 0.0;
        while n.condition() != NeedleCondition::Penetrated {
            n.step(dt, Vec3::new(0.0, 0.0, x), Vec3::new(0.0, 0.0, 0.01));
            x += 0.01 * dt;
        }
        // Inside: purely viscous, both ways.
        let f_in = n.step(dt, Vec3::new(0.0, 0.0, x), Vec3::new(0.0, 0.0, 0.01));
        let f_out = n.step(dt, Vec3::new(0.0, 0.0, x), Vec3::new(0.0, 0.0, -0.01));
        assert!((f_in.z + 0.007).abs() < 1e-12 && (f_out.z - 0.007).abs() < 1e-12);
        // Out above the surface: no contact, and the next contact must be punctured again.
        // The slow mode of M_t s^2 + B_t s + K_t has a time constant of 2.3 s: give it 20 s.
        for _ in 0..80_000 {
            n.step(dt, Vec3::new(0.0, 0.0, -0.01), Vec3::ZERO);
        }
        assert_eq!(n.condition(), NeedleCondition::NoContact);
        assert!(
            n.surface().abs() < 1e-3,
            "the surface relaxed back: {}",
            n.surface()
        );
        assert_eq!(n.probe().punctures(), 1);
    }
}
