//! `hatn replay`: publishes a recording frame by frame to a running hatnd as live perception,
//! through the real client, and scores what comes back: online ADE/FDE at 0.3 s and 3 s on the
//! samples `hatn eval` uses (every assigned vehicle window, stride 10), scoring the most
//! probable mode (and, as extra information, the best of the served modes), the same offline
//! baselines on the same samples beside it (`hatn eval`'s `cv`, and with a map its `path_cv`,
//! which is what a hatnd with the map serves), and the latency the client sees.

use std::collections::HashMap;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use glam::DVec2;
use hatn_client::{Client, ClientConfig};
use hatn_types::{T_F, status};
use hdrhistogram::Histogram;
use serde::Serialize;

use hatn_core::baselines::constant_velocity_observed;
use hatn_core::data::windows::DEFAULT_STRIDE;
use hatn_core::data::{ReadOptions, Recording, Window, read_recordings, windows};
use hatn_core::eval::learned::ModelColumn;
use hatn_core::eval::learned::{AdaptationScores, score_adaptation};
use hatn_core::eval::{
    ErrorAccumulator, ErrorSummary, EvalAccumulator, EvalConfig, Method, assign_recording,
    evaluate_recording_with, future,
};
use hatn_core::kinematics::path_follow::{DEFAULT_LATERAL, Motion, primary_trajectory};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::MekfConfig;
use hatn_core::map::Map;
use hatn_core::scene::Routing;
use hatn_core::scene::motion::velocity;
use hatn_core::scene::routes::{RouteInference, RouteMode, RouteTrail, observations};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// Lanelet2 map (.osm) of the recording (decides the scored samples, as in `hatn eval`).
    #[arg(long, required_unless_present = "mcap")]
    pub map: Option<PathBuf>,
    /// Projection of the map: auto (the map's own statement, else UTM as INTERACTION), utm,
    /// utm:LAT,LON, tmerc:LAT,LON[,K], '+proj=tmerc ...', mgrs:GRID or local, as hatnd's
    /// --projection.
    #[arg(long, value_parser = crate::cli::parse_projection, value_name = "PROJECTION")]
    pub projection: Option<hatn_core::map::ProjectionSetting>,
    /// INTERACTION recordings (.csv files, or directories of them, in name order), replayed one
    /// after another; files with several cases are replayed case after case.
    #[arg(long, num_args = 1.., required_unless_present = "mcap")]
    pub tracks: Vec<PathBuf>,
    /// Instead of --map/--tracks: an MCAP recording (`hatn record`), whose snapshots are
    /// published as recorded and whose frames the new answers are compared with.
    #[arg(long, conflicts_with_all = ["map", "tracks", "model"])]
    pub mcap: Option<PathBuf>,
    /// Model directory hatnd serves: scored offline beside it (`hatn eval --model DIR
    /// --route inferred` on the same samples), so the two can be compared.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// With --model: hatnd adapts online (`hatnd --adapt` with these `--mekf-*` settings), so
    /// score `hatn eval --adapt --route inferred`'s `hatn_adapted` offline beside it.
    #[arg(long, requires = "model")]
    pub adapt: bool,
    #[command(flatten)]
    pub mekf: crate::cli::MekfArgs,
    /// Frames per second to publish (10 is real time), or `max` to go as fast as hatnd answers.
    #[arg(long, default_value = "10")]
    pub rate: Rate,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Service prefix of the running hatnd.
    #[arg(long, default_value = hatn_types::service::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Seconds to wait for hatnd to answer the connection.
    #[arg(long, default_value_t = 10.0)]
    pub connect_timeout_s: f64,
}

/// How fast to publish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    Hz(f64),
    Max,
}

impl FromStr for Rate {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("max") {
            return Ok(Rate::Max);
        }
        match s.parse::<f64>() {
            Ok(hz) if hz.is_finite() && hz > 0.0 && hz <= 10_000.0 => Ok(Rate::Hz(hz)),
            _ => Err(format!("'{s}' is neither a rate in Hz (e.g. 10) nor 'max'")),
        }
    }
}

/// Latency percentiles, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

impl Percentiles {
    pub(crate) fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50_us: h.value_at_quantile(0.5) as f64,
            p90_us: h.value_at_quantile(0.9) as f64,
            p99_us: h.value_at_quantile(0.99) as f64,
            max_us: h.max() as f64,
            mean_us: h.mean(),
        }
    }
}

