//! hatnd settings: defaults, overridden by a TOML file, overridden by the command line.
//!
//! One struct serves both the file and the command line, so every key of `hatnd.toml` is also
//! a flag (`forget_after_s` <-> `--forget-after-s`) and `hatnd --help` documents both. The log
//! filter has one more layer: `RUST_LOG`, when set, wins over the file's `log` (and `--log`
//! over both), so `RUST_LOG=debug hatnd --config ...` is heard.
//!
//! [`ServiceConfig::to_toml`] writes a resolved configuration back as a file of settings that
//! resolves to the same configuration (`hatnd --check` prints it).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use serde::{Deserialize, Serialize};

use hatn_engine::{EngineConfig, Limits};
use hatn_geometry::map::{Origin, ProjectionSetting};
use hatn_learned::adapt::MekfConfig;

/// Every setting, all optional: unset means "take it from the next layer".
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    /// Service prefix: services are PREFIX/perception, PREFIX/predictions, PREFIX/heartbeat
    /// [default: hatn]
    #[arg(long)]
    pub prefix: Option<String>,
    /// Lanelet2 map (.osm) for route inference; without it every agent gets the kinematic
    /// fallback
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Projection origin of the map, LAT,LON in degrees, as Lanelet2's UtmProjector takes it
    /// (the same as --projection utm:LAT,LON)
    /// [default: the map's own; lat/lon (0, 0) for maps drawn around it, as INTERACTION's]
    #[arg(long, value_name = "LAT,LON")]
    pub origin: Option<String>,
    /// How the map's lat/lon become the metres perception sends and hatnd serves: auto (the
    /// map's map_projector_info.yaml, local_x/local_y tags, tmerc header or origin, else UTM
    /// as INTERACTION), utm, utm:LAT,LON, tmerc:LAT,LON[,K] (Autoware's TransverseMercator),
    /// '+proj=tmerc +lat_0=.. +lon_0=.. [+k=..]', mgrs:GRID (e.g. mgrs:54SUE) or local
    /// [default: auto]
    #[arg(long, value_name = "PROJECTION")]
    pub projection: Option<String>,
    /// Directory of a trained model (`hatn train --out`, needs --map): SGN and EDN for every
    /// vehicle with T_H steps of history; without it hatnd serves constant speed along inferred
    /// paths (constant velocity without --map)
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// With --model: adapt each vehicle's EDN output layer online from its own recent errors
    /// (MEKF) [default: false]
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub adapt: Option<bool>,
    /// MEKF initial parameter covariance P0 = p0 · I [default: 0.01]
    #[arg(long)]
    pub mekf_p0: Option<f32>,
    /// MEKF forgetting factor λ, in (0, 1] [default: 0.999999]
    #[arg(long)]
    pub mekf_lambda: Option<f32>,
    /// MEKF measurement noise R = σ_r · I, m² [default: 0.00001]
    #[arg(long)]
    pub mekf_sigma_r: Option<f32>,
    /// MEKF process noise Q = σ_q · I [default: 0.00001]
    #[arg(long)]
    pub mekf_sigma_q: Option<f32>,
    /// Steps τ of each MEKF correction, 1 to 10 [default: 2]
    #[arg(long)]
    pub mekf_tau: Option<usize>,
    /// Decoding steps that use the adapted layer, tau to 30 (the trained layer decodes the
    /// rest) [default: 3]
    #[arg(long)]
    pub mekf_horizon: Option<usize>,
    /// Linearise each MEKF correction at the current parameters (re-predict the past) rather
    /// than at those of the prediction [default: true]
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub mekf_relinearize: Option<bool>,
    /// Heartbeat period while idle, milliseconds (a heartbeat also follows every frame)
    /// [default: 100]
    #[arg(long)]
    pub heartbeat_ms: Option<u64>,
    /// Longest sleep between looks at the perception input when no wake-up arrives,
    /// milliseconds [default: 20]
    #[arg(long)]
    pub poll_ms: Option<u64>,
    /// How often dead clients' shared-memory ports are cleaned up, seconds [default: 2]
    #[arg(long)]
    pub cleanup_every_s: Option<f64>,
    /// Notify readers when a frame is near (event id `frame_event::SOON`, sent while the
    /// tick's last vehicles are predicted), so planners that wait for it stay awake for the
    /// frame; readers that ignore event ids are woken twice per frame [default: true]
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub announce_frames: Option<bool>,
    /// Stay runnable (polling, yielding the CPU) from this long before the next snapshot is
    /// due until this long after, so a snapshot on time is taken without a wake-up; due: the
    /// last one's arrival plus the median of the last 8 periods. At most an eighth of the
    /// period on each side; 0 sleeps until notified, milliseconds [default: 1]
    #[arg(long)]
    pub spin_for_input_ms: Option<f64>,
    /// Compute threads for the tick, 1 or 2 [default: 2]
    #[arg(long)]
    pub threads: Option<usize>,
    /// Below this many agents a tick stays on one thread [default: 32; 2 with --model]
    #[arg(long)]
    pub parallel_min_agents: Option<usize>,
    /// Track slots kept (at least 128) [default: 256]
    #[arg(long)]
    pub max_tracks: Option<usize>,
    /// Forget a track unseen for this long, seconds [default: 2]
    #[arg(long)]
    pub forget_after_s: Option<f64>,
    /// A snapshot stamped more than this after the last accepted one is rejected unless the
    /// next ones confirm the jump (a corrupt stamp costs one snapshot), seconds [default: 5]
    #[arg(long)]
    pub max_forward_jump_s: Option<f64>,
    /// Snapshots in a row on another clock (stamps going backwards, or past
    /// max_forward_jump_s) before the perception clock is taken as reset and followed
    /// (histories cleared) [default: 3]
    #[arg(long)]
    pub clock_reset_after: Option<u32>,
    /// Reject agents faster than this, m/s [default: 90]
    #[arg(long)]
    pub max_speed_mps: Option<f32>,
    /// Reject agents farther than this from the map origin in x or y, metres [default: 1e6]
    #[arg(long)]
    pub max_abs_coord_m: Option<f32>,
    /// Reject agents longer or wider than this, metres [default: 50]
    #[arg(long)]
    pub max_size_m: Option<f32>,
    /// Largest acceleration believed of a track between two snapshots, m/s² [default: 12]
    #[arg(long)]
    pub max_accel_mps2: Option<f32>,
    /// A track whose new position is farther than this (plus what max_accel_mps2 allows)
    /// from its own constant-velocity motion restarts as a new object, metres [default: 2]
    #[arg(long)]
    pub max_jump_m: Option<f32>,
    /// Log filter (tracing EnvFilter syntax, e.g. `info` or `hatn=debug`; debug shows per-stage
    /// timings); RUST_LOG, when set, wins over the file's `log`, and this flag over both
    /// [default: info]
    #[arg(long)]
    pub log: Option<String>,
}

