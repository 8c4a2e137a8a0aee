//! A built-in pipeline run: one needle-insertion trial (`haptix_needle_run`), teleoperation in one
//! process on the sim devices with the passivity pipeline and a delay line, in simulated time.
//!
//! The same building blocks as the examples' trial (the C library does not depend on the examples):
//! a simulated handle carrying a fingertip display held by a simulated operator, a force-driven virtual
//! needle in the needle-insertion environment, a constant-delay line, the passivity pipeline's two
//! halves inside `MasterSide`/`SlaveSide` (with the safety layer), ticked with simulated time.

use haptix::Error;
use haptix::abi::struct_size;
use haptix::render::passivity::{Feedback, Layer, TdpaConfig};
use haptix_sim::needle_operator::NeedleSubject;
use haptix_sim::needle_trial::{TrialSpec, run_trial};

use crate::ffi::{guard, non_null, read_sized, write_out};
use crate::haptix_status;

/// Kinesthetic feedback only.
pub const HAPTIX_FEEDBACK_K: u32 = 0;
/// Cutaneous feedback only.
pub const HAPTIX_FEEDBACK_C: u32 = 1;
/// Kinesthetic and cutaneous feedback (the passivity layer's cut goes to the fingertip).
pub const HAPTIX_FEEDBACK_KC: u32 = 2;

/// Passivity layer: energy tanks with the scaling law (the default).
pub const HAPTIX_LAYER_TWO_LAYER: u32 = 0;
/// Passivity layer: TDPA observers with a damping controller.
pub const HAPTIX_LAYER_TDPA: u32 = 1;
/// No passivity layer (shows what the layer prevents; never for a real device).
pub const HAPTIX_LAYER_BYPASS: u32 = 2;

/// One needle-insertion trial. Fill it with `haptix_needle_config_default`, then change fields.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct haptix_needle_config {
    /// `sizeof(haptix_needle_config)`, set by `haptix_needle_config_default`.
    pub struct_size: u32,
    /// `HAPTIX_FEEDBACK_K`, `_C` or `_KC` (default KC).
    pub feedback: u32,
    /// `HAPTIX_LAYER_TWO_LAYER` (default), `_TDPA` or `_BYPASS`.
    pub layer: u32,
    /// One-way channel delay (s), >= 0. Default 0.2.
    pub delay: f64,
    /// Servo rate (Hz). Default 1000.
    pub rate_hz: f64,
    /// Simulated time after which a trial that has not ended is stopped (s). Default 30.
    pub max_time: f64,
    /// The simulated operator's insertion speed (m/s). Default 0.010.
    pub speed: f64,
    /// The operator's reaction delay (s). Default 0.15.
    pub reaction_delay: f64,
    /// Weight of the cutaneous percept. Default 0.6.
    pub cutaneous_gain: f64,
    /// The operator's stop threshold on the percept (N). Default 0.75.
    pub threshold: f64,
}

/// What a needle trial gave.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct haptix_needle_result {
    /// Deepest penetration of the needle past the stiff constraint (m).
    pub peak_penetration: f64,
    /// When the operator ended the trial, or `max_time` (s).
    pub completion_time: f64,
    /// When the operator's percept first crossed the threshold (s), or -1 if never.
    pub stopped_at: f64,
    /// Energy the teleoperator put into the operator and the tissue beyond what its tanks held (J):
    /// positive means the loop generated energy.
    pub energy_generated: f64,
    /// Work done by the master device (J).
    pub work_master: f64,
    /// Work done by the slave actuator (J).
    pub work_slave: f64,
    /// Energy the two tanks started with (J).
    pub initial_energy: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Times the needle punctured the tissue surface.
    pub punctures: u64,
    /// Times the needle entered the region past the constraint.
    pub constraint_entries: u64,
    /// 1 when the operator ended the trial, 0 when `max_time` did.
    pub ended_by_operator: u32,
}

/// `[any]` Writes experiment 2's defaults to `*out`: KC feedback, two-layer passivity, 0.2 s delay each
/// way, 1 kHz, at most 30 s, a subject inserting at 10 mm/s.
///
/// # Safety
/// `out` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_needle_config_default(
    out: *mut haptix_needle_config,
) -> haptix_status {
    guard("haptix_needle_config_default", || {
        non_null(out, "out")?;
        let cfg = haptix_needle_config {
            struct_size: struct_size::<haptix_needle_config>(),
            feedback: HAPTIX_FEEDBACK_KC,
            layer: HAPTIX_LAYER_TWO_LAYER,
            delay: 0.2,
            rate_hz: 1000.0,
            max_time: 30.0,
            speed: 0.010,
            reaction_delay: 0.15,
            cutaneous_gain: 0.6,
            threshold: 0.75,
        };
        // SAFETY: not NULL (checked), valid by the contract.
        unsafe { write_out(out, cfg) };
        Ok(())
    })
}

