//! An in-memory RGB image that plotters draws on, saved as PNG at the end.
//!
//! Drawing goes to a plain buffer (so tests can read pixels back) and only `save_png` touches
//! the file system, through plotters' bitmap encoder.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, DrawingArea, DrawingBackend, IntoDrawingArea, RGBColor};

use super::RenderError;

/// An RGB image, 3 bytes per pixel, rows top to bottom.
pub struct Canvas {
    width: u32,
    height: u32,
    buf: Vec<u8>,
}

/// The drawing area type every primitive in this module draws on.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

impl Canvas {
    /// A canvas filled with `background`.
    pub fn new(width: u32, height: u32, background: RGBColor) -> Result<Self, RenderError> {
        if width == 0 || height == 0 || width > 20_000 || height > 20_000 {
            return Err(RenderError::Size { width, height });
        }
        let RGBColor(r, g, b) = background;
        let buf = [r, g, b].repeat(width as usize * height as usize);
        Ok(Self { width, height, buf })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// A plotters drawing area over the whole canvas, pixel coordinates, origin top left.
    pub fn area(&mut self) -> Area<'_> {
        BitMapBackend::with_buffer(&mut self.buf, (self.width, self.height)).into_drawing_area()
    }

    /// The colour at pixel (x, y), if inside.
    pub fn pixel(&self, x: u32, y: u32) -> Option<RGBColor> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        Some(RGBColor(self.buf[i], self.buf[i + 1], self.buf[i + 2]))
    }

    /// Writes the canvas as a PNG file, creating missing parent directories.
    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        let is_png = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !is_png {
            return Err(RenderError::NotPng(path.to_path_buf()));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RenderError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let mut backend = BitMapBackend::new(path, (self.width, self.height));
        let write_err = |e: &dyn std::fmt::Display| RenderError::Write {
            path: path.to_path_buf(),
            problem: e.to_string(),
        };
        backend
            .blit_bitmap((0, 0), (self.width, self.height), &self.buf)
            .map_err(|e| write_err(&e))?;
        backend.present().map_err(|e| write_err(&e))?;
        Ok(())
    }
}
