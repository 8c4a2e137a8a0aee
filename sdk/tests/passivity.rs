//! The invariants of the two-layer passivity pipeline (docs/passivity.md), in the real servo path: simulated
//! master moved by a hand, force-driven slave against a 2 N/mm wall, the pipeline's halves inside
//! MasterSide/SlaveSide, and a delay line with random delay, jitter, reordering, 10 % loss and
//! duplication. Work is computed independently from the devices' states and compared with the tanks.

use haptix::channel::{DelayLine, DelayLineConfig, Inbox, Link, LinkStats, Message};
use haptix::env::Wall;
use haptix::render::passivity::{Feedback, Layer, PassivityConfig, TdpaConfig};
use haptix::servo::{MasterSide, MasterSideConfig, ServoTask, SlaveSide, SlaveSideConfig, Tick};
use haptix::{Device, Vec3};
use haptix_sim::{SimConfig, SimDevice};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

/// Sums the energy packets a link carries, independently of the tanks.
struct Observed<L: Link> {
    inner: L,
    sent: std::sync::Arc<std::sync::Mutex<(f64, f64)>>,
}

impl<L: Link> Link for Observed<L> {
    fn send(&mut self, now: f64, m: &Message) -> haptix::Result<()> {
        if let Message::Energy { joules, .. } = m {
            self.sent.lock().unwrap().0 += joules;
        }
        self.inner.send(now, m)
    }
    fn receive(&mut self, now: f64, inbox: &mut Inbox) -> haptix::Result<()> {
        let before = inbox.len();
        self.inner.receive(now, inbox)?;
        let delivered: f64 = inbox[before..]
            .iter()
            .map(|m| {
                if let Message::Energy { joules, .. } = m {
                    *joules
                } else {
                    0.0
                }
            })
            .sum();
        self.sent.lock().unwrap().1 += delivered;
        Ok(())
    }
    fn stats(&self) -> LinkStats {
        self.inner.stats()
    }
}

const WALL_Z: f64 = 0.02;

fn devices(push_to: f64) -> (Box<dyn Device>, Box<dyn Device>) {
    // The hand moves the intent from 0 to `push_to` over 2 s and holds it: into the wall at 20 mm.
    let m = SimConfig::from_toml(&format!(
        r#"[master]
mass = 0.2
damping = 0.5
operator = {{ kind = "hand", stiffness = 200.0, damping = 10.0, path = {{ kind = "waypoints", times = [0.0, 2.0], points = [[0, 0, 0], [0, 0, {push_to}]] }} }}"#
    ))
    .unwrap();
    let s =
        SimConfig::from_toml("[slave]\nmass = 0.2\nmax_force = 40.0\nsensor_noise = 0.0").unwrap();
    let mut master = SimDevice::open("master", &m).unwrap();
    // 2 N/mm, the stiffness of the stiff constraint; pushes back toward -z.
    let wall = Wall::new(Vec3::new(0.0, 0.0, WALL_Z), -Vec3::Z, 2000.0, 0.0).unwrap();
    let mut slave = SimDevice::open("slave", &s)
        .unwrap()
        .with_environment(Box::new(wall))
        .unwrap();
    master.start(1000.0).unwrap();
    slave.start(1000.0).unwrap();
    (Box::new(master), Box::new(slave))
}

struct Outcome {
    work_total: f64,
    initial: f64,
    min_tank: f64,
    max_tank: f64,
    worst_balance: f64,
    worst_work_mismatch: f64,
    worst_split: f64,
    cut_while_sufficient: u64,
    contact_losses: u64,
}

