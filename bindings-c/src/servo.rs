//! The servo loop with a C callback per tick: `haptix_servo_*`.

use std::ffi::c_void;
use std::time::Duration;

use haptix::abi::struct_size;
use haptix::servo::{
    LoopStats, Realtime, RealtimeStatus, ServoConfig, ServoHandle, ServoLoop, ServoTask, Summary,
    Tick, TickControl, simulate,
};
use haptix::{Error, ErrorKind};

use crate::ffi::{check_size, copy_out, guard, non_null, read_sized, status_error, write_out};
use crate::haptix_status;

/// The callback asks for another tick.
pub const HAPTIX_TICK_CONTINUE: u32 = 0;
/// The callback asks the loop to end after this tick (any value but `HAPTIX_TICK_CONTINUE` does).
pub const HAPTIX_TICK_STOP: u32 = 1;
/// `haptix_tick.watchdog` bit: this tick started later than the watchdog bound (or after a stall).
pub const HAPTIX_WATCHDOG_LATE_TICK: u32 = 16;

/// `haptix_servo_realtime.fifo` and `.pinning`: not asked for (priority 0, or cpu -1).
pub const HAPTIX_REALTIME_NOT_ASKED: u32 = 0;
/// `haptix_servo_realtime.fifo` and `.pinning`: granted (SCHED_FIFO at `priority`; pinned to `cpu`).
pub const HAPTIX_REALTIME_GRANTED: u32 = 1;
/// `haptix_servo_realtime.fifo` and `.pinning`: asked for and refused by the system; the loop runs
/// anyway (normal scheduling, unpinned) and `haptix_servo_realtime_message` says why.
pub const HAPTIX_REALTIME_REFUSED: u32 = 2;

/// What real-time scheduling a servo loop's thread got (`haptix_servo_get_realtime`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_servo_realtime {
    /// Set by the caller to `sizeof(haptix_servo_realtime)` (a larger size is accepted); the library
    /// writes its own size back.
    pub struct_size: u32,
    /// `HAPTIX_REALTIME_NOT_ASKED`, `_GRANTED` or `_REFUSED`, for SCHED_FIFO.
    pub fifo: u32,
    /// The SCHED_FIFO priority asked for (granted when `fifo` is `HAPTIX_REALTIME_GRANTED`), or 0.
    pub priority: u32,
    /// `HAPTIX_REALTIME_NOT_ASKED`, `_GRANTED` or `_REFUSED`, for pinning to `cpu`.
    pub pinning: u32,
    /// The CPU asked for, or -1.
    pub cpu: i32,
}

/// How a servo loop runs. Fill it with `haptix_servo_config_default`, then change fields.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct haptix_servo_config {
    /// `sizeof(haptix_servo_config)`, set by `haptix_servo_config_default`.
    pub struct_size: u32,
    /// `SCHED_FIFO` priority 1..=99 where permitted (root or `CAP_SYS_NICE`; normal scheduling where
    /// not), or 0 for normal scheduling. Default 80.
    pub realtime_priority: u32,
    /// Pin the servo thread to this CPU where permitted, or -1 (default) for no pinning. A CPU this
    /// process may not run on (absent, offline or outside its affinity mask) is
    /// `HAPTIX_STATUS_INVALID_ARGUMENT`.
    pub cpu: i32,
    /// Tick rate (Hz), in (0, 100000]. Default 1000.
    pub rate_hz: f64,
    /// A tick starting later than this past its deadline trips the watchdog (s); 0 (default) for 5
    /// periods.
    pub watchdog_late: f64,
}

/// One tick, as the callback sees it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_tick {
    /// Tick number (skipped deadlines are skipped numbers).
    pub index: u64,
    /// Scheduled time of the tick since the loop started (s).
    pub t: f64,
    /// Nominal period (s).
    pub dt: f64,
    /// How late the tick started against its deadline (s).
    pub lateness: f64,
    /// `HAPTIX_WATCHDOG_LATE_TICK` when the watchdog tripped for this tick, else 0: zero forces then.
    pub watchdog: u32,
}

/// Percentiles of one timing quantity (s).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_summary {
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
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_servo_stats {
    /// Ticks run.
    pub ticks: u64,
    /// Times the loop fell more than a period behind and skipped deadlines.
    pub overruns: u64,
    /// Ticks that tripped the watchdog.
    pub watchdog_trips: u64,
    /// |actual period - nominal period| (s).
    pub period_error: haptix_summary,
    /// Start of each tick after its deadline (s).
    pub lateness: haptix_summary,
    /// Time spent in the callback (s).
    pub compute: haptix_summary,
}

