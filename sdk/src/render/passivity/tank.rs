//! Energy tanks and energy packets (docs/passivity.md).
//!
//! Each side owns a tank H (J). Every tick the side pays the exact work its device did over the last
//! sample, `F(k-1) . (x(k) - x(k-1))` with the force actually applied, and sends a fraction `beta` of
//! what is left to the other side as an energy packet. Packets are numbered; a repeated or stale packet
//! is dropped, so duplication never creates energy and loss only loses it. A tank never holds more
//! than `h_max`: energy above it, from a packet or from work the device harvested, is discarded and
//! counted (a fuller tank would loosen the bound on what the side can release later).

use std::sync::atomic::{AtomicU64, Ordering};

use crate::channel::{Message, Seen, SeqWindow};
use crate::error::{Error, Result};

/// Running totals of a tank, for energy bookkeeping (J).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TankTotals {
    /// Energy the tank started with.
    pub initial: f64,
    /// Work the side's device did, summed: `sum F(k-1) . (x(k) - x(k-1))`.
    pub work: f64,
    /// Energy sent to the other side in packets.
    pub sent: f64,
    /// Energy received from the other side and accepted.
    pub received: f64,
    /// Energy received but refused because the tank was at its ceiling.
    pub discarded: f64,
    /// Energy harvested from the device (negative work) but discarded at the ceiling.
    pub spilled: f64,
    /// Packets dropped as repeats or as older than the window.
    pub repeats: u64,
}

/// One side's energy tank.
#[derive(Debug, Clone)]
pub struct EnergyTank {
    h: f64,
    beta: f64,
    h_max: Option<f64>,
    floor: f64,
    window: SeqWindow,
    next_seq: u64,
    totals: TankTotals,
}

impl EnergyTank {
    /// A tank holding `initial` J that sends `beta` of its energy each tick, with an optional ceiling.
    pub fn new(initial: f64, beta: f64, h_max: Option<f64>) -> Result<EnergyTank> {
        if !(initial.is_finite() && initial >= 0.0) {
            return Err(Error::invalid(format!(
                "initial tank energy must be finite and >= 0 J, got {initial}"
            )));
        }
        if !(beta.is_finite() && (0.0..=1.0).contains(&beta)) {
            return Err(Error::invalid(format!(
                "beta must be in [0, 1], got {beta}"
            )));
        }
        if let Some(m) = h_max
            && !(m.is_finite() && m >= initial)
        {
            return Err(Error::invalid(format!(
                "h_max must be finite and >= the initial energy, got {m}"
            )));
        }
        Ok(EnergyTank {
            h: initial,
            beta,
            h_max,
            floor: 0.0,
            window: SeqWindow::default(),
            next_seq: 1,
            totals: TankTotals {
                initial,
                ..Default::default()
            },
        })
    }

    /// The same tank with a floor `h_min` (J, finite, `>= 0`, at most the ceiling): it never sends
    /// energy it holds below the floor, so what the floor holds stays on this side for the error of
    /// the passivity layer's work prediction.
    pub fn with_floor(mut self, h_min: f64) -> Result<EnergyTank> {
        if !(h_min.is_finite() && h_min >= 0.0 && self.h_max.is_none_or(|m| h_min <= m)) {
            return Err(Error::invalid(format!(
                "tank floor must be finite, >= 0 J and at most the ceiling, got {h_min}"
            )));
        }
        self.floor = h_min;
        Ok(self)
    }

    /// The fraction of the energy above the floor sent per tick.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The floor (J): energy below it is never sent.
    pub fn floor(&self) -> f64 {
        self.floor
    }

    /// Energy in the tank now (J).
    pub fn energy(&self) -> f64 {
        self.h
    }

    /// The running totals.
    pub fn totals(&self) -> TankTotals {
        self.totals
    }

    /// Pays for the work the device did over the last sample (J; negative work fills the tank).
    #[inline]
    pub fn pay(&mut self, work: f64) {
        if work.is_finite() {
            self.h -= work;
            self.totals.work += work;
            if let Some(m) = self.h_max
                && self.h > m
            {
                self.totals.spilled += self.h - m;
                self.h = m;
            }
        }
    }

    /// Takes in an energy packet; repeats and stale packets are dropped.
    #[inline]
    pub fn receive(&mut self, seq: u64, joules: f64) {
        if !(joules.is_finite() && joules >= 0.0) {
            return;
        }
        if self.window.check(seq) == Seen::Replay {
            self.totals.repeats += 1;
            return;
        }
        self.window.accept(seq);
        let room = self.h_max.map_or(f64::INFINITY, |m| (m - self.h).max(0.0));
        let taken = joules.min(room);
        self.h += taken;
        self.totals.received += taken;
        self.totals.discarded += joules - taken;
    }

