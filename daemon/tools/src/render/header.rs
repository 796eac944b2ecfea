//! The scene's furniture: title, key, north arrow and metre scale bar.

use plotters::coord::Shift;
use plotters::prelude::{DrawingArea, DrawingBackend, RGBAColor, RGBColor};

use super::RenderError;
use super::draw::{self, Px};
use super::scene::{HEADER_LINE_PX, HEADER_PX, LABEL_SCALE, MARGIN_PX, SceneRenderer};
use super::style::{self, opaque, with_alpha};

/// The little picture in front of a key entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Swatch {
    Disc(RGBColor),
    Square(RGBColor),
    Line {
        color: RGBAColor,
        width: u32,
    },
    Dashed(RGBAColor),
    /// A vehicle box: body and front.
    Car {
        body: RGBAColor,
        front: RGBAColor,
    },
    /// A filled band with an outline.
    Band(RGBAColor),
}

/// One entry of the key line.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyItem {
    pub swatch: Swatch,
    pub text: String,
}

impl KeyItem {
    pub fn new(swatch: Swatch, text: impl Into<String>) -> Self {
        Self {
            swatch,
            text: text.into(),
        }
    }
}

/// The key of a scene: the map markers, then vehicles as drawn (the graph view's emphasis
/// when `graph`), then the trajectory styles present.
pub fn scene_key(graph: bool, future: bool) -> Vec<KeyItem> {
    let blue = RGBColor(0, 130, 200);
    let blue_front = opaque(style::darker(blue, 0.45));
    let mut key = vec![
        KeyItem::new(Swatch::Disc(style::CROSSING_MARK), "crossing"),
        KeyItem::new(Swatch::Square(style::MERGING_MARK), "merging"),
        KeyItem::new(
            Swatch::Line {
                color: RGBAColor(90, 120, 200, 0.8),
                width: 2,
            },
            "path",
        ),
    ];
    if graph {
        key.push(KeyItem::new(
            Swatch::Car {
                body: opaque(style::BLACK),
                front: RGBAColor(110, 110, 110, 1.0),
            },
            "ego",
        ));
        key.push(KeyItem::new(
            Swatch::Car {
                body: opaque(blue),
                front: blue_front,
            },
            "interacting",
        ));
        key.push(KeyItem::new(
            Swatch::Car {
                body: with_alpha(blue, 0.25),
                front: with_alpha(style::darker(blue, 0.45), 0.25),
            },
            "other",
        ));
        key.push(KeyItem::new(
            Swatch::Band(with_alpha(style::DIA_FILL, 0.75)),
            "DIA (darker = more likely)",
        ));
    } else {
        key.push(KeyItem::new(
            Swatch::Car {
                body: opaque(blue),
                front: blue_front,
            },
            "vehicle, dark end = front",
        ));
    }
    key.push(KeyItem::new(
        Swatch::Line {
            color: RGBAColor(0, 0, 0, 0.35),
            width: 4,
        },
        "past 1 s",
    ));
    if future {
        key.push(KeyItem::new(
            Swatch::Dashed(RGBAColor(0, 0, 0, 0.9)),
            "true next 3 s",
        ));
    }
    key
}

const SWATCH_PX: i32 = 28;

fn draw_swatch<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x, y): Px,
    swatch: Swatch,
) -> Result<(), RenderError> {
    let mid = y + 8;
    match swatch {
        Swatch::Disc(c) => draw::disc(area, (x + 8, mid), 5, opaque(c)),
        Swatch::Square(c) => draw::fill_rect(area, (x + 3, mid - 5), (x + 13, mid + 5), opaque(c)),
        Swatch::Line { color, width } => {
            draw::polyline(area, &[(x, mid), (x + SWATCH_PX - 4, mid)], color, width)
        }
        Swatch::Dashed(color) => draw::dashed_polyline(
            area,
            &[(x, mid), (x + SWATCH_PX - 4, mid)],
            color,
            2,
            6.0,
            4.0,
        ),
        Swatch::Car { body, front } => {
            draw::fill_rect(area, (x, mid - 6), (x + 22, mid + 6), body)?;
            draw::fill_rect(area, (x + 16, mid - 6), (x + 22, mid + 6), front)
        }
        Swatch::Band(c) => {
            draw::fill_rect(area, (x, mid - 6), (x + 22, mid + 6), c)?;
            draw::polygon_outline(
                area,
                &[
                    (x, mid - 6),
                    (x + 22, mid - 6),
                    (x + 22, mid + 6),
                    (x, mid + 6),
                ],
                opaque(style::DIA_FILL),
                1,
            )
        }
    }
}

/// Splits `text` at " | " into lines no wider than `max_px`; a single overlong part is cut.
fn wrap_title(text: &str, max_px: u32) -> Vec<String> {
    let max_chars = (max_px / draw::text_size("x", LABEL_SCALE).0).max(4) as usize;
    let mut lines: Vec<String> = Vec::new();
    for part in text.split(" | ") {
        match lines.last_mut() {
            Some(l) if l.chars().count() + 3 + part.chars().count() <= max_chars => {
                l.push_str(" | ");
                l.push_str(part);
            }
            _ => lines.push(part.to_owned()),
        }
    }
    for l in &mut lines {
        if l.chars().count() > max_chars {
            *l = l.chars().take(max_chars - 3).collect::<String>() + "...";
        }
    }
    lines
}

