//! INTERACTION CSV reader.
//!
//! Two layouts, told apart by the header:
//! - recorded track files: `track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width`;
//!   one file is one [`Recording`].
//! - the INTERPRET release: the same columns after a leading `case_id`. Each case is an
//!   independent clip whose frame numbers restart at 1 and whose track ids restart per case, so
//!   each case becomes its own [`Recording`] (named `<stem>_case<case>`; putting several cases
//!   in one recording would make vehicles of different clips share frames), and its track ids
//!   become `case_id * 1000 + track_id` (see [`case_track_id`]) so they are unique in the file.
//!
//! Columns are found by name, so their order does not matter and unknown extra columns are
//! ignored. Pedestrian files, which lack `psi_rad,length,width` and use ids like `P12`, are
//! accepted: heading then comes from the velocity and the footprint is a 1 m square.
//!
//! Every malformed line is an error naming the file and the line; nothing panics. A track must
//! be contiguous in frames: a track with a missing frame is rejected (naming the line where it
//! resumes) rather than split, because a split would need new track ids and INTERACTION's
//! processed tracks never have gaps, so a gap means the file is broken.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use glam::DVec2;
use hatn_types::AgentKind;

use crate::data::{Recording, Track, TrackPoint};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("cannot read {path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {problem}")]
    Line {
        path: PathBuf,
        line: u64,
        problem: String,
    },
    #[error("{path}: {problem}")]
    File { path: PathBuf, problem: String },
}

/// What to keep while reading.
#[derive(Debug, Clone, Copy)]
pub struct ReadOptions {
    /// Keep only vehicles (cars, trucks, ...); the default.
    pub vehicles_only: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            vehicles_only: true,
        }
    }
}

/// Track ids of one case must stay below this in the `case_id` layout.
pub const CASE_TRACK_ID_LIMIT: u64 = 1000;

/// The track id used for `track` of `case` in the `case_id` layout: `case * 1000 + track`.
pub fn case_track_id(case: u32, track: u32) -> Option<u32> {
    if u64::from(track) >= CASE_TRACK_ID_LIMIT {
        return None;
    }
    let id = u64::from(case) * CASE_TRACK_ID_LIMIT + u64::from(track);
    u32::try_from(id).ok()
}

/// Reads one plain track file as one recording. A `case_id` file is accepted only if it holds
/// a single case; use [`read_file`] or [`read_recordings`] for files with many cases.
pub fn read_recording(path: &Path, opts: &ReadOptions) -> Result<Recording, DataError> {
    let mut recs = read_file(path, opts)?;
    match recs.len() {
        1 => Ok(recs.remove(0)),
        n => Err(DataError::File {
            path: path.to_path_buf(),
            problem: format!("holds {n} cases; read it with read_recordings"),
        }),
    }
}

