//! Contact models and the slave-side estimator: Kelvin-Voigt and log-linearised Hunt-Crossley
//! (docs/predictive.md), contact-point latching, gating, filters.
//!
//! Units: the estimator works in N, mm and mm/s inside (the published initial values are in mm, and
//! `P0 = I` is a weak prior only there; in metres the prior dominates for seconds) and takes and
//! gives SI at its edge: positions in m, velocities in m/s, forces in N, parameters in
//! [`ModelParams`] in N/m^n and N s/m^(n+1).
//!
//! Geometry: the model is 1-DoF along a unit `normal`, the direction in which the environment pushes
//! the tool (out of the surface). The indentation is `x = -(p - p_contact) . normal` (positive
//! deeper), its rate `v = -p' . normal`, and the contact force `F = f . normal`.

use std::fmt::Debug;

use nalgebra::SVector;

use super::ewrls::{Ewrls, EwrlsConfig};
use crate::error::{Error, Result};
use crate::render::filter::{Kinematics, LowPass};
use crate::units::Vec3;

/// Millimetres per metre: the estimator's inside unit.
const MM: f64 = 1000.0;

/// Which contact model a set of parameters belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    /// Kelvin-Voigt: `F = K x + B v`.
    KelvinVoigt,
    /// Hunt-Crossley: `F = K x^n + B x^n v`.
    HuntCrossley,
}

impl ModelKind {
    /// The id carried in `Message::Model::kind` (low byte).
    pub fn id(self) -> u32 {
        match self {
            ModelKind::KelvinVoigt => 1,
            ModelKind::HuntCrossley => 2,
        }
    }

    /// The kind with this id.
    pub fn from_id(id: u32) -> Option<ModelKind> {
        match id {
            1 => Some(ModelKind::KelvinVoigt),
            2 => Some(ModelKind::HuntCrossley),
            _ => None,
        }
    }

    /// `"kelvin-voigt"` or `"hunt-crossley"`.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::KelvinVoigt => "kelvin-voigt",
            ModelKind::HuntCrossley => "hunt-crossley",
        }
    }
}

/// Contact-model parameters in SI, as the master renders them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelParams {
    /// The model.
    pub kind: ModelKind,
    /// Stiffness K (N/m^n; N/m for Kelvin-Voigt).
    pub stiffness: f64,
    /// Damping B (N s/m^(n+1) for Hunt-Crossley; N s/m for Kelvin-Voigt).
    pub damping: f64,
    /// Exponent n (1 for Kelvin-Voigt).
    pub exponent: f64,
}

impl ModelParams {
    /// The model's force (N) at indentation `x` (m) and indentation rate `v` (m/s): `K x^n + B x^n v`
    /// (Kelvin-Voigt: `K x + B v`) for `x >= 0`, else 0. Not clipped: the renderer clips.
    #[inline]
    pub fn force(&self, x: f64, v: f64) -> f64 {
        if x.is_nan() || x < 0.0 {
            return 0.0;
        }
        match self.kind {
            ModelKind::KelvinVoigt => self.stiffness * x + self.damping * v,
            ModelKind::HuntCrossley => {
                let xn = x.powf(self.exponent);
                self.stiffness * xn + self.damping * xn * v
            }
        }
    }

    /// These parameters projected onto the physical range a renderer may use, and whether anything
    /// was changed: `K >= 0`, `B >= 0` (a negative damping would push along the motion), and
    /// Hunt-Crossley's `n` within [1, 3] (Kelvin-Voigt's is 1).
    #[must_use]
    pub fn projected(&self) -> (ModelParams, bool) {
        let (lo, hi) = match self.kind {
            ModelKind::KelvinVoigt => (1.0, 1.0),
            ModelKind::HuntCrossley => (1.0, 3.0),
        };
        let p = ModelParams {
            kind: self.kind,
            stiffness: self.stiffness.max(0.0),
            damping: self.damping.max(0.0),
            exponent: self.exponent.clamp(lo, hi),
        };
        (p, p != *self)
    }

    /// As the four `params` of a `Message::Model`: `[K, B, n, accepted updates]`.
    pub fn to_message(&self, updates: u64) -> [f64; 4] {
        [self.stiffness, self.damping, self.exponent, updates as f64]
    }

