//! Representative frames of the example runs, drawn offscreen with haptix-viz (feature `render`).

use std::path::{Path, PathBuf};

use haptix::Vec3;
use haptix::record::TickRecord;
use haptix_viz::{Scene, VizConfig};

use crate::needle::TraceRow;

/// The scene of one needle-trial trace row. The trace holds depths along the insertion axis (world
/// z, pointing into the tissue) and the forces' z components; the fingertip force is a normal
/// magnitude pushing back, drawn against the insertion direction like the kinesthetic forces.
pub fn needle_scene(row: &TraceRow) -> Scene {
    let z = |f: f64| Vec3::new(0.0, 0.0, f);
    Scene {
        t: row.t,
        master: z(row.master),
        tool: z(row.needle),
        tissue_surface: Some(row.surface),
        constraint: Some(row.constraint),
        force_desired: z(row.desired),
        force_applied: z(row.applied),
        force_cutaneous: z(-row.cutaneous),
    }
}

/// Writes the frame where the fingertip force in `trace` peaks (the passivity layer cutting off the
/// most, so desired, applied and cutaneous arrows all show) to `dir/name.png`.
pub fn needle_peak_cutaneous_frame(
    trace: &[TraceRow],
    dir: &Path,
    name: &str,
) -> haptix::Result<PathBuf> {
    let row = trace
        .iter()
        .max_by(|a, b| a.cutaneous.abs().total_cmp(&b.cutaneous.abs()))
        .ok_or_else(|| haptix::Error::invalid("render: the trial recorded no trace"))?;
    write(dir, name, |path| {
        haptix_viz::render_needle_frame(&needle_scene(row), path)
    })
}

/// Writes the frame of the slave's deepest point into the foam (z up, the surface at `surface`) to
/// `dir/name.png`; `master` and `slave` are one run's records.
pub fn palpation_deepest_frame(
    master: &[TickRecord],
    slave: &[TickRecord],
    surface: f64,
    dir: &Path,
    name: &str,
) -> haptix::Result<PathBuf> {
    let s = slave
        .iter()
        .min_by(|a, b| a.position.z.total_cmp(&b.position.z))
        .ok_or_else(|| haptix::Error::invalid("render: the run recorded no slave ticks"))?;
    let m = master
        .iter()
        .min_by_key(|m| m.tick.abs_diff(s.tick))
        .ok_or_else(|| haptix::Error::invalid("render: the run recorded no master ticks"))?;
    let cfg = VizConfig {
        tissue_surface: Some(surface),
        ..VizConfig::palpation()
    };
    let scene = Scene::from_records(m, s, &cfg);
    write(dir, name, |path| {
        haptix_viz::Renderer::new(&cfg)?.render_png(&scene, path)
    })
}

fn write(
    dir: &Path,
    name: &str,
    draw: impl FnOnce(&Path) -> haptix_viz::Result<()>,
) -> haptix::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let path = dir.join(format!("{name}.png"));
    draw(&path).map_err(|e| haptix::Error::invalid(format!("render {}: {e}", path.display())))?;
    Ok(path)
}