/// Reads one file: one recording, or one per case in the `case_id` layout.
pub fn read_file(path: &Path, opts: &ReadOptions) -> Result<Vec<Recording>, DataError> {
    let file = std::fs::File::open(path).map_err(|e| DataError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    parse_csv(path, std::io::BufReader::new(file), opts)
}

/// Files, or directories whose `*.csv` files are read in name order (not recursively).
/// A directory without CSV files is an error, and so is an empty list.
pub fn read_recordings(paths: &[PathBuf], opts: &ReadOptions) -> Result<Vec<Recording>, DataError> {
    let files = expand_paths(paths)?;
    let mut out = Vec::new();
    for f in &files {
        out.extend(read_file(f, opts)?);
    }
    Ok(out)
}

/// The CSV files `paths` name: files as given, directories replaced by their `*.csv` files in
/// name order.
pub fn expand_paths(paths: &[PathBuf]) -> Result<Vec<PathBuf>, DataError> {
    if paths.is_empty() {
        return Err(DataError::File {
            path: PathBuf::new(),
            problem: "no track files given".into(),
        });
    }
    let mut files = Vec::new();
    for p in paths {
        let io_err = |e| DataError::Io {
            path: p.clone(),
            source: e,
        };
        let meta = std::fs::metadata(p).map_err(io_err)?;
        if !meta.is_dir() {
            files.push(p.clone());
            continue;
        }
        let mut found = Vec::new();
        for entry in std::fs::read_dir(p).map_err(io_err)? {
            let entry = entry.map_err(io_err)?;
            let path = entry.path();
            let is_csv = path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
            if is_csv && path.is_file() {
                found.push(path);
            }
        }
        if found.is_empty() {
            return Err(DataError::File {
                path: p.clone(),
                problem: "directory holds no .csv track files".into(),
            });
        }
        found.sort();
        files.extend(found);
    }
    Ok(files)
}

/// Where each known column sits in a row.
#[derive(Debug, Clone, Copy)]
struct Columns {
    case_id: Option<usize>,
    track_id: usize,
    frame_id: usize,
    timestamp_ms: usize,
    agent_type: usize,
    x: usize,
    y: usize,
    vx: usize,
    vy: usize,
    psi_rad: Option<usize>,
    length: Option<usize>,
    width: Option<usize>,
    count: usize,
}

impl Columns {
    fn from_header(names: &[&str]) -> Result<Self, String> {
        let find = |name: &str| names.iter().position(|n| n.eq_ignore_ascii_case(name));
        let need = |name: &str| {
            find(name).ok_or_else(|| {
                format!(
                    "header lacks column `{name}` (found `{}`); expected \
                     [case_id,]track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width",
                    names.join(",")
                )
            })
        };
        let cols = Self {
            case_id: find("case_id"),
            track_id: need("track_id")?,
            frame_id: need("frame_id")?,
            timestamp_ms: need("timestamp_ms")?,
            agent_type: need("agent_type")?,
            x: need("x")?,
            y: need("y")?,
            vx: need("vx")?,
            vy: need("vy")?,
            psi_rad: find("psi_rad"),
            length: find("length"),
            width: find("width"),
            count: names.len(),
        };
        let sizes = [cols.psi_rad, cols.length, cols.width];
        if sizes.iter().any(Option::is_some) && sizes.iter().any(Option::is_none) {
            return Err("header has some but not all of `psi_rad,length,width`".into());
        }
        Ok(cols)
    }
}

/// One parsed row, before grouping into tracks.
#[derive(Debug, Clone, Copy)]
struct Row {
    line: u64,
    case: Option<u32>,
    track: u32,
    kind: AgentKind,
    length: f64,
    width: f64,
    point: TrackPoint,
}

/// Footprint of agents whose file has no size columns (pedestrians, bicycles).
const DEFAULT_SIZE_M: f64 = 1.0;

/// Parses INTERACTION CSV text; `path` names the source in errors and in the recordings.
pub fn parse_csv(
    path: &Path,
    input: impl Read,
    opts: &ReadOptions,
) -> Result<Vec<Recording>, DataError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(input);
    let line_err = |line: u64, problem: String| DataError::Line {
        path: path.to_path_buf(),
        line,
        problem,
    };
    let csv_err = |e: csv::Error| {
        let line = e.position().map_or(0, |p| p.line());
        match e.into_kind() {
            csv::ErrorKind::Io(source) => DataError::Io {
                path: path.to_path_buf(),
                source,
            },
            other => line_err(line, format!("{other:?}")),
        }
    };

    let mut records = reader.byte_records();
    let header = match records.next() {
        None => {
            return Err(DataError::File {
                path: path.to_path_buf(),
                problem: "empty file: no header line".into(),
            });
        }
        Some(r) => r.map_err(csv_err)?,
    };
    let header_line = header.position().map_or(1, |p| p.line());
    let names: Vec<&str> = header
        .iter()
        .map(|f| std::str::from_utf8(f).unwrap_or(""))
        .collect();
    let cols = Columns::from_header(&names).map_err(|p| line_err(header_line, p))?;

    let mut rows = Vec::new();
    for rec in records {
        let rec = rec.map_err(csv_err)?;
        let line = rec.position().map_or(0, |p| p.line());
        let row = parse_row(&rec, &cols).map_err(|p| line_err(line, p))?;
        rows.push(Row { line, ..row });
    }
    assemble(path, rows, opts)
}

fn field<'a>(rec: &'a csv::ByteRecord, i: usize, name: &str) -> Result<&'a str, String> {
    let raw = rec.get(i).ok_or_else(|| format!("missing `{name}`"))?;
    std::str::from_utf8(raw).map_err(|_| format!("`{name}` is not valid UTF-8"))
}

