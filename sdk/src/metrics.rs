//! Metrics of teleoperation runs: the prediction error of Batty et al. (Sensors 2022, Sec. 3.1;
//! docs/predictive.md), and small statistics helpers.
//!
//! **Prediction error.** For each slave sample `k_s` (in the palpation phase) find the master
//! reference `k_m`: the master passed the slave's position `x_s[k_s]` before, moving in the same
//! direction as the slave, and the force it rendered there is compared with the force the slave
//! measures now: `e[k_s] = F_m[k_m] - F_s[k_s]`. Precisely (the rule both searches implement):
//!
//! - candidates are master segments `(j, j + 1)` with `t_m[j + 1] < t_s[k_s]` and
//!   `t_s[k_s] - t_m[j] <= W` (window W = 2 s);
//! - a segment matches when `min(x_m[j], x_m[j+1]) <= x_s[k_s] <= max(...)` and, unless the slave is
//!   slower than 0.5 mm/s (then either direction matches), `x_m[j+1] - x_m[j]` has the sign of the
//!   slave velocity;
//! - the latest matching segment is taken, and `k_m` is its endpoint nearer to `x_s[k_s]` (a tie goes
//!   to the later endpoint `j + 1`);
//! - samples without a match are excluded from the statistics and counted.
//!
//! [`find_matches_naive`] is the literal search (every segment, O(N M)); [`find_matches`] scans back
//! from the slave time with an early exit at the first match and skips whole blocks of master
//! samples whose range cannot contain the slave position, O(N (lag / B + B + log M)). A test
//! proves them equal; a 3.6-million-sample record takes well under a second (see the benchmark
//! `metrics/prediction_error_3_6M`).
//!
//! Positions are 1-DoF (the coordinate along the contact normal, in the slave frame), all SI.

use std::ops::Range;

use crate::error::{Error, Result};
use crate::render::filter::LowPass;

/// Master samples: time (s), position (m, 1-DoF in the slave frame), rendered force (N).
#[derive(Debug, Clone, Copy)]
pub struct MasterTrace<'a> {
    /// Times (s), non-decreasing.
    pub t: &'a [f64],
    /// Positions (m).
    pub x: &'a [f64],
    /// Forces rendered on the master (N).
    pub f: &'a [f64],
}

/// Slave samples: time (s), position (m), velocity (m/s), measured force (N).
#[derive(Debug, Clone, Copy)]
pub struct SlaveTrace<'a> {
    /// Times (s).
    pub t: &'a [f64],
    /// Positions (m), the same coordinate as the master's.
    pub x: &'a [f64],
    /// Velocities (m/s).
    pub v: &'a [f64],
    /// Raw measured contact forces (N).
    pub f: &'a [f64],
}

impl MasterTrace<'_> {
    fn validate(&self) -> Result<()> {
        if self.t.len() != self.x.len() || self.t.len() != self.f.len() {
            return Err(Error::invalid("master trace: t, x and f differ in length"));
        }
        if self.t.iter().any(|t| t.is_nan()) || self.t.windows(2).any(|w| w[1] < w[0]) {
            return Err(Error::invalid("master trace: times must be non-decreasing"));
        }
        Ok(())
    }
}

impl SlaveTrace<'_> {
    fn validate(&self) -> Result<()> {
        let n = self.t.len();
        if self.x.len() != n || self.v.len() != n || self.f.len() != n {
            return Err(Error::invalid(
                "slave trace: t, x, v and f differ in length",
            ));
        }
        Ok(())
    }
}

/// Settings of the matching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchConfig {
    /// Search window W (s). Default 2.
    pub window: f64,
    /// Below this slave speed (m/s) either direction matches. Default 0.5e-3 (0.5 mm/s).
    pub slow_speed: f64,
}

impl Default for MatchConfig {
    fn default() -> Self {
        MatchConfig {
            window: 2.0,
            slow_speed: 0.5e-3,
        }
    }
}

/// Whether a master sample at `t` lies before the window of a slave sample at `ts` (`ts - t > W`,
/// or not comparable): the complement of the window test `ts - t <= W`.
#[inline(always)]
fn before_window(ts: f64, t: f64, window: f64) -> bool {
    (ts - t)
        .partial_cmp(&window)
        .is_none_or(std::cmp::Ordering::is_gt)
}

