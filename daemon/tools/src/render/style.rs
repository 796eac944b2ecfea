//! Colours and line styles shared by the scene renderer and the plots.

use plotters::prelude::{RGBAColor, RGBColor};

pub const WHITE: RGBColor = RGBColor(255, 255, 255);
pub const BLACK: RGBColor = RGBColor(0, 0, 0);
pub const ROAD: RGBColor = RGBColor(234, 234, 234);
pub const CROSSWALK: RGBColor = RGBColor(222, 226, 238);
pub const CROSSING_MARK: RGBColor = RGBColor(205, 30, 30);
pub const MERGING_MARK: RGBColor = RGBColor(235, 140, 0);
pub const DIA_FILL: RGBColor = RGBColor(40, 60, 190);

/// Bright, mutually distinct colours (no greys, no black: those mean map and ego).
const BRIGHT: [RGBColor; 12] = [
    RGBColor(230, 25, 75),
    RGBColor(60, 180, 75),
    RGBColor(0, 130, 200),
    RGBColor(245, 130, 48),
    RGBColor(145, 30, 180),
    RGBColor(70, 200, 220),
    RGBColor(240, 50, 230),
    RGBColor(160, 200, 40),
    RGBColor(250, 190, 212),
    RGBColor(0, 128, 128),
    RGBColor(170, 110, 40),
    RGBColor(128, 0, 0),
];

/// A stable colour per track id, so one vehicle keeps its colour across frames and pictures.
pub fn track_color(track_id: u32) -> RGBColor {
    BRIGHT[(track_id as usize * 7) % BRIGHT.len()]
}

/// A stable colour per reference path or plot series.
pub fn series_color(i: usize) -> RGBColor {
    BRIGHT[i % BRIGHT.len()]
}

pub fn with_alpha(c: RGBColor, alpha: f64) -> RGBAColor {
    RGBAColor(c.0, c.1, c.2, alpha.clamp(0.0, 1.0))
}

pub fn opaque(c: RGBColor) -> RGBAColor {
    with_alpha(c, 1.0)
}

/// `c` mixed towards black by `f` (0 = unchanged, 1 = black).
pub fn darker(c: RGBColor, f: f64) -> RGBColor {
    let k = 1.0 - f.clamp(0.0, 1.0);
    let m = |v: u8| (v as f64 * k).round() as u8;
    RGBColor(m(c.0), m(c.1), m(c.2))
}

/// How one map line string is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineStyle {
    pub color: RGBAColor,
    pub width: u32,
    /// `(dash, gap)` in pixels; `None` is solid.
    pub dash: Option<(f64, f64)>,
}

/// Style of a Lanelet2 line string by its `type` and `subtype` tags: kerbs darkest, painted
/// lines mid grey (dashed ones dashed), virtual bounds faint and dotted, stop lines thick.
pub fn line_style(kind: &str, subtype: &str) -> LineStyle {
    let grey = |v: u8, a: f64| RGBAColor(v, v, v, a);
    match kind {
        "curbstone" | "road_border" | "guard_rail" | "fence" | "wall" => LineStyle {
            color: grey(45, 1.0),
            width: 2,
            dash: None,
        },
        "stop_line" => LineStyle {
            color: grey(20, 1.0),
            width: 3,
            dash: None,
        },
        "virtual" => LineStyle {
            color: grey(175, 1.0),
            width: 1,
            dash: Some((2.0, 4.0)),
        },
        "line_thin" | "line_thick" => {
            let width = if kind == "line_thick" { 2 } else { 1 };
            if subtype.contains("dashed") {
                LineStyle {
                    color: grey(120, 1.0),
                    width,
                    dash: Some((8.0, 6.0)),
                }
            } else {
                LineStyle {
                    color: grey(95, 1.0),
                    width,
                    dash: None,
                }
            }
        }
        "pedestrian_marking" | "zebra_marking" => LineStyle {
            color: grey(150, 1.0),
            width: 1,
            dash: Some((4.0, 3.0)),
        },
        _ => LineStyle {
            color: grey(150, 1.0),
            width: 1,
            dash: None,
        },
    }
}
