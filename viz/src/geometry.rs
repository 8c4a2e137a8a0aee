//! Flat 2-D geometry of a frame: coloured triangles in pixel coordinates, built on the CPU.

use bytemuck::{Pod, Zeroable};

use crate::scene::{Scene, VizConfig, colors};

/// One vertex: position in normalised device coordinates and an RGBA colour (0..1).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub(crate) struct Vertex {
    pub pos: [f32; 2],
    pub color: [f32; 4],
}

/// Half the width of the needle bar (pixels).
pub(crate) const NEEDLE_HALF_WIDTH: f64 = 2.0;
/// Half the side of the master handle marker (pixels).
pub(crate) const MASTER_HALF: f64 = 7.0;
/// Horizontal offsets (pixels) of the desired, applied and cutaneous arrows from the handle.
pub(crate) const ARROW_OFFSETS: [f64; 3] = [-18.0, 0.0, 18.0];
/// Thickness of the tissue surface line (pixels), centred on its row.
pub(crate) const SURFACE_THICKNESS: f64 = 3.0;

/// The legend's entries, in order: colour and label.
pub(crate) const LEGEND: [([u8; 4], &str); 7] = [
    (colors::DESIRED, "desired force"),
    (colors::APPLIED, "applied force"),
    (colors::CUTANEOUS, "cutaneous force"),
    (colors::MASTER, "master handle"),
    (colors::NEEDLE, "needle"),
    (colors::SURFACE, "tissue surface"),
    (colors::CONSTRAINT, "constraint"),
];
/// Legend layout (pixels): panel width, margin, row pitch, swatch side.
pub(crate) const LEGEND_WIDTH: f64 = 150.0;
pub(crate) const LEGEND_MARGIN: f64 = 8.0;
pub(crate) const LEGEND_PITCH: f64 = 18.0;
pub(crate) const LEGEND_SWATCH: f64 = 12.0;

/// Left and top of the legend panel (pixels).
pub(crate) fn legend_origin(cfg: &VizConfig) -> (f64, f64) {
    (
        f64::from(cfg.width) - LEGEND_WIDTH - LEGEND_MARGIN,
        LEGEND_MARGIN,
    )
}

/// Collects triangles in pixel coordinates and converts them to NDC.
#[derive(Debug)]
pub(crate) struct Canvas {
    w: f64,
    h: f64,
    pub vertices: Vec<Vertex>,
}

fn rgba(c: [u8; 4]) -> [f32; 4] {
    c.map(|v| f32::from(v) / 255.0)
}

impl Canvas {
    pub fn new(width: u32, height: u32) -> Canvas {
        Canvas {
            w: f64::from(width),
            h: f64::from(height),
            vertices: Vec::with_capacity(256),
        }
    }

    fn vertex(&self, (x, y): (f64, f64), color: [f32; 4]) -> Vertex {
        Vertex {
            pos: [
                (2.0 * x / self.w - 1.0) as f32,
                (1.0 - 2.0 * y / self.h) as f32,
            ],
            color,
        }
    }

    /// A triangle with corners in pixels.
    pub fn triangle(&mut self, a: (f64, f64), b: (f64, f64), c: (f64, f64), color: [u8; 4]) {
        let col = rgba(color);
        for p in [a, b, c] {
            let v = self.vertex(p, col);
            self.vertices.push(v);
        }
    }