    /// The packet to send this tick, if the tank holds energy above its floor: `beta (H - H_min)`
    /// leaves the tank.
    #[inline]
    pub fn emit(&mut self, t: f64) -> Option<Message> {
        if self.h <= self.floor || self.beta == 0.0 {
            return None;
        }
        let out = self.beta * (self.h - self.floor);
        self.h -= out;
        self.totals.sent += out;
        let seq = self.next_seq;
        self.next_seq += 1;
        Some(Message::Energy {
            t,
            seq,
            joules: out,
        })
    }
}

/// A tank's state published each tick for another thread (a test, a status line): no locks.
#[derive(Debug, Default)]
pub struct TankProbe {
    values: [AtomicU64; 7],
    repeats: AtomicU64,
}

impl TankProbe {
    /// Publishes the tank's energy and totals. `[servo]`
    #[inline]
    pub fn publish(&self, tank: &EnergyTank) {
        let t = tank.totals;
        for (slot, v) in self.values.iter().zip([
            tank.h,
            t.initial,
            t.work,
            t.sent,
            t.received,
            t.discarded,
            t.spilled,
        ]) {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
        self.repeats.store(t.repeats, Ordering::Relaxed);
    }

    /// The last published (energy, totals).
    pub fn read(&self) -> (f64, TankTotals) {
        let v = |i: usize| f64::from_bits(self.values[i].load(Ordering::Relaxed));
        (
            v(0),
            TankTotals {
                initial: v(1),
                work: v(2),
                sent: v(3),
                received: v(4),
                discarded: v(5),
                spilled: v(6),
                repeats: self.repeats.load(Ordering::Relaxed),
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_move_energy_and_repeats_never_create_it() {
        let mut a = EnergyTank::new(0.010, 0.1, Some(0.050)).unwrap();
        let mut b = EnergyTank::new(0.010, 0.1, Some(0.050)).unwrap();
        let Some(Message::Energy { seq, joules, .. }) = a.emit(0.0) else {
            panic!()
        };
        assert!((joules - 0.001).abs() < 1e-15 && (a.energy() - 0.009).abs() < 1e-15);
        b.receive(seq, joules);
        b.receive(seq, joules); // duplicated by the channel
        assert!((b.energy() - 0.011).abs() < 1e-15);
        assert_eq!(b.totals().repeats, 1);
        // Work paid leaves; negative work (the operator pushing against the force) fills.
        b.pay(0.002);
        b.pay(-0.0005);
        assert!((b.energy() - 0.0095).abs() < 1e-15);
        // The ceiling discards and counts.
        b.receive(seq + 1, 0.1);
        assert!((b.energy() - 0.050).abs() < 1e-15);
        assert!((b.totals().discarded - (0.1 - 0.0405)).abs() < 1e-12);
        // Harvested work cannot lift a tank past its ceiling either: the excess is spilled.
        let mut full = EnergyTank::new(0.049, 0.1, Some(0.050)).unwrap();
        full.pay(-0.003);
        assert!((full.energy() - 0.050).abs() < 1e-15, "{}", full.energy());
        assert!((full.totals().spilled - 0.002).abs() < 1e-15);
        assert!((full.totals().work + 0.003).abs() < 1e-15);
        // Energy below the floor stays: 10 mJ with a 4 mJ floor sends 0.1 * 6 mJ.
        let mut floored = EnergyTank::new(0.010, 0.1, Some(0.050))
            .unwrap()
            .with_floor(0.004)
            .unwrap();
        let Some(Message::Energy { joules, .. }) = floored.emit(0.0) else {
            panic!()
        };
        assert!((joules - 0.0006).abs() < 1e-15 && (floored.energy() - 0.0094).abs() < 1e-15);
        floored.pay(0.0060);
        assert!(
            floored.emit(0.0).is_none(),
            "below its floor a tank sends nothing"
        );
        assert!(
            EnergyTank::new(0.01, 0.1, Some(0.02))
                .unwrap()
                .with_floor(0.03)
                .is_err()
        );
        assert!(
            EnergyTank::new(0.01, 0.1, None)
                .unwrap()
                .with_floor(f64::NAN)
                .is_err()
        );
        // Empty tanks send nothing.
        let mut empty = EnergyTank::new(0.0, 0.1, None).unwrap();
        assert!(empty.emit(0.0).is_none());
        assert!(EnergyTank::new(-1.0, 0.1, None).is_err());
        assert!(EnergyTank::new(0.01, 1.5, None).is_err());
        assert!(EnergyTank::new(0.01, 0.1, Some(0.001)).is_err());
    }
}
