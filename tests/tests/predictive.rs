//! The predictive pipeline end to end, in the servo path: simulated master moved by the one-way
//! palpation operator, simulated slave on a 1 Hz position loop pressing the foam, master and slave
//! sides with the safety layer, a delay line, recording; direct, spring adaptor, Kelvin-Voigt and
//! Hunt-Crossley compared by the prediction-error metric on a short trial. And the predictive halves
//! allocate nothing per tick.

use std::sync::{Arc, Mutex};

use haptix::channel::{DelayLine, DelayLineConfig};
use haptix::env::foam::{Foam, FoamParams};
use haptix::metrics::{
    MasterTrace, MatchConfig, PhaseConfig, SlaveTrace, palpation_phase, prediction_error,
};
use haptix::record::{RecordSink, Recorder, TickRecord};
use haptix::render::direct::{DirectMaster, DirectSlave};
use haptix::render::predictive::{
    EstimatorConfig, HuntCrossleySlave, KelvinVoigtSlave, PredictiveMaster, PredictiveMasterConfig,
    SpringAdaptorConfig, SpringAdaptorMaster,
};
use haptix::render::{MasterHalf, SlaveHalf};
use haptix::servo::{
    MasterSide, MasterSideConfig, ServoTask, SlaveSide, SlaveSideConfig, Tick, TickControl,
    simulate,
};
use haptix::{Device, FrameMap};
use haptix_sim::SimDevice;
use haptix_sim::config::{MasterConfig, SimConfig, SlaveConfig};
use haptix_sim::palpation::{Handle, PalpationOperator, PalpationTrial};

#[global_allocator]
static GLOBAL: haptix_tests::alloc::Counting = haptix_tests::alloc::Counting;

const RATE: f64 = 200.0;
const SURFACE: f64 = -0.003;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Method {
    Direct,
    Spring,
    KelvinVoigt,
    HuntCrossley,
}

fn halves(method: Method) -> (Box<dyn MasterHalf>, Box<dyn SlaveHalf>) {
    let dt = 1.0 / RATE;
    let map = FrameMap::IDENTITY;
    let predictive = PredictiveMasterConfig::default();
    let est = EstimatorConfig::default();
    match method {
        Method::Direct => (
            Box::new(DirectMaster::new(map)),
            Box::new(DirectSlave::new(map)),
        ),
        Method::Spring => (
            Box::new(SpringAdaptorMaster::new(SpringAdaptorConfig::default(), dt).unwrap()),
            Box::new(DirectSlave::new(map)),
        ),
        Method::KelvinVoigt => (
            Box::new(PredictiveMaster::new(predictive, dt).unwrap()),
            Box::new(KelvinVoigtSlave::new(map, est, dt).unwrap()),
        ),
        Method::HuntCrossley => (
            Box::new(PredictiveMaster::new(predictive, dt).unwrap()),
            Box::new(HuntCrossleySlave::new(map, est, dt).unwrap()),
        ),
    }
}

struct MemorySink(Arc<Mutex<Vec<TickRecord>>>);

impl RecordSink for MemorySink {
    fn write(&mut self, r: &TickRecord) -> haptix::Result<()> {
        self.0.lock().unwrap().push(*r);
        Ok(())
    }
    fn flush(&mut self) -> haptix::Result<()> {
        Ok(())
    }
    fn finish(self: Box<Self>) -> haptix::Result<()> {
        Ok(())
    }
}

/// Both sides, master first; counts the allocations of ticks from `count_from` on.
struct Both {
    m: MasterSide,
    s: SlaveSide,
    count_from: u64,
    allocations: u64,
}

impl ServoTask for Both {
    fn tick(&mut self, tick: &Tick) -> TickControl {
        let (_, n) = haptix_tests::alloc::armed(|| {
            self.m.tick(tick);
            self.s.tick(tick);
        });
        if tick.index >= self.count_from {
            self.allocations += n;
        }
        TickControl::Continue
    }
}

struct Outcome {
    master: Vec<TickRecord>,
    slave: Vec<TickRecord>,
    retraction: f64,
    allocations: u64,
}

