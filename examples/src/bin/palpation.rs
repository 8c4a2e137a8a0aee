//! The palpation comparison of the predictive pipeline (docs/predictive.md): direct force feedback,
//! the spring-based adaptor, and the predictive pipeline with a Kelvin-Voigt and with a Hunt-Crossley
//! model, three trials each, on simulated devices touching a foam.
//!
//! ```sh
//! cargo run --release -p haptix-examples --bin palpation
//! cargo run --release -p haptix-examples --bin palpation -- --delay 0.1 --json out.json --plot plots/
//! cargo run --release -p haptix-examples --features render --bin palpation -- --render frames/
//! ```
//!
//! Setup: a 200 Hz loop on both sides; the master is a simulated handle (3 N maximum force, the
//! Phantom Omni of the reproduced setup) moved by a one-way simulated operator
//! ([`haptix_sim::palpation`]: the trajectory does not depend on the rendered force, so every method
//! sees the same motion); the slave is a simulated tool on a second-order position loop of 1 Hz and
//! damping ratio 0.7 with position set-points only (no velocity feed-forward), so it lags the master
//! by about a quarter of a second, touching the foam of [`haptix::env::foam`] through a force sensor
//! with 0.02 N noise. The master and slave sides run in the servo path (`MasterSide`, `SlaveSide`,
//! safety layer, a `DelayLine` with the optional `--delay` one way) under simulated time.
//!
//! Printed per method and trial: the RMSE and mean of the prediction error (docs/predictive.md) over the
//! palpation phase (insertion excluded), the match rate, the mean match lag, the mean slave speed and
//! the largest foam force in the phase.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use clap::Parser;
use haptix::channel::{DelayLine, DelayLineConfig};
use haptix::device::{DeviceInfo, DeviceStatus, Slave, SlaveCommand, SlaveState};
use haptix::env::foam::{Foam, FoamParams};
use haptix::metrics::{
    MasterTrace, MatchConfig, PhaseConfig, PredictionError, SlaveTrace, palpation_phase,
    prediction_error,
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
};
use haptix::{Device, FrameMap, Vec3};
use haptix_sim::SimDevice;
use haptix_sim::config::{MasterConfig, SimConfig, SlaveConfig};
use haptix_sim::palpation::{Handle, PalpationOperator, PalpationTrial};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

/// Servo rate of both sides (Hz), as in the reproduced setup.
const RATE: f64 = 200.0;
/// The foam's surface: 3 mm below the start of the tool (m).
const SURFACE: f64 = -0.003;
/// The master's largest force (N).
const MASTER_MAX_FORCE: f64 = 3.0;
/// The relaxed foam force at the insertion depth (N): with the Maxwell branch loaded by the
/// insertion, the slave reaches about 3 N.
const INSERTION_FORCE: f64 = 2.7;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Palpation comparison: direct, spring adaptor, Kelvin-Voigt, Hunt-Crossley"
)]
struct Args {
    /// One-way network delay (s) on top of the loop's own tick.
    #[arg(long, default_value_t = 0.0)]
    delay: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write plots (PNG and SVG) into this folder.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write one representative frame per method as a PNG into this folder: trial 1 at the
    /// slave's deepest point in the foam (needs the `render` feature).
    #[arg(long)]
    render: Option<PathBuf>,
    /// Seed of the operator's jitter and of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Oscillation time of each trial (s).
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
enum Method {
    Direct,
    SpringAdaptor,
    KelvinVoigt,
    HuntCrossley,
}

impl Method {
    const ALL: [Method; 4] = [
        Method::Direct,
        Method::SpringAdaptor,
        Method::KelvinVoigt,
        Method::HuntCrossley,
    ];

    fn name(self) -> &'static str {
        match self {
            Method::Direct => "direct",
            Method::SpringAdaptor => "spring adaptor",
            Method::KelvinVoigt => "Kelvin-Voigt",
            Method::HuntCrossley => "Hunt-Crossley",
        }
    }

