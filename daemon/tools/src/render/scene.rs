//! Bird's-eye pictures of a map and the vehicles on it: lanelet bounds, reference paths,
//! conflict points, oriented vehicle boxes with track ids, trajectories, and DIA bands.
//!
//! Call the `draw_*` methods back to front (map, paths, DIAs, trails, vehicles, header), then
//! `save`. Every method draws in world coordinates through one [`WorldToPixel`].

use std::path::Path;

use glam::DVec2;
use plotters::prelude::{RGBAColor, RGBColor};

use super::canvas::Canvas;
use super::draw::{self, Anchor};
use super::labels::{self, PxBox};
use super::style::{self, darker, opaque, with_alpha};
use super::transform::WorldToPixel;
use super::{RenderError, dia::DiaShape};
use hatn_core::map::{ConflictKind, Map};

/// Pixel rows above the map for the title and the key.
pub const HEADER_PX: u32 = 8 + 3 * HEADER_LINE_PX;
/// Height of one header line (scale-2 text and spacing).
pub const HEADER_LINE_PX: u32 = 26;
pub(super) const MARGIN_PX: u32 = 24;
/// Font scale of vehicle labels and the header.
pub const LABEL_SCALE: u32 = 2;

/// How prominently a vehicle is drawn (Figure 3 of the paper: ego black, interacting vehicles
/// bright, the rest transparent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Emphasis {
    #[default]
    Normal,
    Ego,
    Faded,
}

/// One vehicle at one instant, map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleShape {
    pub track_id: u32,
    pub pos: DVec2,
    /// Heading, radians.
    pub yaw: f64,
    pub length: f64,
    pub width: f64,
    pub color: RGBColor,
    pub emphasis: Emphasis,
}

impl VehicleShape {
    /// Track `track` as observed at `p`.
    pub fn observed(
        track: &hatn_core::data::Track,
        p: &hatn_core::data::TrackPoint,
        color: RGBColor,
        emphasis: Emphasis,
    ) -> Self {
        Self {
            track_id: track.id,
            pos: p.pos,
            yaw: p.yaw,
            length: track.length,
            width: track.width,
            color,
            emphasis,
        }
    }

    /// Corners of the footprint: front left, front right, rear right, rear left.
    pub fn corners(&self) -> [DVec2; 4] {
        let f = DVec2::from_angle(self.yaw) * (self.length * 0.5);
        let l = DVec2::from_angle(self.yaw).perp() * (self.width * 0.5);
        [
            self.pos + f + l,
            self.pos + f - l,
            self.pos - f - l,
            self.pos - f + l,
        ]
    }
}

/// What a drawn trajectory is, which decides its line style.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajectoryKind {
    /// Where the vehicle came from: faint and wide.
    Past,
    /// What it actually did next: dashed.
    TrueFuture,
    /// What was predicted: solid with a dot per second.
    Predicted,
}

/// Draws one scene of one map.
pub struct SceneRenderer<'m> {
    pub(super) map: &'m Map,
    pub(super) canvas: Canvas,
    pub(super) tf: WorldToPixel,
    /// Pixel boxes of drawn vehicles and their labels, for placing later labels around them.
    pub(super) occupied: Vec<PxBox>,
}

impl<'m> SceneRenderer<'m> {
    /// A white canvas `width_px` wide showing the whole map, north up, height from its aspect.
    pub fn new(map: &'m Map, width_px: u32) -> Result<Self, RenderError> {
        Self::with_view(map, width_px, map.min, map.max)
    }

    /// Like [`SceneRenderer::new`], showing only the world box `min..max` (a zoomed view).
    pub fn with_view(
        map: &'m Map,
        width_px: u32,
        min: DVec2,
        max: DVec2,
    ) -> Result<Self, RenderError> {
        if !(min.is_finite() && max.is_finite() && max.x > min.x && max.y > min.y) {
            return Err(RenderError::EmptyMap(map.name.clone()));
        }
        if width_px < 200 {
            return Err(RenderError::Size {
                width: width_px,
                height: 0,
            });
        }
        let (tf, map_h) = WorldToPixel::fit(min, max, width_px, MARGIN_PX, HEADER_PX);
        let canvas = Canvas::new(width_px, HEADER_PX + map_h, style::WHITE)?;
        Ok(Self {
            map,
            canvas,
            tf,
            occupied: Vec::new(),
        })
    }

    pub fn transform(&self) -> &WorldToPixel {
        &self.tf
    }

    pub fn canvas(&self) -> &Canvas {
        &self.canvas
    }

