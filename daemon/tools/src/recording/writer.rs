//! The MCAP file of a recording: each message's raw wire bytes on a channel named after its
//! iceoryx2 type name (schema: the generated C header), beside the Foxglove scene channels of
//! `hatn view`; zstd chunks with message and chunk indexes, a summary and statistics.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::Context;
use foxglove::Encode;
use foxglove::messages::SceneUpdate;
use hatn_types::{Heartbeat, LAYOUT_VERSION, PerceptionSnapshot, PredictionFrame};
use mcap::records::{MessageHeader, Metadata};
use serde::Serialize;

use super::wire::Wire;
use super::{METADATA_NAME, WIRE_MESSAGE_ENCODING, WIRE_SCHEMA_ENCODING};
use crate::foxglove_scene::{self as scene, FrameTimings, HeartbeatPlot, heartbeat_schema};

/// Messages written, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    pub snapshots: u64,
    pub frames: u64,
    pub heartbeats: u64,
    pub scene_updates: u64,
}

#[derive(Debug, Clone, Copy)]
struct Channel {
    id: u16,
    sequence: u32,
}

impl Channel {
    fn header(&mut self, log_time: u64, publish_time: u64) -> MessageHeader {
        self.sequence = self.sequence.wrapping_add(1);
        MessageHeader {
            channel_id: self.id,
            sequence: self.sequence,
            log_time,
            publish_time,
        }
    }
}

/// An MCAP recording being written.
pub struct McapRecorder {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    snapshot: Channel,
    frame: Channel,
    heartbeat: Channel,
    map: Channel,
    scene: Channel,
    plot: Channel,
    buf: Vec<u8>,
    counts: Counts,
}

fn wire_channel<T: Wire>(
    w: &mut mcap::Writer<BufWriter<File>>,
    header: &str,
) -> anyhow::Result<Channel> {
    let name = T::wire_name();
    let schema = w
        .add_schema(name, WIRE_SCHEMA_ENCODING, header.as_bytes())
        .with_context(|| format!("adding the schema of {name}"))?;
    let meta = BTreeMap::from([
        ("layout_version".to_owned(), LAYOUT_VERSION.to_string()),
        ("size_bytes".to_owned(), size_of::<T>().to_string()),
        ("c_struct".to_owned(), T::C_STRUCT.to_owned()),
    ]);
    let id = w
        .add_channel(schema, name, WIRE_MESSAGE_ENCODING, &meta)
        .with_context(|| format!("adding the channel {name}"))?;
    Ok(Channel { id, sequence: 0 })
}

fn foxglove_channel(
    w: &mut mcap::Writer<BufWriter<File>>,
    topic: &str,
    schema: Option<foxglove::Schema>,
    encoding: &str,
) -> anyhow::Result<Channel> {
    let schema_id = match schema {
        Some(s) => w
            .add_schema(&s.name, &s.encoding, &s.data)
            .with_context(|| format!("adding the schema of {topic}"))?,
        None => 0,
    };
    let id = w
        .add_channel(schema_id, topic, encoding, &BTreeMap::new())
        .with_context(|| format!("adding the channel {topic}"))?;
    Ok(Channel { id, sequence: 0 })
}

fn put(
    mcap: &mut mcap::Writer<BufWriter<File>>,
    path: &Path,
    ch: &mut Channel,
    log_time: u64,
    publish_time: u64,
    data: &[u8],
) -> anyhow::Result<()> {
    mcap.write_to_known_channel(&ch.header(log_time, publish_time), data)
        .with_context(|| format!("writing to {}", path.display()))
}

