//! One trial of the needle-insertion experiments (docs/passivity.md), run through the real servo
//! path: simulated devices (a handle carrying a fingertip display; a force-driven virtual needle in the
//! needle-insertion environment), a delay line, the passivity pipeline's two halves inside
//! `MasterSide`/`SlaveSide` with the safety layer, ticked with simulated time.

use crate::needle_operator::{NeedleOperator, NeedleOperatorParams, NeedleSubject};
use crate::{SimConfig, SimDevice};
use haptix::channel::{DelayLine, DelayLineConfig};
use haptix::env::needle::{NeedleInsertion, NeedleParams};
use haptix::render::passivity::{Feedback, Layer, PassivityConfig};
use haptix::servo::{MasterSide, MasterSideConfig, ServoTask, SlaveSide, SlaveSideConfig, Tick};
use haptix::{Device, Result, Vec3};
use serde::Serialize;

/// Where the needle and the handle start: 5 mm above the tissue surface (m).
pub const START_Z: f64 = -0.005;

/// What one trial runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialSpec {
    /// K, C or KC.
    pub feedback: Feedback,
    /// The passivity layer (or none, for `--bypass-passivity`).
    pub layer: Layer,
    /// One-way delay of the channel (s). Experiment 1: one tick; experiment 2: 0.2 s.
    pub delay: f64,
    /// The subject, already varied for this trial.
    pub subject: NeedleSubject,
    /// Servo rate (Hz).
    pub rate: f64,
    /// A trial that has not ended by then is stopped (s).
    pub max_time: f64,
    /// Record a trace row every this many ticks (0: no trace).
    pub trace_every: usize,
    /// The pipeline's parameters (feedback and layer are taken from above).
    pub passivity: PassivityConfig,
    /// The tissue's constants.
    pub needle: NeedleParams,
}

impl TrialSpec {
    /// Experiment 2's defaults for a subject and a condition.
    pub fn new(feedback: Feedback, delay: f64, subject: NeedleSubject) -> Self {
        TrialSpec {
            feedback,
            layer: Layer::TwoLayer,
            delay,
            subject,
            rate: 1000.0,
            max_time: 30.0,
            trace_every: 0,
            passivity: PassivityConfig::default(),
            needle: NeedleParams::default(),
        }
    }
}

/// One sample of a trial's trace.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct TraceRow {
    /// Time (s).
    pub t: f64,
    /// Master handle depth (m).
    pub master: f64,
    /// Needle depth (m).
    pub needle: f64,
    /// Tissue surface (m).
    pub surface: f64,
    /// The stiff constraint (m).
    pub constraint: f64,
    /// The force the transparency layer asked for on the master, along the insertion axis (N).
    pub desired: f64,
    /// The force the master applied (N).
    pub applied: f64,
    /// The fingertip display's commanded normal force (N).
    pub cutaneous: f64,
    /// Master tank (J).
    pub master_tank: f64,
}

/// What a trial gave.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TrialResult {
    /// Deepest penetration past the constraint, `max(0, x_n - x_sc)` (m).
    pub peak_penetration: f64,
    /// When the operator ended the trial (s), or the time limit.
    pub completion_time: f64,
    /// When the operator's percept first crossed the threshold (s).
    pub stopped_at: Option<f64>,
    /// Whether the operator ended it (false: the time limit did).
    pub ended_by_operator: bool,
    /// Times the needle punctured the tissue surface.
    pub punctures: u64,
    /// Times the needle entered the forbidden region (x_n crossing x_sc inward).
    pub constraint_entries: u64,
    /// Ticks run.
    pub ticks: u64,
    /// Work done by the master device (J), summed exactly.
    pub work_master: f64,
    /// Work done by the slave actuator (J), summed exactly.
    pub work_slave: f64,
    /// Energy the two tanks started with (J).
    pub initial_energy: f64,
    /// The trace, when asked for.
    pub trace: Vec<TraceRow>,
}

impl TrialResult {
    /// Energy the teleoperator put into the operator and the tissue beyond what its tanks held (J):
    /// positive means the loop generated energy.
    pub fn energy_generated(&self) -> f64 {
        self.work_master + self.work_slave - self.initial_energy
    }
}

fn devices(
    spec: &TrialSpec,
    operator: NeedleOperator,
    env: NeedleInsertion,
) -> Result<(Box<dyn Device>, Box<dyn Device>)> {
    let z = START_Z;
    let master_cfg = SimConfig::from_toml(&format!(
        r#"[master]
mass = 0.2
damping = 0.0
max_force = 12.0
max_velocity = 2.0
workspace = {{ min = [-0.1, -0.1, -0.1], max = [0.1, 0.1, 0.12] }}
start = [0.0, 0.0, {z}]
[fingertip]
bandwidth = 8.0
max_force = 5.0
sensor_noise = 0.0"#
    ))?;
    let slave_cfg = SimConfig::from_toml(&format!(
        r#"[slave]
mass = {m}
max_force = 40.0
max_velocity = 2.0
sensor_noise = 0.0
workspace = {{ min = [-0.1, -0.1, -0.1], max = [0.1, 0.1, 0.12] }}
start = [0.0, 0.0, {z}]"#,
        m = spec.passivity.slave_mass
    ))?;
    let mut master =
        SimDevice::open("master-fingertip", &master_cfg)?.with_operator(Box::new(operator))?;
    let mut slave = SimDevice::open("slave", &slave_cfg)?.with_environment(Box::new(env))?;
    master.start(spec.rate)?;
    slave.start(spec.rate)?;
    Ok((Box::new(master), Box::new(slave)))
}

