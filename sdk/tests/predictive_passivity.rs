//! The predictive master cannot generate energy, whatever the estimator sends: a *two-way* operator
//! (a hand that is a spring and damper to its intended path, so it reacts to the force) palpates
//! the foam through the Hunt-Crossley pipeline with 0.2 s of delay each way. The work the master
//! does on the hand is summed independently from the device's states; the energy it gives back to
//! the operator must never exceed what the operator put in plus the bound's initial tank. An
//! estimator that pumps energy (its stiffness raised while the tool comes out of the foam, lowered
//! while it goes in) is stopped by the energy bound and, without it, generates energy.

use haptix::channel::Message;
use haptix::channel::{DelayLine, DelayLineConfig};
use haptix::env::foam::{Foam, FoamParams};
use haptix::render::predictive::{
    EnergyBound, EstimatorConfig, HuntCrossleySlave, PredictiveMaster, PredictiveMasterConfig,
};
use haptix::render::{SlaveContext, SlaveHalf};
use haptix::servo::{MasterSide, MasterSideConfig, ServoTask, SlaveSide, SlaveSideConfig, Tick};
use haptix::{Device, FrameMap, Vec3};
use haptix_sim::{SimConfig, SimDevice};

const RATE: f64 = 200.0;
const SURFACE: f64 = -0.003;

/// The Hunt-Crossley slave half, with its stiffness estimate rewritten to pump energy: x3 while the
/// tool moves out of the foam, x0.3 while it moves in.
struct Pumping(HuntCrossleySlave);

impl SlaveHalf for Pumping {
    fn tick(&mut self, ctx: &mut SlaveContext<'_>) {
        self.0.tick(ctx);
        let out_of_foam = ctx.slave.velocity.z > 0.0;
        for m in ctx.outbox.iter_mut() {
            if let Message::Model { params, .. } = m {
                params[0] *= if out_of_foam { 3.0 } else { 0.3 };
            }
        }
    }
}

struct Outcome {
    /// Largest energy the master had given back to the hand beyond what the hand put in (J).
    worst_generated: f64,
    /// Mean force rendered while in the foam (N).
    mean_force: f64,
    /// Largest tank energy seen (J).
    max_tank: f64,
}

