//! Two-process teleoperation over authenticated UDP, on simulated devices by default.
//!
//! ```sh
//! cargo run --release -p haptix-examples --bin teleop -- keygen --out /tmp/teleop.key
//! cargo run --release -p haptix-examples --bin teleop -- master --listen 127.0.0.1:47000 --key-file /tmp/teleop.key
//! cargo run --release -p haptix-examples --bin teleop -- slave --connect 127.0.0.1:47000 --key-file /tmp/teleop.key
//! ```
//!
//! The master side runs the master device (by default a simulated handle moved by a simulated hand)
//! and the master half of the pipeline; the slave side runs the slave device (by default a simulated
//! tool that touches a wall 10 mm below its start) and the slave half. Each process prints a status
//! line: tick rate, p99 period error, link round-trip time, messages lost and frames rejected, force.
//! `--record FILE.csv` or `FILE.mcap` records every tick. Ctrl-C stops with forces zeroed.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand, ValueEnum};
use haptix::channel::{UdpLink, UdpRole, load_key_file, write_key_file};
use haptix::plugin::Registry;
use haptix::record::Recorder;
use haptix::render::direct::{DirectMaster, DirectSlave};
use haptix::render::{MasterHalf, SlaveHalf};
use haptix::servo::{
    MasterSide, MasterSideConfig, Realtime, ServoConfig, ServoLoop, SlaveSide, SlaveSideConfig,
};
use haptix::{Device, FrameMap};

const MASTER_DEFAULT: &str = r#"
[master]
operator = { kind = "hand", stiffness = 200.0, damping = 10.0,
             path = { kind = "sine", center = [0, 0, -0.005], axis = [0, 0, 1], amplitude = 0.01, frequency = 0.5 } }
"#;

const SLAVE_DEFAULT: &str = r#"
seed = 1
[slave]
environment = { kind = "wall", point = [0, 0, -0.01], normal = [0, 0, 1], stiffness = 500.0, damping = 2.0 }
"#;

#[derive(Parser, Debug)]
#[command(version, about = "Two-process teleoperation over authenticated UDP")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write a new random pre-shared key file (never overwrites).
    Keygen {
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the master side: waits for the slave on --listen.
    Master {
        /// Address to listen on, e.g. 127.0.0.1:47000.
        #[arg(long)]
        listen: std::net::SocketAddr,
        #[command(flatten)]
        common: Common,
    },
    /// Run the slave side: connects to the master at --connect.
    Slave {
        /// The master's address.
        #[arg(long)]
        connect: std::net::SocketAddr,
        /// Local address to bind.
        #[arg(long, default_value = "0.0.0.0:0")]
        bind: std::net::SocketAddr,
        #[command(flatten)]
        common: Common,
    },
}