fn run(cfg: PassivityConfig, line: DelayLineConfig, seconds: f64, push_to: f64) -> Outcome {
    let (master, slave) = devices(push_to);
    let (pm, ps) = cfg.halves().unwrap();
    let (mt, st, msplit) = (pm.tank_probe(), ps.tank_probe(), pm.split_probe());
    let (a, b) = DelayLine::pair(line).unwrap();
    let a_obs = std::sync::Arc::new(std::sync::Mutex::new((0.0, 0.0)));
    let b_obs = std::sync::Arc::new(std::sync::Mutex::new((0.0, 0.0)));
    let timeout = line.delay + line.jitter + 0.2;
    let mut ms = MasterSide::new(
        master,
        Box::new(pm),
        Box::new(Observed {
            inner: a,
            sent: a_obs.clone(),
        }),
        MasterSideConfig {
            channel_timeout: timeout,
            // The safety layer as the experiments run it (500 N/s on the master).
            ..MasterSideConfig::default()
        },
    )
    .unwrap();
    let mut ss = SlaveSide::new(
        slave,
        Box::new(ps),
        Box::new(Observed {
            inner: b,
            sent: b_obs.clone(),
        }),
        SlaveSideConfig {
            channel_timeout: timeout,
        },
    )
    .unwrap();
    let (m_status, s_status) = (ms.status(), ss.status());
    let mut o = Outcome {
        work_total: 0.0,
        initial: cfg.master_tank + cfg.slave_tank,
        min_tank: f64::INFINITY,
        max_tank: 0.0,
        worst_balance: 0.0,
        worst_work_mismatch: 0.0,
        worst_split: 0.0,
        cut_while_sufficient: 0,
        contact_losses: 0,
    };
    let mut prev_m: Option<(Vec3, Vec3)> = None;
    let mut work_m = 0.0;
    let mut in_contact = false;
    for k in 0..(seconds * 1000.0) as u64 {
        let tick = Tick {
            index: k,
            t: k as f64 * 1e-3,
            dt: 1e-3,
            lateness: 0.0,
            watchdog: 0,
        };
        ms.tick(&tick);
        ss.tick(&tick);
        assert!(ms.error().is_none() && ss.error().is_none());
        // Independent work of the master device: the force it applied over the last sample.
        let (x, f) = (m_status.position(), m_status.force());
        if let Some((xp, fp)) = prev_m {
            work_m += fp.dot(x - xp);
        }
        prev_m = Some((x, f));
        let (hm, tm) = mt.read();
        let (hs, ts) = st.read();
        o.min_tank = o.min_tank.min(hm).min(hs);
        o.max_tank = o.max_tank.max(hm).max(hs);
        o.worst_work_mismatch = o.worst_work_mismatch.max((tm.work - work_m).abs());
        // Energy balance: tanks + in flight + lost (+ refused at a ceiling or as repeats, + harvested
        // work spilled at a ceiling) = initial - sum of the work the devices did.
        let (sent_a, delivered_a) = *a_obs.lock().unwrap();
        let (sent_b, delivered_b) = *b_obs.lock().unwrap();
        let in_flight_or_lost = (sent_a - delivered_b) + (sent_b - delivered_a);
        let refused = (delivered_a - tm.received) + (delivered_b - ts.received);
        let spilled = tm.spilled + ts.spilled;
        let balance =
            hm + hs + in_flight_or_lost + refused + spilled - (o.initial - tm.work - ts.work);
        o.worst_balance = o.worst_balance.max(balance.abs());
        o.work_total = tm.work + ts.work;
        // The split: tau_PL + tau_C = tau_TL, |tau_C| <= |tau_TL|, no cut while the tank pays.
        let s = msplit.read();
        let scale = s.tau_tl.length().max(1e-300);
        o.worst_split = o
            .worst_split
            .max((s.tau_pl + s.tau_c - s.tau_tl).length() / scale);
        // Scaling never cuts more than there is; TDPA's damping `a v` may exceed the force it
        // corrects (its cut is not bounded by tau_TL).
        if cfg.layer == Layer::TwoLayer {
            assert!(s.tau_c.length() <= s.tau_tl.length() * (1.0 + 1e-12));
        }
        if s.tau_c != Vec3::ZERO && s.tau_pl == s.tau_tl {
            o.cut_while_sufficient += 1;
        }
        let z = s_status.position().z;
        if z > WALL_Z {
            in_contact = true;
        } else if in_contact && z < WALL_Z - 0.001 {
            in_contact = false;
            o.contact_losses += 1;
        }
    }
    o
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, rng_seed: RngSeed::Fixed(2013), ..ProptestConfig::default() })]

    #[test]
    fn energy_is_conserved_and_the_loop_stays_passive(
        delay in 0.0f64..0.3,
        jitter in 0.0f64..0.005,
        reorder in any::<bool>(),
        seed in any::<u64>(),
        feedback in prop_oneof![Just(Feedback::K), Just(Feedback::KC)],
    ) {
        let layer = Layer::TwoLayer;
        let line = DelayLineConfig { delay, jitter, reorder, loss: 0.1, duplicate: 0.05, seed, ..Default::default() };
        let cfg = PassivityConfig { feedback, layer, ..Default::default() };
        let o = run(cfg, line, 4.0, 0.03);
        prop_assert!(o.worst_balance < 1e-9, "energy balance off by {} J", o.worst_balance);
        prop_assert!(o.worst_work_mismatch < 1e-9, "tank work differs from the devices' work by {}", o.worst_work_mismatch);
        prop_assert!(o.work_total <= o.initial + 1e-3, "generated {} J > initial {} J", o.work_total, o.initial);
        // The floor H_min pays the work prediction's error: a tank dips below it (by at most 0.42 mJ
        // in these cases), never below zero.
        prop_assert!(o.min_tank >= 0.0, "tank dipped to {} J", o.min_tank);
        prop_assert!(o.max_tank <= cfg.tank_max.unwrap(), "tank rose to {} J", o.max_tank);
        prop_assert!(o.worst_split < 1e-12, "split off by {}", o.worst_split);
        prop_assert_eq!(o.cut_while_sufficient, 0);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, rng_seed: RngSeed::Fixed(2013), ..ProptestConfig::default() })]

    /// TDPA keeps the same books, but it is not passive here: its damping, capped at `a_max`, cannot
    /// drain what the stiff wall under delay takes, so a tank is overdrawn (by up to 19 mJ in these
    /// cases) and the loop generates up to 4.7 mJ beyond its tanks in 4 s. The two-layer layer
    /// never overdraws (above).
    #[test]
    fn tdpa_keeps_the_books(
        delay in 0.0f64..0.3,
        jitter in 0.0f64..0.005,
        reorder in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let line = DelayLineConfig { delay, jitter, reorder, loss: 0.1, duplicate: 0.05, seed, ..Default::default() };
        let cfg = PassivityConfig { feedback: Feedback::K, layer: Layer::Tdpa(TdpaConfig::default()), ..Default::default() };
        let o = run(cfg, line, 4.0, 0.03);
        prop_assert!(o.worst_balance < 1e-9, "energy balance off by {} J", o.worst_balance);
        prop_assert!(o.worst_work_mismatch < 1e-9);
        prop_assert!(o.max_tank <= cfg.tank_max.unwrap());
    }
}

