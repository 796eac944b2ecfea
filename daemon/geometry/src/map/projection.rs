//! How a map's lat/lon become the local metres hatnd serves in.
//!
//! Lanelet2 maps store WGS84 lat/lon; the frame a map is used in is stated in one of several
//! ways, each a [`Projection`] here:
//!
//! - **UTM** in the zone of an origin, the origin's easting/northing subtracted: Lanelet2's
//!   `UtmProjector`, Autoware's `LocalCartesianUTM`, and the INTERACTION maps (origin lat/lon
//!   (0, 0), zone 31), through the `utm` crate;
//! - **transverse Mercator** about a central meridian of the map's own: a `+proj=tmerc +lat_0
//!   +lon_0 [+k +x_0 +y_0]` header (PROJ's meaning: (lat_0, lon_0) lands at (x_0, y_0), scale
//!   k, default 1), or Autoware's `TransverseMercator` (the map origin at (0, 0), scale
//!   factor 0.9996 unless given), by Krüger's series to sixth order in n (Karney 2011, "Transverse
//!   Mercator with an accuracy of a few nanometers"), well under a millimetre within a few
//!   hundred kilometres of the central meridian;
//! - **MGRS**: UTM in the zone of an MGRS 100 km square less the square's south-west corner
//!   (Autoware's `MGRS`: the metres inside the square, continued across its edges);
//! - **local**: the `local_x`/`local_y` tags Autoware writes on every node, taken as given.
//!
//! [`ProjectionSetting`] is what a user or the map asks for; `osm::resolve_projection` turns it
//! into a [`Projection`] with the map's nodes and the `map_projector_info.yaml` beside the file.

use std::fmt;
use std::str::FromStr;

use glam::DVec2;
use hatn_types::projection_kind;

mod mgrs;
pub use mgrs::MgrsGrid;

/// WGS84.
const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// UTM's scale on the central meridian, also Autoware's default for `TransverseMercator`.
pub const UTM_K0: f64 = 0.9996;

/// A resolved projection: lat/lon (degrees) to local metres (x east, y north).
#[derive(Debug, Clone, PartialEq)]
pub enum Projection {
    /// UTM in the zone of `origin` (lat, lon), its easting/northing subtracted.
    Utm { origin: (f64, f64) },
    /// Transverse Mercator on WGS84 about meridian `lon0`, scale `k0`; (lat0, lon0) lands at
    /// (x0, y0).
    Tmerc {
        lat0: f64,
        lon0: f64,
        k0: f64,
        x0: f64,
        y0: f64,
    },
    /// UTM less the south-west corner of the MGRS 100 km square `grid` (e.g. `54SUE`).
    Mgrs { grid: MgrsGrid },
    /// Positions are the nodes' `local_x`/`local_y` tags.
    Local,
}

impl Projection {
    /// The [`hatn_types::projection_kind`] of this projection.
    pub fn kind(&self) -> u32 {
        match self {
            Projection::Utm { .. } => projection_kind::UTM,
            Projection::Tmerc { .. } => projection_kind::TMERC,
            Projection::Mgrs { .. } => projection_kind::MGRS,
            Projection::Local => projection_kind::LOCAL,
        }
    }

    /// The setting that gives exactly this projection (and [`Self::canonical`] text).
    pub fn setting(&self) -> ProjectionSetting {
        match self {
            Projection::Utm { origin } => ProjectionSetting::Utm(Some(*origin)),
            &Projection::Tmerc {
                lat0,
                lon0,
                k0,
                x0,
                y0,
            } => ProjectionSetting::Tmerc {
                lat0,
                lon0,
                k0,
                x0,
                y0,
            },
            Projection::Mgrs { grid } => ProjectionSetting::Mgrs(grid.clone()),
            Projection::Local => ProjectionSetting::Local,
        }
    }

    /// One line that names the projection and every parameter exactly; part of the map's
    /// identity, so it must not change for the same projection.
    pub fn canonical(&self) -> String {
        self.setting().to_string()
    }
}

impl fmt::Display for Projection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.canonical())
    }
}

/// What the user (`--projection`, `projection = ...`) or the map asks for.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum ProjectionSetting {
    /// From the map: a `map_projector_info.yaml` beside it, else `local_x`/`local_y` on every
    /// node, else its declared origin or tmerc header, else UTM at lat/lon (0, 0) for maps
    /// drawn around it (INTERACTION), else UTM at the centre of its nodes.
    #[default]
    Auto,
    /// UTM at this origin, or at the origin the map declares (else as [`Self::Auto`] finds
    /// one).
    Utm(Option<(f64, f64)>),
    Tmerc {
        lat0: f64,
        lon0: f64,
        k0: f64,
        x0: f64,
        y0: f64,
    },
    Mgrs(MgrsGrid),
    Local,
}