impl Settings {
    /// Reads a TOML file of settings.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        Self::from_toml(&text).with_context(|| format!("bad config {}", path.display()))
    }

    pub fn from_toml(text: &str) -> anyhow::Result<Self> {
        // toml's messages span several lines (position, source excerpt, problem); join the
        // position, the problem and the offending source line into one.
        toml::from_str(text).map_err(|e| {
            let msg = e.to_string();
            let mut lines = msg.lines().map(str::trim).filter(|l| !l.is_empty());
            let position = lines.next().unwrap_or("invalid TOML").to_owned();
            let rest: Vec<&str> = lines.collect();
            let source = rest
                .iter()
                .filter_map(|l| {
                    l.split_once(" | ")
                        .filter(|(n, _)| n.trim().parse::<u32>().is_ok())
                })
                .map(|(_, src)| src.trim())
                .next();
            let problem = rest.iter().rev().find(|l| !l.contains('|')).copied();
            let mut one = position;
            if let Some(p) = problem {
                one.push_str(": ");
                one.push_str(p);
            }
            if let Some(src) = source {
                one.push_str(&format!(" (in `{src}`)"));
            }
            anyhow::anyhow!(one)
        })
    }

    /// The layer `RUST_LOG` makes (its value, `std::env::var_os("RUST_LOG")`): the log filter
    /// when it is set and not empty, nothing else.
    pub fn from_rust_log(value: Option<std::ffi::OsString>) -> anyhow::Result<Self> {
        let log = match value {
            None => None,
            Some(v) if v.is_empty() => None,
            Some(v) => Some(
                v.into_string()
                    .map_err(|v| anyhow::anyhow!("RUST_LOG = {v:?} is not UTF-8"))?,
            ),
        };
        Ok(Settings {
            log,
            ..Settings::default()
        })
    }

    /// `self` where set, else `lower`.
    pub fn over(self, lower: Settings) -> Settings {
        Settings {
            prefix: self.prefix.or(lower.prefix),
            map: self.map.or(lower.map),
            origin: self.origin.or(lower.origin),
            projection: self.projection.or(lower.projection),
            model: self.model.or(lower.model),
            adapt: self.adapt.or(lower.adapt),
            mekf_p0: self.mekf_p0.or(lower.mekf_p0),
            mekf_lambda: self.mekf_lambda.or(lower.mekf_lambda),
            mekf_sigma_r: self.mekf_sigma_r.or(lower.mekf_sigma_r),
            mekf_sigma_q: self.mekf_sigma_q.or(lower.mekf_sigma_q),
            mekf_tau: self.mekf_tau.or(lower.mekf_tau),
            mekf_horizon: self.mekf_horizon.or(lower.mekf_horizon),
            mekf_relinearize: self.mekf_relinearize.or(lower.mekf_relinearize),
            heartbeat_ms: self.heartbeat_ms.or(lower.heartbeat_ms),
            poll_ms: self.poll_ms.or(lower.poll_ms),
            cleanup_every_s: self.cleanup_every_s.or(lower.cleanup_every_s),
            announce_frames: self.announce_frames.or(lower.announce_frames),
            spin_for_input_ms: self.spin_for_input_ms.or(lower.spin_for_input_ms),
            threads: self.threads.or(lower.threads),
            parallel_min_agents: self.parallel_min_agents.or(lower.parallel_min_agents),
            max_tracks: self.max_tracks.or(lower.max_tracks),
            forget_after_s: self.forget_after_s.or(lower.forget_after_s),
            max_forward_jump_s: self.max_forward_jump_s.or(lower.max_forward_jump_s),
            clock_reset_after: self.clock_reset_after.or(lower.clock_reset_after),
            max_speed_mps: self.max_speed_mps.or(lower.max_speed_mps),
            max_abs_coord_m: self.max_abs_coord_m.or(lower.max_abs_coord_m),
            max_size_m: self.max_size_m.or(lower.max_size_m),
            max_accel_mps2: self.max_accel_mps2.or(lower.max_accel_mps2),
            max_jump_m: self.max_jump_m.or(lower.max_jump_m),
            log: self.log.or(lower.log),
        }
    }
}