/// A short trial: 12 mm at 4 mm/s, 1 s hold, 6 s of 0.4 Hz, 3 mm oscillation, retraction.
fn run(method: Method, delay: f64) -> Outcome {
    let trial = PalpationTrial {
        depth: 0.012,
        speed: 0.004,
        hold: 1.0,
        frequency: 0.4,
        range: 0.003,
        duration: 6.0,
        jitter: 0.1,
        rest: 0.5,
        seed: 4,
    };
    let mc = MasterConfig {
        max_force: 3.0,
        ..Default::default()
    };
    let op = PalpationOperator::new(
        trial,
        mc.start,
        Handle {
            mass: mc.mass,
            damping: mc.damping,
        },
    )
    .unwrap();
    let (retraction, ticks) = (op.retraction_start(), (op.end() * RATE) as u64);
    let mut master = SimDevice::master(mc)
        .unwrap()
        .with_operator(Box::new(op))
        .unwrap();
    let mut slave = SimDevice::open(
        "slave",
        &SimConfig {
            seed: 9,
            slave: Some(SlaveConfig {
                mass: 1000.0,
                bandwidth: 1.0,
                damping_ratio: 0.7,
                max_force: 1e6,
                sensor_noise: 0.02,
                ..Default::default()
            }),
            ..Default::default()
        },
    )
    .unwrap()
    .with_environment(Box::new(
        Foam::new(FoamParams {
            surface: SURFACE,
            ..Default::default()
        })
        .unwrap(),
    ))
    .unwrap();
    master.start(RATE).unwrap();
    slave.start(RATE).unwrap();
    let (me, se) = DelayLine::pair(DelayLineConfig::constant(delay)).unwrap();
    let (mh, sh) = halves(method);
    let (mr, sr) = (Arc::default(), Arc::default());
    let (mp, m_rec) = Recorder::spawn(Box::new(MemorySink(Arc::clone(&mr))), 1 << 13).unwrap();
    let (sp, s_rec) = Recorder::spawn(Box::new(MemorySink(Arc::clone(&sr))), 1 << 13).unwrap();
    let m = MasterSide::new(
        Box::new(master),
        mh,
        Box::new(me),
        MasterSideConfig::default(),
    )
    .unwrap()
    .with_recorder(mp);
    let s = SlaveSide::new(
        Box::new(slave),
        sh,
        Box::new(se),
        SlaveSideConfig::default(),
    )
    .unwrap()
    .with_recorder(sp);
    let mut both = Both {
        m,
        s,
        count_from: 100,
        allocations: 0,
    };
    simulate(&mut both, RATE, ticks).unwrap();
    assert!(both.m.error().is_none() && both.s.error().is_none());
    let allocations = both.allocations;
    drop(both);
    let (a, b) = (m_rec.stop().unwrap(), s_rec.stop().unwrap());
    assert_eq!((a.dropped, b.dropped), (0, 0));
    let take = |r: Arc<Mutex<Vec<TickRecord>>>| std::mem::take(&mut *r.lock().unwrap());
    Outcome {
        master: take(mr),
        slave: take(sr),
        retraction,
        allocations,
    }
}

/// RMSE (N), match rate and mean lag (s) of the prediction error in the palpation phase.
fn score(o: &Outcome) -> (f64, f64, f64) {
    let col = |rs: &[TickRecord], f: fn(&TickRecord) -> f64| rs.iter().map(f).collect::<Vec<_>>();
    let (mt, mx, mf) = (
        col(&o.master, |r| r.t),
        col(&o.master, |r| SURFACE - r.position.z),
        col(&o.master, |r| r.force_applied.z),
    );
    let (st, sx, sv, sf) = (
        col(&o.slave, |r| r.t),
        col(&o.slave, |r| SURFACE - r.position.z),
        col(&o.slave, |r| -r.velocity.z),
        col(&o.slave, |r| r.force_measured.z),
    );
    let phase = palpation_phase(&mt, &mx, &st, &sf, o.retraction, &PhaseConfig::default())
        .expect("a palpation phase");
    let pe = prediction_error(
        &MasterTrace {
            t: &mt,
            x: &mx,
            f: &mf,
        },
        &SlaveTrace {
            t: &st,
            x: &sx,
            v: &sv,
            f: &sf,
        },
        phase,
        &MatchConfig::default(),
    )
    .unwrap();
    (pe.rmse, pe.match_rate, pe.mean_lag)
}

#[test]
fn predictive_pipelines_beat_direct_feedback_in_the_servo_path() {
    let delay = 0.05;
    let direct = run(Method::Direct, delay);
    let spring = run(Method::Spring, delay);
    let kv = run(Method::KelvinVoigt, delay);
    let hc = run(Method::HuntCrossley, delay);
    let (d, s, k, h) = (score(&direct), score(&spring), score(&kv), score(&hc));
    println!("direct {d:?}\nspring {s:?}\nkelvin-voigt {k:?}\nhunt-crossley {h:?}");
    // The one-way operator gives every method the same motion: same matches.
    assert_eq!(d.1, h.1);
    // Measured 68 %: unmatched are slave samples at positions the master did not pass in the same
    // direction within the 2 s window (around the turning points of the jittered strokes).
    assert!(d.1 > 0.6, "match rate {}", d.1);
    // The slave lags (1 Hz loop, 50 ms delay); near the turning points a slow slave matches the
    // latest crossing in either direction, which shortens the mean (measured 0.125 s).
    assert!(d.2 > 0.1 && d.2 < 0.4, "mean lag {}", d.2);
    // Hunt-Crossley (the shape of the foam's core) predicts best; both models and the adaptor
    // beat direct feedback.
    assert!(h.0 < 0.5 * d.0, "HC {} vs direct {}", h.0, d.0);
    assert!(
        h.0 < s.0 && h.0 < k.0,
        "HC {} spring {} KV {}",
        h.0,
        s.0,
        k.0
    );
    assert!(s.0 < d.0 && k.0 < d.0);
    assert!(h.0 < 0.1, "HC RMSE {} N", h.0);
    // The estimate was sent and rendered: the master switched from the safe start to the model.
    let modes: Vec<f64> = hc.master.iter().map(|r| r.aux[0]).collect();
    let first_model = modes.iter().position(|&m| m == 2.0).expect("model mode");
    assert!(modes[..first_model].contains(&1.0));
    let n = hc.slave[hc.slave.len() / 2].aux[2];
    assert!((1.2..1.8).contains(&n), "HC exponent mid-run {n}");
    // Nothing allocated per tick on the master or slave side, for any pipeline.
    for (name, o) in [
        ("direct", &direct),
        ("spring", &spring),
        ("kv", &kv),
        ("hc", &hc),
    ] {
        assert_eq!(o.allocations, 0, "{name} allocated in the servo path");
    }
}