    /// An axis-aligned rectangle covering pixels x0..x1, y0..y1 (edges in pixel units).
    pub fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, color: [u8; 4]) {
        if x1 <= x0 || y1 <= y0 {
            return;
        }
        self.triangle((x0, y0), (x1, y0), (x1, y1), color);
        self.triangle((x0, y0), (x1, y1), (x0, y1), color);
    }

    /// An arrow from `from` by `(dx, dy)` pixels: a shaft and a head. Nothing below half a pixel.
    pub fn arrow(&mut self, from: (f64, f64), (dx, dy): (f64, f64), color: [u8; 4]) {
        let len = dx.hypot(dy);
        if !len.is_finite() || len < 0.5 {
            return;
        }
        let (ux, uy) = (dx / len, dy / len);
        let (nx, ny) = (-uy, ux);
        let head = len.min(12.0);
        let (hw, sw) = (6.0, 2.0);
        let tip = (from.0 + dx, from.1 + dy);
        let neck = (tip.0 - ux * head, tip.1 - uy * head);
        if len > head {
            let a = (from.0 + nx * sw, from.1 + ny * sw);
            let b = (from.0 - nx * sw, from.1 - ny * sw);
            let c = (neck.0 - nx * sw, neck.1 - ny * sw);
            let d = (neck.0 + nx * sw, neck.1 + ny * sw);
            self.triangle(a, b, c, color);
            self.triangle(a, c, d, color);
        }
        self.triangle(
            (neck.0 + nx * hw, neck.1 + ny * hw),
            (neck.0 - nx * hw, neck.1 - ny * hw),
            tip,
            color,
        );
    }
}

/// Clamps a coordinate to a little outside the image, so huge or infinite values stay drawable.
fn clamp(v: f64, max: f64) -> f64 {
    if v.is_nan() {
        -10.0
    } else {
        v.clamp(-10.0, max + 10.0)
    }
}

/// The triangles of one frame (background is the clear colour, text is added on the CPU).
pub(crate) fn build(scene: &Scene, cfg: &VizConfig) -> Vec<Vertex> {
    let cam = &cfg.camera;
    let (w, h) = (f64::from(cfg.width), f64::from(cfg.height));
    let mut c = Canvas::new(cfg.width, cfg.height);

    // Tissue body below its surface, the constraint region beyond its plane (deeper = down).
    if let Some(s) = scene.tissue_surface {
        let r = clamp(cam.row(s), h);
        c.rect(0.0, r, w, h, colors::TISSUE);
    }
    if let Some(k) = scene.constraint {
        let r = clamp(cam.row(k), h);
        c.rect(0.0, r, w, h, colors::CONSTRAINT);
    }
    if let Some(s) = scene.tissue_surface {
        let r = clamp(cam.row(s), h);
        let half = SURFACE_THICKNESS / 2.0;
        c.rect(0.0, r - half, w, r + half, colors::SURFACE);
    }

    // The tool comes down from the top of the image (the operator's side) and ends at its tip.
    let tx = clamp(cam.tool_column(scene.tool.x), w);
    let tip = clamp(cam.row(scene.tool.z), h);
    c.rect(
        tx - NEEDLE_HALF_WIDTH,
        0.0,
        tx + NEEDLE_HALF_WIDTH,
        tip,
        colors::NEEDLE,
    );

    // The master handle and the forces rendered on it.
    let mx = clamp(cam.master_column(scene.master.x), w);
    let my = clamp(cam.row(scene.master.z), h);
    c.rect(
        mx - MASTER_HALF,
        my - MASTER_HALF,
        mx + MASTER_HALF,
        my + MASTER_HALF,
        colors::MASTER,
    );
    let forces = [
        (scene.force_desired, colors::DESIRED),
        (scene.force_applied, colors::APPLIED),
        (scene.force_cutaneous, colors::CUTANEOUS),
    ];
    for ((f, color), off) in forces.into_iter().zip(ARROW_OFFSETS) {
        let (dx, dy) = cam.force_offset(f);
        let (dx, dy) = (dx.clamp(-2.0 * w, 2.0 * w), dy.clamp(-2.0 * h, 2.0 * h));
        c.arrow((mx + off, my), (dx, dy), color);
    }

    if cfg.legend {
        let (lx, ly) = legend_origin(cfg);
        let lh = LEGEND_PITCH * LEGEND.len() as f64 + 6.0;
        c.rect(lx, ly, lx + LEGEND_WIDTH, ly + lh, colors::PANEL);
        for (i, (color, _)) in LEGEND.iter().enumerate() {
            let y = ly + 6.0 + LEGEND_PITCH * i as f64;
            c.rect(
                lx + 6.0,
                y,
                lx + 6.0 + LEGEND_SWATCH,
                y + LEGEND_SWATCH,
                *color,
            );
        }
    }
    c.vertices
}
