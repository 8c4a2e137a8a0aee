//! Exponentially weighted recursive least squares (EWRLS), generic over the number of parameters.
//!
//! Per accepted sample (docs/predictive.md), with exponential forgetting:
//! ```text
//! e = y - phi^T theta;  g = P phi / (lambda + phi^T P phi);  theta += g e;  P = (P - g phi^T P) / lambda
//! ```
//! Exponential forgetting divides all of `P` by lambda every sample, so in a direction the data does
//! not excite (a static hold in contact: the rate is zero and the indentation constant) `P` grows as
//! `lambda^-k` ("wind-up": x2.7 per second at 200 Hz and lambda = 0.995), and the first motion after
//! the hold meets an enormous gain. Two protections, neither of which touches a direction the data
//! excite:
//! - **a per-parameter variance bound** (the default, `max_variance`): when a diagonal entry of `P`
//!   exceeds the bound, its row and column are scaled by `sqrt(bound / P_ii)` (a congruence
//!   `D P D`, so `P` stays symmetric positive definite): no parameter is ever held more uncertain
//!   than the bound, by default the prior's `p0` (it may not be set below `p0`). While every
//!   variance is below it (in excited operation by orders of magnitude) the estimator is exactly
//!   EWRLS; when it acts it also scales that parameter's covariances with the others;
//! - **directional forgetting** (Kulhavy and Karny, 1984; [`Forgetting::Directional`]): only the
//!   information along the new regressor is forgotten, by the factor lambda, before the sample is
//!   added,
//!   ```text
//!   R = P^-1;  R- = R - (1 - lambda) R phi phi^T R / (phi^T R phi)
//!     <=>  P- = P + (1 - lambda) / lambda  phi phi^T / (phi^T R phi);  then RLS with lambda = 1 on P-
//!   ```
//!   so `P` does not grow at all without excitation; but with the same lambda its memory is longer
//!   than exponential forgetting's wherever the regressor excites only some directions at a time
//!   (re-learning a stiffness step takes 1.75x as many samples in the tests; the palpation
//!   comparison's Hunt-Crossley error doubles), so it is not the default.
//!
//! `P` is symmetrised after every update (round-off would otherwise make it drift asymmetric and,
//! over hours, indefinite) and, optionally, scaled down when its trace exceeds a bound. A sample that
//! would produce a non-finite state is refused and leaves `theta` and `P` bit-identical.
//!
//! Fixed-size nalgebra types: no heap, so an update can run in the servo tick.

use nalgebra::{SMatrix, SVector};

use crate::error::{Error, Result};

/// Settings of an [`Ewrls`] estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EwrlsConfig {
    /// Forgetting factor lambda, in (0, 1]. Default 0.995 (memory of about 1 / (1 - lambda) = 200
    /// samples).
    pub lambda: f64,
    /// Initial covariance `P0 = p0 I` (> 0). Default 1: a weak prior in the units the estimator
    /// works in (mm for the contact models).
    pub p0: f64,
    /// When set, `P` is scaled so that its trace never exceeds this (> 0). Default none: it scales
    /// all of `P`, so it also slows learning in the excited directions; `max_variance` does not.
    pub trace_bound: Option<f64>,
    /// When set, no diagonal entry of `P` (a parameter's variance) exceeds this (> 0): the default
    /// protection against wind-up, `Some(1.0)` (the default `p0`).
    pub max_variance: Option<f64>,
    /// How old data are forgotten. Default [`Forgetting::Exponential`].
    pub forgetting: Forgetting,
}

/// How an [`Ewrls`] estimator forgets (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Forgetting {
    /// All of `P` is divided by lambda every sample (classic EWRLS; winds up without excitation
    /// unless `max_variance` or `trace_bound` holds it). The default.
    #[default]
    Exponential,
    /// Only the information along each new regressor is forgotten (no wind-up without
    /// excitation, a longer memory with it).
    Directional,
}

impl Default for EwrlsConfig {
    fn default() -> Self {
        EwrlsConfig {
            lambda: 0.995,
            p0: 1.0,
            trace_bound: None,
            max_variance: Some(1.0),
            forgetting: Forgetting::Exponential,
        }
    }
}