    fn halves(self) -> haptix::Result<(Box<dyn MasterHalf>, Box<dyn SlaveHalf>)> {
        let dt = 1.0 / RATE;
        let map = FrameMap::IDENTITY;
        let adaptor = SpringAdaptorConfig {
            max_force: MASTER_MAX_FORCE,
            ..Default::default()
        };
        let predictive = PredictiveMasterConfig {
            adaptor,
            ..Default::default()
        };
        let est = EstimatorConfig::default();
        Ok(match self {
            Method::Direct => (
                Box::new(DirectMaster::new(map)),
                Box::new(DirectSlave::new(map)),
            ),
            Method::SpringAdaptor => (
                Box::new(SpringAdaptorMaster::new(adaptor, dt)?),
                Box::new(DirectSlave::new(map)),
            ),
            Method::KelvinVoigt => (
                Box::new(PredictiveMaster::new(predictive, dt)?),
                Box::new(KelvinVoigtSlave::new(map, est, dt)?),
            ),
            Method::HuntCrossley => (
                Box::new(PredictiveMaster::new(predictive, dt)?),
                Box::new(HuntCrossleySlave::new(map, est, dt)?),
            ),
        })
    }
}

/// The three trials: speed and range grow together.
fn trials(seed: u64, duration: f64, depth: f64) -> [PalpationTrial; 3] {
    let t = |speed: f64, frequency: f64, range: f64, k: u64| PalpationTrial {
        depth,
        speed,
        hold: 1.0,
        frequency,
        range,
        duration,
        jitter: 0.1,
        rest: 1.0,
        seed: seed.wrapping_mul(31).wrapping_add(k),
    };
    [
        t(0.002, 0.2, 0.002, 1),
        t(0.003, 0.35, 0.003, 2),
        t(0.004, 0.5, 0.004, 3),
    ]
}

/// A slave drive that takes position set-points only, as the reproduced robot: the velocity
/// feed-forward of a `Position` command is dropped, so the 1 Hz loop lags the master.
struct PositionOnly(SimDevice);

impl Device for PositionOnly {
    fn info(&self) -> &DeviceInfo {
        self.0.info()
    }
    fn start(&mut self, rate: f64) -> haptix::Result<()> {
        self.0.start(rate)
    }
    fn stop(&mut self) -> haptix::Result<()> {
        self.0.stop()
    }
    fn status(&self) -> DeviceStatus {
        self.0.status()
    }
    fn as_slave(&mut self) -> Option<&mut dyn Slave> {
        Some(self)
    }
}

impl Slave for PositionOnly {
    fn exchange(&mut self, command: Option<&SlaveCommand>) -> haptix::Result<SlaveState> {
        let command = command.map(|c| match *c {
            SlaveCommand::Position { position, .. } => SlaveCommand::Position {
                position,
                velocity: Vec3::ZERO,
            },
            other => other,
        });
        Slave::exchange(&mut self.0, command.as_ref())
    }
}

/// A recording kept in memory.
struct MemorySink(Arc<Mutex<Vec<TickRecord>>>);

impl RecordSink for MemorySink {
    fn write(&mut self, r: &TickRecord) -> haptix::Result<()> {
        self.0.lock().expect("recording lock").push(*r);
        Ok(())
    }
    fn flush(&mut self) -> haptix::Result<()> {
        Ok(())
    }
    fn finish(self: Box<Self>) -> haptix::Result<()> {
        Ok(())
    }
}

/// Both sides, ticked in turn (master first) under simulated time.
struct System {
    master: MasterSide,
    slave: SlaveSide,
    progress: ProgressBar,
}

impl ServoTask for System {
    fn tick(&mut self, tick: &Tick) -> TickControl {
        let a = self.master.tick(tick);
        let b = self.slave.tick(tick);
        if tick.index % 200 == 199 {
            self.progress.inc(200);
        }
        if a == TickControl::Stop || b == TickControl::Stop {
            TickControl::Stop
        } else {
            TickControl::Continue
        }
    }
    fn stop(&mut self) {
        self.master.stop();
        self.slave.stop();
    }
}

/// One run's recordings and the operator's schedule.
struct Run {
    master: Vec<TickRecord>,
    slave: Vec<TickRecord>,
    retraction: f64,
}

fn ticks_of(op: &PalpationOperator) -> u64 {
    (op.end() * RATE).ceil() as u64
}

fn operator(trial: PalpationTrial) -> haptix::Result<PalpationOperator> {
    let cfg = MasterConfig::default();
    PalpationOperator::new(
        trial,
        cfg.start,
        Handle {
            mass: cfg.mass,
            damping: cfg.damping,
        },
    )
}

