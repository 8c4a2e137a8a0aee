//! Runs the haptix servo loop and a naive `thread::sleep` loop side by side in one run, at 1, 4 and
//! 8 kHz for a few seconds each, and prints both period-error distributions and the ratio of their
//! p99. Period error is |actual period - nominal period| of each tick.
//!
//! ```sh
//! cargo run --release -p haptix-examples --bin servo-jitter
//! cargo run --release -p haptix-examples --bin servo-jitter -- --seconds 5 --json
//! ```

use std::time::{Duration, Instant};

use clap::Parser;
use haptix::servo::{Histogram, Realtime, ServoConfig, ServoLoop, Summary, TickControl};
use serde::Serialize;

/// Compare the haptix servo loop with a naive thread::sleep loop.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Seconds per loop and rate.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Rates to test (Hz).
    #[arg(long, value_delimiter = ',', default_values_t = [1000.0, 4000.0, 8000.0])]
    rates: Vec<f64>,
    /// Do not ask for SCHED_FIFO (the naive loop never has it).
    #[arg(long)]
    no_realtime: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Row {
    rate_hz: f64,
    seconds: f64,
    haptix: Summary,
    haptix_ticks: u64,
    haptix_overruns: u64,
    haptix_scheduling: String,
    naive: Summary,
    naive_ticks: u64,
    /// naive p99 / haptix p99: how many times larger the naive loop's p99 period error is.
    p99_ratio: f64,
    /// Achieved tick rate (Hz) of each loop: the naive loop drifts below its nominal rate.
    haptix_rate_hz: f64,
    naive_rate_hz: f64,
}

fn naive(rate: f64, seconds: f64) -> (Summary, u64, f64) {
    let period = Duration::from_secs_f64(1.0 / rate);
    let h = Histogram::new();
    let start = Instant::now();
    let mut prev = Instant::now();
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        std::thread::sleep(period);
        let now = Instant::now();
        h.record((now - prev).as_nanos().abs_diff(period.as_nanos()) as u64);
        prev = now;
        n += 1;
    }
    (h.summary(), n, n as f64 / start.elapsed().as_secs_f64())
}

fn us(s: f64) -> String {
    format!("{:8.1}", s * 1e6)
}

fn main() -> haptix::Result<()> {
    let args = Args::parse();
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        eprintln!("servo-jitter: --seconds must be > 0");
        std::process::exit(2);
    }
    let mut rows = Vec::new();
    for &rate in &args.rates {
        let cfg = ServoConfig {
            realtime: if args.no_realtime {
                Realtime::Off
            } else {
                Realtime::Fifo(80)
            },
            ..ServoConfig::at(rate)
        };
        let handle = ServoLoop::spawn(cfg, |_: &haptix::servo::Tick| TickControl::Continue)?;
        let scheduling = handle.realtime().to_string();
        let t0 = Instant::now();
        std::thread::sleep(Duration::from_secs_f64(args.seconds));
        let s = handle.stats().summary();
        let elapsed = t0.elapsed().as_secs_f64();
        let _task = handle.stop()?;
        let (n, n_ticks, n_rate) = naive(rate, args.seconds);
        rows.push(Row {
            rate_hz: rate,
            seconds: args.seconds,
            haptix: s.period_error,
            haptix_ticks: s.ticks,
            haptix_overruns: s.overruns,
            haptix_scheduling: scheduling,
            naive: n,
            naive_ticks: n_ticks,
            p99_ratio: if s.period_error.p99 > 0.0 {
                n.p99 / s.period_error.p99
            } else {
                f64::INFINITY
            },
            haptix_rate_hz: s.ticks as f64 / elapsed,
            naive_rate_hz: n_rate,
        });
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).unwrap_or_default()
        );
        return Ok(());
    }
    println!(
        "period error |actual - nominal| in microseconds, {} s per loop",
        args.seconds
    );
    println!(
        "{:>7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>10}",
        "rate", "loop", "p50", "p99", "p99.9", "max", "rate (Hz)"
    );
    for r in &rows {
        for (name, s, achieved) in [
            ("haptix", &r.haptix, r.haptix_rate_hz),
            ("naive", &r.naive, r.naive_rate_hz),
        ] {
            println!(
                "{:>7} {:>7} {} {} {} {} {:>10.1}",
                format!("{}k", r.rate_hz / 1000.0),
                name,
                us(s.p50),
                us(s.p99),
                us(s.p999),
                us(s.max),
                achieved
            );
        }
        println!(
            "{:>7} p99 ratio naive/haptix = {:.1}   ({}; overruns {})",
            "", r.p99_ratio, r.haptix_scheduling, r.haptix_overruns
        );
    }
    Ok(())
}
