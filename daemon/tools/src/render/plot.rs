//! Simple line plots (y against step), e.g. prediction error by future step, drawn with the
//! same primitives as the scenes: axes with round ticks, one coloured line per series, legend.

use std::path::Path;

use plotters::prelude::RGBAColor;

use super::RenderError;
use super::canvas::Canvas;
use super::draw::{self, Anchor};
use super::style::{self, opaque, with_alpha};

pub const PLOT_WIDTH: u32 = 1000;
pub const PLOT_HEIGHT: u32 = 640;
const SCALE: u32 = 2;
const LEFT: i32 = 100;
const RIGHT: i32 = 30;
const TOP: i32 = 70;
const BOTTOM: i32 = 70;

/// Plots each series against its step number (1, 2, ...) and writes a PNG to `out`.
/// Non-finite values leave a gap in their line.
pub fn line_plot<S: AsRef<str>>(
    out: &Path,
    title: &str,
    series: &[(S, Vec<f64>)],
    x_label: &str,
    y_label: &str,
) -> Result<(), RenderError> {
    render_line_plot(title, series, x_label, y_label)?.save_png(out)
}

/// [`line_plot`] without writing the file.
pub fn render_line_plot<S: AsRef<str>>(
    title: &str,
    series: &[(S, Vec<f64>)],
    x_label: &str,
    y_label: &str,
) -> Result<Canvas, RenderError> {
    let mut canvas = Canvas::new(PLOT_WIDTH, PLOT_HEIGHT, style::WHITE)?;
    let area = canvas.area();
    let black = opaque(style::BLACK);
    let grid = RGBAColor(0, 0, 0, 0.12);

    let n_steps = series
        .iter()
        .map(|(_, v)| v.len())
        .max()
        .unwrap_or(0)
        .max(2);
    let finite = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    // Errors are non-negative: start the axis at 0 unless data go below it.
    let (y_min, y_max) = if lo.is_finite() {
        let lo = lo.min(0.0);
        let hi = if hi > lo { hi } else { lo + 1.0 };
        (lo, hi + 0.05 * (hi - lo))
    } else {
        (0.0, 1.0)
    };
    let (x_min, x_max) = (1.0, n_steps as f64);

    let (x0, x1) = (LEFT, PLOT_WIDTH as i32 - RIGHT);
    let (y0, y1) = (TOP, PLOT_HEIGHT as i32 - BOTTOM);
    let px = |x: f64, y: f64| {
        let fx = (x - x_min) / (x_max - x_min);
        let fy = (y - y_min) / (y_max - y_min);
        (
            x0 + (fx * (x1 - x0) as f64).round() as i32,
            y1 - (fy * (y1 - y0) as f64).round() as i32,
        )
    };

    let (tw, _) = draw::text_size(title, SCALE);
    draw::draw_text(
        &area,
        ((PLOT_WIDTH as i32 - tw as i32) / 2, 12),
        title,
        SCALE,
        black,
    )?;
    draw::draw_text(&area, (12, TOP - 28), y_label, SCALE, black)?;
    let (lw, _) = draw::text_size(x_label, SCALE);
    draw::draw_text(
        &area,
        ((x0 + x1 - lw as i32) / 2, y1 + 42),
        x_label,
        SCALE,
        black,
    )?;

    for t in ticks(y_min, y_max, 6) {
        let (_, y) = px(x_min, t);
        draw::polyline(&area, &[(x0, y), (x1, y)], grid, 1)?;
        draw::label(
            &area,
            (x0 - 8, y),
            Anchor::Right,
            &fmt_tick(t, y_max - y_min),
            SCALE,
            black,
            RGBAColor(0, 0, 0, 0.0),
        )?;
    }
    for t in ticks(x_min, x_max, 10) {
        let (x, _) = px(t, y_min);
        draw::polyline(&area, &[(x, y0), (x, y1)], grid, 1)?;
        let s = fmt_tick(t, x_max - x_min);
        let (sw, _) = draw::text_size(&s, SCALE);
        draw::draw_text(&area, (x - sw as i32 / 2, y1 + 10), &s, SCALE, black)?;
    }
    draw::polyline(&area, &[(x0, y0), (x0, y1), (x1, y1)], black, 2)?;

    for (i, (_, values)) in series.iter().enumerate() {
        let color = with_alpha(style::series_color(i), 1.0);
        let mut run: Vec<(i32, i32)> = Vec::new();
        for (k, &v) in values.iter().enumerate() {
            if v.is_finite() {
                run.push(px((k + 1) as f64, v));
            } else {
                draw::polyline(&area, &run, color, 2)?;
                run.clear();
            }
        }
        draw::polyline(&area, &run, color, 2)?;
        if let [single] = run[..] {
            draw::disc(&area, single, 3, color)?;
        }
    }

    // Legend, top left inside the axes.
    let line_h = 22;
    let widest = series
        .iter()
        .map(|(n, _)| draw::text_size(n.as_ref(), SCALE).0)
        .max()
        .unwrap_or(0) as i32;
    if !series.is_empty() {
        let (lx, ly) = (x0 + 12, y0 + 10);
        draw::fill_rect(
            &area,
            (lx - 6, ly - 6),
            (lx + 40 + widest + 6, ly + line_h * series.len() as i32),
            RGBAColor(255, 255, 255, 0.85),
        )?;
        for (i, (name, _)) in series.iter().enumerate() {
            let y = ly + line_h * i as i32;
            let color = with_alpha(style::series_color(i), 1.0);
            draw::polyline(&area, &[(lx, y + 8), (lx + 30, y + 8)], color, 3)?;
            draw::draw_text(&area, (lx + 40, y), name.as_ref(), SCALE, black)?;
        }
    }
    drop(area);
    Ok(canvas)
}

/// Round tick values covering `lo..=hi`, about `target` of them.
fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let step = tick_step(hi - lo, target);
    let first = (lo / step).ceil() * step;
    (0..)
        .map(|i| first + i as f64 * step)
        .take_while(|&t| t <= hi + step * 1e-9)
        .collect()
}

fn tick_step(range: f64, target: usize) -> f64 {
    let raw = (range / target.max(1) as f64).max(1e-12);
    let decade = 10f64.powf(raw.log10().floor());
    let f = raw / decade;
    let nice = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * decade
}

/// A tick value with as many decimals as its step needs.
fn fmt_tick(v: f64, range: f64) -> String {
    let step = tick_step(range, 6);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let t = ticks(0.0, 1.0, 5);
        assert_eq!(t.len(), 6);
        assert!((t[3] - 0.6).abs() < 1e-12 && (t[5] - 1.0).abs() < 1e-12);
        let t = ticks(1.0, 30.0, 10);
        assert_eq!(t.first().copied(), Some(5.0));
        assert_eq!(t.last().copied(), Some(30.0));
        assert_eq!(fmt_tick(0.4, 1.0), "0.4");
        assert_eq!(fmt_tick(20.0, 30.0), "20");
    }
}
