//! `hatn view`: a Foxglove WebSocket server (the SDK's `foxglove.sdk.v1` protocol) showing a
//! running hatnd live: the map, every frame's agents, modes, sigma and status, the heartbeat.
//! It reads through `hatn-client` like any planner (and snapshots from the perception tap, for
//! the boxes), at lower CPU priority, and sends at most `--max-hz` scenes a second, so hatnd
//! is never slowed by it.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use foxglove::messages::SceneUpdate;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Channel, WebSocketServer};
use hatn_types::PerceptionSnapshot;

use crate::foxglove_scene::{
    self as scene, FrameScene, FrameTimings, HeartbeatPlot, Judged, heartbeat_schema, map_update,
    unix_now_ns,
};
use crate::observe::{connect_waiting, lower_priority};
use crate::recording::tap::Tap;
use crate::recording::wire::Wire;
use hatn_core::map::Map;

#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    /// Service prefix of the hatnd to show.
    #[arg(long, default_value = hatn_types::service::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Lanelet2 map hatnd serves, sent to every Foxglove client as a scene that stays.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Address to listen on: loopback unless told otherwise.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// TCP port (0: any free one, printed at start).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Most scene updates sent per second (hatnd may tick faster in a replay).
    #[arg(long, default_value_t = 20.0)]
    pub max_hz: f64,
}

/// Sends the map to each client when it subscribes to the map channel: it was sent once, and
/// a client that connects later must see it too.
struct MapOnSubscribe {
    channel: Channel<SceneUpdate>,
    map: Option<SceneUpdate>,
}

impl ServerListener for MapOnSubscribe {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.topic() == scene::MAP_TOPIC
            && let Some(m) = &self.map
        {
            self.channel.log_to_sink(m, client.sink_id());
        }
    }
}

/// Snapshots kept to find the one a frame answers.
const RECENT_SNAPSHOTS: usize = 16;

pub fn run(args: ViewArgs) -> anyhow::Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if !(args.max_hz.is_finite() && args.max_hz > 0.0) {
        bail!("--max-hz must be a positive number");
    }
    let map = match &args.map {
        Some(p) => Some(Map::load(p).with_context(|| format!("loading map {}", p.display()))?),
        None => None,
    };
    // Before the server starts its threads, which inherit it.
    lower_priority();
    let ctx = foxglove::Context::new();
    let map_channel = ctx.channel_builder(scene::MAP_TOPIC).build::<SceneUpdate>();
    let scene_channel = ctx
        .channel_builder(scene::SCENE_TOPIC)
        .build::<SceneUpdate>();
    let plot_channel = ctx
        .channel_builder(scene::HEARTBEAT_TOPIC)
        .message_encoding("json")
        .schema(heartbeat_schema())
        .build_raw()
        .context("creating the heartbeat channel")?;
    let listener = MapOnSubscribe {
        channel: map_channel,
        map: map.as_ref().map(|m| map_update(m, unix_now_ns())),
    };
    let server = WebSocketServer::new()
        .name(format!("hatn view ({})", args.prefix))
        .context(&ctx)
        .bind(args.host.clone(), args.port)
        .listener(Arc::new(listener))
        .start_blocking()
        .with_context(|| {
            format!(
                "starting the Foxglove WebSocket server on {}:{}",
                args.host, args.port
            )
        })?;
    println!(
        "hatn view: Foxglove WebSocket server on ws://{}:{} for hatnd on prefix '{}'",
        args.host,
        server.port(),
        args.prefix
    );
    let min_period = Duration::from_secs_f64(1.0 / args.max_hz);
    let frames = FrameScene::new(map.as_ref());
    // Ends on SIGINT/SIGTERM (their default action): nothing to finish.
    let never = AtomicBool::new(false);
    // The client follows hatnd's restarts by itself: one connection serves for good.
    let Some(mut client) = connect_waiting(&args.prefix, &never, "hatn view")? else {
        return Ok(());
    };
    let mut tap = Tap::<PerceptionSnapshot>::new(&args.prefix, hatn_types::service::PERCEPTION)?;
    let mut recent: VecDeque<Box<PerceptionSnapshot>> = VecDeque::with_capacity(RECENT_SNAPSHOTS);
    let mut last_sent: Option<Instant> = None;
    let mut last_beat: Option<(u64, u64)> = None;
    let mut timings: Option<FrameTimings> = None;
    loop {
        let frame = client
            .wait_next(Duration::from_millis(100))
            .context("reading frames from hatnd")?;
        tap.drain(|s| {
            if recent.len() == RECENT_SNAPSHOTS {
                recent.pop_front();
            }
            recent.push_back(s.boxed_copy());
        })?;
        if let Some(f) = frame {
            timings = Some(FrameTimings::of(&f));
            let due = last_sent.is_none_or(|t| t.elapsed() >= min_period);
            if due && scene_channel.has_sinks() {
                let judged = Judged {
                    freshness: f.freshness(),
                    age: f.age(),
                };
                let source = recent.iter().rev().find(|s| s.seq == f.source_seq);
                let now = unix_now_ns();
                scene_channel
                    .log_with_time(&frames.update(&f, source.map(|b| &**b), judged, now), now);
                last_sent = Some(Instant::now());
            }
        }
        if let Some(hb) = client.last_heartbeat().copied()
            && last_beat != Some((hb.instance, hb.seq))
        {
            last_beat = Some((hb.instance, hb.seq));
            if plot_channel.has_sinks() {
                plot_channel.log(&HeartbeatPlot::new(&hb, timings).to_json());
            }
        }
    }
}
