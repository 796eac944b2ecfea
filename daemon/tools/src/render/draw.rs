//! Drawing primitives in pixel coordinates, on any plotters backend: polylines (solid and
//! dashed), filled polygons, discs, and bitmap-font text.
//!
//! plotters is built without its TTF feature (no system fonts on the vehicle computer), so text
//! is drawn glyph by glyph from the public-domain 8x8 font in `font8x8`, each lit font pixel as a
//! `scale` x `scale` square.

use font8x8::UnicodeFonts;
use plotters::coord::Shift;
use plotters::prelude::{
    Circle, Color, DrawingArea, DrawingBackend, PathElement, Polygon, RGBAColor, Rectangle,
    ShapeStyle,
};

use super::RenderError;

/// A pixel position, x to the right, y down.
pub type Px = (i32, i32);

/// Font cell size at scale 1 (the glyphs are 8x8).
pub const GLYPH_PX: u32 = 8;

fn drawing_err(e: impl std::fmt::Display) -> RenderError {
    RenderError::Draw(e.to_string())
}

/// A solid polyline `width` pixels wide.
pub fn polyline<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: &[Px],
    color: RGBAColor,
    width: u32,
) -> Result<(), RenderError> {
    if points.len() < 2 {
        return Ok(());
    }
    let style = ShapeStyle {
        color,
        filled: false,
        stroke_width: width,
    };
    // plotters squashes off-area points onto the edge; clip instead, so lines leaving the
    // picture end at its border rather than running along it.
    let rect = pixel_rect(area);
    let mut run: Vec<Px> = Vec::new();
    for w in points.windows(2) {
        match clip_segment(w[0], w[1], rect) {
            Some((a, b)) => {
                if run.last() != Some(&a) {
                    flush_run(area, &mut run, style)?;
                    run.push(a);
                }
                run.push(b);
            }
            None => flush_run(area, &mut run, style)?,
        }
    }
    flush_run(area, &mut run, style)
}

fn flush_run<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    run: &mut Vec<Px>,
    style: ShapeStyle,
) -> Result<(), RenderError> {
    if run.len() >= 2 {
        area.draw(&PathElement::new(std::mem::take(run), style))
            .map_err(drawing_err)?;
    }
    run.clear();
    Ok(())
}

/// The area's drawable pixels, inclusive: `(x_min, y_min, x_max, y_max)`.
type PixelRect = (f64, f64, f64, f64);

fn pixel_rect<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> PixelRect {
    let (w, h) = area.dim_in_pixel();
    (0.0, 0.0, w as f64 - 1.0, h as f64 - 1.0)
}

/// Liang-Barsky: the part of segment a-b inside `r`.
fn clip_segment(a: Px, b: Px, r: PixelRect) -> Option<(Px, Px)> {
    let (x0, y0) = (a.0 as f64, a.1 as f64);
    let (dx, dy) = (b.0 as f64 - x0, b.1 as f64 - y0);
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, q) in [
        (-dx, x0 - r.0),
        (dx, r.2 - x0),
        (-dy, y0 - r.1),
        (dy, r.3 - y0),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| ((x0 + dx * t).round() as i32, (y0 + dy * t).round() as i32);
    let (ca, cb) = (
        if t0 == 0.0 { a } else { at(t0) },
        if t1 == 1.0 { b } else { at(t1) },
    );
    Some((ca, cb))
}

