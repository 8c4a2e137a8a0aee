//! A foam block for palpation (docs/predictive.md): a Hunt-Crossley core plus a Maxwell relaxation branch.
//!
//! 1-DoF along z: the foam fills `z < surface` below a horizontal surface; the tool presses down (-z),
//! the indentation is `d = surface - z` (positive deeper), its rate `v = -z'`, and the force on the tool
//! points up (+z):
//!
//! ```text
//! F = max(0, K d^n (1 + (B/K) v) + f_M)        for d > 0, else 0
//! f_M' = k_M v - f_M / tau                      (spring k_M in series with a damper k_M tau)
//! ```
//!
//! Defaults: K = 0.1 N/mm^n, n = 1.5, B/K = 0.03 s/mm; k_M = 0.04 N/mm, tau = 4 s. The truth is
//! deliberately neither estimator's model (Kelvin-Voigt, log-linear Hunt-Crossley), and none of its
//! values is an estimator's initial value. The 0.02 N force-sensor noise of the setup belongs to the
//! slave's sensor (the sim slave's `sensor_noise`), not to the foam. Gravity-free.

use crate::env::Environment;
use crate::error::{Error, Result};
use crate::units::Vec3;

/// The parameters of a [`Foam`] (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FoamParams {
    /// Height of the surface (m); the foam lies below it. Default 0.
    pub surface: f64,
    /// Hunt-Crossley stiffness K (N/m^n). Default 0.1 N/mm^1.5 = 0.1 * 1000^1.5 N/m^1.5.
    pub stiffness: f64,
    /// Hunt-Crossley exponent n. Default 1.5.
    pub exponent: f64,
    /// Hunt-Crossley damping over stiffness B/K (s/m). Default 30 (0.03 s/mm).
    pub damping_per_stiffness: f64,
    /// Stiffness of the Maxwell branch k_M (N/m). Default 40 (0.04 N/mm).
    pub maxwell_stiffness: f64,
    /// Relaxation time of the Maxwell branch tau (s). Default 4.
    pub maxwell_tau: f64,
}

impl Default for FoamParams {
    fn default() -> Self {
        FoamParams {
            surface: 0.0,
            stiffness: 0.1 * 1000f64.powf(1.5),
            exponent: 1.5,
            damping_per_stiffness: 30.0,
            maxwell_stiffness: 40.0,
            maxwell_tau: 4.0,
        }
    }
}

impl FoamParams {
    /// The Hunt-Crossley core's force (N) at indentation `d` (m) and rate `v` (m/s), unclipped;
    /// 0 for `d <= 0`.
    pub fn core_force(&self, d: f64, v: f64) -> f64 {
        if d <= 0.0 {
            return 0.0;
        }
        self.stiffness * d.powf(self.exponent) * (1.0 + self.damping_per_stiffness * v)
    }

    /// The indentation (m) at which the relaxed foam (Maxwell branch at rest) pushes with `force` (N).
    pub fn relaxed_depth(&self, force: f64) -> f64 {
        (force.max(0.0) / self.stiffness).powf(1.0 / self.exponent)
    }
}

/// The foam: [`FoamParams`] plus the Maxwell branch's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Foam {
    params: FoamParams,
    branch: f64,
    depth: f64,
}