    pub fn save(&self, path: &Path) -> Result<(), RenderError> {
        self.canvas.save_png(path)
    }

    /// Road surface, then every line string of the map styled by its Lanelet2 type.
    pub fn draw_map(&mut self) -> Result<(), RenderError> {
        let area = self.canvas.area();
        for l in &self.map.lanelets {
            let fill = if l.subtype == "crosswalk" {
                style::CROSSWALK
            } else {
                style::ROAD
            };
            draw::fill_polygon(&area, &self.tf.to_px_all(&l.polygon()), opaque(fill))?;
        }
        for ls in &self.map.line_strings {
            let st = style::line_style(&ls.kind, &ls.subtype);
            let px = self.tf.to_px_all(&ls.points);
            match st.dash {
                None => draw::polyline(&area, &px, st.color, st.width)?,
                Some((dash, gap)) => {
                    draw::dashed_polyline(&area, &px, st.color, st.width, dash, gap)?
                }
            }
        }
        Ok(())
    }

    /// Reference path centrelines with an arrowhead at each exit. `coloured`: one colour per
    /// path and its id written along it (for debugging routing); otherwise thin and faint.
    pub fn draw_reference_paths(&mut self, coloured: bool) -> Result<(), RenderError> {
        let area = self.canvas.area();
        for p in &self.map.reference_paths {
            let (color, width) = if coloured {
                (with_alpha(style::series_color(p.id as usize), 0.8), 2)
            } else {
                (RGBAColor(90, 120, 200, 0.45), 1)
            };
            // The mapped part of the line; its straight extensions would run off the map.
            let len = p.length();
            let pts: Vec<DVec2> = p
                .line
                .points()
                .iter()
                .zip(p.line.arc_lengths())
                .filter(|&(_, &s)| (0.0..=len).contains(&s))
                .map(|(q, _)| *q)
                .collect();
            draw::polyline(&area, &self.tf.to_px_all(&pts), color, width)?;
            if len > 2.0 {
                let tip = p.line.point_at(len);
                let dir = p.line.tangent_at(len - 0.5);
                let back = tip - dir * 2.5;
                let wing = dir.perp() * 1.2;
                let head = [tip, back + wing, back - wing];
                draw::fill_polygon(&area, &self.tf.to_px_all(&head), color)?;
            }
            if coloured {
                // Stagger labels along the path so paths sharing an entry do not overprint.
                let frac = 0.25 + 0.5 * ((p.id as usize * 7) % 11) as f64 / 10.0;
                let at = self.tf.to_px(p.line.point_at(len * frac));
                draw::label(
                    &area,
                    at,
                    Anchor::Center,
                    &format!("P{}", p.id),
                    1,
                    opaque(darker(style::series_color(p.id as usize), 0.3)),
                    RGBAColor(255, 255, 255, 0.7),
                )?;
            }
        }
        Ok(())
    }

    /// Conflict points: crossings as red discs, merges as orange squares.
    pub fn draw_conflict_points(&mut self) -> Result<(), RenderError> {
        let area = self.canvas.area();
        for c in &self.map.conflict_points {
            let (x, y) = self.tf.to_px(c.position);
            match c.kind {
                ConflictKind::Crossing => {
                    draw::disc(&area, (x, y), 4, with_alpha(style::CROSSING_MARK, 0.85))?
                }
                ConflictKind::Merging => draw::fill_rect(
                    &area,
                    (x - 4, y - 4),
                    (x + 4, y + 4),
                    with_alpha(style::MERGING_MARK, 0.9),
                )?,
            }
        }
        Ok(())
    }

    /// DIA bands: the path centreline between each DIA's rear and front boundary, 3 m wide,
    /// darker the higher its weight. Their labels come later ([`Self::draw_dia_labels`]), on
    /// top of the vehicles.
    pub fn draw_dias(&mut self, dias: &[DiaShape]) -> Result<(), RenderError> {
        let area = self.canvas.area();
        for dia in dias {
            let path = self
                .map
                .reference_paths
                .get(dia.path as usize)
                .ok_or(RenderError::UnknownPath(dia.path))?;
            let ring = dia.band(&path.line);
            if ring.len() < 3 {
                continue;
            }
            let w = dia.weight.clamp(0.0, 1.0);
            let px = self.tf.to_px_all(&ring);
            draw::fill_polygon(&area, &px, with_alpha(style::DIA_FILL, 0.10 + 0.65 * w))?;
            draw::polygon_outline(&area, &px, with_alpha(style::DIA_FILL, 0.9), 1)?;
        }
        Ok(())
    }

