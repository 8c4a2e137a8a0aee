//! Rendering recordings (CSV or MCAP, read by [`haptix::record::read_records`]) to PNG.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use haptix::record::{Side, TickRecord};

use crate::error::{Result, VizError};
use crate::renderer::Renderer;
use crate::scene::{Scene, VizConfig};

impl Scene {
    /// The scene of one tick from its master and slave records (see [`scenes_from_records`] for
    /// which field goes where); the planes come from `cfg`.
    pub fn from_records(master: &TickRecord, slave: &TickRecord, cfg: &VizConfig) -> Scene {
        Scene {
            t: master.t,
            master: master.position,
            tool: slave.position,
            tissue_surface: cfg.tissue_surface,
            constraint: cfg.constraint,
            force_desired: master.force_desired,
            force_applied: master.force_applied,
            force_cutaneous: master.fingertip_force,
        }
    }
}

/// One scene per recorded tick, in tick order: the master record gives the handle position and
/// the desired, applied and fingertip forces, the slave record the tool position; a side missing
/// at a tick keeps its latest values. The planes come from `cfg`, since recordings do not hold them.
pub fn scenes_from_records(records: &[TickRecord], cfg: &VizConfig) -> Vec<(u64, Scene)> {
    let mut ticks: BTreeMap<u64, (Option<&TickRecord>, Option<&TickRecord>)> = BTreeMap::new();
    for r in records {
        let e = ticks.entry(r.tick).or_default();
        match r.side {
            Side::Master => e.0 = Some(r),
            Side::Slave => e.1 = Some(r),
        }
    }
    let mut scene = Scene {
        tissue_surface: cfg.tissue_surface,
        constraint: cfg.constraint,
        ..Scene::default()
    };
    let mut out = Vec::with_capacity(ticks.len());
    for (tick, (m, s)) in ticks {
        if let Some(m) = m {
            scene.t = m.t;
            scene.master = m.position;
            scene.force_desired = m.force_desired;
            scene.force_applied = m.force_applied;
            scene.force_cutaneous = m.fingertip_force;
        }
        if let Some(s) = s {
            if m.is_none() {
                scene.t = s.t;
            }
            scene.tool = s.position;
        }
        out.push((tick, scene));
    }
    out
}

/// Renders every `every_n_ticks`-th tick (ticks 0, N, 2N, ...; and the first recorded tick if no
/// tick is a multiple of N) of the recording at `recording` (`.csv` or `.mcap`) to
/// `out_dir/frame_TTTTTTTT.png` (T the tick number), creating `out_dir`. Returns the files written.
pub fn render_recording(
    recording: impl AsRef<Path>,
    out_dir: impl AsRef<Path>,
    every_n_ticks: u64,
    cfg: &VizConfig,
) -> Result<Vec<PathBuf>> {
    if every_n_ticks == 0 {
        return Err(VizError::Config("every_n_ticks must be at least 1".into()));
    }
    let records = haptix::record::read_records(recording.as_ref())?;
    let scenes = scenes_from_records(&records, cfg);
    let out_dir = out_dir.as_ref();
    std::fs::create_dir_all(out_dir).map_err(|e| VizError::Io(out_dir.display().to_string(), e))?;
    let mut picked: Vec<&(u64, Scene)> = scenes
        .iter()
        .filter(|(t, _)| t % every_n_ticks == 0)
        .collect();
    if picked.is_empty() {
        picked.extend(scenes.first());
    }
    if picked.is_empty() {
        return Err(VizError::Config(format!(
            "{}: no records",
            recording.as_ref().display()
        )));
    }
    let mut renderer = Renderer::new(cfg)?;
    let mut files = Vec::with_capacity(picked.len());
    for (tick, scene) in picked {
        let path = out_dir.join(format!("frame_{tick:08}.png"));
        renderer.render_png(scene, &path)?;
        files.push(path);
    }
    Ok(files)
}

/// Renders the recorded tick nearest to time `t` (s) of `recording` to the PNG `out_png`.
/// Returns the scene drawn.
pub fn render_instant(
    recording: impl AsRef<Path>,
    t: f64,
    out_png: impl AsRef<Path>,
    cfg: &VizConfig,
) -> Result<Scene> {
    let records = haptix::record::read_records(recording.as_ref())?;
    let scenes = scenes_from_records(&records, cfg);
    let (_, scene) = scenes
        .iter()
        .min_by(|a, b| (a.1.t - t).abs().total_cmp(&(b.1.t - t).abs()))
        .ok_or_else(|| VizError::Config(format!("{}: no records", recording.as_ref().display())))?;
    Renderer::new(cfg)?.render_png(scene, out_png)?;
    Ok(*scene)
}
