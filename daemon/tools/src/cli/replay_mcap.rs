//! `hatn replay --mcap`: publishes a recording's perception snapshots, bit for bit, into a
//! running hatnd and scores what it serves now against what the recording says was served
//! for the same snapshot: how far each agent's modes moved, and what else changed. A
//! regression check between two builds or two models; the same build and model give 0.
//! The snapshots keep their recorded stamps, so the hatnd should be freshly started (one that
//! ran before judges them by its old perception clock).

use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hatn_client::{Client, ClientConfig};
use hatn_types::AgentPrediction;
use hdrhistogram::Histogram;
use serde::Serialize;

use super::replay::{Percentiles, Rate};
use crate::recording::reader::{self, Recorded, RecordedFrame};

/// What the replay of a recording measured.
#[derive(Debug, Clone, Default, Serialize)]
pub struct McapReplayReport {
    pub recording: String,
    /// Snapshots published (all the recording holds).
    pub snapshots: u64,
    pub answered: u64,
    pub unanswered: u64,
    /// Frames in the recording.
    pub recorded_frames: usize,
    /// Answers compared with a recorded answer to the same snapshot.
    pub compared_frames: u64,
    /// Of those, answers whose every agent's prediction is bit for bit the recorded one.
    pub identical_frames: u64,
    pub agents_compared: u64,
    /// Agents in the recorded answer missing from the new one, and the other way round.
    pub agents_only_recorded: u64,
    pub agents_only_replayed: u64,
    /// Agents whose status bits, or number of modes, changed.
    pub status_changed: u64,
    pub mode_count_changed: u64,
    /// Modes compared (same agent, same mode index).
    pub modes_compared: u64,
    /// Largest distance between a recorded and a new predicted point, metres.
    pub max_displacement_m: f64,
    /// Mean over compared modes of the mean distance of their points, metres.
    pub mean_displacement_m: f64,
    pub max_probability_change: f64,
    pub max_sigma_change_m: f64,
    pub max_insertion_change: f64,
    pub latency: Percentiles,
    pub daemon_compute: Percentiles,
    pub wall_s: f64,
}

impl McapReplayReport {
    /// Whether hatnd served exactly what the recording holds.
    pub fn unchanged(&self) -> bool {
        self.unanswered == 0
            && self.compared_frames > 0
            && self.identical_frames == self.compared_frames
    }
}

fn same_agent_bits(a: &AgentPrediction, b: &AgentPrediction) -> bool {
    let f = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
    a.track_id == b.track_id
        && a.status == b.status
        && a.num_modes == b.num_modes
        && a.num_insertion == b.num_insertion
        && f(&a.insertion, &b.insertion)
        && a.goal_distance_m.to_bits() == b.goal_distance_m.to_bits()
        && a.source_stamp_ns == b.source_stamp_ns
        && a.modes.iter().zip(&b.modes).all(|(m, n)| {
            m.probability.to_bits() == n.probability.to_bits()
                && m.route_id == n.route_id
                && f(m.points.as_flattened(), n.points.as_flattened())
                && f(&m.sigma, &n.sigma)
        })
}

#[derive(Default)]
struct Diff {
    displacement_sum: f64,
}

fn compare(
    recorded: &RecordedFrame,
    now: &[AgentPrediction],
    r: &mut McapReplayReport,
    d: &mut Diff,
) {
    r.compared_frames += 1;
    let by_id: HashMap<u32, &AgentPrediction> = now.iter().map(|a| (a.track_id, a)).collect();
    let mut identical = recorded.agents.len() == now.len();
    for old in &recorded.agents {
        let Some(new) = by_id.get(&old.track_id) else {
            r.agents_only_recorded += 1;
            identical = false;
            continue;
        };
        r.agents_compared += 1;
        identical &= same_agent_bits(old, new);
        if old.status != new.status {
            r.status_changed += 1;
        }
        if old.num_modes != new.num_modes {
            r.mode_count_changed += 1;
        }
        for (p, q) in old.insertion().iter().zip(new.insertion()) {
            r.max_insertion_change = r.max_insertion_change.max((p - q).abs() as f64);
        }
        for (m, n) in old.modes().iter().zip(new.modes()) {
            r.modes_compared += 1;
            r.max_probability_change = r
                .max_probability_change
                .max((m.probability - n.probability).abs() as f64);
            let mut sum = 0.0;
            for (p, q) in m.points.iter().zip(&n.points) {
                let dist = ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64);
                r.max_displacement_m = r.max_displacement_m.max(dist);
                sum += dist;
            }
            d.displacement_sum += sum / m.points.len() as f64;
            for (s, t) in m.sigma.iter().zip(&n.sigma) {
                r.max_sigma_change_m = r.max_sigma_change_m.max((s - t).abs() as f64);
            }
        }
    }
    let old_ids: std::collections::HashSet<u32> =
        recorded.agents.iter().map(|a| a.track_id).collect();
    r.agents_only_replayed += now
        .iter()
        .filter(|a| !old_ids.contains(&a.track_id))
        .count() as u64;
    if identical {
        r.identical_frames += 1;
    }
}