#[test]
fn without_the_passivity_layer_a_delayed_loop_generates_energy_and_bounces() {
    let cfg = PassivityConfig {
        feedback: Feedback::K,
        layer: Layer::Bypass,
        ..Default::default()
    };
    let o = run(cfg, DelayLineConfig::constant(0.2), 8.0, 0.03);
    assert!(
        o.work_total > o.initial + 1e-3,
        "generated {} J from {} J",
        o.work_total,
        o.initial
    );
    assert!(
        o.contact_losses >= 3,
        "lost contact {} times",
        o.contact_losses
    );
    // The same delay with the layer: passive, and the tanks stay near zero instead.
    let with = run(
        PassivityConfig {
            feedback: Feedback::K,
            ..Default::default()
        },
        DelayLineConfig::constant(0.2),
        8.0,
        0.03,
    );
    assert!(
        with.work_total <= with.initial + 1e-3,
        "{}",
        with.work_total
    );
}

#[test]
fn without_delay_and_without_the_layer_the_loop_stays_in_contact() {
    let cfg = PassivityConfig {
        feedback: Feedback::K,
        layer: Layer::Bypass,
        ..Default::default()
    };
    let o = run(cfg, DelayLineConfig::constant(0.001), 8.0, 0.03);
    assert_eq!(o.contact_losses, 0);
    assert!(o.work_total <= o.initial + 1e-3, "{}", o.work_total);
}