impl EwrlsConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if !(self.lambda.is_finite() && self.lambda > 0.0 && self.lambda <= 1.0) {
            return Err(Error::invalid(format!(
                "EWRLS forgetting factor must be in (0, 1], got {}",
                self.lambda
            )));
        }
        if !(self.p0.is_finite() && self.p0 > 0.0) {
            return Err(Error::invalid(format!(
                "EWRLS initial covariance must be finite and > 0, got {}",
                self.p0
            )));
        }
        if let Some(b) = self.trace_bound
            && !(b.is_finite() && b > 0.0)
        {
            return Err(Error::invalid(format!(
                "EWRLS trace bound must be finite and > 0, got {b}"
            )));
        }
        if let Some(b) = self.max_variance
            && !(b.is_finite() && b >= self.p0)
        {
            return Err(Error::invalid(format!(
                "EWRLS variance bound must be finite and >= p0 ({}), got {b} (raise it with p0)",
                self.p0
            )));
        }
        Ok(())
    }
}

/// An EWRLS estimator of `N` parameters `theta` in `y = phi^T theta + noise`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ewrls<const N: usize> {
    theta: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    lambda: f64,
    trace_bound: Option<f64>,
    max_variance: Option<f64>,
    forgetting: Forgetting,
    updates: u64,
}

impl<const N: usize> Ewrls<N> {
    /// Starts at `theta0` with `P0 = p0 I`.
    pub fn new(theta0: SVector<f64, N>, config: EwrlsConfig) -> Result<Self> {
        Self::with_covariance(theta0, SMatrix::identity() * config.p0, config)
    }

