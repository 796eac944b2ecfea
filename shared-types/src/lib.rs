//! The wire contract between `hatnd` and its clients.
//!
//! Every type here is fixed-size `#[repr(C)]` plain old data that iceoryx2 writes in place in
//! shared memory and every subscriber reads in place. Nothing here may hold a pointer, a
//! `Vec`, or an enum whose discriminant could be invalid: a reader must be able to look at any
//! bytes a (possibly buggy or stale) writer left behind without undefined behaviour. That is
//! why `kind` and `status` are plain integers with named constants, and why every count field
//! is clamped on read ([`PerceptionSnapshot::agents`], [`PredictionFrame::agents`]).
//!
//! The layout version is part of each type's iceoryx2 type name, so a client built against
//! another layout is refused by iceoryx2 itself (`IncompatibleTypes`) instead of misreading memory.

use iceoryx2::prelude::*;

pub mod access;
pub mod clock;
pub mod wait;
mod words;
pub use words::words;

/// Bumped whenever any type in this crate changes size, order or meaning.
pub const LAYOUT_VERSION: u32 = 4;

/// History length the models consume, in steps of [`DT_S`].
pub const T_H: usize = 10;
/// Prediction horizon, in steps of [`DT_S`].
pub const T_F: usize = 30;
/// Sampling period of perception and of predicted points, seconds.
pub const DT_S: f32 = 0.1;
/// [`DT_S`] as f64 for computing: 0.1f32 widened is 0.1000000015, which would put a 3 s
/// prediction micrometres off.
pub const DT_S_F64: f64 = 0.1;
/// Most agents one snapshot or one frame carries.
pub const MAX_AGENTS: usize = 128;
/// Most predicted modes (one per plausible reference path) per agent.
pub const MAX_MODES: usize = 3;
/// Most Dynamic Insertion Areas whose insertion probability is reported per agent.
pub const MAX_DIA: usize = 8;

/// Service names, relative to a deployment prefix (see [`ServiceNames`]).
pub mod service {
    /// Perception snapshots in (publish-subscribe), plus an event service of the same name
    /// that writers notify so the daemon wakes at once.
    pub const PERCEPTION: &str = "perception";
    /// Prediction frames out (publish-subscribe), plus an event service of the same name
    /// notified after every frame ([`frame_event::PUBLISHED`]) and shortly before it
    /// ([`frame_event::SOON`]).
    pub const PREDICTIONS: &str = "predictions";
    /// Reserved. The latest frame is served by [`PREDICTIONS`] itself: it keeps a history of
    /// one, so a reader that connects or wakes late still borrows the newest frame in place
    /// (a blackboard would copy every read).
    pub const LATEST: &str = "latest";
    /// Daemon liveness and counters (publish-subscribe, one per tick and when idle).
    pub const HEARTBEAT: &str = "heartbeat";
    /// Default deployment prefix.
    pub const DEFAULT_PREFIX: &str = "hatn";

    /// Event ids on the [`PREDICTIONS`] event service. A listener that ignores ids is woken
    /// twice per frame and finds the frame after the second wake-up.
    pub mod frame_event {
        /// A frame was published.
        pub const PUBLISHED: usize = 0;
        /// A frame is about to be published: the daemon is predicting the tick's last
        /// vehicles (one per thread at most). A planner that stays runnable from here on
        /// takes the frame the moment it lands; one that sleeps until [`PUBLISHED`] pays a
        /// wake-up of its CPU after the frame, which on a virtual machine costs more than
        /// the transport.
        pub const SOON: usize = 1;
    }
}

/// Full service names of one deployment. Tests use a unique prefix each, so parallel tests
/// never share shared memory.
#[derive(Debug, Clone, Copy)]
pub struct ServiceNames<'a> {
    pub prefix: &'a str,
}

impl<'a> ServiceNames<'a> {
    pub const fn new(prefix: &'a str) -> Self {
        Self { prefix }
    }

    /// `prefix/leaf`, the iceoryx2 service name of one service of this deployment.
    pub fn full(&self, leaf: &str) -> String {
        format!("{}/{}", self.prefix, leaf)
    }
}