/// The per-tick callback: runs on the servo thread once per tick with the user pointer given to
/// `haptix_servo_new` and the tick; returns `HAPTIX_TICK_CONTINUE` or `HAPTIX_TICK_STOP`. `[servo]`:
/// it must not block, allocate, or let a C++ exception escape (the C++ wrapper catches them).
pub type haptix_servo_tick_fn =
    Option<unsafe extern "C" fn(user: *mut c_void, tick: *const haptix_tick) -> u32>;

/// A running servo loop. Opaque; created by `haptix_servo_new`, ended and freed by
/// `haptix_servo_stop_free`.
#[derive(Debug)]
pub struct haptix_servo {
    handle: Option<ServoHandle<CTask>>,
    /// What was asked for, to report it beside what was granted.
    priority: u32,
    cpu: i32,
}

struct CTask {
    callback: unsafe extern "C" fn(*mut c_void, *const haptix_tick) -> u32,
    user: *mut c_void,
}

// SAFETY: the user pointer is only ever passed back to the C callback, on the servo thread; the C
// caller promises (documented on `haptix_servo_new`) that what it points to may be used from there.
unsafe impl Send for CTask {}

impl ServoTask for CTask {
    fn tick(&mut self, tick: &Tick) -> TickControl {
        let t = haptix_tick {
            index: tick.index,
            t: tick.t,
            dt: tick.dt,
            lateness: tick.lateness,
            watchdog: tick.watchdog,
        };
        // SAFETY: the callback and user pointer were given together by the C caller, who promises the
        // callback may be called with them on this thread until `haptix_servo_stop_free` returns; `t`
        // lives across the call. A C function cannot unwind into Rust.
        let r = unsafe { (self.callback)(self.user, &t) };
        if r == HAPTIX_TICK_CONTINUE {
            TickControl::Continue
        } else {
            TickControl::Stop
        }
    }
}

fn summary(s: Summary) -> haptix_summary {
    haptix_summary {
        count: s.count,
        mean: s.mean,
        p50: s.p50,
        p99: s.p99,
        p999: s.p999,
        max: s.max,
    }
}

fn stats_of(s: &LoopStats) -> haptix_servo_stats {
    let s = s.summary();
    haptix_servo_stats {
        ticks: s.ticks,
        overruns: s.overruns,
        watchdog_trips: s.watchdog_trips,
        period_error: summary(s.period_error),
        lateness: summary(s.lateness),
        compute: summary(s.compute),
    }
}

/// `[any]` Writes the default configuration to `*out`: 1 kHz, `SCHED_FIFO` 80 where permitted, no
/// pinning, watchdog at 5 periods.
///
/// # Safety
/// `out` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_config_default(
    out: *mut haptix_servo_config,
) -> haptix_status {
    guard("haptix_servo_config_default", || {
        non_null(out, "out")?;
        let cfg = haptix_servo_config {
            struct_size: struct_size::<haptix_servo_config>(),
            realtime_priority: 80,
            cpu: -1,
            rate_hz: 1000.0,
            watchdog_late: 0.0,
        };
        // SAFETY: not NULL (checked), valid by the contract.
        unsafe { write_out(out, cfg) };
        Ok(())
    })
}

fn to_rust(c: &haptix_servo_config) -> haptix::Result<ServoConfig> {
    let realtime = match c.realtime_priority {
        0 => Realtime::Off,
        p @ 1..=99 => Realtime::Fifo(p as u8),
        p => {
            return Err(Error::invalid(format!(
                "realtime_priority must be 0 (off) or 1..=99, got {p}"
            )));
        }
    };
    let cpu = match c.cpu {
        -1 => None,
        n if n >= 0 => Some(cpu_of_this_process(n as usize)?),
        n => return Err(Error::invalid(format!("cpu must be -1 or >= 0, got {n}"))),
    };
    let watchdog_late = if c.watchdog_late == 0.0 {
        None
    } else {
        Some(c.watchdog_late)
    };
    Ok(ServoConfig {
        rate_hz: c.rate_hz,
        realtime,
        cpu,
        watchdog_late,
        spin_window: None::<Duration>,
        ..ServoConfig::default()
    })
}

/// `cpu` when this process may run on it (the CPUs the servo loop can pin to), else an error listing
/// the ones it may.
fn cpu_of_this_process(cpu: usize) -> haptix::Result<usize> {
    let ids: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect();
    if ids.contains(&cpu) {
        return Ok(cpu);
    }
    let list: Vec<String> = ids.iter().map(usize::to_string).collect();
    Err(Error::invalid(format!(
        "cpu {cpu} does not exist or this process may not run on it (it may run on CPUs {})",
        list.join(", ")
    )))
}

