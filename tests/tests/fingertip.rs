//! A needle run with the fingertip display plugin (its file, simulated firmware) as the cutaneous
//! device: the passivity layer's cut reaches the finger pad through the kinematics, the HID protocol
//! and the firmware, and the display's sensors read it back.

use std::sync::{Arc, Mutex};

use haptix::channel::{DelayLine, DelayLineConfig};
use haptix::env::needle::{NeedleInsertion, NeedleParams};
use haptix::plugin::{LoadedPlugin, Plugin};
use haptix::render::passivity::{Feedback, PassivityConfig, PassivityMaster};
use haptix::render::{MasterContext, MasterHalf};
use haptix::servo::{MasterSide, MasterSideConfig, ServoTask, SlaveSide, SlaveSideConfig, Tick};
use haptix::{Device, Roles, Vec3};
use haptix_sim::needle_operator::{NeedleOperator, NeedleOperatorParams, NeedleSubject};
use haptix_sim::{SimConfig, SimDevice};

/// The passivity master, noting what the fingertip display measured each tick.
struct Noting {
    inner: PassivityMaster,
    seen: Arc<Mutex<Vec<(Vec3, Vec3)>>>,
}

impl MasterHalf for Noting {
    fn tick(&mut self, ctx: &mut MasterContext<'_>) {
        if let Some(c) = ctx.cutaneous {
            self.seen.lock().unwrap().push((c.force, c.target));
        }
        self.inner.tick(ctx);
    }
}

#[test]
fn the_fingertip_plugin_renders_the_cut_in_a_needle_run() {
    let plugin =
        LoadedPlugin::load(haptix_tests::built_library("haptix_fingertip_plugin")).unwrap();
    assert_eq!(plugin.name(), "fingertip");
    let devs = plugin.enumerate().unwrap();
    assert!(
        devs.iter()
            .any(|d| d.id == "sim" && d.roles == Roles::CUTANEOUS),
        "{devs:?}"
    );
    assert_eq!(
        plugin
            .open("sim", "finger_stiffness = -3.0")
            .unwrap_err()
            .kind(),
        haptix::ErrorKind::Config
    );
    let mut display = plugin
        .open("sim", "finger_stiffness = 500.0\nwatchdog_ms = 50")
        .unwrap();
    display.start(1000.0).unwrap();
    assert_eq!(display.info().limits.max_fingertip_force, 5.0);

    let subject = NeedleSubject {
        speed: 0.012,
        reaction_delay: 0.15,
        cutaneous_gain: 0.6,
        threshold: 0.8,
    };
    let operator = NeedleOperator::new(NeedleOperatorParams::new(
        subject,
        Vec3::new(0.0, 0.0, -0.005),
    ));
    let done = operator.status();
    let m = SimConfig::from_toml("[master]\nmass = 0.2\ndamping = 0.0\nstart = [0.0, 0.0, -0.005]")
        .unwrap();
    let s = SimConfig::from_toml(
        "[slave]\nmass = 0.2\nmax_force = 40.0\nsensor_noise = 0.0\nstart = [0.0, 0.0, -0.005]",
    )
    .unwrap();
    let mut master = SimDevice::open("master", &m)
        .unwrap()
        .with_operator(Box::new(operator))
        .unwrap();
    let mut slave = SimDevice::open("slave", &s)
        .unwrap()
        .with_environment(Box::new(
            NeedleInsertion::new(NeedleParams::default()).unwrap(),
        ))
        .unwrap();
    master.start(1000.0).unwrap();
    slave.start(1000.0).unwrap();

    let cfg = PassivityConfig {
        feedback: Feedback::KC,
        ..Default::default()
    };
    let (pm, ps) = cfg.halves().unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let (a, b) = DelayLine::pair(DelayLineConfig::constant(0.2)).unwrap();
    let mc = MasterSideConfig {
        channel_timeout: 0.3,
        ..Default::default()
    };
    let mut ms = MasterSide::new(
        Box::new(master),
        Box::new(Noting {
            inner: pm,
            seen: seen.clone(),
        }),
        Box::new(a),
        mc,
    )
    .unwrap()
    .with_cutaneous(display)
    .unwrap();
    let mut ss = SlaveSide::new(
        Box::new(slave),
        Box::new(ps),
        Box::new(b),
        SlaveSideConfig {
            channel_timeout: 0.3,
        },
    )
    .unwrap();
    let mut k = 0;
    while !done.done() && k < 20_000 {
        let tick = Tick {
            index: k,
            t: k as f64 * 1e-3,
            dt: 1e-3,
            lateness: 0.0,
            watchdog: 0,
        };
        ms.tick(&tick);
        ss.tick(&tick);
        assert!(
            ms.error().is_none() && ss.error().is_none(),
            "{:?} {:?}",
            ms.error(),
            ss.error()
        );
        k += 1;
    }
    assert!(done.done(), "the operator finished the trial");
    let seen = seen.lock().unwrap();
    assert!(seen.len() as u64 >= k - 1);
    // The display pressed when the passivity layer cut, and its sensors followed its target (a 10 ms
    // motor lag and one tick of command latency apart).
    let peak = seen.iter().map(|(f, _)| f.length()).fold(0.0, f64::max);
    assert!(peak > 0.2, "the display rendered the cut: peak {peak} N");
    assert!(
        seen.iter().all(|(f, _)| f.length() <= 5.0 + 1e-6),
        "within the display's limit"
    );
    let settled = seen
        .windows(60)
        .filter(|w| w.iter().all(|(_, t)| (*t - w[0].1).length() < 1e-9))
        .map(|w| (w[59].0 - w[59].1).length())
        .fold(0.0, f64::max);
    assert!(
        settled < 0.01,
        "measured force settles on the target: {settled}"
    );
    drop(seen);
    ms.stop();
    ss.stop();
}