/// What kind of road user an agent is. Stored as `u8` on the wire; unknown values read as
/// [`AgentKind::Unknown`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum AgentKind {
    Unknown = 0,
    Car = 1,
    Truck = 2,
    Bus = 3,
    Motorcycle = 4,
    Bicycle = 5,
    Pedestrian = 6,
}

impl AgentKind {
    pub const fn from_u8(v: u8) -> Self {
        match v {
            1 => Self::Car,
            2 => Self::Truck,
            3 => Self::Bus,
            4 => Self::Motorcycle,
            5 => Self::Bicycle,
            6 => Self::Pedestrian,
            _ => Self::Unknown,
        }
    }

    /// Vehicles follow lanes and get the map-based model; others get a kinematic fallback.
    pub const fn is_vehicle(self) -> bool {
        matches!(self, Self::Car | Self::Truck | Self::Bus | Self::Motorcycle)
    }

    /// INTERACTION's `agent_type` strings.
    pub fn from_interaction(s: &str) -> Self {
        match s {
            "car" => Self::Car,
            "truck" | "truck_bus" => Self::Truck,
            "bus" => Self::Bus,
            "motorcycle" => Self::Motorcycle,
            "bicycle" => Self::Bicycle,
            "pedestrian" | "pedestrian/bicycle" => Self::Pedestrian,
            _ => Self::Unknown,
        }
    }
}

/// One perceived agent, map frame (metres, m/s, radians).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, PlacementDefault)]
#[repr(C)]
pub struct AgentState {
    pub track_id: u32,
    /// An [`AgentKind`] as `u8`.
    pub kind: u8,
    pub _reserved: [u8; 3],
    pub x: f32,
    pub y: f32,
    pub vx: f32,
    pub vy: f32,
    pub yaw: f32,
    pub length: f32,
    pub width: f32,
}

impl AgentState {
    pub fn agent_kind(&self) -> AgentKind {
        AgentKind::from_u8(self.kind)
    }
}

/// One perception cycle, written by the perception side.
#[derive(Debug, ZeroCopySend, PlacementDefault)]
#[type_name("hatn.PerceptionSnapshot.v4")]
#[repr(C)]
pub struct PerceptionSnapshot {
    /// [`LAYOUT_VERSION`] of the writer, checked by the daemon as a second line of defence.
    pub layout_version: u32,
    /// Number of valid entries in `agents`; values above [`MAX_AGENTS`] are invalid.
    pub len: u32,
    pub seq: u64,
    /// Time of the perception cycle, nanoseconds on the writer's monotonic clock.
    pub stamp_ns: u64,
    pub agents: [AgentState; MAX_AGENTS],
}

impl PerceptionSnapshot {
    /// The valid agents, clamped so a corrupt `len` can never index out of bounds.
    pub fn agents(&self) -> &[AgentState] {
        &self.agents[..(self.len as usize).min(MAX_AGENTS)]
    }

    /// Resets to an empty snapshot of this layout version, in place.
    pub fn clear(&mut self, seq: u64, stamp_ns: u64) {
        self.layout_version = LAYOUT_VERSION;
        self.len = 0;
        self.seq = seq;
        self.stamp_ns = stamp_ns;
    }

    /// Appends an agent; returns `false` when the snapshot is full.
    pub fn push(&mut self, agent: AgentState) -> bool {
        let i = self.len as usize;
        if i >= MAX_AGENTS {
            return false;
        }
        self.agents[i] = agent;
        self.len += 1;
        true
    }
}

