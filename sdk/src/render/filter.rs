//! Filters of the servo path: a first-order Butterworth low-pass (bilinear transform with prewarping),
//! a backward-difference differentiator, and the velocity estimator built from them.
//!
//! All are generic over the sample type ([`Sample`]): `f64` and [`Vec3`](crate::units::Vec3) (filtered
//! per component). None allocates; each is a few multiplications per sample.
//!
//! ```
//! use haptix::render::filter::LowPass;
//! // 5 Hz at a 200 Hz loop, the filter of the predictive pipeline.
//! let mut lp = LowPass::<f64>::butterworth(5.0, 1.0 / 200.0)?;
//! let (b0, b1, a1) = lp.coefficients();
//! assert!((b0 - 0.0729596573).abs() < 1e-9 && b0 == b1 && (a1 + 0.8540806855).abs() < 1e-9);
//! assert_eq!(lp.step(2.0), 2.0); // initialised to the first sample
//! # Ok::<(), haptix::Error>(())
//! ```

use std::ops::{Add, Mul, Sub};

use crate::error::{Error, Result};

/// A value a filter can work on: a vector space over `f64` (`f64`, `Vec3`).
pub trait Sample:
    Copy + Default + Add<Output = Self> + Sub<Output = Self> + Mul<f64, Output = Self>
{
    /// The value with magnitudes below [`crate::units::TINY`] set to zero (no subnormal states).
    fn flushed(self) -> Self;
}

impl Sample for f64 {
    #[inline]
    fn flushed(self) -> Self {
        if self.abs() < crate::units::TINY {
            0.0
        } else {
            self
        }
    }
}

impl Sample for crate::units::Vec3 {
    #[inline]
    fn flushed(self) -> Self {
        crate::units::flush_tiny(self)
    }
}

/// The coefficients `(b0, b1, a1)` of a first-order Butterworth low-pass with cut-off `cutoff_hz`
/// at sample period `dt` (s), by the bilinear transform with the cut-off prewarped:
/// `K = tan(pi fc dt)`, `b0 = b1 = K / (1 + K)`, `a1 = (K - 1) / (K + 1)`, so that
/// `y[k] = b0 x[k] + b1 x[k-1] - a1 y[k-1]` has exactly -3 dB at `fc`.
///
/// Fails unless `0 < fc < 1 / (2 dt)` (below the Nyquist frequency) and both are finite.
pub fn butterworth_coefficients(cutoff_hz: f64, dt: f64) -> Result<(f64, f64, f64)> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::invalid(format!(
            "filter sample period must be finite and > 0 s, got {dt}"
        )));
    }
    if !(cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz * dt < 0.5) {
        return Err(Error::invalid(format!(
            "filter cut-off must be in (0, {}) Hz (below Nyquist), got {cutoff_hz}",
            0.5 / dt
        )));
    }
    let k = (std::f64::consts::PI * cutoff_hz * dt).tan();
    let b = k / (1.0 + k);
    Ok((b, b, (k - 1.0) / (k + 1.0)))
}

/// A first-order Butterworth low-pass, initialised to its first sample (no start-up transient).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass<T> {
    cutoff_hz: f64,
    dt: f64,
    b0: f64,
    b1: f64,
    a1: f64,
    x_prev: T,
    y: T,
    primed: bool,
}

impl<T: Sample> LowPass<T> {
    /// A low-pass with cut-off `cutoff_hz` at sample period `dt` (s); see [`butterworth_coefficients`].
    pub fn butterworth(cutoff_hz: f64, dt: f64) -> Result<Self> {
        let (b0, b1, a1) = butterworth_coefficients(cutoff_hz, dt)?;
        Ok(LowPass {
            cutoff_hz,
            dt,
            b0,
            b1,
            a1,
            x_prev: T::default(),
            y: T::default(),
            primed: false,
        })
    }

    /// `(b0, b1, a1)`.
    pub fn coefficients(&self) -> (f64, f64, f64) {
        (self.b0, self.b1, self.a1)
    }

    /// The cut-off frequency (Hz).
    pub fn cutoff(&self) -> f64 {
        self.cutoff_hz
    }