/// The human-readable report.
pub fn text(r: &McapReplayReport, prefix: &str) -> String {
    let mut out = format!(
        "replay of {} ({} snapshots) to hatnd on prefix '{prefix}'\n",
        r.recording, r.snapshots
    );
    out += &format!(
        "  frames: {} answered, {} unanswered; {} compared with the {} recorded; {:.1} s\n",
        r.answered, r.unanswered, r.compared_frames, r.recorded_frames, r.wall_s
    );
    out += &format!(
        "  served modes moved: max {:.6} m, mean {:.6} m over {} modes of {} agents; {} of {} frames identical\n",
        r.max_displacement_m,
        r.mean_displacement_m,
        r.modes_compared,
        r.agents_compared,
        r.identical_frames,
        r.compared_frames
    );
    out += &format!(
        "  changed: {} statuses, {} mode counts, {} agents only recorded, {} only served now; largest change of a probability {:.6}, a sigma {:.6} m, an insertion probability {:.6}\n",
        r.status_changed,
        r.mode_count_changed,
        r.agents_only_recorded,
        r.agents_only_replayed,
        r.max_probability_change,
        r.max_sigma_change_m,
        r.max_insertion_change
    );
    let c = &r.daemon_compute;
    out += &format!(
        "  hatnd compute per frame (us): p50 {:.0}  p90 {:.0}  p99 {:.0}  max {:.0}",
        c.p50_us, c.p90_us, c.p99_us, c.max_us
    );
    out
}

fn histogram() -> anyhow::Result<Histogram<u64>> {
    Histogram::new_with_bounds(1, 60_000_000, 3).context("creating a latency histogram")
}

/// Give up after this many unanswered snapshots in a row.
const MAX_UNANSWERED_IN_A_ROW: u64 = 20;

/// Replays `path` into hatnd through `client`.
pub fn replay(
    client: &mut Client,
    rec: &Recorded,
    path: &Path,
    rate: Rate,
) -> anyhow::Result<McapReplayReport> {
    let start = Instant::now();
    let mut latency = histogram()?;
    let mut compute = histogram()?;
    let mut r = McapReplayReport {
        recording: path.display().to_string(),
        recorded_frames: rec.frames,
        ..Default::default()
    };
    let mut d = Diff::default();
    let mut pacer = super::replay::Pacer::new(rate);
    let mut unanswered_in_a_row = 0;
    for (snap, recorded) in rec.snapshots.iter().zip(&rec.answers) {
        pacer.wait();
        let sent = Instant::now();
        client
            .publish(snap)
            .context("publishing a perception snapshot")?;
        r.snapshots += 1;
        let deadline = sent + Duration::from_secs(2);
        let mut answered = false;
        while Instant::now() < deadline {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(frame) = client.wait_next(left)? else {
                break;
            };
            if frame.source_seq != snap.seq {
                continue;
            }
            answered = true;
            let _ = latency.record((sent.elapsed().as_micros() as u64).max(1));
            let _ = compute.record((frame.compute_ns / 1000).max(1));
            if let Some(old) = recorded {
                compare(old, frame.agents(), &mut r, &mut d);
            }
            break;
        }
        if answered {
            r.answered += 1;
            unanswered_in_a_row = 0;
        } else {
            r.unanswered += 1;
            unanswered_in_a_row += 1;
            if unanswered_in_a_row >= MAX_UNANSWERED_IN_A_ROW {
                bail!(
                    "hatnd on prefix '{}' stopped answering ({unanswered_in_a_row} snapshots in a row unanswered)",
                    client.config().prefix
                );
            }
        }
    }
    r.mean_displacement_m = d.displacement_sum / r.modes_compared.max(1) as f64;
    r.latency = Percentiles::of(&latency);
    r.daemon_compute = Percentiles::of(&compute);
    r.wall_s = start.elapsed().as_secs_f64();
    Ok(r)
}

/// `hatn replay --mcap FILE`.
pub fn run(
    path: &Path,
    prefix: &str,
    rate: Rate,
    connect_timeout: Duration,
    json: bool,
) -> anyhow::Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    // Read first: a bad file fails before hatnd is bothered.
    let rec = reader::read(path)?;
    let mut client = Client::connect(&ClientConfig {
        timeout: connect_timeout,
        ..ClientConfig::new(prefix)
    })?;
    let report = replay(&mut client, &rec, path, rate)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("writing JSON")?
        );
    } else {
        println!("{}", text(&report, prefix));
    }
    Ok(())
}