/// Sutherland-Hodgman: polygon `points` clipped to `r`.
fn clip_polygon(points: &[Px], r: PixelRect) -> Vec<Px> {
    let mut poly: Vec<(f64, f64)> = points.iter().map(|p| (p.0 as f64, p.1 as f64)).collect();
    // Each edge: inside test and intersection with the boundary line.
    let edges: [(usize, f64, bool); 4] = [
        (0, r.0, true),
        (0, r.2, false),
        (1, r.1, true),
        (1, r.3, false),
    ];
    for (axis, bound, keep_above) in edges {
        let coord = |p: (f64, f64)| if axis == 0 { p.0 } else { p.1 };
        let inside = |p: (f64, f64)| {
            if keep_above {
                coord(p) >= bound
            } else {
                coord(p) <= bound
            }
        };
        let cross = |a: (f64, f64), b: (f64, f64)| {
            let t = (bound - coord(a)) / (coord(b) - coord(a));
            (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t)
        };
        let mut out = Vec::with_capacity(poly.len() + 4);
        for i in 0..poly.len() {
            let cur = poly[i];
            let prev = poly[(i + poly.len() - 1) % poly.len()];
            match (inside(prev), inside(cur)) {
                (true, true) => out.push(cur),
                (true, false) => out.push(cross(prev, cur)),
                (false, true) => {
                    out.push(cross(prev, cur));
                    out.push(cur);
                }
                (false, false) => {}
            }
        }
        poly = out;
        if poly.is_empty() {
            break;
        }
    }
    poly.iter()
        .map(|p| (p.0.round() as i32, p.1.round() as i32))
        .collect()
}

/// A dashed polyline: `dash` pixels drawn, `gap` pixels skipped, the pattern continuing across
/// vertices so short segments still look dashed.
pub fn dashed_polyline<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: &[Px],
    color: RGBAColor,
    width: u32,
    dash: f64,
    gap: f64,
) -> Result<(), RenderError> {
    let period = dash + gap;
    if period <= 0.0 {
        return polyline(area, points, color, width);
    }
    // Distance along the pattern at the start of the current segment.
    let mut phase = 0.0_f64;
    for w in points.windows(2) {
        let (a, b) = (
            (w[0].0 as f64, w[0].1 as f64),
            (w[1].0 as f64, w[1].1 as f64),
        );
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        if len <= 0.0 {
            continue;
        }
        let at = |t: f64| {
            let f = t / len;
            (
                (a.0 + (b.0 - a.0) * f).round() as i32,
                (a.1 + (b.1 - a.1) * f).round() as i32,
            )
        };
        let mut t = 0.0;
        while t < len {
            let in_period = (phase + t) % period;
            if in_period < dash {
                let end = (t + dash - in_period).min(len);
                polyline(area, &[at(t), at(end)], color, width)?;
                t = end;
            } else {
                t += period - in_period;
            }
        }
        phase = (phase + len) % period;
    }
    Ok(())
}

/// A filled polygon (closed implicitly).
pub fn fill_polygon<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: &[Px],
    color: RGBAColor,
) -> Result<(), RenderError> {
    if points.len() < 3 {
        return Ok(());
    }
    let clipped = clip_polygon(points, pixel_rect(area));
    if clipped.len() < 3 {
        return Ok(());
    }
    area.draw(&Polygon::new(clipped, color.filled()))
        .map_err(drawing_err)
}

/// The outline of a closed polygon.
pub fn polygon_outline<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: &[Px],
    color: RGBAColor,
    width: u32,
) -> Result<(), RenderError> {
    let mut ring = points.to_vec();
    if let Some(&first) = points.first() {
        ring.push(first);
    }
    polyline(area, &ring, color, width)
}

/// A filled axis-aligned rectangle, corners inclusive.
pub fn fill_rect<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    top_left: Px,
    bottom_right: Px,
    color: RGBAColor,
) -> Result<(), RenderError> {
    let r = pixel_rect(area);
    let (x0, y0) = (top_left.0.max(r.0 as i32), top_left.1.max(r.1 as i32));
    let (x1, y1) = (
        bottom_right.0.min(r.2 as i32),
        bottom_right.1.min(r.3 as i32),
    );
    if x0 > x1 || y0 > y1 {
        return Ok(());
    }
    // The bitmap backend fills up to, not including, the second corner.
    area.draw(&Rectangle::new(
        [(x0, y0), (x1 + 1, y1 + 1)],
        color.filled(),
    ))
    .map_err(drawing_err)
}

/// A filled disc.
pub fn disc<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    center: Px,
    radius: u32,
    color: RGBAColor,
) -> Result<(), RenderError> {
    let r = pixel_rect(area);
    let rad = radius as f64;
    let (cx, cy) = (center.0 as f64, center.1 as f64);
    if cx < r.0 - rad || cy < r.1 - rad || cx > r.2 + rad || cy > r.3 + rad {
        return Ok(());
    }
    area.draw(&Circle::new(center, radius, color.filled()))
        .map_err(drawing_err)
}