    /// Each DIA's label at the middle of its band, moved aside where it would cover a vehicle
    /// or its label (call after [`Self::draw_vehicles`]).
    pub fn draw_dia_labels(&mut self, dias: &[DiaShape]) -> Result<(), RenderError> {
        let mut points = Vec::new();
        let mut sizes = Vec::new();
        let mut texts = Vec::new();
        for dia in dias {
            let Some(path) = self.map.reference_paths.get(dia.path as usize) else {
                return Err(RenderError::UnknownPath(dia.path));
            };
            let s_mid = 0.5 * (dia.s_front + dia.s_rear);
            if dia.label.is_empty() || !s_mid.is_finite() {
                continue;
            }
            points.push(self.tf.to_px(path.line.point_at(s_mid)));
            let (w, h) = draw::text_size(&dia.label, LABEL_SCALE);
            let pad = 2 * LABEL_SCALE as i32;
            sizes.push((w as i32 + pad, h as i32 + pad));
            texts.push(dia.label.as_str());
        }
        let (cw, ch) = (self.canvas.width() as i32, self.canvas.height() as i32);
        let bounds = ((0, HEADER_PX as i32), (cw - 1, ch - 1));
        let spots = labels::place_over(&points, &sizes, bounds, &self.occupied);
        let area = self.canvas.area();
        for ((&at, spot), text) in points.iter().zip(&spots).zip(&texts) {
            if !labels::overlap(grow(*spot, 2), (at, at)) {
                let to = (
                    at.0.clamp(spot.0.0, spot.1.0),
                    at.1.clamp(spot.0.1, spot.1.1),
                );
                draw::polyline(&area, &[at, to], with_alpha(style::DIA_FILL, 0.8), 1)?;
            }
            let pad = LABEL_SCALE as i32;
            draw::label(
                &area,
                (spot.0.0 + pad, spot.0.1 + pad),
                Anchor::TopLeft,
                text,
                LABEL_SCALE,
                opaque(style::DIA_FILL),
                RGBAColor(255, 255, 255, 0.85),
            )?;
        }
        self.occupied.extend(spots);
        Ok(())
    }

    /// A trajectory in `color`, styled by what it is.
    pub fn draw_trajectory(
        &mut self,
        points: &[DVec2],
        color: RGBColor,
        kind: TrajectoryKind,
    ) -> Result<(), RenderError> {
        let area = self.canvas.area();
        let px = self.tf.to_px_all(points);
        match kind {
            TrajectoryKind::Past => draw::polyline(&area, &px, with_alpha(color, 0.35), 4)?,
            TrajectoryKind::TrueFuture => {
                draw::dashed_polyline(&area, &px, with_alpha(color, 0.9), 2, 6.0, 4.0)?
            }
            TrajectoryKind::Predicted => {
                draw::polyline(&area, &px, with_alpha(color, 0.9), 2)?;
                // One dot per second at 10 Hz.
                for &p in px.iter().skip(9).step_by(10) {
                    draw::disc(&area, p, 3, opaque(darker(color, 0.2)))?;
                }
            }
        }
        Ok(())
    }