/// The 1-2-5 series value closest below `m` (at least 1 m).
fn nice_length(m: f64) -> f64 {
    if !m.is_finite() || m <= 1.0 {
        return 1.0;
    }
    let decade = 10f64.powf(m.log10().floor());
    let f = m / decade;
    let step = if f >= 5.0 {
        5.0
    } else if f >= 2.0 {
        2.0
    } else {
        1.0
    };
    step * decade
}

impl SceneRenderer<'_> {
    /// Title (wrapped at " | " onto a second line when too wide), the key below it (wrapped
    /// onto the remaining header lines), a north arrow and a scale bar in metres.
    pub fn draw_header(&mut self, title: &str, key: &[KeyItem]) -> Result<(), RenderError> {
        let w = self.canvas.width() as i32;
        let h = self.canvas.height() as i32;
        let tf = self.tf;
        let area = self.canvas.area();
        let header = HEADER_PX as i32;
        let line = HEADER_LINE_PX as i32;
        draw::fill_rect(&area, (0, 0), (w - 1, header - 1), opaque(style::WHITE))?;
        let mut lines = wrap_title(title, w as u32 - 24);
        lines.truncate(2);
        let mut y = 8;
        for l in &lines {
            draw::draw_text(&area, (12, y), l, LABEL_SCALE, opaque(style::BLACK))?;
            y += line;
        }

        let text_c = opaque(RGBColor(60, 60, 60));
        let mut x = 12;
        for item in key {
            let item_w = SWATCH_PX + draw::text_size(&item.text, LABEL_SCALE).0 as i32 + 20;
            if x + item_w > w - 12 && x > 12 {
                x = 12;
                y += line;
            }
            if y + line > header {
                break;
            }
            draw_swatch(&area, (x, y), item.swatch)?;
            draw::draw_text(&area, (x + SWATCH_PX, y), &item.text, LABEL_SCALE, text_c)?;
            x += item_w;
        }
        draw::polyline(
            &area,
            &[(0, header - 1), (w, header - 1)],
            RGBAColor(0, 0, 0, 0.3),
            1,
        )?;

        // North arrow, top right of the map.
        let (nx, ny) = (w - 40, header + 16);
        draw::fill_rect(
            &area,
            (nx - 16, ny - 4),
            (nx + 16, ny + 52),
            RGBAColor(255, 255, 255, 0.8),
        )?;
        draw::fill_polygon(
            &area,
            &[(nx, ny), (nx - 9, ny + 26), (nx + 9, ny + 26)],
            opaque(style::BLACK),
        )?;
        let (tw, _) = draw::text_size("N", LABEL_SCALE);
        draw::draw_text(
            &area,
            (nx - tw as i32 / 2, ny + 32),
            "N",
            LABEL_SCALE,
            opaque(style::BLACK),
        )?;

        // Scale bar, bottom left: a round length near a sixth of the width.
        let bar_m = nice_length(w as f64 / 6.0 / tf.px_per_m());
        let bar_px = tf.len_px(bar_m).round() as i32;
        let (bx, by) = (MARGIN_PX as i32, h - 14);
        let half = bar_px / 2;
        let end = format!("{bar_m:.0} m");
        let (ew, _) = draw::text_size(&end, LABEL_SCALE);
        draw::fill_rect(
            &area,
            (bx - 4, by - 30),
            (bx + bar_px + ew as i32, by + 4),
            RGBAColor(255, 255, 255, 0.8),
        )?;
        draw::fill_rect(&area, (bx, by - 6), (bx + half, by), opaque(style::BLACK))?;
        draw::fill_rect(
            &area,
            (bx + half, by - 6),
            (bx + bar_px, by),
            opaque(RGBColor(150, 150, 150)),
        )?;
        draw::polygon_outline(
            &area,
            &[
                (bx, by - 6),
                (bx + bar_px, by - 6),
                (bx + bar_px, by),
                (bx, by),
            ],
            opaque(style::BLACK),
            1,
        )?;
        draw::draw_text(&area, (bx, by - 26), "0", LABEL_SCALE, opaque(style::BLACK))?;
        draw::draw_text(
            &area,
            (bx + bar_px - 8, by - 26),
            &end,
            LABEL_SCALE,
            opaque(style::BLACK),
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_lengths_follow_one_two_five() {
        assert_eq!(nice_length(0.3), 1.0);
        assert_eq!(nice_length(3.0), 2.0);
        assert_eq!(nice_length(27.0), 20.0);
        assert_eq!(nice_length(60.0), 50.0);
        assert_eq!(nice_length(140.0), 100.0);
    }

    #[test]
    fn titles_wrap_at_separators() {
        // 16 px per character at scale 2: 20 characters per 320 px.
        let lines = wrap_title("map name | rec | frame 12 | ego 3", 320);
        assert_eq!(lines, vec!["map name | rec", "frame 12 | ego 3"]);
        let cut = wrap_title("a_very_long_single_part_of_a_title", 320);
        assert_eq!(cut, vec!["a_very_long_singl..."]);
    }
}