/// Whether master segment `j` matches position `c` with slave velocity `v`.
#[inline(always)]
fn segment_matches(x: &[f64], j: usize, c: f64, v: f64, slow: bool) -> bool {
    let (a, b) = (x[j], x[j + 1]);
    let crosses = a.min(b) <= c && c <= a.max(b);
    crosses && (slow || (b - a) * v > 0.0)
}

/// The nearer endpoint of segment `j` to `c`; a tie goes to `j + 1`.
#[inline(always)]
fn nearer(x: &[f64], j: usize, c: f64) -> usize {
    if (x[j + 1] - c).abs() <= (x[j] - c).abs() {
        j + 1
    } else {
        j
    }
}

/// The master reference of every slave sample in `range`, by the literal rule (every master
/// segment is examined). Quadratic: for tests and small records.
pub fn find_matches_naive(
    master: &MasterTrace<'_>,
    slave: &SlaveTrace<'_>,
    range: Range<usize>,
    config: &MatchConfig,
) -> Result<Vec<Option<usize>>> {
    master.validate()?;
    slave.validate()?;
    let (tm, xm) = (master.t, master.x);
    Ok(range
        .map(|k| {
            let (ts, c, v) = (slave.t[k], slave.x[k], slave.v[k]);
            let slow = v.abs() < config.slow_speed;
            let mut best = None;
            for j in 0..tm.len().saturating_sub(1) {
                let eligible = tm[j + 1] < ts && ts - tm[j] <= config.window;
                if eligible && segment_matches(xm, j, c, v, slow) {
                    best = Some(j);
                }
            }
            best.map(|j| nearer(xm, j, c))
        })
        .collect())
}

/// Segments per block of the fast search.
const BLOCK: usize = 64;

/// The master trace prepared for fast matching: the range of positions over each block of
/// 64 segments.
#[derive(Debug, Clone)]
pub struct MasterIndex<'a> {
    trace: MasterTrace<'a>,
    min: Vec<f64>,
    max: Vec<f64>,
}