/// What a replay measured.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    pub map: Option<String>,
    pub recordings: Vec<String>,
    /// Distinct vehicles published.
    pub vehicles: usize,
    /// Snapshots published (one per recording frame).
    pub frames: u64,
    /// Frames hatnd answered.
    pub answered: u64,
    /// Snapshots hatnd did not answer in time.
    pub unanswered: u64,
    /// Answers the client judged stale.
    pub stale: u64,
    /// Frames with more vehicles than a snapshot holds (the rest were not published).
    pub truncated: u64,
    /// Windows scored (the `hatn eval` sample set).
    pub samples: usize,
    /// Windows whose vehicle had no usable prediction in the answer.
    pub missing_predictions: usize,
    /// Predictions by the learned model / along inferred routes (path_cv) / by the kinematic
    /// fallback, over scored samples.
    pub model_predictions: usize,
    pub route_predictions: usize,
    pub fallback_predictions: usize,
    /// Errors of what hatnd served: its most probable mode.
    pub online: Option<ErrorSummary>,
    /// The same, taking for each sample the served mode closest to the truth (minADE over at
    /// most `MAX_MODES` modes; extra information, not comparable with single-mode numbers).
    pub online_best_of_modes: Option<ErrorSummary>,
    /// Mean number of modes served per scored sample.
    pub mean_modes: f64,
    /// Constant velocity computed here on the same samples (`hatn eval`'s "cv").
    pub offline_cv: Option<ErrorSummary>,
    /// With a map, `hatn eval`'s "path_cv" on the same samples (what hatnd serves with the map).
    pub offline_path_cv: Option<ErrorSummary>,
    /// With `--model`, `hatn eval --route inferred`'s "hatn" on the same samples.
    pub offline_hatn: Option<ErrorSummary>,
    /// With `--adapt`, `hatn eval --adapt --route inferred`'s "hatn_adapted": the samples the
    /// model serves (those `online_model` scores).
    pub offline_hatn_adapted: Option<ErrorSummary>,
    /// What hatnd served on the samples it served by the model.
    pub online_model: Option<ErrorSummary>,
    /// Round trip as the client sees it: publish to the answering frame in hand.
    pub latency: Percentiles,
    /// hatnd's own time from receiving a snapshot to publishing its frame.
    pub daemon_compute: Percentiles,
    pub wall_s: f64,
    /// Daemon restarts seen during the replay.
    pub daemon_restarts: u64,
}

/// One answered frame, kept for a picture.
#[derive(Debug, Clone)]
pub struct KeptFrame {
    pub recording: usize,
    pub frame: i64,
    /// (track id, most probable predicted positions).
    pub predictions: Vec<(u32, Vec<DVec2>)>,
}

/// Knobs of [`replay`].
#[derive(Debug, Clone, Copy)]
pub struct ReplayOptions {
    pub rate: Rate,
    /// How long to wait for each answer.
    pub answer_timeout: Duration,
    /// Keep the answered frame with the most predicted vehicles.
    pub keep_busiest: bool,
}

/// Silence between two recordings: longer than hatnd takes to forget a track (`forget_after_s`,
/// 2 s by default), so the previous clip's tracks are gone, and short enough (with the
/// rounding to whole seconds, under 4 s) that hatnd's clock follows the jump at once
/// (`max_forward_jump_s`, 5 s) rather than refusing the next clip's first snapshots.
const GAP_BETWEEN_RECORDINGS_NS: u64 = 2_500_000_000;
const FRAME_NS: u64 = 100_000_000;

/// Where a recording's clock starts: frame `f` is stamped `offset + f` × 100 ms, the offset a
/// whole number of seconds, so that the first tick of each second falls on the frames that are
/// multiples of 10, the frames `hatn eval` keeps evidence at (`learned::fallback`); the first
/// frame no earlier than `earliest_ns`.
/// Publishes at `--rate`: sleeps until the next snapshot is due (never, at `max`).
pub(crate) struct Pacer {
    period: Option<Duration>,
    next: Instant,
}

impl Pacer {
    pub(crate) fn new(rate: Rate) -> Self {
        Self {
            period: match rate {
                Rate::Hz(hz) => Some(Duration::from_secs_f64(1.0 / hz)),
                Rate::Max => None,
            },
            next: Instant::now(),
        }
    }

