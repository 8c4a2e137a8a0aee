//! The servo loop, its watchdog and the safety layer, on simulated devices.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use haptix::channel::{DelayLine, DelayLineConfig, Inbox, Link, LinkStats, Message};
use haptix::render::{MasterContext, MasterHalf};
use haptix::servo::{
    Events, MasterSide, MasterSideConfig, Realtime, ServoConfig, ServoLoop, TickControl, simulate,
};
use haptix::{Device, ErrorKind, Vec3};
use haptix_sim::{SimConfig, SimDevice};

fn sim_master() -> Box<dyn Device> {
    let cfg = SimConfig::from_toml("[master]\ndamping = 50.0\nmass = 1.0").unwrap();
    let mut d = SimDevice::open("master", &cfg).unwrap();
    d.start(1000.0).unwrap();
    Box::new(d)
}

/// A link that always has one fresh message: the channel is never silent.
struct Chatty;

impl Link for Chatty {
    fn send(&mut self, _now: f64, _m: &Message) -> haptix::Result<()> {
        Ok(())
    }
    fn receive(&mut self, now: f64, inbox: &mut Inbox) -> haptix::Result<()> {
        inbox.push(Message::Energy {
            t: now,
            seq: 1,
            joules: 0.0,
        });
        Ok(())
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

/// Asks for 1 N along z every tick, notes what the device reported, and stalls once if told to.
struct Probe {
    seen: Arc<Mutex<Vec<(u64, f64, f64)>>>,
    stall_at: Option<u64>,
    ticks: u64,
}

impl MasterHalf for Probe {
    fn tick(&mut self, ctx: &mut MasterContext<'_>) {
        self.seen
            .lock()
            .unwrap()
            .push((self.ticks, ctx.t, ctx.master.force.z));
        if Some(self.ticks) == self.stall_at {
            std::thread::sleep(Duration::from_millis(30));
        }
        self.ticks += 1;
        ctx.force = Vec3::new(0.0, 0.0, 1.0);
    }
}

fn quiet(rate: f64) -> ServoConfig {
    ServoConfig {
        realtime: Realtime::Off,
        ..ServoConfig::at(rate)
    }
}

#[test]
fn a_stalled_tick_trips_the_watchdog_and_the_next_tick_reads_zero_force() {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let probe = Probe {
        seen: seen.clone(),
        stall_at: Some(300),
        ticks: 0,
    };
    let side = MasterSide::new(
        sim_master(),
        Box::new(probe),
        Box::new(Chatty),
        MasterSideConfig::default(),
    )
    .unwrap();
    let handle = ServoLoop::spawn(quiet(1000.0), side).unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let trips = handle.stats().summary().watchdog_trips;
    let side = handle.stop().unwrap();
    assert!(trips >= 1, "the 30 ms stall is past the 5 ms bound");
    assert!(side.error().is_none());
    let seen = seen.lock().unwrap();
    // Before the stall the device was pushing the full 1 N...
    assert_eq!(seen[299].2, 1.0);
    assert_eq!(seen[300].2, 1.0);
    // ...and in the tick right after it, the device reports zero: the watchdog zeroed the command
    // before that tick's exchange.
    assert_eq!(
        seen[301].2, 0.0,
        "tick after the stall at t = {}",
        seen[301].1
    );
    // Then the force comes back, rate-limited (500 N/s: 2 ms to 1 N), within a few ticks. This
    // VM's own scheduling stalls may trip the watchdog again later, so the rest of the run is
    // judged as a whole: most ticks at full force.
    assert!(
        seen[302..=310].iter().any(|s| s.2 > 0.99),
        "back at full force within 10 ticks of the stall"
    );
    let after = &seen[310..];
    let full = after.iter().filter(|s| s.2 > 0.99).count();
    assert!(
        after.len() > 100 && full * 2 > after.len(),
        "recovers: {full} of {} ticks at full force after the stall",
        after.len()
    );
}

#[test]
fn channel_silence_zeroes_the_force_until_the_link_speaks() {
    let (mut slave_end, master_end) = DelayLine::pair(DelayLineConfig::constant(0.02)).unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let probe = Probe {
        seen: seen.clone(),
        stall_at: None,
        ticks: 0,
    };
    let mut side = MasterSide::new(
        sim_master(),
        Box::new(probe),
        Box::new(master_end),
        MasterSideConfig::default(),
    )
    .unwrap();
    let rate = 1000.0;
    let mut k = 0u64;
    let mut task = |tick: &haptix::servo::Tick| {
        // The far end speaks for 0.5 s, then goes silent.
        if tick.t < 0.5 {
            slave_end
                .send(
                    tick.t,
                    &Message::Energy {
                        t: tick.t,
                        seq: k + 1,
                        joules: 0.0,
                    },
                )
                .unwrap();
        }
        k += 1;
        haptix::servo::ServoTask::tick(&mut side, tick)
    };
    simulate(&mut task, rate, 1000).unwrap();
    let seen = seen.lock().unwrap();
    let at = |t: f64| seen.iter().find(|s| s.1 >= t - 1e-9).unwrap().2;
    assert_eq!(at(0.01), 0.0, "nothing received yet: silent, zero");
    assert_eq!(at(0.1), 1.0, "messages flowing: full force");
    assert_eq!(at(0.5), 1.0);
    // Last message sent at 0.499 s arrives at 0.519 s; silent past 0.1 s after that.
    assert_eq!(at(0.615), 1.0);
    assert_eq!(at(0.625), 0.0, "silent for more than the timeout: zero");
    assert_eq!(at(0.99), 0.0);
}

#[test]
fn the_loop_keeps_its_absolute_schedule() {
    let handle = ServoLoop::spawn(quiet(1000.0), |_: &haptix::servo::Tick| {
        TickControl::Continue
    })
    .unwrap();
    let start = std::time::Instant::now();
    std::thread::sleep(Duration::from_millis(1000));
    let s = handle.stats().summary();
    let elapsed = start.elapsed().as_secs_f64();
    drop(handle);
    // No drift: ticks run plus ticks skipped track the wall clock.
    let expected = elapsed * 1000.0;
    assert!(
        (s.ticks as f64) <= expected + 5.0 && (s.ticks + s.overruns * 50) as f64 >= expected * 0.9,
        "{s:?} in {elapsed} s"
    );
    // Medians only: this VM's tails reach milliseconds.
    assert!(
        s.lateness.p50 < 200e-6,
        "median lateness {}",
        s.lateness.p50
    );
    assert!(
        s.period_error.p50 < 200e-6,
        "median period error {}",
        s.period_error.p50
    );
}

#[test]
fn a_panicking_task_is_stopped_and_its_outputs_zeroed() {
    #[derive(Debug)]
    struct Boom {
        stopped: Arc<Mutex<bool>>,
    }
    impl haptix::servo::ServoTask for Boom {
        fn tick(&mut self, tick: &haptix::servo::Tick) -> TickControl {
            if tick.index == 20 {
                panic!("bug in a pipeline");
            }
            TickControl::Continue
        }
        fn stop(&mut self) {
            *self.stopped.lock().unwrap() = true;
        }
    }
    let stopped = Arc::new(Mutex::new(false));
    let handle = ServoLoop::spawn(
        quiet(1000.0),
        Boom {
            stopped: stopped.clone(),
        },
    )
    .unwrap();
    while !handle.is_finished() {
        std::thread::sleep(Duration::from_millis(5));
    }
    let e = handle.join().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Panic);
    assert!(*stopped.lock().unwrap(), "stop ran after the panic");
}

#[test]
fn bad_loop_configurations_are_refused() {
    for rate in [0.0, -1.0, f64::NAN, 1e9] {
        let e =
            ServoLoop::spawn(quiet(rate), |_: &haptix::servo::Tick| TickControl::Stop).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{rate}");
    }
    let bad = ServoConfig {
        realtime: Realtime::Fifo(0),
        ..ServoConfig::default()
    };
    assert!(ServoLoop::spawn(bad, |_: &haptix::servo::Tick| TickControl::Stop).is_err());
    assert!(Events(Events::LATE_TICK).zeroed());
}