fn callback_of(
    cb: haptix_servo_tick_fn,
) -> haptix::Result<unsafe extern "C" fn(*mut c_void, *const haptix_tick) -> u32> {
    cb.ok_or_else(|| status_error(ErrorKind::NullPointer, "`callback` was NULL"))
}

/// `[main]` Starts a servo loop on a new thread that calls `callback(user, &tick)` once per tick at
/// `cfg->rate_hz` on an absolute-deadline schedule, until the callback returns `HAPTIX_TICK_STOP` or
/// `haptix_servo_stop_free` is called. Writes the loop to `*out`.
///
/// `user` (may be NULL) is passed to every call; what it points to (typically the devices the
/// callback exchanges with) must stay valid until `haptix_servo_stop_free` returns, and must not be
/// used by other threads meanwhile. Errors: `HAPTIX_STATUS_INVALID_ARGUMENT` for a bad configuration
/// (a `struct_size` smaller than this library's `haptix_servo_config`, a priority over 99, a rate out
/// of range, a CPU this process may not run on), `HAPTIX_STATUS_NULL_POINTER` for a NULL `cfg`,
/// `callback` or `out`. SCHED_FIFO or pinning refused by the system is not an error: the loop runs
/// without, and `haptix_servo_get_realtime` says so.
///
/// # Safety
/// `cfg` is NULL or valid for reads of `cfg->struct_size` bytes; `callback` may be called with `user`
/// on another thread; `out` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_new(
    cfg: *const haptix_servo_config,
    callback: haptix_servo_tick_fn,
    user: *mut c_void,
    out: *mut *mut haptix_servo,
) -> haptix_status {
    guard("haptix_servo_new", || {
        non_null(cfg, "cfg")?;
        non_null(out, "out")?;
        let callback = callback_of(callback)?;
        // SAFETY: not NULL (checked), valid for reads of its `struct_size` by the contract.
        let c = unsafe {
            read_sized(
                cfg,
                "cfg",
                "fill the struct with haptix_servo_config_default",
            )
        }?;
        let config = to_rust(&c)?;
        let handle = ServoLoop::spawn(config, CTask { callback, user })?;
        let servo = Box::into_raw(Box::new(haptix_servo {
            handle: Some(handle),
            priority: c.realtime_priority,
            cpu: c.cpu,
        }));
        // SAFETY: not NULL (checked), valid by the contract.
        unsafe { write_out(out, servo) };
        Ok(())
    })
}

/// `[any]` The loop's live statistics, to `*out`.
///
/// # Safety
/// `servo` is NULL or live; `out` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_get_stats(
    servo: *const haptix_servo,
    out: *mut haptix_servo_stats,
) -> haptix_status {
    guard("haptix_servo_get_stats", || {
        non_null(servo, "servo")?;
        non_null(out, "out")?;
        // SAFETY: not NULL (checked); live by the contract.
        let s = unsafe { &*servo };
        let h = s.handle.as_ref().expect("present until freed");
        // SAFETY: not NULL (checked), valid by the contract.
        unsafe { write_out(out, stats_of(h.stats())) };
        Ok(())
    })
}

fn state_of<T>(r: &Option<Result<T, String>>) -> u32 {
    match r {
        None => HAPTIX_REALTIME_NOT_ASKED,
        Some(Ok(_)) => HAPTIX_REALTIME_GRANTED,
        Some(Err(_)) => HAPTIX_REALTIME_REFUSED,
    }
}

/// # Safety
/// `servo` is NULL or live.
unsafe fn realtime_of<'a>(
    servo: *const haptix_servo,
) -> haptix::Result<(&'a haptix_servo, &'a RealtimeStatus)> {
    non_null(servo, "servo")?;
    // SAFETY: not NULL (checked); live by the contract.
    let s = unsafe { &*servo };
    let h = s.handle.as_ref().expect("present until freed");
    Ok((s, h.realtime()))
}

