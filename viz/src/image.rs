//! The rendered frame: tightly packed RGBA8 pixels, and PNG output.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use crate::error::{Result, VizError};

/// An RGBA image with 8 bits per channel, rows top to bottom, no padding.
#[derive(Clone, PartialEq, Eq)]
pub struct RgbaImage {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl std::fmt::Debug for RgbaImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RgbaImage")
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

impl RgbaImage {
    /// An image from its pixels; `data` must hold `width * height * 4` bytes.
    pub fn from_raw(width: u32, height: u32, data: Vec<u8>) -> Result<RgbaImage> {
        if data.len() != width as usize * height as usize * 4 {
            return Err(VizError::Config(format!(
                "{} bytes for a {width} x {height} RGBA image",
                data.len()
            )));
        }
        Ok(RgbaImage {
            width,
            height,
            data,
        })
    }

    /// Width (pixels).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height (pixels).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// All pixels, RGBA, row by row.
    pub fn as_raw(&self) -> &[u8] {
        &self.data
    }

    /// The pixel at column `x`, row `y` (panics outside the image).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside the image"
        );
        let i = (y as usize * self.width as usize + x as usize) * 4;
        [
            self.data[i],
            self.data[i + 1],
            self.data[i + 2],
            self.data[i + 3],
        ]
    }

    /// Blends `color` over the pixel at (`x`, `y`) with coverage `alpha` (0..1); outside: nothing.
    pub fn blend(&mut self, x: i64, y: i64, color: [u8; 4], alpha: f32) {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return;
        }
        let a = alpha.clamp(0.0, 1.0) * f32::from(color[3]) / 255.0;
        let i = (y as usize * self.width as usize + x as usize) * 4;
        for (d, &c) in self.data[i..i + 3].iter_mut().zip(&color[..3]) {
            let v = f32::from(*d);
            *d = (v + (f32::from(c) - v) * a).round() as u8;
        }
    }

    /// Writes the image as a PNG (RGBA, 8 bits).
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let io = |e: std::io::Error| VizError::Io(path.display().to_string(), e);
        let file = File::create(path).map_err(io)?;
        let mut enc = png::Encoder::new(BufWriter::new(file), self.width, self.height);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let png = |e: png::EncodingError| VizError::Png(path.display().to_string(), e.to_string());
        let mut w = enc.write_header().map_err(png)?;
        w.write_image_data(&self.data).map_err(png)?;
        w.finish().map_err(png)
    }
}