    pub(crate) fn wait(&mut self) {
        if let Some(p) = self.period {
            let now = Instant::now();
            if self.next > now {
                std::thread::sleep(self.next - now);
            }
            self.next = self.next.max(now) + p;
        }
    }
}

pub fn recording_offset_ns(first_frame: i64, earliest_ns: i64) -> i64 {
    const SECOND_NS: i64 = 1_000_000_000;
    let needed = earliest_ns - first_frame * FRAME_NS as i64;
    needed.div_euclid(SECOND_NS) * SECOND_NS
        + if needed.rem_euclid(SECOND_NS) > 0 {
            SECOND_NS
        } else {
            0
        }
}
/// Give up after this many unanswered snapshots in a row.
const MAX_UNANSWERED_IN_A_ROW: u64 = 20;

fn histogram() -> anyhow::Result<Histogram<u64>> {
    Histogram::new_with_bounds(1, 60_000_000, 3).context("creating a latency histogram")
}

/// Publishes every frame of `recs` through `client` and scores the answers.
pub fn replay(
    client: &mut Client,
    map: Option<&Map>,
    recs: &[Recording],
    opts: &ReplayOptions,
) -> anyhow::Result<(ReplayReport, Option<KeptFrame>)> {
    let start = Instant::now();
    let mut latency = histogram()?;
    let mut compute = histogram()?;
    let mut online = ErrorAccumulator::default();
    let mut online_best = ErrorAccumulator::default();
    let mut online_model = ErrorAccumulator::default();
    let mut offline = ErrorAccumulator::default();
    let mut offline_path = ErrorAccumulator::default();
    let mut route_scratch = RouteInference::default();
    let mut modes_served = 0usize;
    let restarts_before = client.stats().daemon_restarts;
    let mut report = ReplayReport {
        map: map.map(|m| m.name.clone()),
        recordings: recs.iter().map(|r| r.name.clone()).collect(),
        vehicles: recs.iter().map(|r| r.tracks.len()).sum(),
        frames: 0,
        answered: 0,
        unanswered: 0,
        stale: 0,
        truncated: 0,
        samples: 0,
        missing_predictions: 0,
        model_predictions: 0,
        route_predictions: 0,
        fallback_predictions: 0,
        online: None,
        online_best_of_modes: None,
        mean_modes: 0.0,
        offline_cv: None,
        offline_path_cv: None,
        offline_hatn: None,
        offline_hatn_adapted: None,
        online_model: None,
        latency: Percentiles::default(),
        daemon_compute: Percentiles::default(),
        wall_s: 0.0,
        daemon_restarts: 0,
    };
    let mut kept: Option<KeptFrame> = None;
    let mut seq = 0u64;
    // The next recording's first stamp may not come before this.
    let mut earliest_ns = FRAME_NS as i64;
    let mut unanswered_in_a_row = 0u64;
    let mut pacer = Pacer::new(opts.rate);

    for (ri, rec) in recs.iter().enumerate() {
        let scored = scored_windows(map, rec);
        let (first, last) = (rec.first_frame(), rec.last_frame());
        let offset_ns = recording_offset_ns(first, earliest_ns);
        for f in first..=last {
            seq += 1;
            let stamp = (offset_ns + f * FRAME_NS as i64) as u64;
            pacer.wait();
            let sent = Instant::now();
            {
                let mut snap = client
                    .loan_snapshot(seq, stamp)
                    .context("loaning a perception snapshot")?;
                let mut full = false;
                for (ti, p) in rec.at_frame(f) {
                    let t = &rec.tracks[ti];
                    full |= !snap.push(t.agent_state(p));
                }
                report.truncated += full as u64;
                snap.send().context("publishing a perception snapshot")?;
            }
            report.frames += 1;

            let deadline = sent + opts.answer_timeout;
            let mut answered = false;
            while Instant::now() < deadline {
                let left = deadline.saturating_duration_since(Instant::now());
                let Some(frame) = client.wait_next(left)? else {
                    break;
                };
                if frame.source_seq != seq {
                    continue;
                }
                answered = true;
                let _ = latency.record((sent.elapsed().as_micros() as u64).max(1));
                let _ = compute.record((frame.compute_ns / 1000).max(1));
                report.answered += 1;
                if !frame.is_fresh() {
                    report.stale += 1;
                }
                let predicted = frame.agents().iter().filter(|a| a.is_predicted()).count();
                if opts.keep_busiest
                    && kept
                        .as_ref()
                        .is_none_or(|k| predicted > k.predictions.len())
                {
                    kept = Some(KeptFrame {
                        recording: ri,
                        frame: f,
                        predictions: frame
                            .agents()
                            .iter()
                            .filter(|a| a.is_predicted())
                            .map(|a| {
                                let pts = a.modes()[0].points.iter();
                                (
                                    a.track_id,
                                    pts.map(|p| DVec2::new(p[0] as f64, p[1] as f64)).collect(),
                                )
                            })
                            .collect(),
                    });
                }
                for w in scored.get(&f).into_iter().flatten() {
                    let track = &rec.tracks[w.track];
                    let Some(truth) = future(track, *w) else {
                        continue;
                    };
                    report.samples += 1;
                    let cv = constant_velocity_observed(track, w.current);
                    offline.add(&cv, &truth);
                    if let Some(map) = map {
                        let p = primary_trajectory(
                            map,
                            &observations(track, w.current),
                            &RouteTrail::of_track(track, w.current),
                            Motion {
                                pos: track.points[w.current].pos,
                                vel: velocity(track, w.current),
                            },
                            DEFAULT_LATERAL,
                            &mut route_scratch,
                        );
                        offline_path.add(&p.unwrap_or(cv), &truth);
                    }
                    match frame.get(track.id).filter(|a| a.is_predicted()) {
                        Some(a) => {
                            if a.status & status::MODEL != 0 {
                                report.model_predictions += 1;
                            } else if a.status & status::KINEMATIC_FALLBACK != 0 {
                                report.fallback_predictions += 1;
                            } else if a.status & status::ROUTE_INFERRED != 0 {
                                report.route_predictions += 1;
                            }
                            let trajectories = a.modes().iter().map(|m| {
                                let pred: [DVec2; T_F] = std::array::from_fn(|k| {
                                    DVec2::new(m.points[k][0] as f64, m.points[k][1] as f64)
                                });
                                pred
                            });
                            let mut best: Option<([DVec2; T_F], f64)> = None;
                            for (i, pred) in trajectories.enumerate() {
                                if i == 0 {
                                    online.add(&pred, &truth);
                                    if a.status & status::MODEL != 0 {
                                        online_model.add(&pred, &truth);
                                    }
                                }
                                modes_served += 1;
                                let ade = pred
                                    .iter()
                                    .zip(&truth)
                                    .map(|(p, q)| p.distance(*q))
                                    .sum::<f64>();
                                if best.is_none_or(|(_, b)| ade < b) {
                                    best = Some((pred, ade));
                                }
                            }
                            if let Some((pred, _)) = best {
                                online_best.add(&pred, &truth);
                            }
                        }
                        None => report.missing_predictions += 1,
                    }
                }
                break;
            }
            if answered {
                unanswered_in_a_row = 0;
            } else {
                report.unanswered += 1;
                unanswered_in_a_row += 1;
                if unanswered_in_a_row >= MAX_UNANSWERED_IN_A_ROW {
                    bail!(
                        "hatnd on prefix '{}' stopped answering ({} snapshots in a row unanswered)",
                        client.config().prefix,
                        unanswered_in_a_row
                    );
                }
            }
        }
        earliest_ns = offset_ns + last * FRAME_NS as i64 + GAP_BETWEEN_RECORDINGS_NS as i64;
    }
    report.online = (online.samples() > 0).then(|| online.summary());
    report.online_best_of_modes = (online_best.samples() > 0).then(|| online_best.summary());
    report.online_model = (online_model.samples() > 0).then(|| online_model.summary());
    report.mean_modes = modes_served as f64 / online.samples().max(1) as f64;
    report.offline_cv = (offline.samples() > 0).then(|| offline.summary());
    report.offline_path_cv = (offline_path.samples() > 0).then(|| offline_path.summary());
    report.latency = Percentiles::of(&latency);
    report.daemon_compute = Percentiles::of(&compute);
    report.wall_s = start.elapsed().as_secs_f64();
    report.daemon_restarts = client.stats().daemon_restarts - restarts_before;
    Ok((report, kept))
}