    /// From a `Message::Model` kind id and params; `None` for an unknown kind or non-finite values.
    pub fn from_message(kind: u32, params: &[f64; 4]) -> Option<(ModelParams, u64)> {
        let kind = ModelKind::from_id(kind & 0xff)?;
        if params.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some((
            ModelParams {
                kind,
                stiffness: params[0],
                damping: params[1],
                exponent: params[2],
            },
            params[3].max(0.0) as u64,
        ))
    }
}

/// A contact model the estimator can fit: its regressor in mm units, its prior, its SI parameters.
pub trait ContactModel<const N: usize>: Debug + Clone + Copy + Send + 'static {
    /// Which model.
    const KIND: ModelKind;

    /// The initial estimate theta0 (mm units), as in docs/predictive.md.
    fn theta0() -> SVector<f64, N>;

    /// The regression `(phi, y)` of a sample at indentation `x` (mm), rate `v` (mm/s) and force `f`
    /// (N). Called only on samples that passed the gate (`x`, `f` > 0).
    fn regressor(x: f64, v: f64, f: f64) -> (SVector<f64, N>, f64);

    /// The SI parameters of an estimate.
    fn params(theta: &SVector<f64, N>) -> ModelParams;
}

/// Kelvin-Voigt: `F = K x + B v`; `y = F`, `phi = [x, v]`, `theta = [K, B]`,
/// `theta0 = [0.05 N/mm, 0.01 N s/mm]`.
#[derive(Debug, Clone, Copy, Default)]
pub struct KelvinVoigt;

impl ContactModel<2> for KelvinVoigt {
    const KIND: ModelKind = ModelKind::KelvinVoigt;

    fn theta0() -> SVector<f64, 2> {
        SVector::<f64, 2>::new(0.05, 0.01)
    }

    #[inline]
    fn regressor(x: f64, v: f64, f: f64) -> (SVector<f64, 2>, f64) {
        (SVector::<f64, 2>::new(x, v), f)
    }

    fn params(theta: &SVector<f64, 2>) -> ModelParams {
        ModelParams {
            kind: ModelKind::KelvinVoigt,
            stiffness: theta[0] * MM,
            damping: theta[1] * MM,
            exponent: 1.0,
        }
    }
}

/// Hunt-Crossley, log-linearised: `ln F ~ ln K + (B/K) v + n ln x` (exact when B = 0, good while
/// `|B v / K| <~ 0.3`); `y = ln F`, `phi = [1, v, ln x]`, `theta = [ln K, B/K, n]`,
/// `theta0 = [ln 0.05, 0.2 s/mm, 2]`.
#[derive(Debug, Clone, Copy, Default)]
pub struct HuntCrossley;

impl ContactModel<3> for HuntCrossley {
    const KIND: ModelKind = ModelKind::HuntCrossley;

    fn theta0() -> SVector<f64, 3> {
        SVector::<f64, 3>::new(0.05f64.ln(), 0.2, 2.0)
    }

    #[inline]
    fn regressor(x: f64, v: f64, f: f64) -> (SVector<f64, 3>, f64) {
        (SVector::<f64, 3>::new(1.0, v, x.ln()), f.ln())
    }

    fn params(theta: &SVector<f64, 3>) -> ModelParams {
        let n = theta[2];
        let k_mm = theta[0].exp();
        // K [N/mm^n] -> N/m^n; B = (B/K) K [N s/mm^(n+1)] -> N s/m^(n+1).
        ModelParams {
            kind: ModelKind::HuntCrossley,
            stiffness: k_mm * MM.powf(n),
            damping: theta[1] * k_mm * MM.powf(n + 1.0),
            exponent: n,
        }
    }
}

/// Contact-point latching on a filtered force: latched when it first exceeds `threshold`, released
/// (re-armed) when it falls below `release`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactLatch {
    threshold: f64,
    release: f64,
    contact: Option<Contact>,
}

/// A latched contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// The position at the latching tick (m), as given to the latch (filtered for the estimator, raw
    /// for the spring adaptor: each compares it with the positions it uses).
    pub point: Vec3,
    /// The force at the latching tick (N), likewise.
    pub force: f64,
    /// When it latched (s).
    pub t: f64,
}

/// What one [`ContactLatch::update`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatchEvent {
    /// Nothing changed.
    None,
    /// Contact latched at this sample.
    Latched,
    /// Contact lost at this sample; the latch is re-armed.
    Released,
}

impl ContactLatch {
    /// Latches above `threshold` (N), releases below `release` (N, <= threshold).
    pub fn new(threshold: f64, release: f64) -> Result<Self> {
        if !(threshold.is_finite() && release.is_finite() && release <= threshold) {
            return Err(Error::invalid(format!(
                "contact latch needs finite release <= threshold, got {release} and {threshold}"
            )));
        }
        Ok(ContactLatch {
            threshold,
            release,
            contact: None,
        })
    }