/// The log filter when nothing sets one.
pub const DEFAULT_LOG: &str = "info";

/// Resolved, checked settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceConfig {
    pub prefix: String,
    pub map: Option<PathBuf>,
    /// How the map is projected (`--origin LAT,LON` is `utm:LAT,LON`).
    pub projection: ProjectionSetting,
    pub model: Option<PathBuf>,
    /// Online adaptation of the model's vehicles, when on.
    pub adapt: Option<MekfConfig>,
    pub heartbeat_ms: u64,
    pub poll_ms: u64,
    pub cleanup_every_s: f64,
    /// Whether frames are announced (`frame_event::SOON`) before they are published.
    pub announce_frames: bool,
    /// How long before and after the next snapshot is due hatnd polls for it (`spin_for_input_ms`).
    pub spin_for_input: Duration,
    /// The tracing filter (`info` unless set).
    pub log: Option<String>,
    pub engine: EngineConfig,
}

impl ServiceConfig {
    /// Fills unset values with defaults and checks ranges; errors name the setting.
    pub fn resolve(s: Settings) -> anyhow::Result<Self> {
        let d = EngineConfig::default();
        let limits = Limits::default();
        let has_model = s.model.is_some();
        let m = MekfConfig::default();
        let mekf = MekfConfig {
            p0: s.mekf_p0.unwrap_or(m.p0),
            lambda: s.mekf_lambda.unwrap_or(m.lambda),
            sigma_r: s.mekf_sigma_r.unwrap_or(m.sigma_r),
            sigma_q: s.mekf_sigma_q.unwrap_or(m.sigma_q),
            tau: s.mekf_tau.unwrap_or(m.tau),
            horizon: s.mekf_horizon.unwrap_or(m.horizon),
            relinearize: s.mekf_relinearize.unwrap_or(m.relinearize),
        };
        let adapt = s.adapt.unwrap_or(false);
        anyhow::ensure!(
            !adapt || has_model,
            "adapt = true needs a model (--model) to adapt"
        );
        if adapt {
            mekf.validate()?;
        }
        let cfg = ServiceConfig {
            prefix: s
                .prefix
                .unwrap_or_else(|| hatn_types::service::DEFAULT_PREFIX.to_owned()),
            map: s.map,
            projection: match (&s.origin, &s.projection) {
                (Some(_), Some(_)) => anyhow::bail!(
                    "origin and projection are both set: give the origin inside the projection \
                     (projection = \"utm:LAT,LON\")"
                ),
                (Some(o), None) => o
                    .parse::<Origin>()
                    .map_err(|e| anyhow::anyhow!("origin: {e}"))?
                    .into(),
                (None, Some(p)) => p
                    .parse::<ProjectionSetting>()
                    .map_err(|e| anyhow::anyhow!("projection: {e}"))?,
                (None, None) => ProjectionSetting::Auto,
            },
            model: s.model,
            adapt: adapt.then_some(mekf),
            heartbeat_ms: s.heartbeat_ms.unwrap_or(100),
            poll_ms: s.poll_ms.unwrap_or(20),
            cleanup_every_s: s.cleanup_every_s.unwrap_or(2.0),
            announce_frames: s.announce_frames.unwrap_or(true),
            spin_for_input: {
                let ms = s.spin_for_input_ms.unwrap_or(1.0);
                anyhow::ensure!(
                    ms.is_finite() && (0.0..=1000.0).contains(&ms),
                    "spin_for_input_ms = {ms} must be between 0 and 1000"
                );
                // Whole nanoseconds, so that `to_toml`'s milliseconds give it back exactly.
                Duration::from_nanos((ms * 1e6).round() as u64)
            },
            log: Some(s.log.unwrap_or_else(|| DEFAULT_LOG.to_owned())),
            engine: EngineConfig {
                max_tracks: s.max_tracks.unwrap_or(d.max_tracks),
                forget_after_s: s.forget_after_s.unwrap_or(d.forget_after_s),
                threads: s.threads.unwrap_or(d.threads),
                // The learned model costs hundreds of microseconds a vehicle: split from two.
                parallel_min_agents: s.parallel_min_agents.unwrap_or(if has_model {
                    2
                } else {
                    d.parallel_min_agents
                }),
                max_forward_jump_s: s.max_forward_jump_s.unwrap_or(d.max_forward_jump_s),
                clock_reset_after: s.clock_reset_after.unwrap_or(d.clock_reset_after),
                limits: Limits {
                    max_abs_coord_m: s.max_abs_coord_m.unwrap_or(limits.max_abs_coord_m),
                    max_speed_mps: s.max_speed_mps.unwrap_or(limits.max_speed_mps),
                    max_size_m: s.max_size_m.unwrap_or(limits.max_size_m),
                    max_accel_mps2: s.max_accel_mps2.unwrap_or(limits.max_accel_mps2),
                    max_jump_m: s.max_jump_m.unwrap_or(limits.max_jump_m),
                },
            },
        };
        cfg.check()?;
        Ok(cfg)
    }