impl<'a> MasterIndex<'a> {
    /// Indexes a master trace (O(M)).
    pub fn new(trace: MasterTrace<'a>) -> Result<Self> {
        trace.validate()?;
        let segments = trace.x.len().saturating_sub(1);
        let blocks = segments.div_ceil(BLOCK);
        let (mut min, mut max) = (Vec::with_capacity(blocks), Vec::with_capacity(blocks));
        for b in 0..blocks {
            // Block b holds segments b*B ..= b*B + B - 1, i.e. points b*B ..= b*B + B.
            let end = ((b + 1) * BLOCK).min(trace.x.len() - 1);
            let pts = &trace.x[b * BLOCK..=end];
            // NaN positions never match; keeping them out of min/max keeps the skip exact.
            min.push(pts.iter().copied().fold(f64::INFINITY, f64::min));
            max.push(pts.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        }
        Ok(MasterIndex { trace, min, max })
    }

    /// The master reference for a slave sample at time `ts` (s), position `c` (m), velocity `v`
    /// (m/s), by the rule of the [module docs](self).
    #[inline]
    pub fn find(&self, ts: f64, c: f64, v: f64, config: &MatchConfig) -> Option<usize> {
        let tm = self.trace.t;
        let p = tm.partition_point(|&t| t < ts);
        let q = tm.partition_point(|&t| before_window(ts, t, config.window));
        self.scan(p, q, c, v, config)
    }

    /// The backward scan, given `p` = the number of master samples before `ts` and `q` = the first
    /// master sample inside the window.
    #[inline]
    fn scan(&self, p: usize, q: usize, c: f64, v: f64, config: &MatchConfig) -> Option<usize> {
        let xm = self.trace.x;
        // Segments j with t[j + 1] < ts: j + 1 < p.
        if p < 2 {
            return None;
        }
        let hi = p - 2;
        // Segments j with ts - t[j] <= W: j >= q.
        if q > hi {
            return None;
        }
        let slow = v.abs() < config.slow_speed;
        let mut j = hi;
        loop {
            let b = j / BLOCK;
            let start = (b * BLOCK).max(q);
            if c >= self.min[b] && c <= self.max[b] {
                for s in (start..=j).rev() {
                    if segment_matches(xm, s, c, v, slow) {
                        return Some(nearer(xm, s, c));
                    }
                }
            }
            if start <= q {
                return None;
            }
            j = start - 1;
        }
    }
}

/// The master reference of every slave sample in `range`: the same answer as
/// [`find_matches_naive`], fast.
pub fn find_matches(
    master: &MasterTrace<'_>,
    slave: &SlaveTrace<'_>,
    range: Range<usize>,
    config: &MatchConfig,
) -> Result<Vec<Option<usize>>> {
    slave.validate()?;
    let index = MasterIndex::new(*master)?;
    let tm = master.t;
    // Slave times usually increase: the window's ends then only move forward (no binary search).
    let (mut p, mut q, mut last) = (0usize, 0usize, f64::NEG_INFINITY);
    Ok(range
        .map(|k| {
            let ts = slave.t[k];
            if ts >= last {
                while p < tm.len() && tm[p] < ts {
                    p += 1;
                }
                while q < tm.len() && before_window(ts, tm[q], config.window) {
                    q += 1;
                }
            } else {
                p = tm.partition_point(|&t| t < ts);
                q = tm.partition_point(|&t| before_window(ts, t, config.window));
            }
            last = ts;
            index.scan(p, q, slave.x[k], slave.v[k], config)
        })
        .collect())
}

/// The prediction error of one run over a range of slave samples.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionError {
    /// Slave samples examined.
    pub samples: usize,
    /// Samples with a master reference.
    pub matched: usize,
    /// Samples without one (excluded from the statistics below).
    pub unmatched: usize,
    /// Root mean square of `e = F_m[k_m] - F_s[k_s]` (N).
    pub rmse: f64,
    /// Mean of `e` (N): positive when the master rendered more than the slave felt.
    pub mean: f64,
    /// `matched / samples`.
    pub match_rate: f64,
    /// Mean of `t_s[k_s] - t_m[k_m]` over the matches (s).
    pub mean_lag: f64,
    /// Mean slave speed |v_s| over all examined samples (m/s).
    pub mean_speed: f64,
    /// Largest measured slave force over all examined samples (N).
    pub max_force: f64,
    /// Per matched sample: (slave index, master index, error in N).
    pub errors: Vec<(usize, usize, f64)>,
}

/// The prediction error of slave samples `range` against the master trace (fast search).
pub fn prediction_error(
    master: &MasterTrace<'_>,
    slave: &SlaveTrace<'_>,
    range: Range<usize>,
    config: &MatchConfig,
) -> Result<PredictionError> {
    if range.end > slave.t.len() || range.start > range.end {
        return Err(Error::invalid(
            "prediction error: range outside the slave trace",
        ));
    }
    let matches = find_matches(master, slave, range.clone(), config)?;
    Ok(summarize(master, slave, range, &matches))
}

/// The statistics of a set of matches (from either search).
pub fn summarize(
    master: &MasterTrace<'_>,
    slave: &SlaveTrace<'_>,
    range: Range<usize>,
    matches: &[Option<usize>],
) -> PredictionError {
    let samples = range.len();
    let mut errors = Vec::with_capacity(samples);
    let (mut sum, mut sum2, mut lag) = (0.0, 0.0, 0.0);
    let (mut speed, mut max_force) = (0.0, f64::NEG_INFINITY);
    for (k, m) in range.zip(matches) {
        speed += slave.v[k].abs();
        max_force = max_force.max(slave.f[k]);
        if let Some(j) = *m {
            let e = master.f[j] - slave.f[k];
            sum += e;
            sum2 += e * e;
            lag += slave.t[k] - master.t[j];
            errors.push((k, j, e));
        }
    }
    let matched = errors.len();
    let per = |s: f64, n: usize| if n == 0 { f64::NAN } else { s / n as f64 };
    PredictionError {
        samples,
        matched,
        unmatched: samples - matched,
        rmse: per(sum2, matched).sqrt(),
        mean: per(sum, matched),
        match_rate: per(matched as f64, samples),
        mean_lag: per(lag, matched),
        mean_speed: per(speed, samples),
        max_force: if samples == 0 { f64::NAN } else { max_force },
        errors,
    }
}