impl McapRecorder {
    /// Creates `path` and writes the header, schemas, channels and a `hatn` metadata record
    /// (`info`: what was recorded, e.g. the prefix and the map).
    pub fn create(path: &Path, info: &BTreeMap<String, String>) -> anyhow::Result<Self> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // The fastest level and no compression threads: the recorder shares the
            // computer with hatnd.
            .compression_level(1)
            .compression_threads(0)
            .profile("")
            .library(format!("hatn {}", env!("CARGO_PKG_VERSION")));
        let mut mcap = opts
            .create(BufWriter::new(file))
            .with_context(|| format!("starting the MCAP file {}", path.display()))?;
        let header = hatn_types::abi::c_header();
        let snapshot = wire_channel::<PerceptionSnapshot>(&mut mcap, &header)?;
        let frame = wire_channel::<PredictionFrame>(&mut mcap, &header)?;
        let heartbeat = wire_channel::<Heartbeat>(&mut mcap, &header)?;
        let map = foxglove_channel(
            &mut mcap,
            scene::MAP_TOPIC,
            SceneUpdate::get_schema(),
            &SceneUpdate::get_message_encoding(),
        )?;
        let scene_ch = foxglove_channel(
            &mut mcap,
            scene::SCENE_TOPIC,
            SceneUpdate::get_schema(),
            &SceneUpdate::get_message_encoding(),
        )?;
        let plot = foxglove_channel(
            &mut mcap,
            scene::HEARTBEAT_TOPIC,
            Some(heartbeat_schema()),
            "json",
        )?;
        let mut meta = info.clone();
        meta.insert("layout_version".to_owned(), LAYOUT_VERSION.to_string());
        meta.insert(
            "hatn_version".to_owned(),
            env!("CARGO_PKG_VERSION").to_owned(),
        );
        mcap.write_metadata(&Metadata {
            name: METADATA_NAME.to_owned(),
            metadata: meta,
        })
        .context("writing the recording's metadata")?;
        Ok(Self {
            path: path.to_path_buf(),
            mcap,
            snapshot,
            frame,
            heartbeat,
            map,
            scene: scene_ch,
            plot,
            buf: Vec::with_capacity(1 << 16),
            counts: Counts::default(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// A snapshot's wire bytes. Times are Unix nanoseconds (`publish_time`: when it was
    /// made, where known).
    pub fn snapshot(&mut self, s: &PerceptionSnapshot, log_time: u64) -> anyhow::Result<()> {
        put(
            &mut self.mcap,
            &self.path,
            &mut self.snapshot,
            log_time,
            log_time,
            s.as_bytes(),
        )?;
        self.counts.snapshots += 1;
        Ok(())
    }

    pub fn frame(
        &mut self,
        f: &PredictionFrame,
        log_time: u64,
        publish_time: u64,
    ) -> anyhow::Result<()> {
        put(
            &mut self.mcap,
            &self.path,
            &mut self.frame,
            log_time,
            publish_time,
            f.as_bytes(),
        )?;
        self.counts.frames += 1;
        Ok(())
    }

    /// A heartbeat's wire bytes and its plot (with the newest frame's timings).
    pub fn heartbeat(
        &mut self,
        hb: &Heartbeat,
        newest: Option<FrameTimings>,
        log_time: u64,
        publish_time: u64,
    ) -> anyhow::Result<()> {
        put(
            &mut self.mcap,
            &self.path,
            &mut self.heartbeat,
            log_time,
            publish_time,
            hb.as_bytes(),
        )?;
        self.buf = HeartbeatPlot::new(hb, newest).to_json();
        put(
            &mut self.mcap,
            &self.path,
            &mut self.plot,
            log_time,
            publish_time,
            &self.buf,
        )?;
        self.counts.heartbeats += 1;
        Ok(())
    }

    /// The map's scene (once, first).
    pub fn map(&mut self, update: &SceneUpdate, log_time: u64) -> anyhow::Result<()> {
        self.encode(update)?;
        put(
            &mut self.mcap,
            &self.path,
            &mut self.map,
            log_time,
            log_time,
            &self.buf,
        )
    }

    /// A frame's scene.
    pub fn scene(&mut self, update: &SceneUpdate, log_time: u64) -> anyhow::Result<()> {
        self.encode(update)?;
        put(
            &mut self.mcap,
            &self.path,
            &mut self.scene,
            log_time,
            log_time,
            &self.buf,
        )?;
        self.counts.scene_updates += 1;
        Ok(())
    }

    fn encode(&mut self, update: &SceneUpdate) -> anyhow::Result<()> {
        self.buf.clear();
        update
            .encode(&mut self.buf)
            .context("encoding a scene update")
    }

    /// Finishes the file: the last chunk, the indexes, the summary and its statistics.
    pub fn finish(mut self) -> anyhow::Result<Counts> {
        self.mcap
            .finish()
            .with_context(|| format!("finishing {}", self.path.display()))?;
        Ok(self.counts)
    }
}