    /// The settings that resolve to this configuration, every value set (map, model, origin
    /// only when given).
    pub fn to_settings(&self) -> Settings {
        let e = &self.engine;
        let mekf = self.adapt;
        Settings {
            prefix: Some(self.prefix.clone()),
            map: self.map.clone(),
            origin: None,
            projection: (self.projection != ProjectionSetting::Auto)
                .then(|| self.projection.to_string()),
            model: self.model.clone(),
            adapt: self.model.is_some().then_some(mekf.is_some()),
            mekf_p0: mekf.map(|m| m.p0),
            mekf_lambda: mekf.map(|m| m.lambda),
            mekf_sigma_r: mekf.map(|m| m.sigma_r),
            mekf_sigma_q: mekf.map(|m| m.sigma_q),
            mekf_tau: mekf.map(|m| m.tau),
            mekf_horizon: mekf.map(|m| m.horizon),
            mekf_relinearize: mekf.map(|m| m.relinearize),
            heartbeat_ms: Some(self.heartbeat_ms),
            poll_ms: Some(self.poll_ms),
            cleanup_every_s: Some(self.cleanup_every_s),
            announce_frames: Some(self.announce_frames),
            spin_for_input_ms: Some(self.spin_for_input.as_nanos() as f64 / 1e6),
            threads: Some(e.threads),
            parallel_min_agents: Some(e.parallel_min_agents),
            max_tracks: Some(e.max_tracks),
            forget_after_s: Some(e.forget_after_s),
            max_forward_jump_s: Some(e.max_forward_jump_s),
            clock_reset_after: Some(e.clock_reset_after),
            max_speed_mps: Some(e.limits.max_speed_mps),
            max_abs_coord_m: Some(e.limits.max_abs_coord_m),
            max_size_m: Some(e.limits.max_size_m),
            max_accel_mps2: Some(e.limits.max_accel_mps2),
            max_jump_m: Some(e.limits.max_jump_m),
            log: self.log.clone(),
        }
    }