/// The projection origin alone (`--origin LAT,LON`), as before `--projection`: UTM there.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Origin {
    /// From the map, as [`ProjectionSetting::Auto`].
    #[default]
    Auto,
    /// This lat/lon, degrees (as Lanelet2's `UtmProjector(Origin({lat, lon}))`).
    LatLon(f64, f64),
}

impl ProjectionSetting {
    /// The projection this setting names by itself; `None` for those the map must complete
    /// (`Auto`, `Utm(None)`: the origin comes from the map) and for `Local` (which only the
    /// map's tags can honour).
    pub fn fixed_projection(&self) -> Option<Projection> {
        Some(match self {
            ProjectionSetting::Auto | ProjectionSetting::Utm(None) | ProjectionSetting::Local => {
                return None;
            }
            ProjectionSetting::Utm(Some(origin)) => Projection::Utm { origin: *origin },
            &ProjectionSetting::Tmerc {
                lat0,
                lon0,
                k0,
                x0,
                y0,
            } => Projection::Tmerc {
                lat0,
                lon0,
                k0,
                x0,
                y0,
            },
            ProjectionSetting::Mgrs(grid) => Projection::Mgrs { grid: grid.clone() },
        })
    }
}

impl From<Origin> for ProjectionSetting {
    fn from(o: Origin) -> Self {
        match o {
            Origin::Auto => ProjectionSetting::Auto,
            Origin::LatLon(lat, lon) => ProjectionSetting::Utm(Some((lat, lon))),
        }
    }
}

fn number(x: &str, what: &str, max: f64) -> Result<f64, String> {
    let n: f64 = x
        .trim()
        .parse()
        .map_err(|_| format!("{what} {x:?} is not a number"))?;
    if !n.is_finite() || n.abs() > max {
        return Err(format!("{what} {n} is outside +-{max}"));
    }
    Ok(n)
}

/// `LAT,LON` in degrees.
pub fn parse_lat_lon(v: &str) -> Result<(f64, f64), String> {
    let (lat, lon) = v
        .split_once(',')
        .ok_or_else(|| format!("expected LAT,LON in degrees, got {v:?}"))?;
    Ok((
        number(lat, "latitude", 90.0)?,
        number(lon, "longitude", 180.0)?,
    ))
}

impl FromStr for Origin {
    type Err = String;

    /// `LAT,LON` in degrees, as `--origin` takes it.
    fn from_str(v: &str) -> Result<Self, String> {
        let (lat, lon) = parse_lat_lon(v)?;
        Ok(Origin::LatLon(lat, lon))
    }
}

/// The parameters of a PROJ `+proj=tmerc` string.
pub fn parse_proj_tmerc(text: &str) -> Result<ProjectionSetting, String> {
    let mut proj = None;
    let (mut lat0, mut lon0, mut k0, mut x0, mut y0) = (0.0, 0.0, 1.0, 0.0, 0.0);
    for token in text.split_whitespace() {
        let t = token.trim_start_matches('+');
        let (key, value) = t.split_once('=').unwrap_or((t, ""));
        match key {
            "proj" => proj = Some(value.to_owned()),
            "lat_0" => lat0 = number(value, "+lat_0", 90.0)?,
            "lon_0" => lon0 = number(value, "+lon_0", 180.0)?,
            "k" | "k_0" => k0 = number(value, "+k", 10.0)?,
            "x_0" => x0 = number(value, "+x_0", 1e8)?,
            "y_0" => y0 = number(value, "+y_0", 1e8)?,
            "ellps" | "datum" if !matches!(value, "WGS84" | "GRS80") => {
                return Err(format!(
                    "{text:?}: only the WGS84 ellipsoid is supported, not {value}"
                ));
            }
            "towgs84" | "units" | "no_defs" | "ellps" | "datum" | "type" | "wktext" => {}
            other => return Err(format!("{text:?}: parameter +{other} is not supported")),
        }
    }
    match proj.as_deref() {
        Some("tmerc") => {}
        Some(p) => {
            return Err(format!(
                "{text:?}: projection +proj={p} is not supported (tmerc is)"
            ));
        }
        None => return Err(format!("{text:?} has no +proj=")),
    }
    if k0 <= 0.0 {
        return Err(format!("{text:?}: the scale +k must be positive"));
    }
    Ok(ProjectionSetting::Tmerc {
        lat0,
        lon0,
        k0,
        x0,
        y0,
    })
}