/// How the palpation phase is found in a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseConfig {
    /// Cut-off of the force filter used to detect contact (Hz). Default 5.
    pub cutoff_hz: f64,
    /// Filtered slave force that marks contact (N). Default 0.05.
    pub contact_threshold: f64,
    /// The phase starts at least this long after contact (s). Default 2.
    pub settle: f64,
    /// A reversal is recognised once the master has come back this far from its deepest point (m).
    /// Default 0.1 mm (above sensor and tremor noise, far below the 2-4 mm strokes).
    pub reversal_travel: f64,
}

impl Default for PhaseConfig {
    fn default() -> Self {
        PhaseConfig {
            cutoff_hz: 5.0,
            contact_threshold: 0.05,
            settle: 2.0,
            reversal_travel: 1e-4,
        }
    }
}

/// The first sample at which the force, low-passed (first-order Butterworth at `cutoff_hz`,
/// initialised to the first sample), exceeds `threshold`. `t` gives the sample period.
pub fn contact_onset(t: &[f64], force: &[f64], cutoff_hz: f64, threshold: f64) -> Option<usize> {
    if t.len() < 2 || force.len() != t.len() {
        return None;
    }
    let dt = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    let mut lp = LowPass::<f64>::butterworth(cutoff_hz, dt).ok()?;
    force.iter().position(|&f| lp.step(f) > threshold)
}

/// The first reversal of a master that moves deeper: the deepest sample after `from` that the
/// master then leaves by more than `travel` (of equally deep samples, the last: a hold at the
/// bottom ends when the master starts back). `depth` increases into the environment.
pub fn first_reversal(depth: &[f64], from: usize, travel: f64) -> Option<usize> {
    let mut deepest = from;
    for k in from..depth.len() {
        if depth[k] >= depth[deepest] {
            deepest = k;
        } else if depth[deepest] - depth[k] > travel {
            return Some(deepest);
        }
    }
    None
}

/// The slave samples of the palpation phase: from the first master reversal after contact (and at
/// least `settle` after contact) to `retraction` (s), the start of the retraction. `master_depth`
/// and `slave_force` are the master's indentation coordinate (m, increasing into the environment;
/// sampled at `master_t`) and the slave's measured force (N, at `slave_t`).
pub fn palpation_phase(
    master_t: &[f64],
    master_depth: &[f64],
    slave_t: &[f64],
    slave_force: &[f64],
    retraction: f64,
    config: &PhaseConfig,
) -> Option<Range<usize>> {
    let onset = contact_onset(
        slave_t,
        slave_force,
        config.cutoff_hz,
        config.contact_threshold,
    )?;
    let t_contact = slave_t[onset];
    let from = master_t.partition_point(|&t| t < t_contact);
    let reversal = first_reversal(master_depth, from, config.reversal_travel)?;
    let start_t = master_t[reversal].max(t_contact + config.settle);
    let start = slave_t.partition_point(|&t| t < start_t);
    let end = slave_t.partition_point(|&t| t < retraction);
    (start < end).then_some(start..end)
}

/// Root mean square of `values` (NaN when empty).
pub fn rmse(values: &[f64]) -> f64 {
    mean_of(values.iter().map(|v| v * v)).sqrt()
}

/// Mean of `values` (NaN when empty).
pub fn mean(values: &[f64]) -> f64 {
    mean_of(values.iter().copied())
}

