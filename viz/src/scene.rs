//! What one frame shows ([`Scene`]) and how it is framed ([`Camera`], [`VizConfig`]).

use haptix::units::Vec3;

/// One instant of a teleoperation run, in SI units (m, N, s).
///
/// Positions are in the devices' own frames; the view is a side view in the x-z plane with the
/// insertion axis (z) vertical. The kinesthetic and cutaneous forces are the ones rendered on the
/// master side, so their arrows start at the master handle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Scene {
    /// Time stamp (s).
    pub t: f64,
    /// Master handle position (m).
    pub master: Vec3,
    /// Slave tool (needle tip) position (m).
    pub tool: Vec3,
    /// Height (z, m) of the tissue or foam surface, if there is one.
    pub tissue_surface: Option<f64>,
    /// Height (z, m) of the stiff constraint plane, if there is one.
    pub constraint: Option<f64>,
    /// Force the pipeline asked for on the master (N).
    pub force_desired: Vec3,
    /// Kinesthetic force applied to the master after the safety layer (N).
    pub force_applied: Vec3,
    /// Cutaneous (fingertip) force (N).
    pub force_cutaneous: Vec3,
}

/// The fixed camera of a side view: scales and where the origins land in the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Pixels per metre of position.
    pub px_per_m: f64,
    /// Pixels per newton of force (arrow length).
    pub px_per_n: f64,
    /// Image row of z = 0.
    pub origin_row: f64,
    /// Image column of the tool's x = 0.
    pub tool_col: f64,
    /// Image column of the master handle's x = 0.
    pub master_col: f64,
    /// `true`: +z points down the image (needle insertion: positive z = deeper); `false`: +z up
    /// (palpation: the foam lies below its surface).
    pub z_down: bool,
}

impl Camera {
    /// Row of height `z` (m), fractional.
    pub fn row(&self, z: f64) -> f64 {
        let s = if self.z_down { 1.0 } else { -1.0 };
        self.origin_row + s * z * self.px_per_m
    }

    /// Column of the tool at `x` (m), fractional.
    pub fn tool_column(&self, x: f64) -> f64 {
        self.tool_col + x * self.px_per_m
    }

    /// Column of the master handle at `x` (m), fractional.
    pub fn master_column(&self, x: f64) -> f64 {
        self.master_col + x * self.px_per_m
    }

    /// A force `f` (N) as an image-space offset (columns, rows) of its arrow.
    pub fn force_offset(&self, f: Vec3) -> (f64, f64) {
        let s = if self.z_down { 1.0 } else { -1.0 };
        (f.x * self.px_per_n, s * f.z * self.px_per_n)
    }
}

/// Everything about rendering that does not change from frame to frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VizConfig {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// The view.
    pub camera: Camera,
    /// Draw the legend (colour swatches with labels, top right).
    pub legend: bool,
    /// Draw the time stamp (top left).
    pub time_stamp: bool,
    /// Tissue surface height (m) used when rendering recordings, which do not store it.
    pub tissue_surface: Option<f64>,
    /// Constraint plane height (m) used when rendering recordings.
    pub constraint: Option<f64>,
}

impl VizConfig {
    /// Needle insertion (docs/passivity.md): 640 x 480, z down, 4000 px/m (the 50 mm constraint 200 px
    /// below the resting surface), 100 px/N, surface at 0, constraint at 0.050 m.
    pub fn needle() -> VizConfig {
        VizConfig {
            width: 640,
            height: 480,
            camera: Camera {
                px_per_m: 4000.0,
                px_per_n: 100.0,
                origin_row: 160.0,
                tool_col: 400.0,
                master_col: 200.0,
                z_down: true,
            },
            legend: true,
            time_stamp: true,
            tissue_surface: Some(0.0),
            constraint: Some(0.050),
        }
    }

    /// Palpation of the foam (docs/predictive.md): z up, the foam surface at 0 on row 240, no constraint,
    /// 60 px/N so that the 3 N of the reproduced master fit above the handle.
    pub fn palpation() -> VizConfig {
        let mut c = VizConfig::needle();
        c.camera.z_down = false;
        c.camera.origin_row = 240.0;
        c.camera.px_per_n = 60.0;
        c.constraint = None;
        c
    }
}

impl Default for VizConfig {
    fn default() -> Self {
        VizConfig::needle()
    }
}

/// The colours of every element (RGBA, 8 bits each), also the legend's swatches.
pub mod colors {
    /// Background.
    pub const BACKGROUND: [u8; 4] = [24, 28, 36, 255];
    /// Tissue body (between the surface and the constraint, or below the surface).
    pub const TISSUE: [u8; 4] = [92, 48, 60, 255];
    /// Tissue surface line.
    pub const SURFACE: [u8; 4] = [240, 120, 150, 255];
    /// Stiff constraint plane and the region beyond it.
    pub const CONSTRAINT: [u8; 4] = [150, 150, 160, 255];
    /// Needle (slave tool).
    pub const NEEDLE: [u8; 4] = [235, 235, 235, 255];
    /// Master handle marker.
    pub const MASTER: [u8; 4] = [250, 210, 40, 255];
    /// Desired force arrow.
    pub const DESIRED: [u8; 4] = [0, 190, 255, 255];
    /// Applied kinesthetic force arrow.
    pub const APPLIED: [u8; 4] = [255, 110, 0, 255];
    /// Cutaneous force arrow.
    pub const CUTANEOUS: [u8; 4] = [60, 220, 80, 255];
    /// Legend panel.
    pub const PANEL: [u8; 4] = [44, 48, 58, 255];
    /// Text.
    pub const TEXT: [u8; 4] = [255, 255, 255, 255];
}