    /// Vehicle boxes (front third darker, to show heading), then all labels on top, so no
    /// box hides another vehicle's id.
    pub fn draw_vehicles(&mut self, vehicles: &[VehicleShape]) -> Result<(), RenderError> {
        let (cw, ch) = (self.canvas.width() as i32, self.canvas.height() as i32);
        let area = self.canvas.area();
        // Faded vehicles first, the ego last, so emphasised ones stay on top.
        let mut order: Vec<&VehicleShape> = vehicles.iter().collect();
        order.sort_by_key(|v| match v.emphasis {
            Emphasis::Faded => 0,
            Emphasis::Normal => 1,
            Emphasis::Ego => 2,
        });
        for v in &order {
            let (body, outline) = match v.emphasis {
                Emphasis::Normal => (opaque(v.color), opaque(style::BLACK)),
                Emphasis::Ego => (opaque(style::BLACK), opaque(style::BLACK)),
                Emphasis::Faded => (with_alpha(v.color, 0.25), RGBAColor(0, 0, 0, 0.3)),
            };
            let c = v.corners();
            draw::fill_polygon(&area, &self.tf.to_px_all(&c), body)?;
            let hood = [c[0], c[1], c[1].lerp(c[2], 0.3), c[0].lerp(c[3], 0.3)];
            let hood_color = match v.emphasis {
                Emphasis::Ego => RGBAColor(110, 110, 110, 1.0),
                Emphasis::Normal => opaque(darker(v.color, 0.45)),
                Emphasis::Faded => with_alpha(darker(v.color, 0.45), 0.25),
            };
            draw::fill_polygon(&area, &self.tf.to_px_all(&hood), hood_color)?;
            draw::polygon_outline(&area, &self.tf.to_px_all(&c), outline, 1)?;
        }
        // Labels: important vehicles choose their spot first, and are drawn last (on top).
        let style_of = |v: &VehicleShape| match v.emphasis {
            Emphasis::Normal => (
                opaque(style::BLACK),
                RGBAColor(255, 255, 255, 0.85),
                LABEL_SCALE,
            ),
            Emphasis::Ego => (opaque(style::WHITE), opaque(style::BLACK), LABEL_SCALE),
            Emphasis::Faded => (RGBAColor(0, 0, 0, 0.6), RGBAColor(255, 255, 255, 0.5), 1),
        };
        let by_importance: Vec<&VehicleShape> = order.iter().rev().copied().collect();
        let car_boxes: Vec<PxBox> = by_importance
            .iter()
            .map(|v| {
                let px = self.tf.to_px_all(&v.corners());
                let lo = px
                    .iter()
                    .fold((i32::MAX, i32::MAX), |a, p| (a.0.min(p.0), a.1.min(p.1)));
                let hi = px
                    .iter()
                    .fold((i32::MIN, i32::MIN), |a, p| (a.0.max(p.0), a.1.max(p.1)));
                (lo, hi)
            })
            .collect();
        let texts: Vec<String> = by_importance
            .iter()
            .map(|v| v.track_id.to_string())
            .collect();
        let sizes: Vec<(i32, i32)> = by_importance
            .iter()
            .zip(&texts)
            .map(|(v, t)| {
                let scale = style_of(v).2;
                let (w, h) = draw::text_size(t, scale);
                (w as i32 + 2 * scale as i32, h as i32 + 2 * scale as i32)
            })
            .collect();
        let bounds = ((0, HEADER_PX as i32), (cw - 1, ch - 1));
        let spots = labels::place(&car_boxes, &sizes, bounds);
        self.occupied.extend(car_boxes.iter().copied());
        self.occupied.extend(spots.iter().copied());
        for k in (0..by_importance.len()).rev() {
            let v = by_importance[k];
            let (fg, bg, scale) = style_of(v);
            let (car, spot) = (car_boxes[k], spots[k]);
            if !labels::overlap(grow(car, 4), spot) {
                // Detached label: a leader line from the car to the label's nearest corner.
                let c = ((car.0.0 + car.1.0) / 2, (car.0.1 + car.1.1) / 2);
                let to = (c.0.clamp(spot.0.0, spot.1.0), c.1.clamp(spot.0.1, spot.1.1));
                draw::polyline(&area, &[c, to], RGBAColor(0, 0, 0, 0.5), 1)?;
            }
            let pad = scale as i32;
            draw::label(
                &area,
                (spot.0.0 + pad, spot.0.1 + pad),
                Anchor::TopLeft,
                &texts[k],
                scale,
                fg,
                bg,
            )?;
        }
        Ok(())
    }
}