/// `[any]` What real-time scheduling the loop's thread got, decided before `haptix_servo_new`
/// returned: SCHED_FIFO granted, refused or not asked for, and the same for CPU pinning. Set
/// `out->struct_size` to `sizeof(haptix_servo_realtime)` first (a larger size is accepted, a smaller
/// one is `HAPTIX_STATUS_INVALID_ARGUMENT`); the library writes its own size back.
///
/// # Safety
/// `servo` is NULL or live; `out` is NULL or valid for reads and writes of `out->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_get_realtime(
    servo: *const haptix_servo,
    out: *mut haptix_servo_realtime,
) -> haptix_status {
    guard("haptix_servo_get_realtime", || {
        non_null(out, "out")?;
        // SAFETY: the caller's contract.
        let (s, rt) = unsafe { realtime_of(servo) }?;
        // SAFETY: not NULL; valid for its own `struct_size` by the contract.
        unsafe { check_size(out, "out", "set it to sizeof(haptix_servo_realtime)") }?;
        let r = haptix_servo_realtime {
            struct_size: struct_size::<haptix_servo_realtime>(),
            fifo: state_of(&rt.fifo),
            priority: s.priority,
            pinning: state_of(&rt.pinned),
            cpu: s.cpu,
        };
        // SAFETY: valid for at least our size (checked).
        unsafe { write_out(out, r) };
        Ok(())
    })
}

/// `[any]` The loop's real-time status in words, with the system's reason for a refusal
/// (`"normal scheduling (SCHED_FIFO refused: ...), pinned to CPU 0"`), under the string rule of
/// the header (see `haptix_registry_plugin_name`).
///
/// # Safety
/// `servo` is NULL or live; `buf` is NULL or valid for `len` bytes; `out_len` is NULL or valid.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_realtime_message(
    servo: *const haptix_servo,
    buf: *mut std::ffi::c_char,
    len: usize,
    out_len: *mut usize,
) -> haptix_status {
    guard("haptix_servo_realtime_message", || {
        // SAFETY: the caller's contract.
        let (_, rt) = unsafe { realtime_of(servo) }?;
        // SAFETY: the caller's contract on the buffer.
        unsafe { copy_out(&rt.to_string(), buf, len, out_len) }
    })
}

/// `[any]` 1 to `*out` once the loop has ended by itself (its callback returned `HAPTIX_TICK_STOP`),
/// else 0. The loop still needs `haptix_servo_stop_free`.
///
/// # Safety
/// `servo` is NULL or live; `out` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_finished(
    servo: *const haptix_servo,
    out: *mut u32,
) -> haptix_status {
    guard("haptix_servo_finished", || {
        non_null(servo, "servo")?;
        non_null(out, "out")?;
        // SAFETY: not NULL (checked); live by the contract.
        let s = unsafe { &*servo };
        let done = s.handle.as_ref().is_none_or(|h| h.is_finished());
        // SAFETY: not NULL (checked), valid by the contract.
        unsafe { write_out(out, u32::from(done)) };
        Ok(())
    })
}

/// `[main]` Stops the loop after its current tick, waits for the servo thread to end and frees the
/// loop. When it returns, the callback is not running and will not be called again, so the devices
/// can be stopped and freed. Takes ownership: `servo` is invalid afterwards. NULL is a no-op
/// (`HAPTIX_STATUS_OK`). Not from the callback itself.
///
/// # Safety
/// `servo` is NULL or a loop from `haptix_servo_new` not yet freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_stop_free(servo: *mut haptix_servo) -> haptix_status {
    guard("haptix_servo_stop_free", || {
        if servo.is_null() {
            return Ok(());
        }
        // SAFETY: made by `Box::into_raw` in `haptix_servo_new`, freed once by the contract.
        let mut s = unsafe { Box::from_raw(servo) };
        match s.handle.take() {
            Some(h) => h.stop().map(|_| ()),
            None => Ok(()),
        }
    })
}

/// `[main]` Runs `callback(user, &tick)` on the calling thread with simulated time: up to `ticks`
/// ticks at `rate_hz` (or until the callback returns `HAPTIX_TICK_STOP`), no waiting, zero lateness.
/// Deterministic, for experiments and tests on the sim devices. Writes the ticks run to `*out_ticks`
/// (may be NULL).
///
/// # Safety
/// `callback` may be called with `user` on this thread; `out_ticks` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_servo_simulate(
    rate_hz: f64,
    ticks: u64,
    callback: haptix_servo_tick_fn,
    user: *mut c_void,
    out_ticks: *mut u64,
) -> haptix_status {
    guard("haptix_servo_simulate", || {
        let callback = callback_of(callback)?;
        let mut task = CTask { callback, user };
        let run = simulate(&mut task, rate_hz, ticks)?;
        if !out_ticks.is_null() {
            // SAFETY: not NULL, valid by the contract.
            unsafe { write_out(out_ticks, run) };
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_bit_is_the_servo_loops() {
        assert_eq!(HAPTIX_WATCHDOG_LATE_TICK, haptix::servo::Events::LATE_TICK);
    }
}