    /// One sample of the filtered force (N) and filtered position (m) at time `t` (s).
    #[inline]
    pub fn update(&mut self, t: f64, force: f64, position: Vec3) -> LatchEvent {
        self.update_at(t, force, position, force)
    }

    /// One sample: the filtered force `detector` (N) decides; the contact records `position` (m)
    /// and `force` (N) of this sample, in whatever filtering the caller compares them with.
    #[inline]
    pub fn update_at(&mut self, t: f64, detector: f64, position: Vec3, force: f64) -> LatchEvent {
        match self.contact {
            None if detector > self.threshold => {
                self.contact = Some(Contact {
                    point: position,
                    force,
                    t,
                });
                LatchEvent::Latched
            }
            Some(_) if detector.is_nan() || detector < self.release => {
                self.contact = None;
                LatchEvent::Released
            }
            _ => LatchEvent::None,
        }
    }

    /// The latched contact, if any.
    pub fn contact(&self) -> Option<&Contact> {
        self.contact.as_ref()
    }

    /// Forgets the contact.
    pub fn reset(&mut self) {
        self.contact = None;
    }
}

/// Settings of the slave-side [`Estimator`] (all SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// The EWRLS settings (lambda 0.995, P0 = I in mm units, no trace bound).
    pub ewrls: EwrlsConfig,
    /// Cut-off of the position, velocity and force filters (Hz). Default 5.
    pub cutoff_hz: f64,
    /// Filtered force that latches the contact point (N). Default 0.05 (well above the filtered
    /// noise of a 0.02 N sensor; the raw force would trigger on noise).
    pub contact_threshold: f64,
    /// Filtered force below which contact is lost and the latch re-arms (N). Default 0.025.
    pub release_threshold: f64,
    /// Samples at indentations up to this are not used (m). Default 1e-4 (0.1 mm).
    pub min_depth: f64,
    /// Samples with force up to this are not used (N). Default 0.1.
    pub min_force: f64,
    /// Direction in which the environment pushes the tool (unit; normalised here). Default +z.
    pub normal: Vec3,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            ewrls: EwrlsConfig::default(),
            cutoff_hz: 5.0,
            contact_threshold: 0.05,
            release_threshold: 0.025,
            min_depth: 1e-4,
            min_force: 0.1,
            normal: Vec3::Z,
        }
    }
}

impl EstimatorConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        self.ewrls.validate()?;
        if !(self.cutoff_hz.is_finite() && self.cutoff_hz > 0.0) {
            return Err(Error::invalid(
                "estimator cut-off must be finite and > 0 Hz",
            ));
        }
        ContactLatch::new(self.contact_threshold, self.release_threshold)?;
        let gate_ok = |v: f64| v.is_finite() && v >= 0.0;
        if !gate_ok(self.min_depth) || !gate_ok(self.min_force) {
            return Err(Error::invalid("estimator gates must be finite and >= 0"));
        }
        if !self.normal.is_finite() || self.normal.length() < 1e-12 {
            return Err(Error::invalid(
                "estimator normal must be finite and non-zero",
            ));
        }
        Ok(())
    }
}

/// What one [`Estimator::step`] saw and did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EstimatorStep {
    /// Indentation past the latched contact point (m); 0 out of contact.
    pub depth: f64,
    /// Indentation rate (m/s), filtered.
    pub rate: f64,
    /// Filtered contact force along the normal (N).
    pub force: f64,
    /// Whether a contact point is latched.
    pub in_contact: bool,
    /// Whether this sample updated the estimate.
    pub accepted: bool,
}

/// The slave-side estimator: filters, contact latching, gating and EWRLS on model `M`.
#[derive(Debug, Clone, Copy)]
pub struct Estimator<M: ContactModel<N>, const N: usize> {
    config: EstimatorConfig,
    normal: Vec3,
    kinematics: Kinematics<Vec3>,
    force: LowPass<f64>,
    latch: ContactLatch,
    ewrls: Ewrls<N>,
    model: M,
}

/// The Kelvin-Voigt estimator.
pub type KelvinVoigtEstimator = Estimator<KelvinVoigt, 2>;
/// The Hunt-Crossley estimator.
pub type HuntCrossleyEstimator = Estimator<HuntCrossley, 3>;