#[derive(clap::Args, Debug)]
struct Common {
    /// The pre-shared key file (see `teleop keygen`). Both sides need the same one.
    #[arg(long)]
    key_file: PathBuf,
    /// The pipeline; both sides must run the same one.
    #[arg(long, value_enum, default_value_t = Pipeline::Direct)]
    pipeline: Pipeline,
    /// Servo rate (Hz).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Stop after this many seconds (0: run until Ctrl-C).
    #[arg(long, default_value_t = 0.0)]
    duration: f64,
    /// Record every tick to this file (.csv or .mcap).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Plugin that provides the device.
    #[arg(long, default_value = "sim")]
    plugin: String,
    /// Device id within the plugin (default: `master` or `slave`).
    #[arg(long)]
    device: Option<String>,
    /// Device configuration (TOML); the default drives the simulated devices.
    #[arg(long)]
    config: Option<String>,
    /// Seconds of link silence after which forces go to zero.
    #[arg(long, default_value_t = 0.1)]
    channel_timeout: f64,
    /// Do not ask for SCHED_FIFO.
    #[arg(long)]
    no_realtime: bool,
    /// Status line interval (s).
    #[arg(long, default_value_t = 0.5)]
    status_every: f64,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Pipeline {
    /// Direct force feedback: the master renders the delayed measured slave force.
    Direct,
    /// The two-layer passivity pipeline (energy tanks; kinesthetic feedback; the slave is
    /// force-driven by the transparency layer).
    Passivity,
    /// The spring-based adaptor baseline.
    Spring,
    /// Predictive: the slave estimates a Kelvin-Voigt model, the master renders it.
    KelvinVoigt,
    /// Predictive: the slave estimates a Hunt-Crossley model, the master renders it.
    HuntCrossley,
}

/// Both halves of a pipeline (each process uses its own).
fn halves(
    p: Pipeline,
    rate: f64,
    map: FrameMap,
) -> haptix::Result<(Box<dyn MasterHalf>, Box<dyn SlaveHalf>)> {
    use haptix::render::passivity::{Feedback, PassivityConfig};
    use haptix::render::predictive::{
        EstimatorConfig, HuntCrossleySlave, KelvinVoigtSlave, PredictiveMaster,
        PredictiveMasterConfig, SpringAdaptorConfig, SpringAdaptorMaster,
    };
    let dt = 1.0 / rate;
    Ok(match p {
        Pipeline::Direct => (
            Box::new(DirectMaster::new(map)),
            Box::new(DirectSlave::new(map)),
        ),
        Pipeline::Passivity => {
            let (m, s) = PassivityConfig {
                feedback: Feedback::K,
                map,
                ..Default::default()
            }
            .halves()?;
            (Box::new(m), Box::new(s))
        }
        Pipeline::Spring => (
            Box::new(SpringAdaptorMaster::new(
                SpringAdaptorConfig::default(),
                dt,
            )?),
            Box::new(DirectSlave::new(map)),
        ),
        Pipeline::KelvinVoigt => (
            Box::new(PredictiveMaster::new(
                PredictiveMasterConfig::default(),
                dt,
            )?),
            Box::new(KelvinVoigtSlave::new(map, EstimatorConfig::default(), dt)?),
        ),
        Pipeline::HuntCrossley => (
            Box::new(PredictiveMaster::new(
                PredictiveMasterConfig::default(),
                dt,
            )?),
            Box::new(HuntCrossleySlave::new(map, EstimatorConfig::default(), dt)?),
        ),
    })
}

fn open_device(c: &Common, role: &str, default_config: &str) -> haptix::Result<Box<dyn Device>> {
    let mut registry = Registry::new();
    registry.register_builtin(haptix_sim::SimPlugin);
    registry.discover();
    let id = c.device.clone().unwrap_or_else(|| role.to_owned());
    let config = c.config.clone().unwrap_or_else(|| {
        if c.plugin == "sim" {
            default_config.to_owned()
        } else {
            String::new()
        }
    });
    let mut dev = registry.open(&c.plugin, &id, &config)?;
    dev.start(c.rate)?;
    Ok(dev)
}

fn run(
    role: &str,
    common: &Common,
    udp: UdpRole,
    bind: std::net::SocketAddr,
) -> haptix::Result<()> {
    let key = load_key_file(&common.key_file)?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))
        .map_err(|e| haptix::Error::invalid(format!("cannot install the Ctrl-C handler: {e}")))?;
    let link = UdpLink::new(udp, bind, key)?;
    eprintln!(
        "teleop {role}: {} on {}",
        match udp {
            UdpRole::Server => "listening",
            UdpRole::Client(_) => "connecting",
        },
        link.local_addr()
    );
    let link_shared = Box::new(link);
    let (producer, recorder) = match &common.record {
        Some(p) => {
            let (prod, rec) = Recorder::spawn(haptix::record::create_sink(p)?, 1 << 16)?;
            (Some(prod), Some(rec))
        }
        None => (None, None),
    };
    let cfg = ServoConfig {
        realtime: if common.no_realtime {
            Realtime::Off
        } else {
            Realtime::Fifo(80)
        },
        name: format!("haptix-{role}"),
        ..ServoConfig::at(common.rate)
    };
    let map = FrameMap::IDENTITY;
    let started = Instant::now();
    let running = |t: &Instant| {
        !stop.load(Ordering::Relaxed)
            && (common.duration <= 0.0 || t.elapsed().as_secs_f64() < common.duration)
    };
    let print = |stats: &haptix::servo::LoopSummary, status: &haptix::servo::SideStatus| {
        let (sent, received, lost, rejected) = status.link();
        let rtt = status.rtt();
        let f = status.force();
        eprint!(
            "\r{role}: {:>6} ticks, {:>6.0} Hz, p99 period error {:>6.1} us | rtt {} | sent {sent} recv {received} lost {lost} rejected {rejected} | |F| {:.2} N   ",
            stats.ticks,
            stats.ticks as f64 / started.elapsed().as_secs_f64().max(1e-9),
            stats.period_error.p99 * 1e6,
            rtt.map_or("  -   ".to_owned(), |r| format!("{:5.2} ms", r * 1e3)),
            f.length()
        );
    };
    match role {
        "master" => {
            let dev = open_device(common, "master", MASTER_DEFAULT)?;
            let (half, _) = halves(common.pipeline, common.rate, map)?;
            let mut side = MasterSide::new(
                dev,
                half,
                link_shared,
                MasterSideConfig {
                    channel_timeout: common.channel_timeout,
                    ..Default::default()
                },
            )?;
            if let Some(p) = producer {
                side = side.with_recorder(p);
            }
            let status = side.status();
            let handle = ServoLoop::spawn(cfg, side)?;
            eprintln!("teleop master: {}", handle.realtime());
            while running(&started) && !handle.is_finished() {
                std::thread::sleep(Duration::from_secs_f64(common.status_every));
                print(&handle.stats().summary(), &status);
            }
            let side = handle.stop()?;
            let ls = side.link_stats();
            eprintln!("\nteleop master: stopped, forces zeroed; link {ls:?}");
            if let Some(e) = side.error() {
                eprintln!("teleop master: the loop ended on: {e}");
            }
        }
        _ => {
            let dev = open_device(common, "slave", SLAVE_DEFAULT)?;
            let (_, half) = halves(common.pipeline, common.rate, map)?;
            let mut side = SlaveSide::new(
                dev,
                half,
                link_shared,
                SlaveSideConfig {
                    channel_timeout: common.channel_timeout,
                },
            )?;
            if let Some(p) = producer {
                side = side.with_recorder(p);
            }
            let status = side.status();
            let handle = ServoLoop::spawn(cfg, side)?;
            eprintln!("teleop slave: {}", handle.realtime());
            while running(&started) && !handle.is_finished() {
                std::thread::sleep(Duration::from_secs_f64(common.status_every));
                print(&handle.stats().summary(), &status);
            }
            let side = handle.stop()?;
            eprintln!(
                "\nteleop slave: stopped, holding; link {:?}",
                side.link_stats()
            );
        }
    }
    if let Some(r) = recorder {
        let st = r.stop()?;
        eprintln!(
            "teleop {role}: recorded {} ticks, dropped {}",
            st.written, st.dropped
        );
    }
    Ok(())
}

fn main() {
    let args = Args::parse();
    let result = match &args.command {
        Command::Keygen { out } => {
            write_key_file(out).map(|()| eprintln!("teleop: wrote a new key to {}", out.display()))
        }
        Command::Master { listen, common } => run("master", common, UdpRole::Server, *listen),
        Command::Slave {
            connect,
            bind,
            common,
        } => run("slave", common, UdpRole::Client(*connect), *bind),
    };
    if let Err(e) = result {
        eprintln!("teleop: {e}");
        std::process::exit(1);
    }
}
