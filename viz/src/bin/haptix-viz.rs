//! `haptix-viz`: renders a recording (CSV or MCAP) to PNG frames, or one instant to one PNG.
//!
//! ```text
//! haptix-viz RECORDING OUT_DIR [--every N] [--palpation]
//! haptix-viz RECORDING --at SECONDS OUT.png [--palpation]
//! haptix-viz --demo OUT.png
//! ```

use std::process::ExitCode;

use haptix::units::Vec3;
use haptix_viz::{Scene, VizConfig};

const USAGE: &str = "usage: haptix-viz RECORDING OUT_DIR [--every N] [--palpation]\n       \
                     haptix-viz RECORDING --at SECONDS OUT.png [--palpation]\n       \
                     haptix-viz --demo OUT.png";

fn run(args: &[String]) -> Result<String, String> {
    let mut cfg = VizConfig::needle();
    let mut every = 100u64;
    let mut at = None;
    let mut demo = false;
    let mut pos = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--every" => {
                let v = it.next().ok_or("--every needs a number of ticks")?;
                every = v
                    .parse()
                    .map_err(|_| format!("--every {v}: not a number of ticks"))?;
            }
            "--at" => {
                let v = it.next().ok_or("--at needs a time in seconds")?;
                at = Some(
                    v.parse::<f64>()
                        .map_err(|_| format!("--at {v}: not a time in seconds"))?,
                );
            }
            "--palpation" => cfg = VizConfig::palpation(),
            "--demo" => demo = true,
            "-h" | "--help" => return Ok(USAGE.to_string()),
            _ if a.starts_with("--") => return Err(format!("unknown option {a}\n{USAGE}")),
            _ => pos.push(a.as_str()),
        }
    }
    let err = |e: haptix_viz::VizError| e.to_string();
    match (demo, at, pos.as_slice()) {
        (true, _, [out]) => {
            // Deeper is +z in the needle view and -z in the palpation view.
            let d = if cfg.camera.z_down { 1.0 } else { -1.0 };
            let scene = Scene {
                t: 1.25,
                master: Vec3::new(0.0, 0.0, d * 0.015),
                tool: Vec3::new(0.0, 0.0, d * 0.030),
                tissue_surface: cfg.tissue_surface,
                constraint: cfg.constraint,
                force_desired: Vec3::new(0.0, 0.0, -d * 0.8),
                force_applied: Vec3::new(0.0, 0.0, -d * 0.6),
                force_cutaneous: Vec3::new(0.0, 0.0, -d * 0.3),
            };
            haptix_viz::Renderer::new(&cfg)
                .and_then(|mut r| r.render_png(&scene, out))
                .map_err(err)?;
            Ok(format!("wrote {out}"))
        }
        (false, Some(t), [rec, out]) => {
            let s = haptix_viz::render_instant(rec, t, out, &cfg).map_err(err)?;
            Ok(format!("wrote {out} (t = {:.4} s)", s.t))
        }
        (false, None, [rec, dir]) => {
            let files = haptix_viz::render_recording(rec, dir, every, &cfg).map_err(err)?;
            Ok(format!("wrote {} frames to {dir}", files.len()))
        }
        _ => Err(USAGE.to_string()),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(msg) => {
            eprintln!("haptix-viz: {msg}");
            ExitCode::FAILURE
        }
    }
}
