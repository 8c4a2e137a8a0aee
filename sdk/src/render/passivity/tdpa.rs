//! Time-domain passivity (Ryu and Hannaford) as a passivity layer (DESIGN 8.2).
//!
//! Observer with exact pairing, `E(n) = E(n-1) - F(n-1) . (x(n) - x(n-1))`: the product of the
//! zero-order-held force and the position increment is the exact work, where `f(n) v(n) Ts` misses the
//! energy a sampled stiff wall creates. Controller: when `E < 0` and `|v| > v_min`, add a damping
//! `a = min(-E / (Ts |v|^2), a_max)` that dissipates the deficit over the next sample; otherwise the
//! force passes unchanged, bit for bit.
//!
//! Sign convention: `F` is the force the device applies (positive work empties the observer), so the
//! dissipating correction is `F' = F - a v`. (DESIGN 8.2 writes `F + a v` with the opposite sign of
//! `F`; the two agree.)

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

/// A one-port TDPA observer and controller, as in DESIGN 8.2.
#[derive(Debug, Clone, Copy)]
pub struct TdpaObserver {
    /// The observed energy (J).
    pub energy: f64,
    cfg: TdpaConfig,
    last: Option<(crate::Vec3, crate::Vec3)>,
}

impl TdpaObserver {
    /// An observer starting at `energy` J.
    pub fn new(energy: f64, cfg: TdpaConfig) -> Self {
        TdpaObserver {
            energy,
            cfg,
            last: None,
        }
    }

    /// One step at position `x` (m) and velocity `v` (m/s) with the desired force `f` (N): observes
    /// the work of the previous force, corrects `f`, and credits the energy the correction will
    /// dissipate over the next sample (`a |v|^2 Ts`). Returns the force to apply.
    pub fn step(&mut self, x: crate::Vec3, v: crate::Vec3, f: crate::Vec3, dt: f64) -> crate::Vec3 {
        if let Some((x_prev, f_prev)) = self.last {
            self.energy -= f_prev.dot(x - x_prev);
        }
        let (out, a) = correct(&self.cfg, f, v, self.energy, dt);
        self.energy += a * v.length_squared() * dt;
        self.last = Some((x, out));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    #[test]
    fn single_step_values() {
        let cfg = TdpaConfig {
            v_min: 1e-4,
            a_max: 1000.0,
        };
        let mut o = TdpaObserver::new(0.0, cfg);
        // First step: nothing observed yet, energy 0: the force passes.
        let f0 = Vec3::new(0.0, 0.0, 1.0);
        assert_eq!(o.step(Vec3::ZERO, Vec3::ZERO, f0, 1e-3), f0);
        // 1 N held over 1 mm: 1 mJ of work, E = -1 mJ. At 0.1 m/s and 1 ms:
        // a = 1e-3 / (1e-3 * 0.01) = 100 N s/m, F' = F - a v = 1 - 10 = -9 N, E back to 0.
        let f = o.step(
            Vec3::new(0.0, 0.0, 1e-3),
            Vec3::new(0.0, 0.0, 0.1),
            f0,
            1e-3,
        );
        assert!((o.energy - 0.0).abs() < 1e-15, "{}", o.energy);
        assert!((f.z - (-9.0)).abs() < 1e-12, "{f}");
        // Capped at a_max.
        let (f, a) = correct(
            &TdpaConfig {
                v_min: 1e-4,
                a_max: 50.0,
            },
            f0,
            Vec3::new(0.0, 0.0, 0.1),
            -1e-3,
            1e-3,
        );
        assert_eq!(a, 50.0);
        assert!((f.z - (1.0 - 5.0)).abs() < 1e-12);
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