fn run(
    method: Method,
    trial: PalpationTrial,
    delay: f64,
    seed: u64,
    progress: &ProgressBar,
) -> haptix::Result<Run> {
    let op = operator(trial)?;
    let ticks = ticks_of(&op);
    let retraction = op.retraction_start();
    let mut master = SimDevice::master(MasterConfig {
        max_force: MASTER_MAX_FORCE,
        ..Default::default()
    })?
    .with_operator(Box::new(op))?;
    master.start(RATE)?;
    // 1000 kg behind a 1 Hz loop: the position loop's stiffness (39 kN/m) makes 3 N of contact
    // move the tool by 0.08 mm, so the tool is a position source with a second-order lag.
    let slave_cfg = SlaveConfig {
        mass: 1000.0,
        bandwidth: 1.0,
        damping_ratio: 0.7,
        max_force: 1e6,
        sensor_noise: 0.02,
        ..Default::default()
    };
    let foam = Foam::new(FoamParams {
        surface: SURFACE,
        ..Default::default()
    })?;
    let mut slave = PositionOnly(
        SimDevice::open(
            "slave",
            &SimConfig {
                seed,
                slave: Some(slave_cfg),
                ..Default::default()
            },
        )?
        .with_environment(Box::new(foam))?,
    );
    slave.start(RATE)?;
    let (m_end, s_end) = DelayLine::pair(DelayLineConfig::constant(delay))?;
    let (mh, sh) = method.halves()?;
    let timeout = MasterSideConfig::default()
        .channel_timeout
        .max(2.0 * delay + 0.05);
    let (m_rec, s_rec) = (Arc::default(), Arc::default());
    let capacity = (ticks as usize + 16).next_power_of_two();
    let (mp, m_recorder) = Recorder::spawn(Box::new(MemorySink(Arc::clone(&m_rec))), capacity)?;
    let (sp, s_recorder) = Recorder::spawn(Box::new(MemorySink(Arc::clone(&s_rec))), capacity)?;
    let master = MasterSide::new(
        Box::new(master),
        mh,
        Box::new(m_end),
        MasterSideConfig {
            channel_timeout: timeout,
            ..Default::default()
        },
    )?
    .with_recorder(mp);
    let slave = SlaveSide::new(
        Box::new(slave),
        sh,
        Box::new(s_end),
        SlaveSideConfig {
            channel_timeout: timeout,
        },
    )?
    .with_recorder(sp);
    let mut system = System {
        master,
        slave,
        progress: progress.clone(),
    };
    haptix::servo::simulate(&mut system, RATE, ticks)?;
    progress.inc(ticks % 200);
    if let Some(e) = system.master.error().or(system.slave.error()) {
        return Err(haptix::Error::invalid(format!("{method:?} trial: {e}")));
    }
    drop(system);
    let (ms, ss) = (m_recorder.stop()?, s_recorder.stop()?);
    if ms.dropped + ss.dropped > 0 {
        return Err(haptix::Error::invalid("recording dropped records"));
    }
    let take = |r: Arc<Mutex<Vec<TickRecord>>>| std::mem::take(&mut *r.lock().expect("lock"));
    Ok(Run {
        master: take(m_rec),
        slave: take(s_rec),
        retraction,
    })
}

/// The traces of a run in the metric's coordinates: indentation below the foam surface (m), its
/// rate (m/s), and forces along +z (N).
struct Traces {
    mt: Vec<f64>,
    mx: Vec<f64>,
    mf: Vec<f64>,
    st: Vec<f64>,
    sx: Vec<f64>,
    sv: Vec<f64>,
    sf: Vec<f64>,
}

impl Traces {
    fn of(run: &Run) -> Traces {
        let col = |rs: &[TickRecord], f: &dyn Fn(&TickRecord) -> f64| rs.iter().map(f).collect();
        Traces {
            mt: col(&run.master, &|r| r.t),
            mx: col(&run.master, &|r| SURFACE - r.position.z),
            mf: col(&run.master, &|r| r.force_applied.z),
            st: col(&run.slave, &|r| r.t),
            sx: col(&run.slave, &|r| SURFACE - r.position.z),
            sv: col(&run.slave, &|r| -r.velocity.z),
            sf: col(&run.slave, &|r| r.force_measured.z),
        }
    }