/// The windows `hatn eval` scores, by current frame: vehicles with T_H + T_F frames at the
/// protocol's stride, restricted to those with an offline path assignment when a map is given.
fn scored_windows(map: Option<&Map>, rec: &Recording) -> HashMap<i64, Vec<Window>> {
    let assigned = map.map(|m| assign_recording(m, rec));
    let mut by_frame: HashMap<i64, Vec<Window>> = HashMap::new();
    for w in windows(rec, DEFAULT_STRIDE) {
        if let Some(a) = &assigned
            && a.get(w.track).is_none_or(|x| x.is_none())
        {
            continue;
        }
        by_frame.entry(w.frame(rec)).or_default().push(w);
    }
    by_frame
}

fn row(name: &str, s: Option<&ErrorSummary>) -> String {
    match s {
        Some(s) => format!(
            "  {name:<20} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
            s.ade_0_3s, s.fde_0_3s, s.ade_3s, s.fde_3s
        ),
        None => format!("  {name:<20} {:>8} {:>8} {:>8} {:>8}", "-", "-", "-", "-"),
    }
}

/// The human-readable report.
pub fn text(r: &ReplayReport, prefix: &str) -> String {
    let mut out = format!(
        "replay of {} ({} vehicles{}) to hatnd on prefix '{prefix}'\n",
        r.recordings.join(", "),
        r.vehicles,
        r.map
            .as_ref()
            .map(|m| format!(", map {m}"))
            .unwrap_or_default()
    );
    out += &format!(
        "  frames: {} published, {} answered, {} unanswered, {} stale, {} truncated; {:.1} s\n",
        r.frames, r.answered, r.unanswered, r.stale, r.truncated, r.wall_s
    );
    out += &format!(
        "  samples: {} scored ({} served by the model, {} along inferred routes, {} by the kinematic fallback, {} without prediction); {:.2} modes per prediction\n",
        r.samples,
        r.model_predictions,
        r.route_predictions,
        r.fallback_predictions,
        r.missing_predictions,
        r.mean_modes
    );
    out += &format!(
        "  {:<20} {:>8} {:>8} {:>8} {:>8}\n",
        "error (m)", "ADE0.3s", "FDE0.3s", "ADE3s", "FDE3s"
    );
    out += &row("online (hatnd)", r.online.as_ref());
    out += "\n";
    out += &row("best of modes", r.online_best_of_modes.as_ref());
    out += "\n";
    out += &row("offline CV", r.offline_cv.as_ref());
    out += "\n";
    if r.offline_path_cv.is_some() {
        out += &row("offline path_cv", r.offline_path_cv.as_ref());
        out += "\n";
    }
    if r.offline_hatn_adapted.is_some() {
        out += &row("online, model only", r.online_model.as_ref());
        out += "\n";
        out += &row("offline hatn_adapted", r.offline_hatn_adapted.as_ref());
        out += "\n";
    }
    if r.offline_hatn.is_some() {
        out += &row("offline hatn", r.offline_hatn.as_ref());
        out += "\n";
    }
    let l = &r.latency;
    out += &format!(
        "  latency seen by the client (us): p50 {:.0}  p90 {:.0}  p99 {:.0}  max {:.0}\n",
        l.p50_us, l.p90_us, l.p99_us, l.max_us
    );
    let c = &r.daemon_compute;
    out += &format!(
        "  hatnd compute per frame (us):    p50 {:.0}  p90 {:.0}  p99 {:.0}  max {:.0}",
        c.p50_us, c.p90_us, c.p99_us, c.max_us
    );
    out
}

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    if !(args.connect_timeout_s.is_finite() && args.connect_timeout_s > 0.0) {
        bail!("--connect-timeout-s must be a positive number of seconds");
    }
    if let Some(mcap) = &args.mcap {
        return super::replay_mcap::run(
            mcap,
            &args.prefix,
            args.rate,
            Duration::from_secs_f64(args.connect_timeout_s),
            args.json,
        );
    }
    let (Some(map_path), false) = (&args.map, args.tracks.is_empty()) else {
        bail!("--map and --tracks (or --mcap) name what to replay");
    };
    let tracks = &args.tracks;
    let model = match &args.model {
        Some(dir) => Some(
            LearnedModel::load(dir)
                .with_context(|| format!("loading --model {}", dir.display()))?,
        ),
        None => None,
    };
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let map = Map::load_with(map_path, args.projection.clone().unwrap_or_default())
        .with_context(|| format!("loading map {}", map_path.display()))?;
    // Scored as hatnd receives them (f32 on the wire), so that the offline runs below see the
    // same inputs as hatnd and any difference is the daemon's.
    let recs: Vec<Recording> = read_recordings(tracks, &ReadOptions::default())
        .context("reading --tracks")?
        .iter()
        .map(Recording::as_sent)
        .collect();
    if recs.iter().all(|r| r.tracks.is_empty()) {
        bail!("--tracks has no vehicle tracks");
    }
    let mut client = Client::connect(&ClientConfig {
        timeout: Duration::from_secs_f64(args.connect_timeout_s),
        ..ClientConfig::new(args.prefix.clone())
    })?;
    let (mut report, _) = replay(
        &mut client,
        Some(&map),
        &recs,
        &ReplayOptions {
            rate: args.rate,
            answer_timeout: Duration::from_secs(2),
            keep_busiest: false,
        },
    )?;
    if let Some(model) = &model {
        report.offline_hatn = Some(offline_hatn(&map, &recs, model)?);
        if args.adapt {
            let mekf = args.mekf.config()?;
            report.offline_hatn_adapted = Some(offline_hatn_adapted(&map, &recs, model, mekf)?);
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("writing JSON")?
        );
    } else {
        println!("{}", text(&report, &args.prefix));
    }
    Ok(())
}