    /// The sample period (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Changes the sample period, keeping the state; a no-op when it is unchanged. Pipelines call it
    /// with each tick's `dt`, so a filter follows the loop it runs in.
    pub fn set_dt(&mut self, dt: f64) -> Result<()> {
        if dt != self.dt {
            let (b0, b1, a1) = butterworth_coefficients(self.cutoff_hz, dt)?;
            (self.b0, self.b1, self.a1, self.dt) = (b0, b1, a1, dt);
        }
        Ok(())
    }

    /// Filters one sample and returns the output. The first sample after construction or
    /// [`LowPass::reset`] is returned unchanged and becomes the filter's state.
    #[inline]
    pub fn step(&mut self, x: T) -> T {
        if !self.primed {
            self.primed = true;
            self.x_prev = x;
            self.y = x;
            return x;
        }
        self.y = (x * self.b0 + self.x_prev * self.b1 - self.y * self.a1).flushed();
        self.x_prev = x;
        self.y
    }

    /// The last output, `None` before the first sample.
    pub fn output(&self) -> Option<T> {
        self.primed.then_some(self.y)
    }

    /// Forgets the state: the next sample initialises the filter again.
    pub fn reset(&mut self) {
        self.primed = false;
        self.x_prev = T::default();
        self.y = T::default();
    }

    /// The magnitude of the transfer function `H(z) = (b0 + b1 z^-1) / (1 + a1 z^-1)` at `freq_hz`,
    /// evaluated on the unit circle at this filter's sample period.
    pub fn gain(&self, freq_hz: f64) -> f64 {
        let w = std::f64::consts::TAU * freq_hz * self.dt;
        let (c, s) = (w.cos(), w.sin());
        // z^-1 = cos w - j sin w
        let (nr, ni) = (self.b0 + self.b1 * c, -self.b1 * s);
        let (dr, di) = (1.0 + self.a1 * c, -self.a1 * s);
        ((nr * nr + ni * ni) / (dr * dr + di * di)).sqrt()
    }
}

/// A backward-difference differentiator: `d[k] = (x[k] - x[k-1]) / dt`; zero at the first sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Differentiator<T> {
    x_prev: Option<T>,
}

impl<T: Sample> Differentiator<T> {
    /// A differentiator with no history.
    pub fn new() -> Self {
        Differentiator { x_prev: None }
    }

    /// The derivative at this sample, `dt` (s) after the previous one.
    #[inline]
    pub fn step(&mut self, x: T, dt: f64) -> T {
        let d = match self.x_prev {
            Some(p) if dt > 0.0 => (x - p) * (1.0 / dt),
            _ => T::default(),
        };
        self.x_prev = Some(x);
        d
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.x_prev = None;
    }
}

/// Position and velocity from sampled positions, filtered consistently for an estimator whose
/// force passes through the same low-pass: the position low-passed once, the velocity the backward
/// difference of that filtered position. Differencing commutes with the (linear) filter, so the
/// velocity carries the same filter lag as the position and the force, plus the half sample of the
/// backward difference. (Low-passing the difference again, as the original design did, lags the
/// velocity behind the force and biases the fit: see the tests.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics<T> {
    position: LowPass<T>,
    diff: Differentiator<T>,
}

impl<T: Sample> Kinematics<T> {
    /// The position filter at `cutoff_hz` and sample period `dt` (s).
    pub fn new(cutoff_hz: f64, dt: f64) -> Result<Self> {
        Ok(Kinematics {
            position: LowPass::butterworth(cutoff_hz, dt)?,
            diff: Differentiator::new(),
        })
    }

    /// Follows a new sample period (see [`LowPass::set_dt`]).
    pub fn set_dt(&mut self, dt: f64) -> Result<()> {
        self.position.set_dt(dt)
    }

    /// One sample: returns (filtered position, its velocity).
    #[inline]
    pub fn step(&mut self, x: T) -> (T, T) {
        let xf = self.position.step(x);
        (xf, self.diff.step(xf, self.position.dt()))
    }