/// Per-agent status bits of an [`AgentPrediction`].
pub mod status {
    /// The learned model (SGN + EDN) produced this prediction.
    pub const MODEL: u32 = 1 << 0;
    /// A kinematic fallback (constant velocity) produced this prediction.
    pub const KINEMATIC_FALLBACK: u32 = 1 << 1;
    /// The agent is not on any lanelet of the map.
    pub const OFF_MAP: u32 = 1 << 2;
    /// The agent is not a vehicle (pedestrian, bicycle, unknown).
    pub const NOT_VEHICLE: u32 = 1 << 3;
    /// Fewer than `T_H` past steps are known; the prediction uses what there is.
    pub const SHORT_HISTORY: u32 = 1 << 4;
    /// Online adaptation (MEKF) has updated this vehicle's parameters.
    pub const ADAPTED: u32 = 1 << 5;
    /// The agent's input had non-finite or out-of-range values; it was dropped, no prediction.
    pub const REJECTED_INVALID: u32 = 1 << 8;
    /// The agent's track id appeared more than once in the snapshot; this copy was dropped
    /// (the first copy with believable values is kept).
    pub const REJECTED_DUPLICATE: u32 = 1 << 9;
    /// The agent's route was inferred online from its past (not known in advance).
    pub const ROUTE_INFERRED: u32 = 1 << 10;
    /// The track's history was restarted at this snapshot: its motion since the last one was
    /// impossible (a teleport, or the id reused by another object), so the old history was
    /// dropped instead of mixed in.
    pub const TRACK_RESTARTED: u32 = 1 << 11;

    /// Any rejection bit: the entry carries no usable prediction.
    pub const REJECTED_ANY: u32 = REJECTED_INVALID | REJECTED_DUPLICATE;
}

/// One predicted future of one agent, map frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, PlacementDefault)]
#[repr(C)]
pub struct Mode {
    pub probability: f32,
    /// Reference-path id the mode follows; `u32::MAX` for a map-free (kinematic) mode.
    pub route_id: u32,
    /// Positions at `DT_S, 2 DT_S, .., T_F DT_S` after the snapshot.
    pub points: [[f32; 2]; T_F],
    /// One-sigma position uncertainty per step, metres.
    pub sigma: [f32; T_F],
}

impl Default for Mode {
    fn default() -> Self {
        Self {
            probability: 0.0,
            route_id: u32::MAX,
            points: [[0.0; 2]; T_F],
            sigma: [0.0; T_F],
        }
    }
}

/// Route id of a map-free mode.
pub const NO_ROUTE: u32 = u32::MAX;

/// The daemon's prediction for one agent.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, PlacementDefault)]
#[type_name("hatn.AgentPrediction.v4")]
#[repr(C)]
pub struct AgentPrediction {
    pub track_id: u32,
    /// Bits of [`status`].
    pub status: u32,
    /// Valid entries in `modes`, most probable first.
    pub num_modes: u32,
    /// Valid entries in `insertion`.
    pub num_insertion: u32,
    /// Probability of inserting into each DIA of the most probable mode's semantic graph
    /// (index 0: the ego's own front DIA, i.e. yielding to everyone).
    pub insertion: [f32; MAX_DIA],
    /// Predicted travelled distance along the path in 3 s (the SGN goal), metres; NaN if none.
    pub goal_distance_m: f32,
    pub _reserved: u32,
    /// Stamp of the snapshot this prediction was made from.
    pub source_stamp_ns: u64,
    pub modes: [Mode; MAX_MODES],
}

impl AgentPrediction {
    pub fn modes(&self) -> &[Mode] {
        &self.modes[..(self.num_modes as usize).min(MAX_MODES)]
    }

    pub fn insertion(&self) -> &[f32] {
        &self.insertion[..(self.num_insertion as usize).min(MAX_DIA)]
    }

    /// `true` when the entry carries a usable prediction.
    pub fn is_predicted(&self) -> bool {
        self.status & status::REJECTED_ANY == 0 && self.num_modes > 0
    }
}

/// Frame-level flags of a [`PredictionFrame`].
pub mod frame_flags {
    /// More agents arrived than fit; the rest were dropped.
    pub const TRUNCATED: u32 = 1 << 0;
}