impl FromStr for ProjectionSetting {
    type Err = String;

    /// `auto`, `utm`, `utm:LAT,LON`, `tmerc:LAT,LON[,K]` (Autoware's TransverseMercator: the
    /// origin at (0, 0), K default 0.9996), `+proj=tmerc +lat_0=.. +lon_0=.. [+k=..]`
    /// (PROJ's meaning), `mgrs:GRID` (e.g. `mgrs:54SUE`) or `local`.
    fn from_str(v: &str) -> Result<Self, String> {
        let t = v.trim();
        if t.starts_with("+proj") || t.starts_with("proj=") {
            return parse_proj_tmerc(t);
        }
        let (kind, rest) = match t.split_once(':') {
            Some((k, r)) => (k.trim(), Some(r.trim())),
            None => (t, None),
        };
        match (kind.to_ascii_lowercase().as_str(), rest) {
            ("auto", None) => Ok(ProjectionSetting::Auto),
            ("utm", None) => Ok(ProjectionSetting::Utm(None)),
            ("utm", Some(o)) => Ok(ProjectionSetting::Utm(Some(parse_lat_lon(o)?))),
            ("tmerc", Some(p)) => {
                let parts: Vec<&str> = p.split(',').collect();
                let (lat0, lon0) = match parts.as_slice() {
                    [la, lo] | [la, lo, _] => (
                        number(la, "latitude", 90.0)?,
                        number(lo, "longitude", 180.0)?,
                    ),
                    _ => return Err(format!("expected tmerc:LAT,LON[,K], got {v:?}")),
                };
                let k0 = match parts.get(2) {
                    Some(k) => number(k, "scale factor", 10.0)?,
                    None => UTM_K0,
                };
                if k0 <= 0.0 {
                    return Err(format!("{v:?}: the scale factor must be positive"));
                }
                // The origin lands at (0, 0).
                Ok(ProjectionSetting::Tmerc {
                    lat0,
                    lon0,
                    k0,
                    x0: 0.0,
                    y0: 0.0,
                })
            }
            ("mgrs", Some(g)) => Ok(ProjectionSetting::Mgrs(g.parse()?)),
            ("local", None) => Ok(ProjectionSetting::Local),
            _ => Err(format!(
                "projection {v:?} is not one of auto, utm, utm:LAT,LON, tmerc:LAT,LON[,K], \
                 '+proj=tmerc +lat_0=.. +lon_0=..', mgrs:GRID, local"
            )),
        }
    }
}

impl fmt::Display for ProjectionSetting {
    /// The form [`FromStr`] reads back to the same value (numbers printed exactly).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProjectionSetting::Auto => f.write_str("auto"),
            ProjectionSetting::Utm(None) => f.write_str("utm"),
            ProjectionSetting::Utm(Some((lat, lon))) => write!(f, "utm:{lat},{lon}"),
            &ProjectionSetting::Tmerc {
                lat0,
                lon0,
                k0,
                x0,
                y0,
            } => write!(
                f,
                "+proj=tmerc +lat_0={lat0} +lon_0={lon0} +k={k0} +x_0={x0} +y_0={y0} +ellps=WGS84"
            ),
            ProjectionSetting::Mgrs(g) => write!(f, "mgrs:{g}"),
            ProjectionSetting::Local => f.write_str("local"),
        }
    }
}

/// The file Autoware keeps beside a map to state its projection.
pub const PROJECTOR_INFO_FILE: &str = "map_projector_info.yaml";