fn mean_of(values: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values {
        s += v;
        n += 1;
    }
    if n == 0 { f64::NAN } else { s / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wide() -> MatchConfig {
        MatchConfig {
            window: 100.0,
            ..Default::default()
        }
    }

    /// Master at 1 s steps: up 0 -> 3, down to 0.
    const TM: [f64; 7] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    const XM: [f64; 7] = [0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0];
    const FM: [f64; 7] = [0.0, 0.5, 1.0, 1.5, 1.2, 0.6, 0.1];

    fn one(c: f64, v: f64, ts: f64, cfg: &MatchConfig) -> Option<usize> {
        let m = MasterTrace {
            t: &TM,
            x: &XM,
            f: &FM,
        };
        let s = SlaveTrace {
            t: &[ts],
            x: &[c],
            v: &[v],
            f: &[0.0],
        };
        let fast = find_matches(&m, &s, 0..1, cfg).unwrap()[0];
        let naive = find_matches_naive(&m, &s, 0..1, cfg).unwrap()[0];
        assert_eq!(fast, naive, "c {c} v {v} ts {ts}");
        fast
    }

    #[test]
    fn hand_computed_matches() {
        let w = wide();
        // Up through 1.5: segment (1, 2), tie between 1 and 2 -> the later, 2.
        assert_eq!(one(1.5, 0.01, 7.0, &w), Some(2));
        // Down through 1.5: segment (4, 5), tie -> 5.
        assert_eq!(one(1.5, -0.01, 7.0, &w), Some(5));
        // Down through 1.2: segment (4, 5), 5 is nearer (0.2 vs 0.8).
        assert_eq!(one(1.2, -0.01, 7.0, &w), Some(5));
        // Down through 1.8: segment (4, 5), 4 is nearer.
        assert_eq!(one(1.8, -0.01, 7.0, &w), Some(4));
        // Up through 2.9: segment (2, 3) -> 3.
        assert_eq!(one(2.9, 0.01, 7.0, &w), Some(3));
        // A slow slave (0.1 mm/s) matches either direction: the latest crossing of 1.5, (4, 5).
        assert_eq!(one(1.5, 1e-4, 7.0, &w), Some(5));
        // Only segments that ended before the slave sample count: at t = 5.5 the segment (5, 6) is
        // not yet complete; down through 0.5 then has no match.
        assert_eq!(one(0.5, -0.01, 5.5, &w), None);
        assert_eq!(one(0.5, -0.01, 6.5, &w), Some(6));
        // Exactly at a sample value: 2 lies on segments (1,2), (2,3) going up; (2,3) is the later,
        // its nearer endpoint is 2 (distance 0 vs 1).
        assert_eq!(one(2.0, 0.01, 7.0, &w), Some(2));
        // Window 2 s at t = 7: only segments with t_j >= 5, i.e. (5, 6).
        let w2 = MatchConfig::default();
        assert_eq!(one(1.5, -0.01, 7.0, &w2), None);
        assert_eq!(one(0.5, -0.01, 7.0, &w2), Some(6));
        // Beyond the master's range: no match.
        assert_eq!(one(3.5, 0.01, 7.0, &w), None);
    }

    #[test]
    fn hand_computed_statistics() {
        let m = MasterTrace {
            t: &TM,
            x: &XM,
            f: &FM,
        };
        // Three slave samples at t = 7: up 1.5 (-> 2, F_m 1.0), down 1.2 (-> 5, F_m 0.6), and one
        // beyond the range (unmatched).
        let s = SlaveTrace {
            t: &[7.0, 7.0, 7.0],
            x: &[1.5, 1.2, 3.5],
            v: &[0.01, -0.02, 0.03],
            f: &[0.8, 0.9, 2.0],
        };
        let r = prediction_error(&m, &s, 0..3, &wide()).unwrap();
        assert_eq!((r.samples, r.matched, r.unmatched), (3, 2, 1));
        // e = 1.0 - 0.8 = 0.2 and 0.6 - 0.9 = -0.3.
        assert!((r.mean - (-0.05)).abs() < 1e-12);
        assert!((r.rmse - ((0.04 + 0.09) / 2.0f64).sqrt()).abs() < 1e-12);
        assert!((r.match_rate - 2.0 / 3.0).abs() < 1e-12);
        // Lags 7 - 2 and 7 - 5.
        assert!((r.mean_lag - 3.5).abs() < 1e-12);
        assert!((r.mean_speed - 0.02).abs() < 1e-12);
        assert_eq!(r.max_force, 2.0);
        assert_eq!(r.errors.len(), 2);
        assert_eq!((r.errors[1].0, r.errors[1].1), (1, 5));
        assert!(prediction_error(&m, &s, 0..4, &wide()).is_err());
    }

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn fast_search_equals_the_literal_one_on_random_records() {
        let mut rng = Lcg(11);
        let mut total_matched = 0;
        for trial in 0..400 {
            let n = 2 + (rng.next() * 400.0) as usize;
            // Irregular times (with repeats), a random walk with flat stretches and quantised
            // values so ties and exact hits happen.
            let mut t = vec![0.0];
            let mut x = vec![0.0];
            for _ in 1..n {
                let dt = if rng.next() < 0.1 {
                    0.0
                } else {
                    0.01 + 0.05 * rng.next()
                };
                t.push(t.last().unwrap() + dt);
                let step = ((rng.next() - 0.5) * 8.0).round() * 2.5e-4;
                let step = if rng.next() < 0.2 { 0.0 } else { step };
                x.push(x.last().unwrap() + step);
            }
            let f: Vec<f64> = x.iter().map(|v| v * 100.0).collect();
            let m = MasterTrace {
                t: &t,
                x: &x,
                f: &f,
            };
            // Slave: a delayed, noisy copy at other times.
            let ns = 1 + (rng.next() * 200.0) as usize;
            let mut st = Vec::new();
            let mut sx = Vec::new();
            let mut sv = Vec::new();
            let end = *t.last().unwrap() + 0.5;
            for k in 0..ns {
                let ts = end * k as f64 / ns as f64;
                let i = t.partition_point(|&v| v < ts - 0.2).min(n - 1);
                st.push(ts);
                let q = (rng.next() - 0.5) * 1e-3;
                sx.push(if rng.next() < 0.3 { x[i] } else { x[i] + q });
                sv.push((rng.next() - 0.5) * 4e-3);
            }
            let sf = vec![0.0; ns];
            let s = SlaveTrace {
                t: &st,
                x: &sx,
                v: &sv,
                f: &sf,
            };
            let cfg = MatchConfig {
                window: 0.3 + 3.0 * rng.next(),
                ..Default::default()
            };
            let fast = find_matches(&m, &s, 0..ns, &cfg).unwrap();
            let naive = find_matches_naive(&m, &s, 0..ns, &cfg).unwrap();
            assert_eq!(fast, naive, "trial {trial}");
            // The one-sample search (binary searches instead of moving window ends) agrees too.
            let index = MasterIndex::new(m).unwrap();
            for k in (0..ns).rev() {
                assert_eq!(
                    index.find(st[k], sx[k], sv[k], &cfg),
                    fast[k],
                    "trial {trial}"
                );
            }
            total_matched += fast.iter().filter(|m| m.is_some()).count();
        }
        assert!(
            total_matched > 5000,
            "the test must exercise matches: {total_matched}"
        );
    }

    #[test]
    fn phase_selection() {
        // 100 Hz: master presses from 0 to 6 mm over 0..3 s, holds to 4 s, oscillates up, retracts
        // at 20 s. Contact (filtered force > 0.05 N) at about 1.1 s.
        let dt = 0.01;
        let t: Vec<f64> = (0..2500).map(|k| k as f64 * dt).collect();
        let depth: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 3.0 {
                    2e-3 * t
                } else if t < 4.0 {
                    6e-3
                } else if t < 20.0 {
                    6e-3 - 1e-3 * (1.0 - (std::f64::consts::TAU * 0.5 * (t - 4.0)).cos())
                } else {
                    (6e-3 - 5e-3 * (t - 20.0)).max(-0.01)
                }
            })
            .collect();
        let force: Vec<f64> = depth
            .iter()
            .map(|d| (100.0 * (d - 2e-3)).max(0.0))
            .collect();
        let onset = contact_onset(&t, &force, 5.0, 0.05).unwrap();
        assert!((t[onset] - 1.28).abs() < 0.05, "{}", t[onset]);
        let rev = first_reversal(&depth, onset, 1e-4).unwrap();
        // The deepest point is held from 3 s to 4 s; the master turns back at the end of the hold.
        assert!((t[rev] - 4.0).abs() < 1e-9, "{}", t[rev]);
        let phase = palpation_phase(&t, &depth, &t, &force, 20.0, &PhaseConfig::default()).unwrap();
        // Starts at the reversal (later than 2 s after contact), ends at the retraction.
        assert_eq!(phase.start, rev);
        // With a longer settling time the 2 s rule wins.
        let late = PhaseConfig {
            settle: 4.0,
            ..Default::default()
        };
        let phase2 = palpation_phase(&t, &depth, &t, &force, 20.0, &late).unwrap();
        assert!((t[phase2.start] - (t[onset] + 4.0)).abs() < dt + 1e-9);
        assert!((t[phase.end] - 20.0).abs() < 1e-9);
        assert!((rmse(&[3.0, 4.0]) - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
        assert!(mean(&[]).is_nan());
    }
}