/// `[main]` Runs one needle-insertion trial on the calling thread in simulated time (as fast as it
/// computes: about 30 000 ticks per simulated 30 s) and writes the result to `*out`. Errors:
/// `HAPTIX_STATUS_INVALID_ARGUMENT` for a bad configuration (message in `haptix_last_error`).
///
/// A `cfg->struct_size` larger than this library's struct is accepted (only the fields it knows are
/// read); a smaller one is `HAPTIX_STATUS_INVALID_ARGUMENT`.
///
/// # Safety
/// `cfg` is NULL or valid for reads of `cfg->struct_size` bytes; `out` is NULL or valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn haptix_needle_run(
    cfg: *const haptix_needle_config,
    out: *mut haptix_needle_result,
) -> haptix_status {
    guard("haptix_needle_run", || {
        non_null(cfg, "cfg")?;
        non_null(out, "out")?;
        // SAFETY: not NULL (checked), valid for reads of its `struct_size` by the contract.
        let cfg = unsafe {
            read_sized(
                cfg,
                "cfg",
                "fill the struct with haptix_needle_config_default",
            )
        }?;
        let r = run(&cfg)?;
        // SAFETY: not NULL (checked), valid by the contract.
        unsafe { write_out(out, r) };
        Ok(())
    })
}

fn check(cfg: &haptix_needle_config) -> haptix::Result<(Feedback, Layer)> {
    let feedback = match cfg.feedback {
        HAPTIX_FEEDBACK_K => Feedback::K,
        HAPTIX_FEEDBACK_C => Feedback::C,
        HAPTIX_FEEDBACK_KC => Feedback::KC,
        f => return Err(Error::invalid(format!("unknown feedback {f}"))),
    };
    let layer = match cfg.layer {
        HAPTIX_LAYER_TWO_LAYER => Layer::TwoLayer,
        HAPTIX_LAYER_TDPA => Layer::Tdpa(TdpaConfig::default()),
        HAPTIX_LAYER_BYPASS => Layer::Bypass,
        l => return Err(Error::invalid(format!("unknown passivity layer {l}"))),
    };
    let finite_pos = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(Error::invalid(format!(
                "{name} must be finite and > 0, got {v}"
            )))
        }
    };
    finite_pos("rate_hz", cfg.rate_hz)?;
    finite_pos("max_time", cfg.max_time)?;
    finite_pos("speed", cfg.speed)?;
    finite_pos("threshold", cfg.threshold)?;
    for (name, v) in [
        ("delay", cfg.delay),
        ("reaction_delay", cfg.reaction_delay),
        ("cutaneous_gain", cfg.cutaneous_gain),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::invalid(format!(
                "{name} must be finite and >= 0, got {v}"
            )));
        }
    }
    if cfg.max_time * cfg.rate_hz > 1e8 {
        return Err(Error::invalid("max_time * rate_hz is over 1e8 ticks"));
    }
    Ok((feedback, layer))
}

fn run(cfg: &haptix_needle_config) -> haptix::Result<haptix_needle_result> {
    let (feedback, layer) = check(cfg)?;
    let subject = NeedleSubject {
        speed: cfg.speed,
        reaction_delay: cfg.reaction_delay,
        cutaneous_gain: cfg.cutaneous_gain,
        threshold: cfg.threshold,
    };
    // The same trial the needle-insertion example runs (haptix_sim::needle_trial).
    let mut spec = TrialSpec::new(feedback, cfg.delay, subject);
    spec.layer = layer;
    spec.rate = cfg.rate_hz;
    spec.max_time = cfg.max_time;
    let r = run_trial(&spec)?;
    Ok(haptix_needle_result {
        peak_penetration: r.peak_penetration,
        completion_time: r.completion_time,
        stopped_at: r.stopped_at.unwrap_or(-1.0),
        energy_generated: r.energy_generated(),
        work_master: r.work_master,
        work_slave: r.work_slave,
        initial_energy: r.initial_energy,
        ticks: r.ticks,
        punctures: r.punctures,
        constraint_entries: r.constraint_entries,
        ended_by_operator: u32::from(r.ended_by_operator),
    })
}