/// All predictions made from one perception snapshot.
#[derive(Debug, ZeroCopySend, PlacementDefault)]
#[type_name("hatn.PredictionFrame.v4")]
#[repr(C)]
pub struct PredictionFrame {
    pub layout_version: u32,
    /// Valid entries in `agents`.
    pub len: u32,
    /// Daemon's own frame counter.
    pub seq: u64,
    /// `seq` of the snapshot the frame answers.
    pub source_seq: u64,
    /// `stamp_ns` of that snapshot.
    pub stamp_ns: u64,
    /// Time the daemon spent from receiving the snapshot to publishing, nanoseconds.
    pub compute_ns: u64,
    /// Bits of [`frame_flags`].
    pub flags: u32,
    /// Agents of the snapshot that were rejected (also present with a rejection status).
    pub rejected_agents: u32,
    /// [`Heartbeat::instance`] of the daemon that wrote the frame, so a reader can tell a frame
    /// of a dead daemon from a fresh one.
    pub instance: u64,
    /// When the frame was published, nanoseconds of the machine's `CLOCK_MONOTONIC`
    /// ([`clock::monotonic_ns`]): a client's own reading minus this is the frame's age.
    pub published_ns: u64,
    /// Upper bound on how long the answered snapshot waited in the daemon's input queue before
    /// the daemon took it (the time since the daemon last found the queue empty), nanoseconds.
    /// Small in normal operation (at most the poll period); large after the daemon stalled, so a
    /// client adds it to the frame's age and a frame answering old input is never fresh.
    pub input_wait_ns: u64,
    /// [`Heartbeat::map_id`] of the daemon that wrote the frame: the map (file and
    /// projection) its coordinates are in, so a reader refuses a frame of another map.
    pub map_id: u64,
    pub agents: [AgentPrediction; MAX_AGENTS],
}

impl PredictionFrame {
    pub fn agents(&self) -> &[AgentPrediction] {
        &self.agents[..(self.len as usize).min(MAX_AGENTS)]
    }

    pub fn get(&self, track_id: u32) -> Option<&AgentPrediction> {
        self.agents().iter().find(|a| a.track_id == track_id)
    }
}

/// Daemon liveness and counters.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, PlacementDefault)]
#[type_name("hatn.Heartbeat.v4")]
#[repr(C)]
pub struct Heartbeat {
    pub layout_version: u32,
    pub pid: u32,
    /// Random per daemon start, so a client can tell a restart from a pause.
    pub instance: u64,
    pub seq: u64,
    /// When it was sent, nanoseconds of the machine's `CLOCK_MONOTONIC`
    /// ([`clock::monotonic_ns`]).
    pub stamp_ns: u64,
    pub ticks: u64,
    /// Snapshots skipped as a whole (bad layout, time going backwards, corrupt).
    pub rejected_snapshots: u64,
    /// Agents dropped inside accepted snapshots.
    pub rejected_agents: u64,
    pub last_source_seq: u64,
    /// Snapshots taken from a backlog (the daemon fell behind) and only added to the
    /// histories: the daemon answers the newest snapshot of a backlog, not each one.
    pub skipped_snapshots: u64,
    /// Snapshots with the same stamp as the last accepted one (a stalled perception
    /// republishing), skipped without effect.
    pub duplicate_snapshots: u64,
    pub tracked_agents: u32,
    /// How the daemon's map turns lat/lon into the metres of the wire (a
    /// [`projection_kind`] value; [`projection_kind::NONE`] without a map).
    pub projection: u32,
    /// Identity of the daemon's map: the first 8 bytes (big-endian) of the SHA-256 of the map
    /// file and its resolved projection, never 0 for a map; 0 without a map. Two daemons on
    /// the same file in the same frame have the same id; `hatn inspect` and `hatnd --check`
    /// print it (as [`map_id_hex`] writes it) for clients to expect.
    pub map_id: u64,
}

/// Values of [`Heartbeat::projection`].
pub mod projection_kind {
    /// No map: positions are in whatever frame perception uses.
    pub const NONE: u32 = 0;
    /// UTM in the zone of an origin, its easting/northing subtracted (Lanelet2's
    /// `UtmProjector`, Autoware's `LocalCartesianUTM`, the INTERACTION maps).
    pub const UTM: u32 = 1;
    /// Transverse Mercator about a central meridian of its own (a `+proj=tmerc` header,
    /// Autoware's `TransverseMercator`).
    pub const TMERC: u32 = 2;
    /// UTM less the south-west corner of an MGRS 100 km square (Autoware's `MGRS`).
    pub const MGRS: u32 = 3;
    /// The nodes' own `local_x`/`local_y` tags, taken as given (Autoware's `Local`).
    pub const LOCAL: u32 = 4;