/// Runs one trial.
pub fn run_trial(spec: &TrialSpec) -> Result<TrialResult> {
    let operator = NeedleOperator::new(NeedleOperatorParams::new(
        spec.subject,
        Vec3::new(0.0, 0.0, START_Z),
    ));
    let op_status = operator.status();
    let env = NeedleInsertion::new(spec.needle)?;
    let needle = env.probe();
    let (master, slave) = devices(spec, operator, env)?;
    let cfg = PassivityConfig {
        feedback: spec.feedback,
        layer: spec.layer,
        ..spec.passivity
    };
    let (pm, ps) = cfg.halves()?;
    let (m_tank, s_tank, m_split) = (pm.tank_probe(), ps.tank_probe(), pm.split_probe());
    let (m_end, s_end) = DelayLine::pair(DelayLineConfig::constant(spec.delay))?;
    let timeout = spec.delay + 0.1;
    let mut ms = MasterSide::new(
        master,
        Box::new(pm),
        Box::new(m_end),
        MasterSideConfig {
            channel_timeout: timeout,
            ..Default::default()
        },
    )?;
    let mut ss = SlaveSide::new(
        slave,
        Box::new(ps),
        Box::new(s_end),
        SlaveSideConfig {
            channel_timeout: timeout,
        },
    )?;
    let (m_status, s_status) = (ms.status(), ss.status());
    let dt = 1.0 / spec.rate;
    let x_sc = spec.needle.x_sc;
    let mut trace = Vec::new();
    let mut inside = false;
    let mut entries = 0;
    let mut t = 0.0;
    let mut ticks = 0u64;
    let max_ticks = (spec.max_time * spec.rate) as u64;
    for k in 0..max_ticks {
        t = k as f64 * dt;
        ticks += 1;
        let tick = Tick {
            index: k,
            t,
            dt,
            lateness: 0.0,
            watchdog: 0,
        };
        ms.tick(&tick);
        ss.tick(&tick);
        if let Some(e) = ms.error().or(ss.error()) {
            return Err(haptix::Error::invalid(format!("needle trial stopped: {e}")));
        }
        let x_n = s_status.position().z;
        if x_n > x_sc && !inside {
            entries += 1;
        }
        inside = x_n > x_sc;
        if spec.trace_every > 0 && (k as usize).is_multiple_of(spec.trace_every) {
            let split = m_split.read();
            let (fingertip, _) = cfg.cutaneous.map(split.tau_c);
            trace.push(TraceRow {
                t,
                master: m_status.position().z,
                needle: x_n,
                surface: needle.surface(),
                constraint: x_sc,
                desired: split.tau_tl.z,
                applied: m_status.force().z,
                cutaneous: if spec.feedback == Feedback::K {
                    0.0
                } else {
                    fingertip.z
                },
                master_tank: m_tank.read().0,
            });
        }
        if op_status.done() {
            break;
        }
    }
    ms.stop();
    ss.stop();
    let (_, mt) = m_tank.read();
    let (_, st) = s_tank.read();
    Ok(TrialResult {
        peak_penetration: needle.peak_penetration(),
        completion_time: t,
        stopped_at: op_status.stopped_at(),
        ended_by_operator: op_status.done(),
        punctures: needle.punctures(),
        constraint_entries: entries,
        ticks,
        work_master: mt.work,
        work_slave: st.work,
        initial_energy: mt.initial + st.initial,
        trace,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn subject() -> NeedleSubject {
        NeedleSubject {
            speed: 0.010,
            reaction_delay: 0.15,
            cutaneous_gain: 0.6,
            threshold: 0.75,
        }
    }

    #[test]
    fn a_trial_without_delay_punctures_stops_at_the_constraint_and_ends() {
        let r = run_trial(&TrialSpec::new(Feedback::KC, 0.001, subject())).unwrap();
        assert!(r.ended_by_operator, "{r:?}");
        assert_eq!(r.punctures, 1);
        // 1 ms delay, full force: the operator feels the constraint within a few mm.
        assert!(
            r.peak_penetration > 0.0 && r.peak_penetration < 0.005,
            "{}",
            r.peak_penetration
        );
        assert!(
            r.energy_generated() < 1e-3,
            "passive: {}",
            r.energy_generated()
        );
    }
}