/// Reads Autoware's `map_projector_info.yaml` (the keys `projector_type`, `mgrs_grid`,
/// `map_origin.latitude`/`longitude` and `scale_factor`; others, such as `vertical_datum`,
/// do not move positions in the plane and are ignored). Only this flat form of YAML is read.
pub fn parse_projector_info(text: &str) -> Result<ProjectionSetting, String> {
    let mut top: Vec<(String, String)> = Vec::new();
    let mut origin: Vec<(String, String)> = Vec::new();
    let mut in_origin = false;
    for raw in text.lines() {
        let line = match raw.find('#') {
            Some(i) => &raw[..i],
            None => raw,
        };
        if line.trim().is_empty() || line.trim() == "---" {
            continue;
        }
        let indented = line.starts_with(' ') || line.starts_with('\t');
        let Some((key, value)) = line.trim().split_once(':') else {
            return Err(format!("line {:?} is not `key: value`", raw.trim()));
        };
        let value = value
            .trim()
            .trim_matches(|c| c == '"' || c == '\'')
            .to_owned();
        let key = key.trim().to_owned();
        if indented && in_origin {
            origin.push((key, value));
        } else {
            in_origin = key == "map_origin" && value.is_empty();
            top.push((key, value));
        }
    }
    let get = |list: &[(String, String)], k: &str| {
        list.iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.clone())
    };
    let lat_lon = || -> Result<(f64, f64), String> {
        match (get(&origin, "latitude"), get(&origin, "longitude")) {
            (Some(la), Some(lo)) => Ok((
                number(&la, "map_origin.latitude", 90.0)?,
                number(&lo, "map_origin.longitude", 180.0)?,
            )),
            _ => Err("needs map_origin with latitude and longitude".to_owned()),
        }
    };
    let kind = get(&top, "projector_type").ok_or("has no projector_type")?;
    match kind.as_str() {
        "Local" | "local" => Ok(ProjectionSetting::Local),
        "MGRS" => {
            let grid = get(&top, "mgrs_grid").ok_or("projector_type MGRS needs mgrs_grid")?;
            Ok(ProjectionSetting::Mgrs(grid.parse()?))
        }
        "LocalCartesianUTM" => Ok(ProjectionSetting::Utm(Some(lat_lon()?))),
        "TransverseMercator" => {
            let (lat0, lon0) = lat_lon()?;
            let k0 = match get(&top, "scale_factor") {
                Some(k) => number(&k, "scale_factor", 10.0)?,
                None => UTM_K0,
            };
            if k0 <= 0.0 {
                return Err("scale_factor must be positive".to_owned());
            }
            Ok(ProjectionSetting::Tmerc {
                lat0,
                lon0,
                k0,
                x0: 0.0,
                y0: 0.0,
            })
        }
        other => Err(format!(
            "projector_type {other} is not supported (Local, MGRS, LocalCartesianUTM and \
             TransverseMercator are; --projection overrides it)"
        )),
    }
}

/// Transverse Mercator on WGS84 about one meridian, by Krüger's series in n to sixth order
/// (Karney 2011, eqs. 7-11 and 35): x east of the meridian, y the scaled distance from the
/// equator along it.
#[derive(Debug, Clone, Copy)]
struct Tm {
    lon0: f64,
    /// k0 · A, the rectifying radius scaled.
    ka: f64,
    alpha: [f64; 6],
    e: f64,
}

impl Tm {
    fn new(lon0: f64, k0: f64) -> Self {
        let f = WGS84_F;
        let n = f / (2.0 - f);
        let (n2, n3) = (n * n, n * n * n);
        let (n4, n5, n6) = (n2 * n2, n2 * n3, n3 * n3);
        let a = WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
        let alpha = [
            n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0 + 41.0 * n4 / 180.0 - 127.0 * n5 / 288.0
                + 7891.0 * n6 / 37800.0,
            13.0 * n2 / 48.0 - 3.0 * n3 / 5.0 + 557.0 * n4 / 1440.0 + 281.0 * n5 / 630.0
                - 1_983_433.0 * n6 / 1_935_360.0,
            61.0 * n3 / 240.0 - 103.0 * n4 / 140.0
                + 15061.0 * n5 / 26880.0
                + 167_603.0 * n6 / 181_440.0,
            49561.0 * n4 / 161_280.0 - 179.0 * n5 / 168.0 + 6_601_661.0 * n6 / 7_257_600.0,
            34729.0 * n5 / 80640.0 - 3_418_889.0 * n6 / 1_995_840.0,
            212_378_941.0 * n6 / 319_334_400.0,
        ];
        Self {
            lon0,
            ka: k0 * a,
            alpha,
            e: (f * (2.0 - f)).sqrt(),
        }
    }

    fn forward(&self, lat_deg: f64, lon_deg: f64) -> DVec2 {
        let phi = lat_deg.to_radians();
        let mut dlon = lon_deg - self.lon0;
        dlon = (dlon + 540.0).rem_euclid(360.0) - 180.0;
        let lam = dlon.to_radians();
        // Conformal latitude.
        let s = phi.sin();
        let t = (s.atanh() - self.e * (self.e * s).atanh()).sinh();
        let xi_p = t.atan2(lam.cos());
        let eta_p = (lam.sin() / (1.0 + t * t).sqrt()).atanh();
        let (mut xi, mut eta) = (xi_p, eta_p);
        for (j, a) in self.alpha.iter().enumerate() {
            let k = 2.0 * (j as f64 + 1.0);
            xi += a * (k * xi_p).sin() * (k * eta_p).cosh();
            eta += a * (k * xi_p).cos() * (k * eta_p).sinh();
        }
        DVec2::new(self.ka * eta, self.ka * xi)
    }
}

