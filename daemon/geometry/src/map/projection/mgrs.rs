//! The MGRS 100 km squares Autoware's projector info names a map's grid by.

use std::fmt;
use std::str::FromStr;

use glam::DVec2;

/// An MGRS 100 km square: zone, latitude band and the two letters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MgrsGrid {
    pub zone: u8,
    pub band: char,
    pub column: char,
    pub row: char,
}

/// Row letters of MGRS (the alphabet without I and O, A to V).
const MGRS_ROWS: &[u8] = b"ABCDEFGHJKLMNPQRSTUV";
/// Column letters by zone set ((zone - 1) mod 3), each starting at 100 km easting.
const MGRS_COLUMNS: [&[u8]; 3] = [b"ABCDEFGH", b"JKLMNPQR", b"STUVWXYZ"];
/// Latitude bands from 80° S, 8° each (X, the last, 12°).
const MGRS_BANDS: &[u8] = b"CDEFGHJKLMNPQRSTUVWX";

impl FromStr for MgrsGrid {
    type Err = String;

    /// `54SUE`: zone (1 to 60), band (C to X), column and row letters.
    fn from_str(v: &str) -> Result<Self, String> {
        let t = v.trim().to_ascii_uppercase();
        let digits = t.chars().take_while(char::is_ascii_digit).count();
        let bad = || {
            format!(
                "MGRS grid {v:?} is not a zone, a band and two letters (e.g. 54SUE, the 100 km \
                 square of Autoware's mgrs_grid)"
            )
        };
        let zone: u8 = t[..digits].parse().map_err(|_| bad())?;
        let letters: Vec<char> = t[digits..].chars().collect();
        if !(1..=60).contains(&zone) || letters.len() != 3 {
            return Err(bad());
        }
        let (band, column, row) = (letters[0], letters[1], letters[2]);
        let set = MGRS_COLUMNS[(zone as usize - 1) % 3];
        if !MGRS_BANDS.contains(&(band as u8))
            || !set.contains(&(column as u8))
            || !MGRS_ROWS.contains(&(row as u8))
        {
            return Err(bad());
        }
        Ok(MgrsGrid {
            zone,
            band,
            column,
            row,
        })
    }
}

impl fmt::Display for MgrsGrid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}{}{}", self.zone, self.band, self.column, self.row)
    }
}

impl MgrsGrid {
    /// The square's south-west corner as UTM easting and northing (false easting and, south
    /// of the equator, false northing included, as MGRS counts them).
    pub(super) fn corner(&self) -> DVec2 {
        let set = MGRS_COLUMNS[(self.zone as usize - 1) % 3];
        let col = set
            .iter()
            .position(|&c| c == self.column as u8)
            .unwrap_or(0);
        let easting = (col as f64 + 1.0) * 100_000.0;
        let row = MGRS_ROWS
            .iter()
            .position(|&c| c == self.row as u8)
            .unwrap_or(0);
        // Even zones start their rows five letters later (F at the equator).
        let shift = if self.zone.is_multiple_of(2) { 5 } else { 0 };
        let row_northing = ((row + 20 - shift) % 20) as f64 * 100_000.0;
        // The letters repeat every 2000 km: the band's latitudes say which repetition.
        let band = MGRS_BANDS
            .iter()
            .position(|&c| c == self.band as u8)
            .unwrap_or(0);
        let south = -80.0 + 8.0 * band as f64;
        let north = if self.band == 'X' { 84.0 } else { south + 8.0 };
        let central = self.zone as f64 * 6.0 - 183.0;
        let southern = self.band < 'N';
        let (lo, hi) = (
            utm_northing(south, central, self.zone, southern),
            utm_northing(north, central, self.zone, southern),
        );
        let mut best = (f64::INFINITY, row_northing);
        for k in 0..6 {
            let n = row_northing + 2_000_000.0 * k as f64;
            let centre = n + 50_000.0;
            let off = if centre < lo {
                lo - centre
            } else if centre > hi {
                centre - hi
            } else {
                0.0
            };
            if off < best.0 {
                best = (off, n);
            }
        }
        DVec2::new(easting, best.1)
    }
}

/// UTM northing in `zone`, with the false northing when `south` (as MGRS counts them there).
fn utm_northing(lat: f64, lon: f64, zone: u8, south: bool) -> f64 {
    let (n, _, _) = utm::to_utm_wgs84(lat, lon, zone);
    // The crate adds the southern false northing by the point's own latitude (at 0 too).
    let added = lat.to_radians() <= 0.0;
    match (south, added) {
        (true, false) => n + 10_000_000.0,
        (false, true) => n - 10_000_000.0,
        _ => n,
    }
}
