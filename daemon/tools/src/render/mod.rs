//! Pictures: bird's-eye scenes of a map and its vehicles (with DIAs and trajectories), and
//! line plots. PNG through plotters' bitmap backend; text from an embedded 8x8 bitmap font,
//! so nothing depends on system fonts.
//!
//! - [`canvas`]: the in-memory image and PNG output.
//! - [`draw`]: pixel primitives (polyline, dashed polyline, polygon, disc, text, label).
//! - [`transform`]: world (metres, north up) to pixel mapping.
//! - [`scene`]: [`SceneRenderer`], which draws a [`Map`](hatn_core::map::Map) and what is on it;
//!   [`header`] adds its title, key, north arrow and scale bar; [`labels`] places labels.
//! - [`dia`]: the plain shapes an ego's semantic graph is drawn from.
//! - [`plot`]: y-against-step line plots (error by step).

pub mod canvas;
pub mod dia;
pub mod draw;
pub mod header;
pub mod labels;
pub mod plot;
pub mod scene;
pub mod style;
pub mod transform;

use std::path::PathBuf;

pub use canvas::Canvas;
pub use dia::{DiaShape, GraphView};
pub use header::{KeyItem, Swatch, scene_key};
pub use scene::{Emphasis, SceneRenderer, TrajectoryKind, VehicleShape};
pub use transform::WorldToPixel;

use hatn_core::map::PathId;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("image size {width}x{height} px is out of range")]
    Size { width: u32, height: u32 },
    #[error("map {0} has nothing to draw (empty bounding box)")]
    EmptyMap(String),
    #[error("DIA on reference path {0}, which the map does not have")]
    UnknownPath(PathId),
    #[error("drawing failed: {0}")]
    Draw(String),
    #[error("{0}: only PNG output is supported (use a .png file name)")]
    NotPng(PathBuf),
    #[error("cannot create {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write {path}: {problem}")]
    Write { path: PathBuf, problem: String },
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use plotters::prelude::{RGBAColor, RGBColor};

    use super::draw::{self, Anchor};
    use super::style::opaque;
    use super::*;

    const RED: RGBColor = RGBColor(220, 20, 20);

    #[test]
    fn filled_rectangle_lands_where_asked() {
        let mut c = Canvas::new(60, 40, RGBColor(255, 255, 255)).unwrap();
        draw::fill_rect(&c.area(), (10, 5), (19, 14), opaque(RED)).unwrap();
        assert_eq!(c.pixel(10, 5), Some(RED));
        assert_eq!(c.pixel(19, 14), Some(RED));
        assert_eq!(c.pixel(20, 14), Some(RGBColor(255, 255, 255)));
        assert_eq!(c.pixel(9, 5), Some(RGBColor(255, 255, 255)));
        assert_eq!(c.pixel(60, 0), None);
    }

    #[test]
    fn half_transparent_fill_blends() {
        let mut c = Canvas::new(20, 20, RGBColor(255, 255, 255)).unwrap();
        draw::fill_polygon(
            &c.area(),
            &[(0, 0), (19, 0), (19, 19), (0, 19)],
            RGBAColor(0, 0, 0, 0.5),
        )
        .unwrap();
        let RGBColor(r, g, b) = c.pixel(10, 10).unwrap();
        assert!(
            (120..=135).contains(&r) && r == g && g == b,
            "got {r} {g} {b}"
        );
    }

    #[test]
    fn text_lights_pixels_inside_its_box_only() {
        let mut c = Canvas::new(100, 40, RGBColor(255, 255, 255)).unwrap();
        draw::draw_text(&c.area(), (4, 4), "A1", 2, opaque(RED)).unwrap();
        let (w, h) = draw::text_size("A1", 2);
        assert_eq!((w, h), (32, 16));
        let mut lit = 0;
        for y in 0..40 {
            for x in 0..100 {
                if c.pixel(x, y) == Some(RED) {
                    lit += 1;
                    assert!((4..4 + w).contains(&x) && (4..4 + h).contains(&y));
                }
            }
        }
        // Two glyphs at scale 2: dozens of lit font pixels, 4 screen pixels each.
        assert!(lit > 80, "only {lit} pixels lit");
        // 'A' has its apex in the top rows, centred: font row 0 of 'A' is 0x0C (columns 2, 3).
        assert_eq!(c.pixel(4 + 2 * 2, 4), Some(RED));
        assert_eq!(c.pixel(4, 4), Some(RGBColor(255, 255, 255)));
    }

    #[test]
    fn label_box_is_centred_and_has_background() {
        let mut c = Canvas::new(100, 60, RGBColor(255, 255, 255)).unwrap();
        let bg = RGBColor(200, 230, 200);
        let (tl, br) = draw::label(
            &c.area(),
            (50, 30),
            Anchor::Center,
            "42",
            2,
            opaque(RED),
            opaque(bg),
        )
        .unwrap();
        assert_eq!((tl, br), ((32, 20), (67, 39)));
        assert_eq!(c.pixel(33, 21), Some(bg));
    }

    #[test]
    fn dashed_line_has_gaps() {
        let mut c = Canvas::new(100, 10, RGBColor(255, 255, 255)).unwrap();
        draw::dashed_polyline(&c.area(), &[(0, 5), (99, 5)], opaque(RED), 1, 5.0, 5.0).unwrap();
        let lit = (0..100).filter(|&x| c.pixel(x, 5) == Some(RED)).count();
        assert!((40..=70).contains(&lit), "{lit} of 100 pixels lit");
        assert_eq!(c.pixel(2, 5), Some(RED));
        assert_eq!(c.pixel(7, 5), Some(RGBColor(255, 255, 255)));
    }

    #[test]
    fn png_is_written_with_missing_directories_created() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a/b/pic.png");
        let mut c = Canvas::new(30, 20, RGBColor(255, 255, 255)).unwrap();
        draw::fill_rect(&c.area(), (0, 0), (9, 9), opaque(RED)).unwrap();
        c.save_png(&out).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let err = c.save_png(&dir.path().join("pic.jpg")).unwrap_err();
        assert!(err.to_string().contains("only PNG"), "{err}");
    }

    #[test]
    fn line_plot_draws_each_series_in_its_colour() {
        let series = vec![
            ("cv", (1..=30).map(|i| 0.05 * i as f64).collect::<Vec<_>>()),
            ("ridge", (1..=30).map(|i| 0.02 * i as f64).collect()),
        ];
        let c = plot::render_line_plot("error by step", &series, "step", "ADE (m)").unwrap();
        for i in 0..2 {
            let color = style::series_color(i);
            let mut found = false;
            for y in 0..c.height() {
                for x in 0..c.width() {
                    found |= c.pixel(x, y) == Some(color);
                }
            }
            assert!(found, "series {i} not drawn");
        }
        let dir = tempfile::tempdir().unwrap();
        plot::line_plot(&dir.path().join("p.png"), "t", &series, "x", "y").unwrap();
        assert!(dir.path().join("p.png").exists());
    }
}
