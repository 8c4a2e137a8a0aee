//! Offscreen visualisation of haptix teleoperation: scenes and recordings to PNG through wgpu,
//! with no window and no GPU needed (Mesa llvmpipe through GL/EGL; see `docs/viz.md`).
//!
//! A frame is a 2-D side view with the insertion axis (z) vertical: the tissue surface and the
//! stiff constraint as horizontal bands at their rows, the needle as a vertical bar ending at its
//! tip, the master handle as a square, and the desired, applied (kinesthetic) and cutaneous forces
//! as arrows from the handle, with a legend and a time stamp.
//!
//! ```no_run
//! use haptix::units::Vec3;
//! use haptix_viz::{Renderer, Scene, VizConfig};
//!
//! # fn main() -> haptix_viz::Result<()> {
//! let cfg = VizConfig::needle();
//! let mut renderer = Renderer::new(&cfg)?; // fails, naming what to install, without an adapter
//! let scene = Scene {
//!     t: 1.5,
//!     tool: Vec3::new(0.0, 0.0, 0.020),
//!     master: Vec3::new(0.0, 0.0, 0.020),
//!     tissue_surface: Some(0.0),
//!     constraint: Some(0.050),
//!     force_applied: Vec3::new(0.0, 0.0, -0.5),
//!     ..Scene::default()
//! };
//! renderer.render(&scene)?.save_png("frame.png")?;
//! haptix_viz::render_recording("run.csv", "frames", 100, &cfg)?;
//! # Ok(())
//! # }
//! ```

mod error;
mod geometry;
mod image;
mod recording;
mod renderer;
mod scene;
mod text;

pub use crate::error::{Result, VizError};
pub use crate::image::RgbaImage;
pub use crate::recording::{render_instant, render_recording, scenes_from_records};
pub use crate::renderer::{Renderer, backends};
pub use crate::scene::{Camera, Scene, VizConfig, colors};

/// Renders one needle-insertion frame ([`VizConfig::needle`]) to the PNG `path`: what
/// `needle-insertion --render DIR` calls for its representative frame.
pub fn render_needle_frame(scene: &Scene, path: impl AsRef<std::path::Path>) -> Result<()> {
    Renderer::new(&VizConfig::needle())?.render_png(scene, path)
}

/// Renders one palpation frame ([`VizConfig::palpation`]: z up, the foam below its surface) to
/// the PNG `path`: what `palpation --render DIR` calls.
pub fn render_palpation_frame(scene: &Scene, path: impl AsRef<std::path::Path>) -> Result<()> {
    Renderer::new(&VizConfig::palpation())?.render_png(scene, path)
}

/// The user guide `docs/viz.md`, included so that its code is compiled as a doctest.
pub mod guide {
    #[doc = include_str!("../../docs/viz.md")]
    pub mod viz {}
}
