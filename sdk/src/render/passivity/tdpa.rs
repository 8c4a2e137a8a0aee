//! Time-domain passivity (Ryu and Hannaford) as a passivity layer (docs/passivity.md).
//!
//! Observer with exact pairing: the product of the zero-order-held force and the position increment,
//! `F(n-1) . (x(n) - x(n-1))`, is the exact work, where `f(n) v(n) Ts` misses the energy a sampled
//! stiff wall creates. Controller: when the energy `E < 0` and `|v| > v_min`, add a damping
//! `a = min(-E / (Ts |v|^2), a_max)` that dissipates the deficit over the next sample; otherwise the
//! force passes unchanged, bit for bit.
//!
//! Two uses. [`TdpaObserver`] is the one-port of Ryu and Hannaford as published: the observer sums
//! the work of the *uncorrected* force and adds the previous step's dissipation `a |v|^2 Ts`. In the
//! pipeline (`Layer::Tdpa`) the side's tank is the observer: it is charged with the force the device
//! really applied (corrected, and after the safety layer), so it already holds the dissipation and
//! adds none; and because haptix applies a force one tick after deciding it, the controller acts on
//! the balance *predicted* after the new force's work (see the [module docs](super)), not on the
//! deficit after the fact.
//!
//! Sign convention: `F` is the force the device applies (positive work empties the observer), so the
//! dissipating correction is `F' = F - a v`. (Papers that take `F` as the force on the device
//! write `F + a v`; the two agree.)

/// TDPA settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdpaConfig {
    /// Below this speed (m/s) no damping is added (it would need an unbounded coefficient).
    pub v_min: f64,
    /// Largest damping coefficient (N s/m). Default 200: haptix applies a force one tick after it is
    /// computed, and a damper acting one tick late on a mass m is unstable above about m / Ts
    /// (0.2 kg at 1 kHz: 200 N s/m), so a larger cap makes things worse, not safer.
    pub a_max: f64,
}

impl Default for TdpaConfig {
    fn default() -> Self {
        TdpaConfig {
            v_min: 1e-4,
            a_max: 200.0,
        }
    }
}

/// The controller alone: the corrected force and the damping coefficient used, for energy `e` (J).
#[inline]
pub fn correct(
    cfg: &TdpaConfig,
    force: crate::Vec3,
    velocity: crate::Vec3,
    e: f64,
    dt: f64,
) -> (crate::Vec3, f64) {
    let v2 = velocity.length_squared();
    if e < 0.0 && v2.sqrt() > cfg.v_min {
        let a = (-e / (dt * v2)).min(cfg.a_max);
        (force - a * velocity, a)
    } else {
        (force, 0.0)
    }
}

/// A one-port TDPA passivity observer and controller as Ryu and Hannaford define it:
/// `E(n) = E(n-1) - f(n-1) . (x(n) - x(n-1)) + a(n-1) |v(n-1)|^2 Ts` with `f` the uncorrected force,
/// then the controller on `E(n)`.
#[derive(Debug, Clone, Copy)]
pub struct TdpaObserver {
    /// The observed energy (J).
    pub energy: f64,
    cfg: TdpaConfig,
    /// Position and uncorrected force of the last step.
    last: Option<(crate::Vec3, crate::Vec3)>,
    /// The dissipation the last correction was sized for, `a |v|^2 Ts` (J).
    dissipation: f64,
}

impl TdpaObserver {
    /// An observer starting at `energy` J.
    pub fn new(energy: f64, cfg: TdpaConfig) -> Self {
        TdpaObserver {
            energy,
            cfg,
            last: None,
            dissipation: 0.0,
        }
    }

