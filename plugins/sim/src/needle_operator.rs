//! A simulated operator for the needle-insertion experiments (docs/passivity.md): a hand holding the master
//! that advances, feels, stops and regulates, as people do.
//!
//! The hand's intent moves deeper at the trial speed and is coupled to the handle by a hand impedance
//! (k_h, b_h). The operator perceives `|F_kinesthetic| + g_c |F_cutaneous|` (the force the device applies
//! to the handle, and the fingertip display's force; g_c < 1: skin is a weaker channel) after a
//! reaction delay. Once the percept crosses the stop threshold the operator stops advancing and
//! regulates for `regulate_time`: retracts at `k_r (P - threshold)` while the percept exceeds the
//! threshold, advances slowly again when it drops below half of it, holds in between. Then the trial
//! ends. Every constant is a parameter; none is tuned to a published result.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use haptix::Vec3;

use crate::models::{HandInput, Operator};

/// One simulated subject: the draws that make people differ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeedleSubject {
    /// Insertion speed of the intent (m/s), 5-15 mm/s.
    pub speed: f64,
    /// Reaction delay (s), 0.12-0.18.
    pub reaction_delay: f64,
    /// Weight of the cutaneous percept, 0.5-0.7.
    pub cutaneous_gain: f64,
    /// Stop threshold on the percept (N), 0.5-1.
    pub threshold: f64,
}

impl NeedleSubject {
    /// A seeded draw from the ranges of docs/passivity.md.
    pub fn draw(rng: &mut impl rand::Rng) -> NeedleSubject {
        NeedleSubject {
            speed: rng.random_range(0.005..=0.015),
            reaction_delay: rng.random_range(0.12..=0.18),
            cutaneous_gain: rng.random_range(0.5..=0.7),
            threshold: rng.random_range(0.5..=1.0),
        }
    }

    /// This subject on one trial: every value varied by up to +-`spread` (0.1 for +-10 %).
    pub fn vary(&self, rng: &mut impl rand::Rng, spread: f64) -> NeedleSubject {
        let mut v = |x: f64| x * (1.0 + rng.random_range(-spread..=spread));
        NeedleSubject {
            speed: v(self.speed),
            reaction_delay: v(self.reaction_delay),
            cutaneous_gain: v(self.cutaneous_gain),
            threshold: v(self.threshold),
        }
    }
}

/// The operator's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeedleOperatorParams {
    /// The subject.
    pub subject: NeedleSubject,
    /// Hand stiffness k_h (N/m). 200.
    pub hand_stiffness: f64,
    /// Hand damping b_h (N s/m). 10.
    pub hand_damping: f64,
    /// Retraction gain k_r (m/s per N). 0.01.
    pub retract_gain: f64,
    /// How long the operator regulates after the stop (s). 2.
    pub regulate_time: f64,
    /// Slow re-advance speed as a fraction of the trial speed. 0.2.
    pub slow_fraction: f64,
    /// Where the intent starts (m).
    pub start: Vec3,
}

impl NeedleOperatorParams {
    /// The defaults of docs/passivity.md for a subject, starting at `start`.
    pub fn new(subject: NeedleSubject, start: Vec3) -> Self {
        NeedleOperatorParams {
            subject,
            hand_stiffness: 200.0,
            hand_damping: 10.0,
            retract_gain: 0.01,
            regulate_time: 2.0,
            slow_fraction: 0.2,
            start,
        }
    }
}

/// What the operator is doing, readable from outside the device.
#[derive(Debug, Default)]
pub struct NeedleOperatorStatus {
    done: AtomicBool,
    stopped_at: AtomicU64,
    intent: AtomicU64,
}

impl NeedleOperatorStatus {
    /// True once the trial is over.
    pub fn done(&self) -> bool {
        self.done.load(Ordering::Relaxed)
    }
    /// When the percept first crossed the threshold (s), if it has.
    pub fn stopped_at(&self) -> Option<f64> {
        let v = f64::from_bits(self.stopped_at.load(Ordering::Relaxed));
        (v > 0.0).then_some(v)
    }
    /// The intent's depth (m).
    pub fn intent(&self) -> f64 {
        f64::from_bits(self.intent.load(Ordering::Relaxed))
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Advancing,
    Regulating { since: f64 },
    Done,
}

/// The needle operator. See the [module docs](self).
#[derive(Debug)]
pub struct NeedleOperator {
    p: NeedleOperatorParams,
    phase: Phase,
    intent: f64,
    intent_v: f64,
    last_t: Option<f64>,
    /// Percept history (time, percept): a ring, allocated once.
    history: Vec<(f64, f64)>,
    head: usize,
    len: usize,
    /// Index of the newest entry old enough to be felt (None before any is).
    read: Option<usize>,
    status: Arc<NeedleOperatorStatus>,
}

const HISTORY: usize = 1 << 13;

impl NeedleOperator {
    /// A fresh operator.
    pub fn new(p: NeedleOperatorParams) -> NeedleOperator {
        NeedleOperator {
            intent: p.start.z,
            p,
            phase: Phase::Advancing,
            intent_v: 0.0,
            last_t: None,
            history: vec![(0.0, 0.0); HISTORY],
            head: 0,
            len: 0,
            read: None,
            status: Arc::new(NeedleOperatorStatus::default()),
        }
    }