fn grow(b: PxBox, by: i32) -> PxBox {
    ((b.0.0 - by, b.0.1 - by), (b.1.0 + by, b.1.1 + by))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_follow_yaw() {
        let v = VehicleShape {
            track_id: 1,
            pos: DVec2::new(10.0, 5.0),
            yaw: std::f64::consts::FRAC_PI_2,
            length: 4.0,
            width: 2.0,
            color: style::BLACK,
            emphasis: Emphasis::Normal,
        };
        let c = v.corners();
        // Facing north: the front is at y + 2, front-left is to the west.
        assert!(c[0].distance(DVec2::new(9.0, 7.0)) < 1e-9);
        assert!(c[2].distance(DVec2::new(11.0, 3.0)) < 1e-9);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod map_tests {
    use super::*;
    use hatn_core::map::projection::Projector;

    /// A west-east road crossing a south-north road at (1000, 1000), one 80 m lanelet each.
    fn crossing_map() -> Map {
        let p = Projector::default();
        let mut nodes = String::new();
        let mut id = 1;
        let mut node = |x: f64, y: f64| {
            let (lat, lon) = p.inverse(DVec2::new(x, y));
            nodes += &format!("<node id=\"{id}\" lat=\"{lat:.11}\" lon=\"{lon:.11}\"/>\n");
            id += 1;
            id - 1
        };
        let ids = [
            node(960.0, 1001.75),
            node(1040.0, 1001.75),
            node(960.0, 998.25),
            node(1040.0, 998.25),
            node(998.25, 960.0),
            node(998.25, 1040.0),
            node(1001.75, 960.0),
            node(1001.75, 1040.0),
        ];
        let way = |wid: i64, a: i64, b: i64, kind: &str| {
            format!(
                "<way id=\"{wid}\"><nd ref=\"{a}\"/><nd ref=\"{b}\"/><tag k=\"type\" v=\"{kind}\"/></way>\n"
            )
        };
        let lanelet = |rid: i64, l: i64, r: i64| {
            format!(
                "<relation id=\"{rid}\"><member type=\"way\" ref=\"{l}\" role=\"left\"/><member type=\"way\" ref=\"{r}\" role=\"right\"/><tag k=\"type\" v=\"lanelet\"/><tag k=\"subtype\" v=\"road\"/></relation>\n"
            )
        };
        let text = format!(
            "<?xml version=\"1.0\"?>\n<osm version=\"0.6\">\n{nodes}{}{}{}{}{}{}</osm>\n",
            way(101, ids[0], ids[1], "curbstone"),
            way(102, ids[2], ids[3], "curbstone"),
            way(103, ids[4], ids[5], "line_thin"),
            way(104, ids[6], ids[7], "line_thin"),
            lanelet(201, 101, 102),
            lanelet(202, 103, 104),
        );
        Map::from_osm_str("test", &text).unwrap()
    }

    #[test]
    fn vehicles_dias_and_map_land_where_the_world_says() {
        let map = crossing_map();
        assert_eq!(map.reference_paths.len(), 2);
        let mut r = SceneRenderer::new(&map, 400).unwrap();
        r.draw_map().unwrap();
        r.draw_reference_paths(false).unwrap();
        r.draw_conflict_points().unwrap();
        let east = map
            .reference_paths
            .iter()
            .find(|p| p.line.tangent_at(1.0).x > 0.9)
            .unwrap();
        // A DIA on the east-bound path 10..30 m from its start: x 970..990 in the world.
        let dia = DiaShape {
            path: east.id,
            s_front: 30.0,
            s_rear: 10.0,
            weight: 1.0,
            label: "A1".into(),
        };
        r.draw_dias(std::slice::from_ref(&dia)).unwrap();
        let car = VehicleShape {
            track_id: 7,
            pos: DVec2::new(1020.0, 1000.0),
            yaw: 0.0,
            length: 4.5,
            width: 1.8,
            color: RGBColor(0, 130, 200),
            emphasis: Emphasis::Normal,
        };
        r.draw_vehicles(std::slice::from_ref(&car)).unwrap();
        r.draw_dia_labels(std::slice::from_ref(&dia)).unwrap();
        r.draw_header("test", &super::super::scene_key(true, false))
            .unwrap();

        let px = |x: f64, y: f64| {
            let (u, v) = r.transform().to_px(DVec2::new(x, y));
            r.canvas().pixel(u as u32, v as u32).unwrap()
        };
        // The car's rear half has its colour, its front (east end) the darker shade.
        assert_eq!(px(1019.0, 1000.0), RGBColor(0, 130, 200));
        assert_eq!(px(1022.0, 1000.3), darker(RGBColor(0, 130, 200), 0.45));
        // Road surface off the car and the band; white off the road.
        assert_eq!(px(1030.0, 1000.5), style::ROAD);
        assert_eq!(px(1020.0, 1020.0), style::WHITE);
        // The band is a dark blue blend over the road, inside its s range only.
        let RGBColor(rr, gg, bb) = px(975.0, 999.0);
        assert!(bb > rr + 60 && bb > gg + 40, "band pixel {rr} {gg} {bb}");
        assert_eq!(px(965.0, 999.0), style::ROAD);
        // Something was written in the header.
        let dark_in_header = (0..400)
            .flat_map(|x| (0..HEADER_PX).map(move |y| (x, y)))
            .filter(|&(x, y)| r.canvas().pixel(x, y) == Some(style::BLACK))
            .count();
        assert!(dark_in_header > 50);
    }

    #[test]
    fn unknown_dia_path_is_an_error() {
        let map = crossing_map();
        let mut r = SceneRenderer::new(&map, 300).unwrap();
        let dia = DiaShape {
            path: 99,
            s_front: 3.0,
            s_rear: 1.0,
            weight: 0.5,
            label: String::new(),
        };
        let err = r.draw_dias(&[dia]).unwrap_err();
        assert!(err.to_string().contains("reference path 99"), "{err}");
    }
}
