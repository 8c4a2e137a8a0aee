//! Timing statistics of the servo loop, written by the servo thread and read by anyone while it runs.
//!
//! A histogram of fixed log-linear buckets (32 per power of two, so a quantile is within about 3 % of
//! the true value) held in atomics: recording is a couple of relaxed atomic adds, never a lock or an
//! allocation, and readers take a consistent-enough snapshot at any time.

use std::sync::atomic::{AtomicU64, Ordering};

const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
/// Values up to 2^40 ns (about 18 minutes) have their own bucket; larger ones share the last.
const MAX_MAGNITUDE: usize = 40;
const BUCKETS: usize = (MAX_MAGNITUDE - SUB_BITS as usize + 2) * SUB;

fn bucket_of(ns: u64) -> usize {
    if ns < SUB as u64 {
        return ns as usize;
    }
    let m = 63 - ns.leading_zeros() as usize; // position of the top bit, >= SUB_BITS
    if m > MAX_MAGNITUDE {
        return BUCKETS - 1;
    }
    let sub = ((ns >> (m - SUB_BITS as usize)) as usize) & (SUB - 1);
    (m - SUB_BITS as usize + 1) * SUB + sub
}

/// The smallest value of a bucket (ns).
fn bucket_low(b: usize) -> u64 {
    if b < SUB {
        return b as u64;
    }
    let m = b / SUB + SUB_BITS as usize - 1;
    let sub = (b % SUB) as u64;
    (1u64 << m) | (sub << (m - SUB_BITS as usize))
}

/// A concurrent histogram of durations in nanoseconds.
#[derive(Debug)]
pub struct Histogram {
    buckets: Box<[AtomicU64]>,
    count: AtomicU64,
    sum: AtomicU64,
    max: AtomicU64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its buckets once, here).
    pub fn new() -> Self {
        Histogram {
            buckets: (0..BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            count: AtomicU64::new(0),
            sum: AtomicU64::new(0),
            max: AtomicU64::new(0),
        }
    }

    /// Records one value (ns). `[servo]`
    #[inline]
    pub fn record(&self, ns: u64) {
        self.buckets[bucket_of(ns)].fetch_add(1, Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum.fetch_add(ns, Ordering::Relaxed);
        self.max.fetch_max(ns, Ordering::Relaxed);
    }

    /// Empties the histogram.
    pub fn clear(&self) {
        for b in self.buckets.iter() {
            b.store(0, Ordering::Relaxed);
        }
        self.count.store(0, Ordering::Relaxed);
        self.sum.store(0, Ordering::Relaxed);
        self.max.store(0, Ordering::Relaxed);
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// A summary: count, mean, p50, p99, p99.9 and max, in seconds.
    pub fn summary(&self) -> Summary {
        let counts: Vec<u64> = self
            .buckets
            .iter()
            .map(|b| b.load(Ordering::Relaxed))
            .collect();
        let total: u64 = counts.iter().sum();
        let q = |p: f64| -> f64 {
            if total == 0 {
                return 0.0;
            }
            let rank = ((p * total as f64).ceil() as u64).clamp(1, total);
            let mut seen = 0;
            for (i, c) in counts.iter().enumerate() {
                seen += c;
                if seen >= rank {
                    // The middle of the bucket: within half a bucket width of any value in it.
                    let lo = bucket_low(i);
                    let hi = if i + 1 < BUCKETS {
                        bucket_low(i + 1)
                    } else {
                        lo
                    };
                    return (lo + hi) as f64 * 0.5e-9;
                }
            }
            0.0
        };
        let n = self.count.load(Ordering::Relaxed);
        Summary {
            count: n,
            mean: if n == 0 {
                0.0
            } else {
                self.sum.load(Ordering::Relaxed) as f64 / n as f64 * 1e-9
            },
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: self.max.load(Ordering::Relaxed) as f64 * 1e-9,
        }
    }
}

/// A distribution's summary, in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Summary {
    /// Number of values.
    pub count: u64,
    /// Mean (s).
    pub mean: f64,
    /// Median (s).
    pub p50: f64,
    /// 99th percentile (s).
    pub p99: f64,
    /// 99.9th percentile (s).
    pub p999: f64,
    /// Largest value (s), exact.
    pub max: f64,
}

/// Live statistics of a servo loop.
#[derive(Debug, Default)]
pub struct LoopStats {
    /// |actual period - nominal period| of every tick after the first.
    pub period_error: Histogram,
    /// How late each tick started against its absolute deadline.
    pub lateness: Histogram,
    /// How long each tick's work took.
    pub compute: Histogram,
    /// Ticks run.
    pub ticks: AtomicU64,
    /// Ticks that started more than one period late (their deadlines were skipped, not bunched).
    pub overruns: AtomicU64,
    /// Ticks on which the watchdog zeroed the forces.
    pub watchdog_trips: AtomicU64,
}

/// A snapshot of [`LoopStats`].
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LoopSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks more than one period late.
    pub overruns: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Period error distribution (s).
    pub period_error: Summary,
    /// Lateness distribution (s).
    pub lateness: Summary,
    /// Tick compute-time distribution (s).
    pub compute: Summary,
}

impl LoopStats {
    /// A snapshot.
    pub fn summary(&self) -> LoopSummary {
        LoopSummary {
            ticks: self.ticks.load(Ordering::Relaxed),
            overruns: self.overruns.load(Ordering::Relaxed),
            watchdog_trips: self.watchdog_trips.load(Ordering::Relaxed),
            period_error: self.period_error.summary(),
            lateness: self.lateness.summary(),
            compute: self.compute.summary(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotonic_and_within_three_percent() {
        let mut last = 0;
        for ns in (0..5000u64).chain((1..60).map(|k| 1u64 << (k % 41)).chain([u64::MAX])) {
            let b = bucket_of(ns);
            let lo = bucket_low(b);
            assert!(lo <= ns || b == BUCKETS - 1, "{ns} below its bucket {lo}");
            if ns >= SUB as u64 && b < BUCKETS - 1 {
                let hi = bucket_low(b + 1);
                assert!(ns < hi, "{ns} at or above the next bucket {hi}");
                assert!(
                    (hi - lo) as f64 <= lo as f64 / 32.0 + 1.0,
                    "bucket {lo}..{hi} too wide"
                );
            }
        }
        for ns in 0..5000u64 {
            let b = bucket_of(ns);
            assert!(b >= last, "bucket order at {ns}");
            last = b;
        }
    }

    #[test]
    fn quantiles_of_a_known_distribution() {
        let h = Histogram::new();
        for us in 1..=1000u64 {
            h.record(us * 1000);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50 - 500e-6).abs() < 500e-6 * 0.03, "p50 {}", s.p50);
        assert!((s.p99 - 990e-6).abs() < 990e-6 * 0.03, "p99 {}", s.p99);
        assert_eq!(s.max, 1000e-6);
        assert!((s.mean - 500.5e-6).abs() < 1e-12);
        h.clear();
        assert_eq!(h.summary(), Summary::default());
    }
}