    fn master(&self) -> MasterTrace<'_> {
        MasterTrace {
            t: &self.mt,
            x: &self.mx,
            f: &self.mf,
        }
    }

    fn slave(&self) -> SlaveTrace<'_> {
        SlaveTrace {
            t: &self.st,
            x: &self.sx,
            v: &self.sv,
            f: &self.sf,
        }
    }
}

#[derive(Debug, Serialize)]
struct Row {
    method: Method,
    trial: usize,
    frequency_hz: f64,
    range_m: f64,
    speed_m_s: f64,
    phase_start_s: f64,
    phase_end_s: f64,
    samples: usize,
    unmatched: usize,
    rmse_n: f64,
    mean_error_n: f64,
    match_rate: f64,
    mean_lag_s: f64,
    mean_speed_m_s: f64,
    max_force_n: f64,
    /// Parameters at the end of the phase (predictive methods): K (SI), B (SI), n.
    final_params: Option<[f64; 3]>,
}

#[derive(Debug, Serialize)]
struct Report {
    rate_hz: f64,
    delay_s: f64,
    seed: u64,
    insertion_depth_m: f64,
    rows: Vec<Row>,
}

fn analyse(
    method: Method,
    index: usize,
    trial: &PalpationTrial,
    run: &Run,
) -> haptix::Result<(Row, Traces, PredictionError)> {
    let tr = Traces::of(run);
    let phase = palpation_phase(
        &tr.mt,
        &tr.mx,
        &tr.st,
        &tr.sf,
        run.retraction,
        &PhaseConfig::default(),
    )
    .ok_or_else(|| haptix::Error::invalid("no palpation phase found"))?;
    let pe = prediction_error(
        &tr.master(),
        &tr.slave(),
        phase.clone(),
        &MatchConfig::default(),
    )?;
    let last = &run.slave[phase.end - 1];
    let final_params = matches!(method, Method::KelvinVoigt | Method::HuntCrossley).then_some([
        last.aux[0],
        last.aux[1],
        last.aux[2],
    ]);
    let row = Row {
        method,
        trial: index + 1,
        frequency_hz: trial.frequency,
        range_m: trial.range,
        speed_m_s: trial.speed,
        phase_start_s: tr.st[phase.start],
        phase_end_s: tr.st[phase.end - 1],
        samples: pe.samples,
        unmatched: pe.unmatched,
        rmse_n: pe.rmse,
        mean_error_n: pe.mean,
        match_rate: pe.match_rate,
        mean_lag_s: pe.mean_lag,
        mean_speed_m_s: pe.mean_speed,
        max_force_n: pe.max_force,
        final_params,
    };
    Ok((row, tr, pe))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if !(args.delay.is_finite() && args.delay >= 0.0) {
        return Err("--delay must be finite and >= 0 s".into());
    }
    if args.render.is_some() && !cfg!(feature = "render") {
        return Err(
            "--render needs the `render` feature: cargo run --release -p haptix-examples \
                    --features render --bin palpation -- --render DIR"
                .into(),
        );
    }
    let depth = -SURFACE + FoamParams::default().relaxed_depth(INSERTION_FORCE);
    let trials = trials(args.seed, args.duration, depth);
    let total: u64 = trials
        .iter()
        .map(|t| operator(*t).map(|o| ticks_of(&o)))
        .sum::<haptix::Result<u64>>()?
        * Method::ALL.len() as u64;
    let progress = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    progress.set_style(
        ProgressStyle::with_template("{msg:28} [{bar:40}] {pos}/{len} ticks ({eta})")?
            .progress_chars("=> "),
    );
    let mut rows = Vec::new();
    let mut kept = Vec::new();
    for (i, trial) in trials.iter().enumerate() {
        for method in Method::ALL {
            progress.set_message(format!("{} trial {}", method.name(), i + 1));
            let run = run(method, *trial, args.delay, args.seed, &progress)?;
            let (row, traces, pe) = analyse(method, i, trial, &run)?;
            rows.push(row);
            kept.push((method, i, run, traces, pe));
        }
    }
    progress.finish_and_clear();

    println!(
        "palpation: {} Hz, one-way delay {:.3} s, seed {}; insertion to {:.2} mm below the surface",
        RATE,
        args.delay,
        args.seed,
        (depth + SURFACE) * 1e3
    );
    println!(
        "{:<15} {:>5} {:>9} {:>9} {:>11} {:>8} {:>8} {:>11} {:>9}",
        "method",
        "trial",
        "f (Hz)",
        "RMSE (N)",
        "mean e (N)",
        "match",
        "lag (s)",
        "speed (mm/s)",
        "max F (N)"
    );
    for r in &rows {
        println!(
            "{:<15} {:>5} {:>9.2} {:>9.3} {:>11.3} {:>7.1}% {:>8.3} {:>11.2} {:>9.2}",
            r.method_name(),
            r.trial,
            r.frequency_hz,
            r.rmse_n,
            r.mean_error_n,
            100.0 * r.match_rate,
            r.mean_lag_s,
            r.mean_speed_m_s * 1e3,
            r.max_force_n
        );
    }
    if let Some(path) = &args.json {
        let report = Report {
            rate_hz: RATE,
            delay_s: args.delay,
            seed: args.seed,
            insertion_depth_m: depth + SURFACE,
            rows,
        };
        std::fs::write(path, serde_json::to_string_pretty(&report)?)?;
        println!("wrote {}", path.display());
    }
    if let Some(dir) = &args.plot {
        std::fs::create_dir_all(dir)?;
        for i in 0..trials.len() {
            let of_trial: Vec<_> = kept.iter().filter(|k| k.1 == i).collect();
            let runs: Vec<plots::Series<'_>> = of_trial
                .iter()
                .map(|(m, _, run, tr, pe)| plots::Series {
                    name: m.name(),
                    run_slave: &run.slave,
                    traces: tr,
                    errors: pe,
                    predictive: matches!(m, Method::KelvinVoigt | Method::HuntCrossley),
                })
                .collect();
            plots::all(dir, i + 1, &runs)?;
        }
        println!("wrote plots to {}", dir.display());
    }
    #[cfg(feature = "render")]
    if let Some(dir) = &args.render {
        for (method, _, run, _, _) in kept.iter().filter(|k| k.1 == 0) {
            let name = format!("trial1_{}_deepest", method.name().replace(' ', "-"));
            let path = haptix_examples::render::palpation_deepest_frame(
                &run.master,
                &run.slave,
                SURFACE,
                dir,
                &name,
            )?;
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}

impl Row {
    fn method_name(&self) -> &'static str {
        self.method.name()
    }
}

mod plots {
    //! The figures: force-indentation profiles, prediction error vs time, parameters vs time.

    use super::*;
    use plotters::coord::Shift;
    use plotters::prelude::*;

    /// One method's run of one trial.
    pub struct Series<'a> {
        pub name: &'static str,
        pub run_slave: &'a [TickRecord],
        pub traces: &'a Traces,
        pub errors: &'a PredictionError,
        pub predictive: bool,
    }

    const COLOURS: [RGBColor; 4] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
    ];

    type Res = haptix_examples::plot::FigureResult;
    use haptix_examples::plot::write_png_and_svg as both;

    fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
        let (lo, hi) = values
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
            return (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0);
        }
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    }

    fn force_indentation<DB: DrawingBackend>(
        area: DrawingArea<DB, Shift>,
        trial: usize,
        runs: &[Series<'_>],
    ) -> Res
    where
        DB::ErrorType: 'static,
    {
        let panels = area.split_evenly((2, 2));
        for (p, s) in panels.iter().zip(runs) {
            let tr = s.traces;
            let (x0, x1) = range(tr.mx.iter().chain(&tr.sx).map(|v| v * 1e3));
            let (y0, y1) = range(tr.mf.iter().chain(&tr.sf).copied());
            let mut chart = ChartBuilder::on(p)
                .caption(format!("{}, trial {trial}", s.name), ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(44)
                .build_cartesian_2d(x0.max(-1.0)..x1, y0..y1)?;
            chart
                .configure_mesh()
                .x_desc("indentation (mm)")
                .y_desc("force (N)")
                .draw()?;
            chart
                .draw_series(LineSeries::new(
                    tr.sx.iter().zip(&tr.sf).map(|(x, f)| (x * 1e3, *f)),
                    COLOURS[0].stroke_width(1),
                ))?
                .label("slave (measured)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], COLOURS[0]));
            chart
                .draw_series(LineSeries::new(
                    tr.mx.iter().zip(&tr.mf).map(|(x, f)| (x * 1e3, *f)),
                    COLOURS[3].stroke_width(1),
                ))?
                .label("master (rendered)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], COLOURS[3]));
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        Ok(())
    }

    fn prediction_error_plot<DB: DrawingBackend>(
        area: DrawingArea<DB, Shift>,
        trial: usize,
        runs: &[Series<'_>],
    ) -> Res
    where
        DB::ErrorType: 'static,
    {
        let t = |s: &Series<'_>, k: usize| s.traces.st[k];
        let (t0, t1) = range(
            runs.iter()
                .flat_map(|s| s.errors.errors.iter().map(move |e| t(s, e.0))),
        );
        let (e0, e1) = range(
            runs.iter()
                .flat_map(|s| s.errors.errors.iter().map(|e| e.2)),
        );
        let mut chart = ChartBuilder::on(&area)
            .caption(
                format!("prediction error, trial {trial}"),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(t0..t1, e0..e1)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("F_m[k_m] - F_s[k_s] (N)")
            .draw()?;
        for (i, s) in runs.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(
                    s.errors.errors.iter().map(|e| (t(s, e.0), e.2)),
                    c.stroke_width(1),
                ))?
                .label(format!("{} (RMSE {:.3} N)", s.name, s.errors.rmse))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        Ok(())
    }

    fn parameters<DB: DrawingBackend>(
        area: DrawingArea<DB, Shift>,
        trial: usize,
        runs: &[Series<'_>],
    ) -> Res
    where
        DB::ErrorType: 'static,
    {
        // Shown in the estimator's mm units (the foam's truth is K = 0.1 N/mm^1.5, n = 1.5, B/K =
        // 0.03 s/mm, plus relaxation).
        let panels = area.split_evenly((2, 2));
        let kv = runs
            .iter()
            .find(|s| s.predictive && s.name == "Kelvin-Voigt");
        let hc = runs
            .iter()
            .find(|s| s.predictive && s.name == "Hunt-Crossley");
        type Pick = fn(&TickRecord) -> f64;
        let specs: [(&str, &str, Option<&Series<'_>>, Pick); 4] = [
            ("Kelvin-Voigt K", "K (N/mm)", kv, |r| r.aux[0] / 1e3),
            ("Kelvin-Voigt B", "B (N s/mm)", kv, |r| r.aux[1] / 1e3),
            ("Hunt-Crossley K", "K (N/mm^n)", hc, |r| {
                r.aux[0] / 1e3f64.powf(r.aux[2])
            }),
            ("Hunt-Crossley n", "n", hc, |r| r.aux[2]),
        ];
        for (p, (title, unit, s, pick)) in panels.iter().zip(specs) {
            let Some(s) = s else { continue };
            let pts: Vec<(f64, f64)> = s.run_slave.iter().map(|r| (r.t, pick(r))).collect();
            let (t0, t1) = range(pts.iter().map(|p| p.0));
            let (y0, y1) = range(pts.iter().map(|p| p.1));
            let mut chart = ChartBuilder::on(p)
                .caption(format!("{title}, trial {trial}"), ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(50)
                .build_cartesian_2d(t0..t1, y0..y1)?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc(unit)
                .draw()?;
            chart.draw_series(LineSeries::new(pts, COLOURS[2].stroke_width(1)))?;
        }
        Ok(())
    }

    pub fn all(dir: &Path, trial: usize, runs: &[Series<'_>]) -> Res {
        both(
            dir,
            &format!("force_indentation_trial{trial}"),
            (1200, 900),
            &|a| force_indentation(a, trial, runs),
            &|a| force_indentation(a, trial, runs),
        )?;
        both(
            dir,
            &format!("prediction_error_trial{trial}"),
            (1200, 500),
            &|a| prediction_error_plot(a, trial, runs),
            &|a| prediction_error_plot(a, trial, runs),
        )?;
        both(
            dir,
            &format!("parameters_trial{trial}"),
            (1200, 800),
            &|a| parameters(a, trial, runs),
            &|a| parameters(a, trial, runs),
        )?;
        Ok(())
    }
}
