//! The projection the INTERACTION tools use: UTM (WGS84, the `utm` crate's transverse
//! Mercator) in the zone of the origin, with the origin's easting/northing subtracted. For the
//! INTERACTION maps the origin is lat/lon (0, 0), zone 31 (central meridian 3° E). A spherical
//! flat-earth conversion is metres off on these maps.

use glam::DVec2;

/// A UTM projector with a local origin.
#[derive(Debug, Clone, Copy)]
pub struct Projector {
    zone: u8,
    origin: DVec2,
}

impl Default for Projector {
    /// The INTERACTION convention: origin lat/lon (0, 0).
    fn default() -> Self {
        Self::with_origin(0.0, 0.0)
    }
}

impl Projector {
    /// Origin (degrees); the UTM zone is the origin's.
    pub fn with_origin(lat0_deg: f64, lon0_deg: f64) -> Self {
        // The standard zone, with the Norway and Svalbard exceptions, as Lanelet2's projector.
        let zone =
            utm::lat_lon_to_zone_number(lat0_deg, lon0_deg.clamp(-180.0, 179.999_999)).clamp(1, 60);
        let mut p = Self {
            zone,
            origin: DVec2::ZERO,
        };
        p.origin = p.utm(lat0_deg, lon0_deg);
        p
    }

    /// Degrees -> local metres (x east, y north).
    pub fn forward(&self, lat_deg: f64, lon_deg: f64) -> DVec2 {
        self.utm(lat_deg, lon_deg) - self.origin
    }

    /// Local metres -> degrees (lat, lon), by Newton iteration on [`Self::forward`] so the
    /// two directions agree to well below a millimetre.
    pub fn inverse(&self, p: DVec2) -> (f64, f64) {
        const M_PER_DEG: f64 = 111_319.49;
        let mut lat = p.y / M_PER_DEG;
        let mut lon = p.x / M_PER_DEG + self.origin_lon_guess();
        for _ in 0..8 {
            let f = self.forward(lat, lon) - p;
            if f.length() < 1e-9 {
                break;
            }
            let h = 1e-7;
            let dlat = (self.forward(lat + h, lon) - self.forward(lat, lon)) / h;
            let dlon = (self.forward(lat, lon + h) - self.forward(lat, lon)) / h;
            // Solve [dlon dlat] * [dx; dy] = f
            let det = dlon.x * dlat.y - dlat.x * dlon.y;
            let step_lon = (f.x * dlat.y - dlat.x * f.y) / det;
            let step_lat = (dlon.x * f.y - f.x * dlon.y) / det;
            lon -= step_lon;
            lat -= step_lat;
        }
        (lat, lon)
    }

    fn origin_lon_guess(&self) -> f64 {
        // Longitude whose easting equals the origin's, at the equator: good enough to start.
        let mut lon = self.zone as f64 * 6.0 - 183.0;
        for _ in 0..20 {
            let e = self.utm(0.0, lon).x - self.origin.x;
            lon -= e / 111_319.49;
        }
        lon
    }

    /// Easting/northing in the projector's zone, without UTM's false easting and northing.
    fn utm(&self, lat_deg: f64, lon_deg: f64) -> DVec2 {
        let (northing, easting, _convergence) = utm::to_utm_wgs84(lat_deg, lon_deg, self.zone);
        // The crate adds the southern false northing from the point's own latitude (at 0 too).
        let false_northing = if lat_deg.to_radians() > 0.0 {
            0.0
        } else {
            10_000_000.0
        };
        DVec2::new(easting - 500_000.0, northing - false_northing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_interaction_tools_on_ma() {
        // The INTERACTION tools put MA's first node at UTM-local (949.27, 1049.56).
        let p = Projector::default().forward(0.00948266565, 0.00851909633);
        assert!((p.x - 949.27).abs() < 0.01, "x = {}", p.x);
        assert!((p.y - 1049.56).abs() < 0.01, "y = {}", p.y);
    }

    #[test]
    fn inverse_round_trips() {
        let pr = Projector::default();
        for &(x, y) in &[
            (0.0, 0.0),
            (949.27, 1049.56),
            (-300.0, 2500.0),
            (1500.0, -40.0),
        ] {
            let (lat, lon) = pr.inverse(DVec2::new(x, y));
            let back = pr.forward(lat, lon);
            assert!(back.distance(DVec2::new(x, y)) < 1e-6, "{back:?}");
        }
    }

    #[test]
    fn other_zones_and_the_equator_round_trip_continuously() {
        // Sydney (zone 56, south), Munich (32), and points just south of the equator.
        for (lat0, lon0) in [(-33.87, 151.21), (48.137, 11.575), (0.0, 0.0)] {
            let pr = Projector::with_origin(lat0, lon0);
            for (dlat, dlon) in [(0.0, 0.0), (0.001, 0.002), (-0.004, 0.003), (0.01, -0.01)] {
                let p = pr.forward(lat0 + dlat, lon0 + dlon);
                assert!(p.length() < 2_000.0, "{lat0},{lon0}: {p:?}");
                let (lat, lon) = pr.inverse(p);
                assert!((lat - lat0 - dlat).abs() < 1e-9 && (lon - lon0 - dlon).abs() < 1e-9);
            }
        }
    }
}