impl<M: ContactModel<N> + Default, const N: usize> Estimator<M, N> {
    /// An estimator at theta0 for sample period `dt` (s); the filters follow the `dt` of each step.
    pub fn new(config: EstimatorConfig, dt: f64) -> Result<Self> {
        config.validate()?;
        Ok(Estimator {
            normal: config.normal.normalize(),
            kinematics: Kinematics::new(config.cutoff_hz, dt)?,
            force: LowPass::butterworth(config.cutoff_hz, dt)?,
            latch: ContactLatch::new(config.contact_threshold, config.release_threshold)?,
            ewrls: Ewrls::new(M::theta0(), config.ewrls)?,
            model: M::default(),
            config,
        })
    }
}

impl<M: ContactModel<N>, const N: usize> Estimator<M, N> {
    /// One sample at time `t` (s), `dt` (s) after the previous one: the tool's `position` (m) and
    /// the measured contact force on it `force` (N). Never allocates; no input produces a NaN
    /// estimate (non-finite samples are ignored).
    pub fn step(&mut self, t: f64, dt: f64, position: Vec3, force: Vec3) -> EstimatorStep {
        if !(position.is_finite() && force.is_finite()) {
            return EstimatorStep {
                in_contact: self.latch.contact().is_some(),
                ..Default::default()
            };
        }
        // A bad dt keeps the previous coefficients.
        let _ = self
            .kinematics
            .set_dt(dt)
            .and_then(|()| self.force.set_dt(dt));
        let (xf, vf) = self.kinematics.step(position);
        let f = self.force.step(force.dot(self.normal));
        self.latch.update(t, f, xf);
        let Some(contact) = self.latch.contact() else {
            return EstimatorStep {
                force: f,
                rate: -vf.dot(self.normal),
                ..Default::default()
            };
        };
        let depth = -(xf - contact.point).dot(self.normal);
        let rate = -vf.dot(self.normal);
        let accepted = self.update_mm(depth * MM, rate * MM, f);
        EstimatorStep {
            depth,
            rate,
            force: f,
            in_contact: true,
            accepted,
        }
    }

    /// One regression sample in the estimator's own units: indentation `x` (mm), rate `v` (mm/s),
    /// force `f` (N). Gated: `x <= min_depth` or `f <= min_force` (or anything non-finite) leaves
    /// the estimate and its covariance bit-identical and returns false.
    #[inline]
    pub fn update_mm(&mut self, x: f64, v: f64, f: f64) -> bool {
        let gated = !(x > self.config.min_depth * MM && f > self.config.min_force && v.is_finite());
        if gated || !x.is_finite() || !f.is_finite() {
            return false;
        }
        let (phi, y) = M::regressor(x, v, f);
        self.ewrls.update(&phi, y)
    }

    /// The estimate in SI.
    pub fn params(&self) -> ModelParams {
        M::params(self.ewrls.theta())
    }

    /// The raw estimate (mm units).
    pub fn theta(&self) -> &SVector<f64, N> {
        self.ewrls.theta()
    }

    /// The EWRLS state.
    pub fn ewrls(&self) -> &Ewrls<N> {
        &self.ewrls
    }

    /// Accepted updates so far.
    pub fn updates(&self) -> u64 {
        self.ewrls.updates()
    }

    /// The latched contact, if any.
    pub fn contact(&self) -> Option<&Contact> {
        self.latch.contact()
    }