    /// A short name for logs and errors.
    pub const fn name(kind: u32) -> &'static str {
        match kind {
            NONE => "none",
            UTM => "utm",
            TMERC => "tmerc",
            MGRS => "mgrs",
            LOCAL => "local",
            _ => "unknown",
        }
    }
}

/// A map id as the tools print it and clients are configured with: 16 hex digits.
pub fn map_id_hex(id: u64) -> String {
    format!("{id:016x}")
}

/// Parses [`map_id_hex`]'s form (an optional `0x` allowed).
pub fn parse_map_id(text: &str) -> Option<u64> {
    let t = text.trim();
    let t = t
        .strip_prefix("0x")
        .or_else(|| t.strip_prefix("0X"))
        .unwrap_or(t);
    if t.is_empty() || t.len() > 16 {
        return None;
    }
    u64::from_str_radix(t, 16).ok()
}

// Compile-time layout checks: a change here must bump LAYOUT_VERSION.
const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<AgentState>() == 36);
    assert!(align_of::<AgentState>() == 4);
    assert!(size_of::<Mode>() == 8 + 8 * T_F + 4 * T_F);
    assert!(size_of::<AgentPrediction>() == 32 + 4 * MAX_DIA + MAX_MODES * size_of::<Mode>());
    assert!(align_of::<AgentPrediction>() == 8);
    assert!(size_of::<PerceptionSnapshot>() == 24 + MAX_AGENTS * size_of::<AgentState>());
    assert!(size_of::<PredictionFrame>() == 80 + MAX_AGENTS * size_of::<AgentPrediction>());
    assert!(size_of::<Heartbeat>() == 96);
    assert!(MAX_AGENTS >= 128);
    assert!(DT_S_F64 as f32 == DT_S);
};

// The wire contract for other languages: the generated C header and Python mirror (its
// module docs say how; an outer doc here would resolve their links from the wrong scope).
pub mod abi;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corrupt_len_is_clamped() {
        let mut s = PerceptionSnapshot {
            layout_version: LAYOUT_VERSION,
            len: u32::MAX,
            seq: 0,
            stamp_ns: 0,
            agents: [AgentState::default(); MAX_AGENTS],
        };
        assert_eq!(s.agents().len(), MAX_AGENTS);
        s.clear(1, 2);
        assert!(s.agents().is_empty());
        for i in 0..MAX_AGENTS {
            assert!(s.push(AgentState {
                track_id: i as u32,
                ..Default::default()
            }));
        }
        assert!(!s.push(AgentState::default()));
    }

    #[test]
    fn unknown_kind_reads_as_unknown() {
        assert_eq!(AgentKind::from_u8(200), AgentKind::Unknown);
        assert!(AgentKind::from_u8(1).is_vehicle());
        assert!(!AgentKind::from_interaction("pedestrian/bicycle").is_vehicle());
    }

    #[test]
    fn service_names_join_prefix() {
        let n = ServiceNames::new("test-42").full(service::PREDICTIONS);
        assert_eq!(n, "test-42/predictions");
    }

    #[test]
    fn map_ids_print_and_parse_back() {
        for id in [1u64, 0xdead_beef, u64::MAX] {
            assert_eq!(parse_map_id(&map_id_hex(id)), Some(id));
        }
        assert_eq!(map_id_hex(0xab), "00000000000000ab");
        assert_eq!(parse_map_id("0x00ab"), Some(0xab));
        assert_eq!(parse_map_id(""), None);
        assert_eq!(parse_map_id("0x"), None);
        assert_eq!(parse_map_id("12345678901234567"), None);
        assert_eq!(parse_map_id("xyz"), None);
    }

    #[test]
    fn type_names_carry_layout_version() {
        let name = unsafe { <PredictionFrame as ZeroCopySend>::type_name() };
        assert!(name.ends_with(&format!(".v{LAYOUT_VERSION}")));
        let name = unsafe { <Heartbeat as ZeroCopySend>::type_name() };
        assert!(name.ends_with(&format!(".v{LAYOUT_VERSION}")));
    }
}
