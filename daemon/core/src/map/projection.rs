//! The projection the INTERACTION tools use: UTM (WGS84) in the zone of the origin, with the
//! origin's easting/northing subtracted. The origin is lat/lon (0, 0), zone 31 (central
//! meridian 3° E). A spherical flat-earth conversion is metres off on these maps.

use glam::DVec2;

const A: f64 = 6_378_137.0;
const F: f64 = 1.0 / 298.257_223_563;
const K0: f64 = 0.9996;

/// A UTM projector with a local origin.
#[derive(Debug, Clone, Copy)]
pub struct Projector {
    lon0: f64,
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
        let zone = (((lon0_deg + 180.0) / 6.0).floor() as i32).clamp(0, 59) + 1;
        let lon0 = (-183.0 + 6.0 * zone as f64).to_radians();
        let mut p = Self {
            lon0,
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
        let mut lon = self.lon0.to_degrees();
        for _ in 0..20 {
            let e = self.utm(0.0, lon).x - self.origin.x;
            lon -= e / 111_319.49;
        }
        lon
    }

    /// Transverse Mercator (Snyder 1987, eq. 8-9 to 8-15), easting/northing without false offsets.
    fn utm(&self, lat_deg: f64, lon_deg: f64) -> DVec2 {
        let e2 = F * (2.0 - F);
        let ep2 = e2 / (1.0 - e2);
        let phi = lat_deg.to_radians();
        let lam = lon_deg.to_radians();
        let (s, c) = phi.sin_cos();
        let n = A / (1.0 - e2 * s * s).sqrt();
        let t = (s / c).powi(2);
        let cc = ep2 * c * c;
        let a = (lam - self.lon0) * c;
        let e4 = e2 * e2;
        let e6 = e4 * e2;
        let m = A
            * ((1.0 - e2 / 4.0 - 3.0 * e4 / 64.0 - 5.0 * e6 / 256.0) * phi
                - (3.0 * e2 / 8.0 + 3.0 * e4 / 32.0 + 45.0 * e6 / 1024.0) * (2.0 * phi).sin()
                + (15.0 * e4 / 256.0 + 45.0 * e6 / 1024.0) * (4.0 * phi).sin()
                - (35.0 * e6 / 3072.0) * (6.0 * phi).sin());
        let x = K0
            * n
            * (a + (1.0 - t + cc) * a.powi(3) / 6.0
                + (5.0 - 18.0 * t + t * t + 72.0 * cc - 58.0 * ep2) * a.powi(5) / 120.0);
        let y = K0
            * (m + n
                * (s / c)
                * (a * a / 2.0
                    + (5.0 - t + 9.0 * cc + 4.0 * cc * cc) * a.powi(4) / 24.0
                    + (61.0 - 58.0 * t + t * t + 600.0 * cc - 330.0 * ep2) * a.powi(6) / 720.0));
        DVec2::new(x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_interaction_tools_on_ma() {
        // DESIGN.md: MA's first node lands at UTM-local (949.27, 1049.56).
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
}