fn run(bound: Option<EnergyBound>, pumping: bool) -> Outcome {
    // The hand presses to 12 mm (9 mm into the foam) over 2 s, then moves between 8 and 14 mm every
    // second for 16 s, then lets go back to the start.
    let mut times = vec![0.0, 2.0];
    let mut points = vec!["[0, 0, 0]".to_owned(), "[0, 0, -0.012]".to_owned()];
    for i in 0..16 {
        times.push(3.0 + i as f64);
        points.push(format!(
            "[0, 0, {}]",
            if i % 2 == 0 { -0.008 } else { -0.014 }
        ));
    }
    times.push(20.0);
    points.push("[0, 0, 0]".to_owned());
    let times: Vec<String> = times.iter().map(|t| format!("{t:.1}")).collect();
    let master_cfg = SimConfig::from_toml(&format!(
        r#"[master]
mass = 0.2
damping = 0.5
max_force = 3.0
operator = {{ kind = "hand", stiffness = 200.0, damping = 10.0, path = {{ kind = "waypoints", times = [{}], points = [{}] }} }}"#,
        times.join(", "),
        points.join(", ")
    ))
    .unwrap();
    let slave_cfg = SimConfig::from_toml(
        "[slave]\nmass = 0.5\nbandwidth = 10.0\nmax_force = 100.0\nsensor_noise = 0.02",
    )
    .unwrap();
    let mut master = SimDevice::open("master", &master_cfg).unwrap();
    let foam = Foam::new(FoamParams {
        surface: SURFACE,
        ..Default::default()
    })
    .unwrap();
    let mut slave = SimDevice::open("slave", &slave_cfg)
        .unwrap()
        .with_environment(Box::new(foam))
        .unwrap();
    master.start(RATE).unwrap();
    slave.start(RATE).unwrap();
    let dt = 1.0 / RATE;
    let cfg = PredictiveMasterConfig {
        energy_bound: bound,
        ..Default::default()
    };
    let pm = PredictiveMaster::new(cfg, dt).unwrap();
    let tank = pm.tank_probe();
    let hc = HuntCrossleySlave::new(FrameMap::IDENTITY, EstimatorConfig::default(), dt).unwrap();
    let sh: Box<dyn SlaveHalf> = if pumping {
        Box::new(Pumping(hc))
    } else {
        Box::new(hc)
    };
    let (a, b) = DelayLine::pair(DelayLineConfig::constant(0.2)).unwrap();
    let timeout = 0.5;
    let mut ms = MasterSide::new(
        Box::new(master) as Box<dyn Device>,
        Box::new(pm),
        Box::new(a),
        MasterSideConfig {
            channel_timeout: timeout,
            ..Default::default()
        },
    )
    .unwrap();
    let mut ss = SlaveSide::new(
        Box::new(slave) as Box<dyn Device>,
        sh,
        Box::new(b),
        SlaveSideConfig {
            channel_timeout: timeout,
        },
    )
    .unwrap();
    let (m_status, s_status) = (ms.status(), ss.status());
    let mut prev: Option<(Vec3, Vec3)> = None;
    let (mut work, mut worst, mut max_tank) = (0.0, 0.0f64, 0.0f64);
    let (mut force_sum, mut in_foam) = (0.0, 0u64);
    for k in 0..(22.0 * RATE) as u64 {
        let tick = Tick {
            index: k,
            t: k as f64 * dt,
            dt,
            lateness: 0.0,
            watchdog: 0,
        };
        ms.tick(&tick);
        ss.tick(&tick);
        assert!(ms.error().is_none() && ss.error().is_none());
        // The master's work on the hand: positive gives energy to the operator.
        let (x, f) = (m_status.position(), m_status.force());
        if let Some((xp, fp)) = prev {
            work += fp.dot(x - xp);
        }
        prev = Some((x, f));
        worst = worst.max(work);
        if let Some(t) = &tank {
            max_tank = max_tank.max(t.read().0);
        }
        if s_status.position().z < SURFACE - 0.001 {
            force_sum += f.length();
            in_foam += 1;
        }
    }
    Outcome {
        worst_generated: worst,
        mean_force: force_sum / in_foam.max(1) as f64,
        max_tank,
    }
}

#[test]
fn the_predictive_master_returns_no_more_energy_than_the_operator_put_in() {
    let bound = EnergyBound::default();
    let honest = run(Some(bound), false);
    let pumped = run(Some(bound), true);
    let unbounded = run(None, true);
    let honest_unbounded = run(None, false);
    eprintln!(
        "generated beyond the operator's input (mJ): honest {:.3} (without the bound {:.3}), \
         pumping estimator {:.3} (without the bound {:.3}); mean force in the foam (N): {:.3} \
         ({:.3}), {:.3} ({:.3}); largest tank {:.2} mJ",
        honest.worst_generated * 1e3,
        honest_unbounded.worst_generated * 1e3,
        pumped.worst_generated * 1e3,
        unbounded.worst_generated * 1e3,
        honest.mean_force,
        honest_unbounded.mean_force,
        pumped.mean_force,
        unbounded.mean_force,
        honest.max_tank.max(pumped.max_tank) * 1e3,
    );
    // Never more than the bound's initial tank (plus the work prediction's error, paid from its
    // floor) goes back to the operator, honest estimator or not.
    for o in [&honest, &pumped] {
        assert!(
            o.worst_generated <= bound.initial + 1e-4,
            "generated {} J",
            o.worst_generated
        );
        assert!(o.max_tank <= bound.tank_max + 1e-12);
    }
    // The pumping estimator does generate energy when nothing bounds it.
    assert!(
        unbounded.worst_generated > bound.initial + 5e-3,
        "{}",
        unbounded.worst_generated
    );
    // And the bound leaves the honest model's force in the foam (it renders, it is not muted).
    assert!(honest.mean_force > 0.5, "{}", honest.mean_force);
}
