//! World (metres, y up = north) to pixel (y down) mapping with equal x and y scale.

use glam::DVec2;

use super::draw::Px;

/// Maps a world rectangle onto a pixel rectangle, north up, same metres per pixel on both axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldToPixel {
    /// World point drawn at pixel `offset` (the top-left of the fitted box).
    world_top_left: DVec2,
    offset: DVec2,
    px_per_m: f64,
}

impl WorldToPixel {
    /// Fits the world box `min..max` into a `width_px` wide viewport with `margin_px` on every
    /// side, its top edge at pixel row `top_px`; returns the transform and the viewport height
    /// (margins included) the box needs.
    pub fn fit(min: DVec2, max: DVec2, width_px: u32, margin_px: u32, top_px: u32) -> (Self, u32) {
        let extent = (max - min).max(DVec2::splat(1.0));
        let inner = (width_px.saturating_sub(2 * margin_px)).max(1) as f64;
        let px_per_m = inner / extent.x;
        let height = (extent.y * px_per_m).ceil() as u32 + 2 * margin_px;
        let t = Self {
            world_top_left: DVec2::new(min.x, max.y),
            offset: DVec2::new(margin_px as f64, (top_px + margin_px) as f64),
            px_per_m,
        };
        (t, height)
    }

    pub fn px_per_m(&self) -> f64 {
        self.px_per_m
    }

    /// Sub-pixel position of a world point.
    pub fn to_px_f(&self, p: DVec2) -> DVec2 {
        let d = p - self.world_top_left;
        DVec2::new(d.x, -d.y) * self.px_per_m + self.offset
    }

    /// Pixel of a world point (rounded; far-away points are clamped so they stay drawable).
    pub fn to_px(&self, p: DVec2) -> Px {
        let q = self
            .to_px_f(p)
            .clamp(DVec2::splat(-1.0e6), DVec2::splat(1.0e6));
        (q.x.round() as i32, q.y.round() as i32)
    }

    /// Pixels of a world polyline.
    pub fn to_px_all(&self, points: &[DVec2]) -> Vec<Px> {
        points.iter().map(|&p| self.to_px(p)).collect()
    }

    /// The world point under a pixel.
    pub fn to_world(&self, px: DVec2) -> DVec2 {
        let d = (px - self.offset) / self.px_per_m;
        self.world_top_left + DVec2::new(d.x, -d.y)
    }

    /// Pixel length of `m` metres.
    pub fn len_px(&self, m: f64) -> f64 {
        m * self.px_per_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_keeps_north_up_and_equal_scale() {
        let (t, h) = WorldToPixel::fit(DVec2::new(0.0, 0.0), DVec2::new(100.0, 50.0), 220, 10, 30);
        assert_eq!(t.px_per_m(), 2.0);
        assert_eq!(h, 120);
        // The north-west corner is at the top left of the viewport, y grows downwards.
        assert_eq!(t.to_px(DVec2::new(0.0, 50.0)), (10, 40));
        assert_eq!(t.to_px(DVec2::new(100.0, 0.0)), (210, 140));
        let p = DVec2::new(37.5, 12.25);
        assert!(t.to_world(t.to_px_f(p)).distance(p) < 1e-9);
    }
}