/// `hatn eval --model --route inferred`'s "hatn" column on `recs`: what hatnd should have served.
pub fn offline_hatn(
    map: &Map,
    recs: &[Recording],
    model: &LearnedModel,
) -> anyhow::Result<ErrorSummary> {
    let cfg = EvalConfig {
        stride: DEFAULT_STRIDE,
        route: RouteMode::Inferred,
        ..EvalConfig::default()
    };
    let mut acc = EvalAccumulator::with_methods(false, true);
    // One column through every recording, as one hatnd serves them in turn.
    let mut column = ModelColumn::new(model);
    for rec in recs {
        let assigned = assign_recording(map, rec);
        let mut routing = Routing::inferred(map, rec);
        evaluate_recording_with(
            &mut routing,
            &assigned,
            None,
            Some(&mut column),
            &cfg,
            &mut acc,
        )
        .with_context(|| format!("scoring the model on {}", rec.name))?;
    }
    let i = Method::ALL
        .iter()
        .position(|&m| m == Method::Hatn)
        .context("the hatn column")?;
    acc.errors[i]
        .as_ref()
        .map(|e| e.summary())
        .context("no hatn samples")
}

/// `hatn eval --adapt --route inferred`'s "hatn_adapted" on `recs`: what hatnd adapting with
/// `mekf` should have served.
pub fn offline_hatn_adapted(
    map: &Map,
    recs: &[Recording],
    model: &LearnedModel,
    mekf: MekfConfig,
) -> anyhow::Result<ErrorSummary> {
    let scores = offline_adaptation(map, recs, model, mekf, DEFAULT_STRIDE, false);
    anyhow::ensure!(scores.adapted.samples() > 0, "no hatn_adapted samples");
    Ok(scores.adapted.summary())
}

/// `hatn eval --adapt --route inferred` of `recs` in turn (one fallback weight through all, as
/// one hatnd serves them), windows `stride` frames apart; with `keep_trajectories`, every
/// scored window's adapted trajectory kept.
pub fn offline_adaptation(
    map: &Map,
    recs: &[Recording],
    model: &LearnedModel,
    mekf: MekfConfig,
    stride: usize,
    keep_trajectories: bool,
) -> AdaptationScores {
    let mut scores = AdaptationScores {
        keep_trajectories,
        ..AdaptationScores::default()
    };
    for rec in recs {
        let assigned = assign_recording(map, rec);
        let mut routing = Routing::inferred(map, rec);
        score_adaptation(
            &mut routing,
            &assigned,
            model,
            &EvalConfig::default().scene,
            mekf,
            stride,
            &mut scores,
        );
    }
    scores
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_parses() {
        assert_eq!("max".parse::<Rate>(), Ok(Rate::Max));
        assert_eq!("10".parse::<Rate>(), Ok(Rate::Hz(10.0)));
        assert!("0".parse::<Rate>().is_err());
        assert!("fast".parse::<Rate>().is_err());
    }
}