    /// The shared status.
    pub fn status(&self) -> Arc<NeedleOperatorStatus> {
        self.status.clone()
    }

    /// The percept as it was `reaction_delay` ago (zero before that much history exists). The time
    /// it looks back to only moves forward, so a cursor makes this O(1) per call.
    fn delayed_percept(&mut self, t: f64) -> f64 {
        let target = t - self.p.subject.reaction_delay;
        let oldest = (self.head + HISTORY - self.len) % HISTORY;
        let mut i = self.read.unwrap_or(oldest);
        if self.read.is_none() {
            if self.len == 0 || self.history[oldest].0 > target {
                return 0.0;
            }
            self.read = Some(oldest);
        }
        loop {
            let next = (i + 1) % HISTORY;
            if next == self.head || self.history[next].0 > target {
                break;
            }
            i = next;
        }
        self.read = Some(i);
        self.history[i].1
    }
}

impl Operator for NeedleOperator {
    fn hand_force(&mut self, input: &HandInput) -> Vec3 {
        let t = input.t;
        let dt = self.last_t.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t = Some(t);
        let percept = input.device_force.length()
            + self.p.subject.cutaneous_gain * input.fingertip_force.length();
        self.history[self.head] = (t, percept);
        self.head = (self.head + 1) % HISTORY;
        self.len = (self.len + 1).min(HISTORY);
        let felt = self.delayed_percept(t);
        let th = self.p.subject.threshold;
        self.intent_v = match self.phase {
            Phase::Advancing => {
                if felt > th {
                    self.phase = Phase::Regulating { since: t };
                    self.status.stopped_at.store(t.to_bits(), Ordering::Relaxed);
                    0.0
                } else {
                    self.p.subject.speed
                }
            }
            Phase::Regulating { since } => {
                if t - since > self.p.regulate_time {
                    self.phase = Phase::Done;
                    self.status.done.store(true, Ordering::Relaxed);
                    0.0
                } else if felt > th {
                    -self.p.retract_gain * (felt - th)
                } else if felt < th / 2.0 {
                    self.p.slow_fraction * self.p.subject.speed
                } else {
                    0.0
                }
            }
            Phase::Done => 0.0,
        };
        self.intent += self.intent_v * dt;
        self.status
            .intent
            .store(self.intent.to_bits(), Ordering::Relaxed);
        let target = Vec3::new(self.p.start.x, self.p.start.y, self.intent);
        let target_v = Vec3::new(0.0, 0.0, self.intent_v);
        self.p.hand_stiffness * (target - input.position)
            + self.p.hand_damping * (target_v - input.velocity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(t: f64, z: f64, f: f64) -> HandInput {
        HandInput {
            t,
            position: Vec3::new(0.0, 0.0, z),
            device_force: Vec3::new(0.0, 0.0, -f),
            ..Default::default()
        }
    }

    #[test]
    fn advances_then_stops_after_the_reaction_delay_then_ends() {
        let subject = NeedleSubject {
            speed: 0.01,
            reaction_delay: 0.15,
            cutaneous_gain: 0.6,
            threshold: 0.8,
        };
        let mut op = NeedleOperator::new(NeedleOperatorParams::new(subject, Vec3::ZERO));
        let status = op.status();
        let dt = 1e-3;
        let mut t = 0.0;
        // 1 s of free advance: the intent goes 10 mm deeper.
        while t < 1.0 {
            op.hand_force(&input(t, op.intent, 0.0));
            t += dt;
        }
        assert!((status.intent() - 0.01).abs() < 2e-5, "{}", status.intent());
        // A 1 N percept from t = 1 s: felt 0.15 s later.
        while status.stopped_at().is_none() {
            op.hand_force(&input(t, op.intent, 1.0));
            t += dt;
        }
        assert!(
            (status.stopped_at().unwrap() - 1.15).abs() < 2.5e-3,
            "{:?}",
            status.stopped_at()
        );
        // While it still feels 1 N > 0.8 N it retracts at 0.01 (1 - 0.8) = 2 mm/s.
        let before = status.intent();
        for _ in 0..500 {
            op.hand_force(&input(t, op.intent, 1.0));
            t += dt;
        }
        assert!((before - status.intent() - 0.002 * 0.5).abs() < 1e-5);
        while !status.done() {
            op.hand_force(&input(t, op.intent, 1.0));
            t += dt;
        }
        assert!(
            (t - 1.15 - 2.0).abs() < 0.01,
            "ends after regulating for 2 s: {t}"
        );
    }

    #[test]
    fn the_cutaneous_percept_counts_with_its_gain() {
        let subject = NeedleSubject {
            speed: 0.01,
            reaction_delay: 0.0,
            cutaneous_gain: 0.5,
            threshold: 0.8,
        };
        let mut op = NeedleOperator::new(NeedleOperatorParams::new(subject, Vec3::ZERO));
        let s = op.status();
        // 1.4 N on the fingertip is perceived as 0.7 N: below the threshold.
        let mut i = input(0.0, 0.0, 0.0);
        i.fingertip_force = Vec3::new(0.0, 0.0, 1.4);
        op.hand_force(&i);
        i.t = 0.1;
        op.hand_force(&i);
        assert!(s.stopped_at().is_none());
        i.fingertip_force = Vec3::new(0.0, 0.0, 1.8);
        i.t = 0.2;
        op.hand_force(&i);
        assert!(s.stopped_at().is_some());
    }
}