    /// One step at position `x` (m) and velocity `v` (m/s) with the desired force `f` (N): observes
    /// the work of the previous uncorrected force and the previous correction's dissipation, then
    /// corrects `f`. Returns the force to apply and the damping used (N s/m).
    pub fn step(
        &mut self,
        x: crate::Vec3,
        v: crate::Vec3,
        f: crate::Vec3,
        dt: f64,
    ) -> (crate::Vec3, f64) {
        if let Some((x_prev, f_prev)) = self.last {
            self.energy += self.dissipation - f_prev.dot(x - x_prev);
        }
        let (out, a) = correct(&self.cfg, f, v, self.energy, dt);
        self.dissipation = a * v.length_squared() * dt;
        self.last = Some((x, f));
        (out, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    #[test]
    fn single_step_values() {
        // Capped at a_max.
        let (f, a) = correct(
            &TdpaConfig {
                v_min: 1e-4,
                a_max: 50.0,
            },
            Vec3::Z,
            Vec3::new(0.0, 0.0, 0.1),
            -1e-3,
            1e-3,
        );
        assert_eq!(a, 50.0);
        assert!((f.z - (1.0 - 5.0)).abs() < 1e-12);
    }

    /// A sequence computed by hand from Ryu and Hannaford's observer (uncorrected force plus the
    /// previous step's `a v^2 Ts`). The old observer, which charged the corrected force *and*
    /// credited `a v^2 Ts`, read +0.9 mJ at step 2 and stopped correcting.
    #[test]
    fn observer_follows_ryu_and_hannaford() {
        let cfg = TdpaConfig {
            v_min: 1e-4,
            a_max: 1000.0,
        };
        let dt = 1e-3;
        let mut o = TdpaObserver::new(0.0, cfg);
        let z = |v: f64| Vec3::new(0.0, 0.0, v);
        // Step 0: nothing observed yet, E = 0: 1 N passes.
        assert_eq!(o.step(z(0.0), z(0.0), z(1.0), dt), (z(1.0), 0.0));
        // Step 1: 1 N held over 1 mm: E = -1 mJ. At 0.1 m/s: a = 1e-3 / (1e-3 * 0.01) = 100 N s/m,
        // F' = 1 - 100 * 0.1 = -9 N, sized to dissipate a v^2 Ts = 1 mJ.
        let (f, a) = o.step(z(1e-3), z(0.1), z(1.0), dt);
        assert!((o.energy + 1e-3).abs() < 1e-15, "{}", o.energy);
        assert!(
            (a - 100.0).abs() < 1e-9 && (f.z + 9.0).abs() < 1e-9,
            "{f} {a}"
        );
        // Step 2: the device moved 0.1 mm. E = -1 mJ - 1 N * 0.1 mm + 1 mJ = -0.1 mJ, which is also
        // the true balance (-1 mJ plus the -9 N actually applied over 0.1 mm: +0.9 mJ).
        let (f, a) = o.step(z(1.1e-3), z(0.1), z(1.0), dt);
        assert!((o.energy + 1e-4).abs() < 1e-15, "{}", o.energy);
        assert!((a - 10.0).abs() < 1e-9 && f.z.abs() < 1e-9, "{f} {a}");
        // Step 3: 0 N applied (corrected) over 0.1 mm: E = -0.1 mJ - 0.1 mJ + 0.1 mJ = -0.1 mJ.
        let (_, a) = o.step(z(1.2e-3), z(0.1), z(1.0), dt);
        assert!((o.energy + 1e-4).abs() < 1e-15, "{}", o.energy);
        assert!((a - 10.0).abs() < 1e-9);
        // At rest nothing is corrected (v below v_min), whatever the deficit.
        let (f, a) = o.step(z(1.2e-3), z(0.0), z(2.0), dt);
        assert_eq!((f, a), (z(2.0), 0.0));
    }

    #[test]
    fn passes_through_bit_identical() {
        let cfg = TdpaConfig::default();
        let f = Vec3::new(0.123456789, -2.5, 1e-7);
        for (e, v) in [
            (0.0, Vec3::X),
            (1e-3, Vec3::X * 5.0),
            (-1.0, Vec3::X * 1e-5),
            (-1.0, Vec3::ZERO),
        ] {
            let (out, a) = correct(&cfg, f, v, e, 1e-3);
            assert_eq!(
                out.to_array().map(f64::to_bits),
                f.to_array().map(f64::to_bits)
            );
            assert_eq!(a, 0.0);
        }
    }
}