    /// This configuration as a `hatnd.toml` that resolves to it again.
    pub fn to_toml(&self) -> anyhow::Result<String> {
        let body = toml::to_string(&self.to_settings())
            .context("the configuration cannot be written as TOML (a path that is not UTF-8?)")?;
        Ok(format!(
            "# hatnd configuration as resolved from the defaults, the --config file, RUST_LOG \
             and the flags.\n{body}"
        ))
    }

    fn check(&self) -> anyhow::Result<()> {
        let p = &self.prefix;
        let prefix_ok = !p.is_empty()
            && p.chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '/' | '.'));
        anyhow::ensure!(
            prefix_ok,
            "prefix '{p}' is invalid (use letters, digits, '-', '_', '.' and '/')"
        );
        for leaf in [
            hatn_types::service::PERCEPTION,
            hatn_types::service::PREDICTIONS,
            hatn_types::service::HEARTBEAT,
        ] {
            crate::ports::name(p, leaf).with_context(|| format!("prefix '{p}'"))?;
        }
        if let Some(f) = &self.log {
            tracing_subscriber::EnvFilter::builder()
                .parse(f)
                .map_err(|e| anyhow::anyhow!("log = '{f}' is not a tracing filter: {e}"))?;
        }
        anyhow::ensure!(
            (1..=60_000).contains(&self.heartbeat_ms),
            "heartbeat_ms = {} is out of range 1..=60000",
            self.heartbeat_ms
        );
        anyhow::ensure!(
            (1..=1000).contains(&self.poll_ms),
            "poll_ms = {} is out of range 1..=1000",
            self.poll_ms
        );
        anyhow::ensure!(
            self.cleanup_every_s.is_finite() && self.cleanup_every_s > 0.0,
            "cleanup_every_s = {} must be a positive number",
            self.cleanup_every_s
        );
        let e = &self.engine;
        anyhow::ensure!(
            (1..=2).contains(&e.threads),
            "threads = {} must be 1 or 2",
            e.threads
        );
        anyhow::ensure!(
            (hatn_types::MAX_AGENTS..=1_000_000).contains(&e.max_tracks),
            "max_tracks = {} must be at least {}",
            e.max_tracks,
            hatn_types::MAX_AGENTS
        );
        anyhow::ensure!(
            e.forget_after_s.is_finite() && e.forget_after_s > 0.0,
            "forget_after_s = {} must be a positive number",
            e.forget_after_s
        );
        anyhow::ensure!(
            e.max_forward_jump_s.is_finite() && e.max_forward_jump_s > 0.0,
            "max_forward_jump_s = {} must be a positive number",
            e.max_forward_jump_s
        );
        anyhow::ensure!(
            e.clock_reset_after >= 1,
            "clock_reset_after must be at least 1"
        );
        for (name, v) in [
            ("max_speed_mps", e.limits.max_speed_mps),
            ("max_abs_coord_m", e.limits.max_abs_coord_m),
            ("max_size_m", e.limits.max_size_m),
            ("max_accel_mps2", e.limits.max_accel_mps2),
            ("max_jump_m", e.limits.max_jump_m),
        ] {
            anyhow::ensure!(
                v.is_finite() && v > 0.0,
                "{name} = {v} must be a positive number"
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_then_cli_override_defaults() {
        let file = Settings::from_toml("prefix = \"from-file\"\nthreads = 1\nheartbeat_ms = 50\n")
            .unwrap();
        let cli = Settings {
            threads: Some(2),
            ..Settings::default()
        };
        let c = ServiceConfig::resolve(cli.over(file)).unwrap();
        assert_eq!(c.prefix, "from-file");
        assert_eq!(c.engine.threads, 2);
        assert_eq!(c.heartbeat_ms, 50);
        assert_eq!(c.poll_ms, 20);
    }

    #[test]
    fn bad_values_give_one_line() {
        let e = Settings::from_toml("threads = \"two\"")
            .unwrap_err()
            .to_string();
        assert!(!e.contains('\n'), "{e}");
        let e = Settings::from_toml("thread = 2").unwrap_err().to_string();
        assert!(e.contains("thread"), "{e}");
        let e = ServiceConfig::resolve(Settings {
            threads: Some(3),
            ..Settings::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("threads"), "{e}");
    }

    #[test]
    fn the_origin_is_a_setting() {
        let c = ServiceConfig::resolve(Settings::from_toml("origin = \"48.137, 11.575\"").unwrap())
            .unwrap();
        assert_eq!(c.projection, ProjectionSetting::Utm(Some((48.137, 11.575))));
        assert_eq!(
            ServiceConfig::resolve(Settings::default())
                .unwrap()
                .projection,
            ProjectionSetting::Auto
        );
        let c = ServiceConfig::resolve(Settings::from_toml("projection = \"mgrs:54SUE\"").unwrap())
            .unwrap();
        assert_eq!(c.projection.to_string(), "mgrs:54SUE");
        for bad in [
            "projection = \"mercator\"",
            "projection = \"local\"\norigin = \"1,2\"",
        ] {
            let e = ServiceConfig::resolve(Settings::from_toml(bad).unwrap()).unwrap_err();
            assert!(
                format!("{e:#}").contains("projection") && !format!("{e:#}").contains('\n'),
                "{e:#}"
            );
        }
        let e = ServiceConfig::resolve(Settings {
            origin: Some("north".into()),
            ..Settings::default()
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("origin"), "{e:#}");
    }

    #[test]
    fn adaptation_is_off_by_default_and_checked_when_on() {
        let c = ServiceConfig::resolve(Settings::default()).unwrap();
        assert_eq!(c.adapt, None);
        let model = Some(PathBuf::from("/models/m"));
        let c = ServiceConfig::resolve(
            Settings::from_toml("adapt = true\nmekf_tau = 3\nmekf_horizon = 5\n")
                .unwrap()
                .over(Settings {
                    model: model.clone(),
                    ..Settings::default()
                }),
        )
        .unwrap();
        let mekf = c.adapt.expect("adapting");
        assert_eq!((mekf.tau, mekf.horizon), (3, 5));
        assert_eq!(mekf.sigma_r, MekfConfig::default().sigma_r);
        for (toml, word) in [
            ("adapt = true\n", "model"),
            ("adapt = true\nmekf_tau = 0\n", "tau"),
            ("adapt = true\nmekf_lambda = 1.5\n", "lambda"),
            ("adapt = true\nmekf_tau = 4\nmekf_horizon = 3\n", "horizon"),
        ] {
            let mut s = Settings::from_toml(toml).unwrap();
            if word != "model" {
                s.model = model.clone();
            }
            let e = ServiceConfig::resolve(s).unwrap_err().to_string();
            assert!(e.contains(word) && !e.contains('\n'), "{toml}: {e}");
        }
    }

    /// `resolve(print(resolve(x))) == resolve(x)`, and printing is stable.
    fn round_trips(settings: Settings) {
        let first = ServiceConfig::resolve(settings).unwrap();
        let printed = first.to_toml().unwrap();
        let again = ServiceConfig::resolve(Settings::from_toml(&printed).unwrap())
            .unwrap_or_else(|e| panic!("{e:#}\n{printed}"));
        assert_eq!(again, first, "{printed}");
        assert_eq!(again.to_toml().unwrap(), printed);
    }

    #[test]
    fn the_printed_configuration_resolves_to_itself() {
        round_trips(Settings::default());
        round_trips(Settings::from_toml(include_str!("../deploy/hatnd.toml")).unwrap());
        round_trips(
            Settings::from_toml(
                "prefix = \"a/b.c\"\nmap = \"/maps/x y.osm\"\nmodel = \"rel/model\"\n\
                 origin = \"48.1371234567, -11.5750000001\"\nadapt = true\nmekf_p0 = 0.0123\n\
                 mekf_lambda = 0.9999\nmekf_sigma_r = 1e-5\nmekf_sigma_q = 0.3\nmekf_tau = 3\n\
                 mekf_horizon = 7\nmekf_relinearize = false\nheartbeat_ms = 7\npoll_ms = 3\n\
                 cleanup_every_s = 0.30000000000000004\nannounce_frames = false\n\
                 spin_for_input_ms = 0.123456789\nthreads = 1\nmax_tracks = 999\n\
                 forget_after_s = 1.1\nmax_forward_jump_s = 0.7\nclock_reset_after = 9\n\
                 max_speed_mps = 33.3\nmax_abs_coord_m = 12345.678\nmax_size_m = 0.1\n\
                 max_accel_mps2 = 1e-3\nmax_jump_m = 3.3\nlog = \"hatnd=debug,warn\"\n",
            )
            .unwrap(),
        );
        // With a model but no adaptation: adapt = false, the filter's settings left out.
        let c = ServiceConfig::resolve(Settings {
            model: Some("m".into()),
            ..Settings::default()
        })
        .unwrap();
        let printed = c.to_toml().unwrap();
        assert!(printed.contains("adapt = false"), "{printed}");
        assert!(!printed.contains("mekf_"), "{printed}");
        round_trips(Settings {
            model: Some("m".into()),
            ..Settings::default()
        });
    }

    #[test]
    fn rust_log_wins_over_the_file_and_the_flag_over_both() {
        let file = Settings::from_toml("log = \"info\"\nthreads = 1\n").unwrap();
        let log = |cli: Settings, env: Option<&str>| {
            let env = Settings::from_rust_log(env.map(Into::into)).unwrap();
            ServiceConfig::resolve(cli.over(env).over(file.clone()))
                .unwrap()
                .log
                .unwrap()
        };
        assert_eq!(log(Settings::default(), None), "info");
        assert_eq!(log(Settings::default(), Some("")), "info");
        assert_eq!(log(Settings::default(), Some("hatnd=debug")), "hatnd=debug");
        let cli = Settings {
            log: Some("warn".into()),
            ..Settings::default()
        };
        assert_eq!(log(cli, Some("debug")), "warn");
        // Nothing else comes from RUST_LOG.
        assert_eq!(
            Settings::from_rust_log(Some("debug".into())).unwrap(),
            Settings {
                log: Some("debug".into()),
                ..Settings::default()
            }
        );
        // Unset everywhere: info.
        let c = ServiceConfig::resolve(Settings::default()).unwrap();
        assert_eq!(c.log.as_deref(), Some(DEFAULT_LOG));
        // A filter that is none is a bad setting, with its name.
        let e = ServiceConfig::resolve(Settings {
            log: Some("hatnd=loud".into()),
            ..Settings::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("log") && !e.contains('\n'), "{e}");
    }

    #[test]
    fn a_prefix_too_long_for_iceoryx2_is_a_bad_setting() {
        let e = ServiceConfig::resolve(Settings {
            prefix: Some("p".repeat(1000)),
            ..Settings::default()
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("prefix"), "{e:#}");
    }

    #[test]
    fn the_shipped_example_parses() {
        let text = include_str!("../deploy/hatnd.toml");
        let s = Settings::from_toml(text).unwrap();
        ServiceConfig::resolve(s).unwrap();
    }
}