    /// The unit normal.
    pub fn normal(&self) -> Vec3 {
        self.normal
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hc_excited(k: f64, n: f64, b: f64, t: f64) -> (f64, f64, f64) {
        // Indentation 2..8 mm with two incommensurate sines: rich in x and v.
        let x = 5.0 + 2.0 * (1.3 * t).sin() + 1.0 * (3.7 * t).cos();
        let v = 2.0 * 1.3 * (1.3 * t).cos() - 3.7 * (3.7 * t).sin();
        (x, v, k * x.powf(n) + b * x.powf(n) * v)
    }

    #[test]
    fn kelvin_voigt_recovered_from_noise_free_excited_data() {
        // Truth 0.3 N/mm, 0.02 N s/mm; far from theta0 (0.05, 0.01).
        let mut est = KelvinVoigtEstimator::new(EstimatorConfig::default(), 5e-3).unwrap();
        for i in 0..4000 {
            let t = i as f64 * 5e-3;
            let x = 4.0 + 2.0 * (1.1 * t).sin() + (2.9 * t).cos();
            let v = 2.2 * (1.1 * t).cos() - 2.9 * (2.9 * t).sin();
            assert!(est.update_mm(x, v, 0.3 * x + 0.02 * v));
        }
        let th = est.theta();
        assert!(((th[0] - 0.3) / 0.3).abs() < 1e-6, "K = {}", th[0]);
        assert!(((th[1] - 0.02) / 0.02).abs() < 1e-6, "B = {}", th[1]);
        // At the SI edge: 300 N/m, 20 N s/m.
        let p = est.params();
        assert!((p.stiffness - 300.0).abs() < 1e-3 && (p.damping - 20.0).abs() < 1e-4);
        assert_eq!(p.exponent, 1.0);
    }

    #[test]
    fn hunt_crossley_with_zero_damping_recovered_exactly() {
        let mut est = HuntCrossleyEstimator::new(EstimatorConfig::default(), 5e-3).unwrap();
        for i in 0..4000 {
            let (x, v, f) = hc_excited(0.1, 1.5, 0.0, i as f64 * 5e-3);
            assert!(est.update_mm(x, v, f));
        }
        let th = est.theta();
        assert!((th[0].exp() - 0.1).abs() < 1e-9, "K = {}", th[0].exp());
        assert!(th[1].abs() < 1e-9, "B/K = {}", th[1]);
        assert!((th[2] - 1.5).abs() < 1e-9, "n = {}", th[2]);
        // SI: K = 0.1 N/mm^1.5 = 0.1 * 1000^1.5 N/m^1.5; the force at 5 mm is 0.1 * 5^1.5 N.
        let p = est.params();
        assert!((p.stiffness - 0.1 * 1000f64.powf(1.5)).abs() < 1e-3);
        assert!((p.force(5e-3, 0.0) - 0.1 * 5f64.powf(1.5)).abs() < 1e-9);
    }

    #[test]
    fn hunt_crossley_with_damping_predicts_well() {
        // B/K = 0.03 s/mm, |B v / K| <= 0.2: the linearisation is close but not exact.
        let mut est = HuntCrossleyEstimator::new(EstimatorConfig::default(), 5e-3).unwrap();
        for i in 0..4000 {
            let (x, v, f) = hc_excited(0.1, 1.5, 0.003, i as f64 * 5e-3);
            est.update_mm(x, v, f);
        }
        let p = est.params();
        let mut worst: f64 = 0.0;
        for i in 4000..4400 {
            let (x, v, f) = hc_excited(0.1, 1.5, 0.003, i as f64 * 5e-3);
            worst = worst.max((p.force(x * 1e-3, v * 1e-3) - f).abs() / f);
        }
        assert!(worst < 0.03, "relative prediction error {worst}");
    }

    #[test]
    fn gating_leaves_theta_and_p_bit_identical_and_nothing_makes_nan() {
        let mut kv = KelvinVoigtEstimator::new(EstimatorConfig::default(), 5e-3).unwrap();
        let mut hc = HuntCrossleyEstimator::new(EstimatorConfig::default(), 5e-3).unwrap();
        assert!(kv.update_mm(3.0, 1.0, 0.5) && hc.update_mm(3.0, 1.0, 0.5));
        let (kv0, hc0) = (*kv.ewrls(), *hc.ewrls());
        let bad = [
            (0.0, 1.0, 1.0),
            (0.1, 1.0, 1.0),  // x <= 0.1 mm
            (-2.0, 1.0, 1.0), // above the contact point
            (3.0, 1.0, 0.1),  // F <= 0.1 N
            (3.0, 1.0, 0.0),
            (3.0, 1.0, -1.0),
            (f64::NAN, 1.0, 1.0),
            (3.0, f64::NAN, 1.0),
            (3.0, 1.0, f64::NAN),
            (f64::INFINITY, 1.0, 1.0),
            (3.0, f64::INFINITY, 1.0),
            (3.0, 1.0, f64::INFINITY),
        ];
        for (x, v, f) in bad {
            assert!(!kv.update_mm(x, v, f), "{x} {v} {f}");
            assert!(!hc.update_mm(x, v, f), "{x} {v} {f}");
            let same =
                |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(same(kv.ewrls().theta().as_slice(), kv0.theta().as_slice()));
            assert!(same(
                kv.ewrls().covariance().as_slice(),
                kv0.covariance().as_slice()
            ));
            assert!(same(hc.ewrls().theta().as_slice(), hc0.theta().as_slice()));
            assert!(same(
                hc.ewrls().covariance().as_slice(),
                hc0.covariance().as_slice()
            ));
        }
        // Whole steps with hostile inputs: the state stays finite.
        for i in 0..500 {
            let t = i as f64 * 5e-3;
            let p = match i % 5 {
                0 => Vec3::splat(f64::NAN),
                1 => Vec3::new(0.0, 0.0, -1e-3 * i as f64),
                2 => Vec3::ZERO,
                3 => Vec3::new(0.0, 0.0, f64::INFINITY),
                _ => Vec3::new(0.0, 0.0, -0.004),
            };
            let f = match i % 3 {
                0 => Vec3::new(0.0, 0.0, f64::NAN),
                1 => Vec3::new(0.0, 0.0, -0.5),
                _ => Vec3::new(0.0, 0.0, 0.2 + 1e-3 * (i % 7) as f64),
            };
            let s = hc.step(t, 5e-3, p, f);
            let s2 = kv.step(t, 5e-3, p, f);
            assert!(s.depth.is_finite() && s2.depth.is_finite());
        }
        for v in hc.theta().iter().chain(kv.theta().iter()) {
            assert!(v.is_finite());
        }
        let p = hc.params();
        assert!(p.stiffness.is_finite() && p.damping.is_finite() && p.exponent.is_finite());
    }

    #[test]
    fn mm_inside_si_outside() {
        // The same Kelvin-Voigt truth (400 N/m, 10 N s/m), fed through the SI edge for 1 s at
        // 200 Hz: the mm estimator has it; the same EWRLS run directly on SI numbers (P0 = I now a
        // strong prior in metres) is still near theta0.
        let cfg = EstimatorConfig::default();
        let mut est = KelvinVoigtEstimator::new(cfg, 5e-3).unwrap();
        let mut si = Ewrls::new(SVector::<f64, 2>::new(50.0, 10.0), cfg.ewrls).unwrap();
        for i in 0..200 {
            let t = i as f64 * 5e-3;
            let x = 4e-3 + 2e-3 * (3.0 * t).sin(); // m
            let v = 6e-3 * (3.0 * t).cos(); // m/s
            let f = 400.0 * x + 10.0 * v;
            est.update_mm(x * MM, v * MM, f);
            si.update(&SVector::<f64, 2>::new(x, v), f);
        }
        let p = est.params();
        assert!((p.stiffness - 400.0).abs() < 1.0, "{}", p.stiffness);
        assert!(
            (si.theta()[0] - 50.0).abs() < 5.0,
            "in metres the prior still holds K near 50 N/m: {}",
            si.theta()[0]
        );
    }

    #[test]
    fn latches_on_the_filtered_force_and_rearms() {
        let cfg = EstimatorConfig::default();
        let mut est = KelvinVoigtEstimator::new(cfg, 5e-3).unwrap();
        // Out of contact, noise of +-0.04 N (raw spikes above 0.05 N) does not latch.
        for i in 0..400 {
            let noise = if i % 2 == 0 { -0.06 } else { 0.06 };
            let s = est.step(
                i as f64 * 5e-3,
                5e-3,
                Vec3::ZERO,
                Vec3::new(0.0, 0.0, noise),
            );
            assert!(!s.in_contact, "latched on noise at {i}");
        }
        // Press into a 0.5 N/mm surface at z = -1 mm, moving down at 2 mm/s.
        let mut latched_at = None;
        for i in 400..1400 {
            let t = i as f64 * 5e-3;
            let z = -2e-3 * (t - 2.0);
            let f = (-(z + 1e-3)).max(0.0) * 500.0;
            let s = est.step(t, 5e-3, Vec3::new(0.0, 0.0, z), Vec3::new(0.0, 0.0, f));
            if s.in_contact && latched_at.is_none() {
                latched_at = Some(t);
                let c = est.contact().unwrap();
                assert!(c.force > 0.05 && c.force < 0.06, "{}", c.force);
            }
        }
        let c = *est.contact().unwrap();
        assert!(c.point.z < -1e-3, "latched past the surface: {}", c.point.z);
        assert!(latched_at.unwrap() > 2.5);
        // Leave: the latch re-arms.
        for i in 0..400 {
            let s = est.step(7.0 + i as f64 * 5e-3, 5e-3, Vec3::ZERO, Vec3::ZERO);
            if i > 100 {
                assert!(!s.in_contact);
            }
        }
        assert!(est.contact().is_none());
    }
}
