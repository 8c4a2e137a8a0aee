//! Exponentially weighted recursive least squares (EWRLS), generic over the number of parameters.
//!
//! Per accepted sample (DESIGN.md 8.4):
//! ```text
//! e = y - phi^T theta;  g = P phi / (lambda + phi^T P phi);  theta += g e;  P = (P - g phi^T P) / lambda
//! ```
//! `P` is symmetrised after every update (round-off would otherwise make it drift asymmetric and,
//! over hours, indefinite) and, optionally, scaled down when its trace exceeds a bound (with
//! forgetting and poor excitation `P` grows as `lambda^-k`: "wind-up"). A sample that would produce
//! a non-finite state is refused and leaves `theta` and `P` bit-identical.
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
    /// When set, `P` is scaled so that its trace never exceeds this (> 0). Default none.
    pub trace_bound: Option<f64>,
}

impl Default for EwrlsConfig {
    fn default() -> Self {
        EwrlsConfig {
            lambda: 0.995,
            p0: 1.0,
            trace_bound: None,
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
        let p_phi = self.p * phi;
        let denom = self.lambda + phi.dot(&p_phi);
        if !(denom.is_finite() && denom > 0.0) {
            return false;
        }
        let g = p_phi / denom;
        let e = y - phi.dot(&self.theta);
        let theta = self.theta + g * e;
        // P phi phi^T P = g (P phi)^T denom; written with P phi so only one product is needed.
        let mut p = (self.p - g * p_phi.transpose()) / self.lambda;
        p = (p + p.transpose()) * 0.5;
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
        let cfg = EwrlsConfig {
            trace_bound: Some(10.0),
            ..Default::default()
        };
        let mut bounded = Ewrls::new(SVector::<f64, 2>::zeros(), cfg).unwrap();
        let mut free = Ewrls::new(SVector::<f64, 2>::zeros(), EwrlsConfig::default()).unwrap();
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
}