    /// Forgets the state.
    pub fn reset(&mut self) {
        self.position.reset();
        self.diff.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_filter_fed_zeros_reaches_zero_not_subnormals() {
        let mut lp = LowPass::<f64>::butterworth(5.0, 1.0 / 200.0).unwrap();
        lp.step(1.0);
        let mut y = 1.0;
        for _ in 0..20_000 {
            y = lp.step(0.0);
            assert!(y == 0.0 || y.abs() >= f64::MIN_POSITIVE, "subnormal {y:e}");
        }
        assert_eq!(y, 0.0);
    }
    use crate::units::Vec3;

    #[test]
    fn coefficients_at_200_hz_and_5_hz() {
        let (b0, b1, a1) = butterworth_coefficients(5.0, 1.0 / 200.0).unwrap();
        assert!((b0 - 0.0729596573).abs() < 1e-9, "{b0}");
        assert!((b1 - 0.0729596573).abs() < 1e-9, "{b1}");
        assert!((a1 + 0.8540806855).abs() < 1e-9, "{a1}");
        assert!(butterworth_coefficients(100.0, 1.0 / 200.0).is_err());
        assert!(butterworth_coefficients(0.0, 1.0 / 200.0).is_err());
        assert!(butterworth_coefficients(5.0, 0.0).is_err());
        assert!(butterworth_coefficients(f64::NAN, 1e-3).is_err());
    }

    #[test]
    fn unit_dc_gain_and_first_sample_init() {
        let mut lp = LowPass::<f64>::butterworth(5.0, 1.0 / 200.0).unwrap();
        assert_eq!(lp.output(), None);
        // Initialised to the first sample: a constant input is passed through from the start.
        for _ in 0..10 {
            assert!((lp.step(1.7) - 1.7).abs() < 1e-15);
        }
        // A step settles to the new level: DC gain 1.
        for _ in 0..2000 {
            lp.step(-0.3);
        }
        assert!((lp.output().unwrap() + 0.3).abs() < 1e-12);
        assert!((lp.gain(0.0) - 1.0).abs() < 1e-15);
        let (b0, b1, a1) = lp.coefficients();
        assert!(((b0 + b1) / (1.0 + a1) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn half_power_at_the_cut_off() {
        for (fc, fs) in [(5.0, 200.0), (5.0, 1000.0), (30.0, 200.0)] {
            let dt = 1.0 / fs;
            let lp = LowPass::<f64>::butterworth(fc, dt).unwrap();
            // The transfer function, evaluated.
            assert!(
                (lp.gain(fc) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12,
                "{fc} Hz at {fs} Hz: |H| = {}",
                lp.gain(fc)
            );
            // A sinusoid at the cut-off, measured in steady state (after 40 time constants).
            let mut lp = lp;
            let w = std::f64::consts::TAU * fc;
            let settle = (40.0 / (w * dt)) as usize;
            // Two seconds: a whole number of periods for these integer frequencies.
            let n = (2.0 * fs) as usize;
            let (mut sum_in, mut sum_out) = (0.0, 0.0);
            for k in 0..settle + n {
                let x = (w * k as f64 * dt).sin();
                let y = lp.step(x);
                if k >= settle {
                    sum_in += x * x;
                    sum_out += y * y;
                }
            }
            let ratio = (sum_out / sum_in).sqrt();
            assert!(
                (ratio - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-3,
                "{fc} Hz at {fs} Hz: measured {ratio}"
            );
        }
    }

    #[test]
    fn vectors_filter_per_component_and_dt_can_change() {
        let mut lp = LowPass::<Vec3>::butterworth(5.0, 1.0 / 200.0).unwrap();
        let mut ls = LowPass::<f64>::butterworth(5.0, 1.0 / 200.0).unwrap();
        for k in 0..50 {
            let x = Vec3::new(k as f64, -2.0 * k as f64, 0.5);
            let y = lp.step(x);
            let s = ls.step(k as f64);
            assert!((y.x - s).abs() < 1e-12 && (y.y + 2.0 * s).abs() < 1e-12);
            assert!((y.z - 0.5).abs() < 1e-12);
        }
        let before = lp.output();
        lp.set_dt(1e-3).unwrap();
        assert_eq!(lp.output(), before);
        let (b0, _, _) = lp.coefficients();
        assert!((b0 - butterworth_coefficients(5.0, 1e-3).unwrap().0).abs() < 1e-15);
        assert!(
            lp.set_dt(0.2).is_err(),
            "5 Hz is above Nyquist at 5 Hz sampling"
        );
    }

    #[test]
    fn differentiator_and_kinematics() {
        let mut d = Differentiator::<f64>::new();
        assert_eq!(d.step(3.0, 0.01), 0.0);
        assert!((d.step(3.05, 0.01) - 5.0).abs() < 1e-12);
        // A ramp at 10 mm/s: the filtered velocity converges to the slope, the position lags by
        // about 1 / (2 pi fc) (a first-order lag's group delay at DC).
        let dt = 1.0 / 200.0;
        let mut k = Kinematics::<f64>::new(5.0, dt).unwrap();
        let mut last = (0.0, 0.0);
        for i in 0..2000 {
            last = k.step(0.01 * i as f64 * dt);
        }
        assert!((last.1 - 0.01).abs() < 1e-9, "{}", last.1);
        let lag = (0.01 * 1999.0 * dt - last.0) / 0.01;
        assert!(
            (lag - 1.0 / (std::f64::consts::TAU * 5.0)).abs() < 2e-3,
            "{lag}"
        );
    }

    /// A Kelvin-Voigt force `f = K x + B v` (K = 0.3 N/mm, B = 0.02 N s/mm) at 200 Hz, the force
    /// through the 5 Hz low-pass and the position through `Kinematics`: least squares on the filtered
    /// signals recovers K and B, because all three carry the same filter lag. Low-passing the
    /// velocity a second time (the original design) lags it behind the force; measured here, the fit then
    /// loses K (-0.2 % at 0.35 + 0.9 Hz, -1.2 % at 1 + 2.5 Hz, -3.4 % at 2 + 4 Hz) while B stays within
    /// 0.1 %, against -0.01 %, -0.09 % and -0.3 % for K filtered once.
    #[test]
    fn consistent_filtering_leaves_the_estimate_unbiased() {
        let (k, b, dt) = (0.3, 0.02, 1.0 / 200.0);
        let fit = |twice: bool, f1: f64, f2: f64| {
            let mut kin = Kinematics::<f64>::new(5.0, dt).unwrap();
            let mut force = LowPass::<f64>::butterworth(5.0, dt).unwrap();
            let mut again = LowPass::<f64>::butterworth(5.0, dt).unwrap();
            let (mut sxx, mut sxv, mut svv, mut sxf, mut svf) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for i in 0..12_000 {
                let t = i as f64 * dt;
                let w1 = std::f64::consts::TAU * f1;
                let w2 = std::f64::consts::TAU * f2;
                let x = 4.0 + 2.0 * (w1 * t).sin() + 0.5 * (w2 * t).sin();
                let v = 2.0 * w1 * (w1 * t).cos() + 0.5 * w2 * (w2 * t).cos();
                let (xf, vf) = kin.step(x);
                let vf = if twice { again.step(vf) } else { vf };
                let ff = force.step(k * x + b * v);
                if i > 400 {
                    sxx += xf * xf;
                    sxv += xf * vf;
                    svv += vf * vf;
                    sxf += xf * ff;
                    svf += vf * ff;
                }
            }
            let det = sxx * svv - sxv * sxv;
            ((svv * sxf - sxv * svf) / det, (sxx * svf - sxv * sxf) / det)
        };
        for (f1, f2) in [(0.35, 0.9), (2.0, 4.0)] {
            let (k1, b1) = fit(false, f1, f2);
            assert!(((k1 - k) / k).abs() < 5e-3, "K = {k1} at {f1} Hz");
            assert!(((b1 - b) / b).abs() < 1e-3, "B = {b1} at {f1} Hz");
        }
        let (k2, _) = fit(true, 2.0, 4.0);
        assert!((k2 - k) / k < -0.02, "filtered twice, K = {k2}");
    }
}