/// Size in pixels of `text` drawn at `scale` (one line).
pub fn text_size(text: &str, scale: u32) -> (u32, u32) {
    let n = text.chars().count() as u32;
    (n * GLYPH_PX * scale, GLYPH_PX * scale)
}

/// Draws `text` with its top-left corner at `pos`; characters the font lacks are drawn as `?`.
pub fn draw_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    pos: Px,
    text: &str,
    scale: u32,
    color: RGBAColor,
) -> Result<(), RenderError> {
    let s = scale.max(1) as i32;
    let step = GLYPH_PX as i32 * s;
    for (i, ch) in text.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS
            .get(ch)
            .or_else(|| font8x8::LATIN_FONTS.get(ch))
            .or_else(|| font8x8::BASIC_FONTS.get('?'))
            .unwrap_or([0; 8]);
        let x0 = pos.0 + i as i32 * step;
        for (row, bits) in glyph.iter().enumerate() {
            // Merge runs of lit pixels in a row into one rectangle: fewer draw calls.
            let mut col = 0;
            while col < 8 {
                if bits & (1 << col) == 0 {
                    col += 1;
                    continue;
                }
                let start = col;
                while col < 8 && bits & (1 << col) != 0 {
                    col += 1;
                }
                let y = pos.1 + row as i32 * s;
                fill_rect(
                    area,
                    (x0 + start * s, y),
                    (x0 + col * s - 1, y + s - 1),
                    color,
                )?;
            }
        }
    }
    Ok(())
}

/// Where a label sits relative to its anchor point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    TopLeft,
    Center,
    /// Horizontally centred, above the point.
    Above,
    /// Right edge at the point, vertically centred.
    Right,
}

/// Text on a padded background box, placed relative to `at` by `anchor`; returns the box drawn
/// (top left, bottom right), so callers can avoid overlaps.
pub fn label<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    at: Px,
    anchor: Anchor,
    text: &str,
    scale: u32,
    fg: RGBAColor,
    bg: RGBAColor,
) -> Result<(Px, Px), RenderError> {
    let (w, h) = text_size(text, scale);
    let pad = scale as i32;
    let (w, h) = (w as i32, h as i32);
    let top_left = match anchor {
        Anchor::TopLeft => at,
        Anchor::Center => (at.0 - w / 2, at.1 - h / 2),
        Anchor::Above => (at.0 - w / 2, at.1 - h - 2 * pad),
        Anchor::Right => (at.0 - w, at.1 - h / 2),
    };
    let box_tl = (top_left.0 - pad, top_left.1 - pad);
    let box_br = (top_left.0 + w + pad - 1, top_left.1 + h + pad - 1);
    if bg.3 > 0.0 {
        fill_rect(area, box_tl, box_br, bg)?;
    }
    draw_text(area, top_left, text, scale, fg)?;
    Ok((box_tl, box_br))
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: PixelRect = (0.0, 0.0, 99.0, 49.0);

    #[test]
    fn segments_are_clipped_to_the_area() {
        assert_eq!(
            clip_segment((10, 10), (20, 20), R),
            Some(((10, 10), (20, 20)))
        );
        assert_eq!(
            clip_segment((-50, 10), (50, 10), R),
            Some(((0, 10), (50, 10)))
        );
        assert_eq!(clip_segment((-50, -10), (-5, 60), R), None);
        assert_eq!(clip_segment((150, 10), (200, 10), R), None);
    }

    #[test]
    fn polygons_are_clipped_to_the_area() {
        let inside = [(10, 10), (20, 10), (20, 20)];
        assert_eq!(clip_polygon(&inside, R), inside.to_vec());
        let outside = [(200, 10), (220, 10), (220, 20)];
        assert!(clip_polygon(&outside, R).is_empty());
        let big = [(-100, -100), (300, -100), (300, 300), (-100, 300)];
        let c = clip_polygon(&big, R);
        assert!(
            c.iter()
                .all(|&(x, y)| (0..=99).contains(&x) && (0..=49).contains(&y))
        );
        assert_eq!(c.len(), 4);
    }
}