    /// Starts at `theta0` with a full initial covariance `p0` (symmetric positive definite; it is
    /// symmetrised here). `config.p0` is ignored.
    pub fn with_covariance(
        theta0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        config: EwrlsConfig,
    ) -> Result<Self> {
        config.validate()?;
        if theta0.iter().any(|v| !v.is_finite()) || p0.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid("EWRLS initial state must be finite"));
        }
        Ok(Ewrls {
            theta: theta0,
            p: (p0 + p0.transpose()) * 0.5,
            lambda: config.lambda,
            trace_bound: config.trace_bound,
            max_variance: config.max_variance,
            forgetting: config.forgetting,
            updates: 0,
        })
    }

    /// One sample. Returns whether it was accepted; a refused sample (non-finite input, or a
    /// result that would not be finite) leaves the state bit-identical.
    #[inline]
    pub fn update(&mut self, phi: &SVector<f64, N>, y: f64) -> bool {
        if !y.is_finite() || phi.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let prior = match self.forgetting {
            Forgetting::Exponential => self.p / self.lambda,
            Forgetting::Directional => {
                // phi^T R phi with R = P^-1, by a Cholesky solve (P is symmetric positive definite).
                let Some(chol) = self.p.cholesky() else {
                    return false;
                };
                let info = phi.dot(&chol.solve(phi));
                if !info.is_finite() || info < 0.0 {
                    return false;
                }
                if info > 0.0 {
                    self.p + (phi * phi.transpose()) * ((1.0 - self.lambda) / (self.lambda * info))
                } else {
                    // phi = 0 carries no information to forget or to add.
                    self.p
                }
            }
        };
        let p_phi = prior * phi;
        let denom = 1.0 + phi.dot(&p_phi);
        if !(denom.is_finite() && denom > 0.0) {
            return false;
        }
        let g = p_phi / denom;
        let e = y - phi.dot(&self.theta);
        let theta = self.theta + g * e;
        // P phi phi^T P = g (P phi)^T denom; written with P phi so only one product is needed.
        let mut p = prior - g * p_phi.transpose();
        p = (p + p.transpose()) * 0.5;
        if let Some(bound) = self.max_variance {
            for i in 0..N {
                let pii = p[(i, i)];
                if pii > bound {
                    let d = (bound / pii).sqrt();
                    p.row_mut(i).scale_mut(d);
                    p.column_mut(i).scale_mut(d);
                }
            }
        }
        if let Some(bound) = self.trace_bound {
            let tr = p.trace();
            if tr > bound {
                p *= bound / tr;
            }
        }
        if theta.iter().any(|v| !v.is_finite()) || p.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.theta = theta;
        self.p = p;
        self.updates += 1;
        true
    }

    /// The current estimate.
    pub fn theta(&self) -> &SVector<f64, N> {
        &self.theta
    }

    /// The current covariance (symmetric).
    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }

    /// Samples accepted so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The forgetting factor.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// The model's output `phi^T theta` for a regressor.
    pub fn predict(&self, phi: &SVector<f64, N>) -> f64 {
        phi.dot(&self.theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{SMatrix, SVector};

    /// A small deterministic generator (tests need no crate for it).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    #[test]
    fn equals_weighted_batch_least_squares_with_prior() {
        // theta_N = argmin sum_i lambda^(N-i) (y_i - phi_i^T theta)^2
        //                 + lambda^N (theta - theta0)^T P0^-1 (theta - theta0)
        let mut rng = Lcg(3);
        let lambda = 0.98;
        let theta0 = SVector::<f64, 3>::new(0.5, -1.0, 2.0);
        let p0 = SMatrix::<f64, 3, 3>::new(2.0, 0.3, 0.0, 0.3, 1.0, 0.1, 0.0, 0.1, 0.5);
        let cfg = EwrlsConfig {
            lambda,
            max_variance: None,
            ..Default::default()
        };
        let mut est = Ewrls::with_covariance(theta0, p0, cfg).unwrap();
        let truth = SVector::<f64, 3>::new(1.5, 0.25, -0.75);
        let mut data = Vec::new();
        for _ in 0..300 {
            let phi = SVector::<f64, 3>::new(rng.next(), 3.0 * rng.next(), 1.0);
            let y = phi.dot(&truth) + 0.1 * rng.next();
            assert!(est.update(&phi, y));
            data.push((phi, y));
        }
        let n = data.len() as i32;
        let p0_inv = p0.try_inverse().unwrap();
        let mut a = p0_inv * lambda.powi(n);
        let mut b = p0_inv * theta0 * lambda.powi(n);
        for (i, (phi, y)) in data.iter().enumerate() {
            let w = lambda.powi(n - 1 - i as i32);
            a += phi * phi.transpose() * w;
            b += phi * (*y * w);
        }
        let theta = a.try_inverse().unwrap() * b;
        let p = a.try_inverse().unwrap();
        let dtheta = (est.theta() - theta).amax();
        let dp = (est.covariance() - p).amax();
        assert!(dtheta < 1e-10, "theta differs by {dtheta:e}");
        assert!(dp < 1e-10, "P differs by {dp:e}");
        assert_eq!(est.updates(), 300);
        assert_eq!(*est.covariance(), est.covariance().transpose());
    }

    #[test]
    fn refused_samples_leave_the_state_bit_identical() {
        let mut est = Ewrls::new(SVector::<f64, 2>::new(1.0, 2.0), EwrlsConfig::default()).unwrap();
        est.update(&SVector::<f64, 2>::new(0.3, 0.7), 1.0);
        let before = est;
        for (phi, y) in [
            (SVector::<f64, 2>::new(f64::NAN, 1.0), 1.0),
            (SVector::<f64, 2>::new(1.0, f64::INFINITY), 1.0),
            (SVector::<f64, 2>::new(1.0, 1.0), f64::NAN),
            (SVector::<f64, 2>::new(1.0, 1.0), f64::NEG_INFINITY),
            (SVector::<f64, 2>::new(1e200, 1e200), 1.0),
        ] {
            assert!(!est.update(&phi, y));
            assert_eq!(est, before);
            for (a, b) in est.theta().iter().zip(before.theta().iter()) {
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }

    #[test]
    fn trace_bound_holds_without_excitation() {
        // Only the first parameter is excited: the other direction of P winds up as lambda^-k
        // unless bounded.
        let exponential = EwrlsConfig {
            max_variance: None,
            ..Default::default()
        };
        let cfg = EwrlsConfig {
            trace_bound: Some(10.0),
            ..exponential
        };
        let mut bounded = Ewrls::new(SVector::<f64, 2>::zeros(), cfg).unwrap();
        let mut free = Ewrls::new(SVector::<f64, 2>::zeros(), exponential).unwrap();
        for _ in 0..2000 {
            bounded.update(&SVector::<f64, 2>::new(1.0, 0.0), 2.0);
            free.update(&SVector::<f64, 2>::new(1.0, 0.0), 2.0);
        }
        assert!(bounded.covariance().trace() <= 10.0 + 1e-9);
        assert!(
            free.covariance().trace() > 1e4,
            "{}",
            free.covariance().trace()
        );
        // Still learns the excited parameter (at the forgetting rate: error 2 * 0.995^2000 ~ 1e-4).
        assert!(
            (bounded.theta()[0] - 2.0).abs() < 1e-3,
            "{}",
            bounded.theta()[0]
        );
        assert!(
            EwrlsConfig {
                lambda: 1.5,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            EwrlsConfig {
                p0: 0.0,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            EwrlsConfig {
                trace_bound: Some(-1.0),
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }

    /// A static hold in contact (constant indentation, zero rate) between two excited phases: 10 s
    /// of palpation of a 0.3 N/mm, 0.02 N s/mm tissue, 60 s held at 5 mm, then 10 s of palpation
    /// of the tissue stiffened to 0.45 N/mm. Kelvin-Voigt regressor `[x, v]` at 200 Hz.
    fn hold_then_motion(cfg: EwrlsConfig, hold: usize) -> (f64, f64, f64, usize) {
        let mut est = Ewrls::new(SVector::<f64, 2>::new(0.05, 0.01), cfg).unwrap();
        let excite = |t: f64, k: f64| {
            let x = 4.0 + 2.0 * (1.1 * t).sin() + (2.9 * t).cos();
            let v = 2.2 * (1.1 * t).cos() - 2.9 * (2.9 * t).sin();
            (SVector::<f64, 2>::new(x, v), k * x + 0.02 * v)
        };
        let dt = 5e-3;
        for i in 0..2000 {
            let (phi, y) = excite(i as f64 * dt, 0.3);
            assert!(est.update(&phi, y));
        }
        let before = est.covariance().trace();
        for _ in 0..hold {
            assert!(est.update(&SVector::<f64, 2>::new(5.0, 0.0), 1.5));
        }
        let after = est.covariance().trace();
        // After the hold: the largest damping error, and when K is within 1 % of the new truth.
        let mut worst_b = 0.0f64;
        let mut settled = None;
        for i in 0..2000 {
            let (phi, y) = excite(i as f64 * dt, 0.45);
            est.update(&phi, y);
            worst_b = worst_b.max((est.theta()[1] - 0.02).abs());
            if settled.is_none() && ((est.theta()[0] - 0.45) / 0.45).abs() < 0.01 {
                settled = Some(i);
            }
        }
        (before, after, worst_b, settled.unwrap_or(usize::MAX))
    }

    /// Measured here (trace of P before -> after the hold, worst damping error after it in N s/mm,
    /// samples to re-learn K to 1 %): unprotected 1.6e-3 -> 9e22, 1.8e5, 279; the default variance
    /// bound 1.6e-3 -> 1.0, 0.50, 855 (475 without a hold); directional forgetting 4.9e-4 -> 4.5e-4,
    /// 0.012, 893 (831 without a hold).
    #[test]
    fn neither_protection_winds_up_in_a_static_hold() {
        let unprotected = EwrlsConfig {
            max_variance: None,
            ..Default::default()
        };
        let directional = EwrlsConfig {
            forgetting: Forgetting::Directional,
            ..unprotected
        };
        // Unprotected EWRLS winds up by lambda^-12000 ~ 1e26 and the first motion throws the
        // damping estimate off by 1e5 N s/mm.
        let (before, after, worst_b, _) = hold_then_motion(unprotected, 12_000);
        assert!(after > 1e20 * before, "trace {before:e} -> {after:e}");
        assert!(worst_b > 1e3, "{worst_b}");
        // The default bound: no parameter more uncertain than the prior, and the motion after the
        // hold re-learns as from the prior: bounded error, at most twice the samples.
        let (_, after, worst_b, settled) = hold_then_motion(EwrlsConfig::default(), 12_000);
        let (_, _, _, settled_no_hold) = hold_then_motion(EwrlsConfig::default(), 0);
        assert!(after <= 2.0 * (1.0 + 1e-9), "trace {after:e}");
        assert!(worst_b < 1.0, "B off by {worst_b}");
        assert!(
            settled <= 2 * settled_no_hold,
            "{settled} vs {settled_no_hold}"
        );
        // Directional forgetting: P does not grow at all, and the hold changes (almost) nothing.
        let (before, after, worst_b, settled) = hold_then_motion(directional, 12_000);
        let (_, _, worst_b_no_hold, settled_no_hold) = hold_then_motion(directional, 0);
        assert!(after <= before * 1.01, "trace {before:e} -> {after:e}");
        assert!(worst_b < 2.0 * worst_b_no_hold, "B off by {worst_b}");
        assert!(
            settled as f64 <= 1.2 * settled_no_hold as f64,
            "{settled} vs {settled_no_hold}"
        );
        assert!(
            EwrlsConfig {
                max_variance: Some(f64::NAN),
                ..Default::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            EwrlsConfig {
                p0: 10.0,
                ..Default::default()
            }
            .validate()
            .is_err(),
            "a bound below the prior would clamp it at the first update"
        );
    }
}