fn float(rec: &csv::ByteRecord, i: usize, name: &str) -> Result<f64, String> {
    let s = field(rec, i, name)?;
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{name}` is not a number: {s:?}"))?;
    if !v.is_finite() {
        return Err(format!("`{name}` is not finite: {s:?}"));
    }
    Ok(v)
}

/// An integer, also accepted when written as a float with no fraction (`12.0`), as some
/// exports of the `case_id` layout do.
fn integer(rec: &csv::ByteRecord, i: usize, name: &str) -> Result<i64, String> {
    let s = field(rec, i, name)?;
    if let Ok(v) = s.parse::<i64>() {
        return Ok(v);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 => Ok(v as i64),
        _ => Err(format!("`{name}` is not an integer: {s:?}")),
    }
}

fn non_negative_u32(v: i64, name: &str) -> Result<u32, String> {
    u32::try_from(v).map_err(|_| format!("`{name}` {v} is out of range 0..=4294967295"))
}

fn parse_row(rec: &csv::ByteRecord, cols: &Columns) -> Result<Row, String> {
    if rec.len() != cols.count {
        return Err(format!(
            "expected {} fields as in the header, found {}",
            cols.count,
            rec.len()
        ));
    }
    let type_str = field(rec, cols.agent_type, "agent_type")?;
    let kind = AgentKind::from_interaction(type_str);
    if kind == AgentKind::Unknown {
        return Err(format!("unknown agent_type {type_str:?}"));
    }
    let track = {
        let s = field(rec, cols.track_id, "track_id")?;
        // Pedestrian files number their tracks P1, P2, ...
        let digits = match s.strip_prefix(['P', 'p']) {
            Some(rest) if !kind.is_vehicle() => rest,
            _ => s,
        };
        let v: i64 = digits
            .parse()
            .map_err(|_| format!("`track_id` is not an integer: {s:?}"))?;
        non_negative_u32(v, "track_id")?
    };
    let case = match cols.case_id {
        Some(i) => Some(non_negative_u32(integer(rec, i, "case_id")?, "case_id")?),
        None => None,
    };
    let frame = integer(rec, cols.frame_id, "frame_id")?;
    let timestamp_ms = integer(rec, cols.timestamp_ms, "timestamp_ms")?;
    let pos = DVec2::new(float(rec, cols.x, "x")?, float(rec, cols.y, "y")?);
    let vel = DVec2::new(float(rec, cols.vx, "vx")?, float(rec, cols.vy, "vy")?);
    let (yaw, length, width) = match (cols.psi_rad, cols.length, cols.width) {
        (Some(p), Some(l), Some(w)) => (
            float(rec, p, "psi_rad")?,
            float(rec, l, "length")?,
            float(rec, w, "width")?,
        ),
        _ => (vel.y.atan2(vel.x), DEFAULT_SIZE_M, DEFAULT_SIZE_M),
    };
    if length <= 0.0 || width <= 0.0 {
        return Err(format!(
            "footprint must be positive, found length {length} width {width}"
        ));
    }
    Ok(Row {
        line: 0,
        case,
        track,
        kind,
        length,
        width,
        point: TrackPoint {
            frame,
            timestamp_ms,
            pos,
            vel,
            yaw,
        },
    })
}

/// Groups rows into tracks (and cases into recordings), checking each track's frames.
fn assemble(path: &Path, rows: Vec<Row>, opts: &ReadOptions) -> Result<Vec<Recording>, DataError> {
    let line_err = |line: u64, problem: String| DataError::Line {
        path: path.to_path_buf(),
        line,
        problem,
    };
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".to_owned());
    let case_layout = rows.first().is_some_and(|r| r.case.is_some());

    // case -> track id -> rows; BTreeMaps give cases and tracks in id order.
    let mut cases: BTreeMap<u32, BTreeMap<u32, Vec<Row>>> = BTreeMap::new();
    for row in rows {
        let id = match row.case {
            Some(case) => case_track_id(case, row.track).ok_or_else(|| {
                line_err(
                    row.line,
                    format!(
                        "track_id {} of case {case}: the case_id layout needs track ids below \
                         {CASE_TRACK_ID_LIMIT} and case_id * {CASE_TRACK_ID_LIMIT} + track_id \
                         to fit in 32 bits",
                        row.track
                    ),
                )
            })?,
            None => row.track,
        };
        cases
            .entry(row.case.unwrap_or(0))
            .or_default()
            .entry(id)
            .or_default()
            .push(row);
    }
    if cases.is_empty() {
        cases.insert(0, BTreeMap::new());
    }

    let mut out = Vec::with_capacity(cases.len());
    for (case, tracks_rows) in cases {
        let mut tracks = Vec::with_capacity(tracks_rows.len());
        for (id, mut rows) in tracks_rows {
            // Stable sort: equal frames keep file order, so the duplicate named is the later line.
            rows.sort_by_key(|r| r.point.frame);
            let first = rows[0];
            for pair in rows.windows(2) {
                let (a, b) = (pair[0], pair[1]);
                if b.point.frame == a.point.frame {
                    return Err(line_err(
                        b.line.max(a.line),
                        format!(
                            "track {} has frame {} twice (also on line {})",
                            b.track,
                            b.point.frame,
                            b.line.min(a.line)
                        ),
                    ));
                }
                if b.point.frame != a.point.frame + 1 {
                    return Err(line_err(
                        b.line,
                        format!(
                            "track {} jumps from frame {} to frame {}: tracks must be \
                             contiguous in frames",
                            b.track, a.point.frame, b.point.frame
                        ),
                    ));
                }
                if b.kind != first.kind {
                    return Err(line_err(
                        b.line,
                        format!(
                            "track {} changes agent_type from {:?} to {:?}",
                            b.track, first.kind, b.kind
                        ),
                    ));
                }
            }
            if opts.vehicles_only && !first.kind.is_vehicle() {
                continue;
            }
            tracks.push(Track {
                id,
                kind: first.kind,
                // INTERACTION keeps a track's footprint constant; the first row stands for all.
                length: first.length,
                width: first.width,
                points: rows.iter().map(|r| r.point).collect(),
            });
        }
        out.push(Recording {
            name: if case_layout {
                format!("{stem}_case{case}")
            } else {
                stem.clone()
            },
            path: path.to_path_buf(),
            tracks,
        });
    }
    Ok(out)
}