impl Foam {
    /// A foam at rest. Fails on non-finite values, a non-positive stiffness, exponent or tau, or
    /// negative damping or branch stiffness.
    pub fn new(params: FoamParams) -> Result<Foam> {
        let p = &params;
        let ok = p.surface.is_finite()
            && p.stiffness.is_finite()
            && p.stiffness > 0.0
            && p.exponent.is_finite()
            && p.exponent > 0.0
            && p.damping_per_stiffness.is_finite()
            && p.damping_per_stiffness >= 0.0
            && p.maxwell_stiffness.is_finite()
            && p.maxwell_stiffness >= 0.0
            && p.maxwell_tau.is_finite()
            && p.maxwell_tau > 0.0;
        if !ok {
            return Err(Error::invalid(format!(
                "foam: invalid parameters {params:?}"
            )));
        }
        Ok(Foam {
            params,
            branch: 0.0,
            depth: 0.0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &FoamParams {
        &self.params
    }

    /// The Maxwell branch's force now (N).
    pub fn branch_force(&self) -> f64 {
        self.branch
    }
}

impl Default for Foam {
    fn default() -> Self {
        Foam {
            params: FoamParams::default(),
            branch: 0.0,
            depth: 0.0,
        }
    }
}

impl Environment for Foam {
    fn step(&mut self, dt: f64, position: Vec3, velocity: Vec3) -> Vec3 {
        if !(position.is_finite() && velocity.is_finite() && dt.is_finite() && dt > 0.0) {
            return Vec3::ZERO;
        }
        let p = &self.params;
        let d = (p.surface - position.z).max(0.0);
        // Exact for a constant indentation rate over the step; out of contact the branch only relaxes.
        let decay = (-dt / p.maxwell_tau).exp();
        let gain = p.maxwell_tau / dt * (1.0 - decay);
        self.branch = self.branch * decay + p.maxwell_stiffness * (d - self.depth) * gain;
        self.depth = d;
        if d <= 0.0 {
            return Vec3::ZERO;
        }
        let f = p.core_force(d, -velocity.z) + self.branch;
        Vec3::Z * f.max(0.0)
    }

    fn reset(&mut self) {
        self.branch = 0.0;
        self.depth = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drives the foam along `z(t)` for `duration` at 4 kHz; returns the last force.
    fn drive(foam: &mut Foam, t0: f64, duration: f64, z: impl Fn(f64) -> (f64, f64)) -> f64 {
        let dt = 2.5e-4;
        let mut f = 0.0;
        for i in 0..(duration / dt).round() as usize {
            let (x, v) = z(t0 + (i + 1) as f64 * dt);
            f = foam
                .step(dt, Vec3::new(0.0, 0.0, x), Vec3::new(0.0, 0.0, v))
                .z;
        }
        f
    }

    #[test]
    fn relaxed_foam_is_the_hunt_crossley_core() {
        let mut foam = Foam::default();
        assert_eq!(
            foam.step(1e-3, Vec3::new(0.0, 0.0, 0.001), Vec3::ZERO),
            Vec3::ZERO
        );
        // Press to 5 mm in 1 s, hold 60 s (15 relaxation times): 0.1 * 5^1.5 = 1.1180 N.
        let f = drive(&mut foam, 0.0, 1.0, |t| (-5e-3 * t, -5e-3));
        assert!(f > 1.118 && f < 1.118 * 1.15 + 0.2, "{f}");
        let f = drive(&mut foam, 1.0, 60.0, |_| (-5e-3, 0.0));
        assert!((f - 0.1 * 5f64.powf(1.5)).abs() < 1e-6, "{f}");
        let depth = foam.params().relaxed_depth(0.1 * 5f64.powf(1.5));
        assert!((depth - 5e-3).abs() < 1e-12);
    }

    #[test]
    fn maxwell_branch_relaxes_with_tau() {
        let mut foam = Foam::default();
        // A fast 5 mm step (10 ms), then hold: the branch holds k_M d = 0.2 N, decaying as e^(-t/4).
        drive(&mut foam, 0.0, 0.01, |t| (-0.5 * t, -0.5));
        let b0 = foam.branch_force();
        assert!((b0 - 0.2).abs() < 1e-3, "{b0}");
        let f = drive(&mut foam, 0.01, 4.0, |_| (-5e-3, 0.0));
        assert!((foam.branch_force() - b0 / std::f64::consts::E).abs() < 1e-9);
        assert!((f - (0.1 * 5f64.powf(1.5) + b0 / std::f64::consts::E)).abs() < 1e-9);
    }

    #[test]
    fn never_pulls_and_damps_on_the_way_in() {
        let mut foam = Foam::default();
        drive(&mut foam, 0.0, 2.0, |t| (-4e-3 * t, -4e-3));
        // Pulled out fast at 40 mm/s: (1 + B/K v) < 0 and the branch is negative, the sum is clipped.
        let mut min: f64 = f64::INFINITY;
        let dt = 2.5e-4;
        for i in 0..100 {
            let z = -8e-3 + 0.04 * i as f64 * dt;
            let f = foam.step(dt, Vec3::new(0.0, 0.0, z), Vec3::new(0.0, 0.0, 0.04));
            min = min.min(f.z);
        }
        assert_eq!(min, 0.0);
        // Pressing in at 10 mm/s raises the core by (1 + 0.03 * 10).
        let p = FoamParams::default();
        assert!((p.core_force(4e-3, 0.01) / p.core_force(4e-3, 0.0) - 1.3).abs() < 1e-12);
        assert!(
            Foam::new(FoamParams {
                stiffness: -1.0,
                ..p
            })
            .is_err()
        );
        assert!(
            Foam::new(FoamParams {
                maxwell_tau: 0.0,
                ..p
            })
            .is_err()
        );
        assert_eq!(
            foam.step(1e-3, Vec3::splat(f64::NAN), Vec3::ZERO),
            Vec3::ZERO
        );
    }
}