/// A projector for one resolved [`Projection`].
#[derive(Debug, Clone)]
pub struct Projector {
    kind: Kind,
}

#[derive(Debug, Clone)]
enum Kind {
    Utm { zone: u8, origin: DVec2 },
    Tm { tm: Tm, offset: DVec2 },
    Local,
}

impl Default for Projector {
    /// The INTERACTION convention: UTM at lat/lon (0, 0).
    fn default() -> Self {
        Self::with_origin(0.0, 0.0)
    }
}

impl Projector {
    /// UTM at this origin (degrees); the UTM zone is the origin's.
    pub fn with_origin(lat0_deg: f64, lon0_deg: f64) -> Self {
        // The standard zone, with the Norway and Svalbard exceptions, as Lanelet2's projector.
        let zone =
            utm::lat_lon_to_zone_number(lat0_deg, lon0_deg.clamp(-180.0, 179.999_999)).clamp(1, 60);
        let origin = utm_local(zone, lat0_deg, lon0_deg);
        Self {
            kind: Kind::Utm { zone, origin },
        }
    }

    /// The projector of `p`. [`Projection::Local`] maps nothing: its positions are the
    /// nodes' own, and [`Self::forward`] gives NaN.
    pub fn new(p: &Projection) -> Self {
        let kind = match p {
            Projection::Utm { origin } => return Self::with_origin(origin.0, origin.1),
            &Projection::Tmerc {
                lat0,
                lon0,
                k0,
                x0,
                y0,
            } => {
                let tm = Tm::new(lon0, k0);
                Kind::Tm {
                    tm,
                    offset: DVec2::new(x0, y0) - tm.forward(lat0, lon0),
                }
            }
            Projection::Mgrs { grid } => {
                let central = grid.zone as f64 * 6.0 - 183.0;
                let tm = Tm::new(central, UTM_K0);
                // UTM's false easting, and its false northing in the southern bands.
                let false_northing = if grid.band < 'N' { 10_000_000.0 } else { 0.0 };
                Kind::Tm {
                    tm,
                    offset: DVec2::new(500_000.0, false_northing) - grid.corner(),
                }
            }
            Projection::Local => Kind::Local,
        };
        Self { kind }
    }

    /// Degrees -> local metres (x east, y north).
    pub fn forward(&self, lat_deg: f64, lon_deg: f64) -> DVec2 {
        match &self.kind {
            Kind::Utm { zone, origin } => utm_local(*zone, lat_deg, lon_deg) - *origin,
            Kind::Tm { tm, offset } => tm.forward(lat_deg, lon_deg) + *offset,
            Kind::Local => DVec2::NAN,
        }
    }

    /// Local metres -> degrees (lat, lon), by Newton iteration on [`Self::forward`] so the
    /// two directions agree to well below a millimetre.
    pub fn inverse(&self, p: DVec2) -> (f64, f64) {
        let (mut lat, mut lon) = self.start(p);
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

    /// Where [`Self::inverse`] starts its iteration for `p`.
    fn start(&self, p: DVec2) -> (f64, f64) {
        const M_PER_DEG: f64 = 111_319.49;
        match &self.kind {
            Kind::Utm { zone, origin } => {
                // Longitude whose easting equals the origin's, at the equator: good enough to
                // start.
                let mut lon = *zone as f64 * 6.0 - 183.0;
                for _ in 0..20 {
                    let e = utm_local(*zone, 0.0, lon).x - origin.x;
                    lon -= e / M_PER_DEG;
                }
                (p.y / M_PER_DEG, p.x / M_PER_DEG + lon)
            }
            Kind::Tm { tm, .. } => {
                let at0 = self.forward(0.0, tm.lon0);
                (
                    (p.y - at0.y) / M_PER_DEG,
                    tm.lon0 + (p.x - at0.x) / M_PER_DEG,
                )
            }
            Kind::Local => (0.0, 0.0),
        }
    }
}

/// Easting/northing in `zone`, without UTM's false easting and northing.
fn utm_local(zone: u8, lat_deg: f64, lon_deg: f64) -> DVec2 {
    let (northing, easting, _convergence) = utm::to_utm_wgs84(lat_deg, lon_deg, zone);
    // The crate adds the southern false northing from the point's own latitude (at 0 too).
    let false_northing = if lat_deg.to_radians() > 0.0 {
        0.0
    } else {
        10_000_000.0
    };
    DVec2::new(easting - 500_000.0, northing - false_northing)
}

#[cfg(test)]
mod tests;
