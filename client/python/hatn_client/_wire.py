# The hatn wire contract (hatn-types, layout v4) as ctypes structures.
#
# GENERATED from shared-types/src/abi.rs; do not edit. Regenerate with
#   HATN_BLESS=1 cargo test -p hatn-types --test abi
# (the test fails while this file is out of date).
#
# Payload classes carry type_name(), the iceoryx2 type name the Rust side declares; the
# iceoryx2 Python binding uses it with ctypes.sizeof and ctypes.alignment, so a mirror of
# another layout is refused with IncompatibleTypes. RUST_LAYOUT holds the sizes and
# offsets rustc computed; check_layout() (run on import) compares ctypes with it.
# ruff: noqa

import ctypes


# Bumped whenever any wire type changes size, order or meaning.
LAYOUT_VERSION = 4

# History length the models consume, in steps of DT_S.
T_H = 10

# Prediction horizon, in steps of DT_S.
T_F = 30

# Sampling period of perception and of predicted points, seconds.
DT_S = 0.1

# Most agents one snapshot or one frame carries.
MAX_AGENTS = 128

# Most predicted modes per agent.
MAX_MODES = 3

# Most insertion probabilities per agent.
MAX_DIA = 8

# Mode.route_id of a map-free (kinematic) mode.
NO_ROUTE = 0xFFFFFFFF

# AgentState.kind values.
KIND_UNKNOWN = 0
KIND_CAR = 1
KIND_TRUCK = 2
KIND_BUS = 3
KIND_MOTORCYCLE = 4
KIND_BICYCLE = 5
KIND_PEDESTRIAN = 6

# AgentPrediction.status bits.
STATUS_MODEL = 0x00000001
STATUS_KINEMATIC_FALLBACK = 0x00000002
STATUS_OFF_MAP = 0x00000004
STATUS_NOT_VEHICLE = 0x00000008
STATUS_SHORT_HISTORY = 0x00000010
STATUS_ADAPTED = 0x00000020
STATUS_REJECTED_INVALID = 0x00000100
STATUS_REJECTED_DUPLICATE = 0x00000200
STATUS_ROUTE_INFERRED = 0x00000400
STATUS_TRACK_RESTARTED = 0x00000800

# Any rejection bit: the entry carries no usable prediction.
STATUS_REJECTED_ANY = 0x00000300

# Heartbeat.projection values: how the daemon's map turns lat/lon into the wire's metres (NONE: no map).
PROJECTION_NONE = 0
PROJECTION_UTM = 1
PROJECTION_TMERC = 2
PROJECTION_MGRS = 3
PROJECTION_LOCAL = 4

# PredictionFrame.flags: more agents arrived than fit.
FRAME_TRUNCATED = 0x00000001

# Service names, after "<prefix>/". Perception: publish-subscribe of PerceptionSnapshot plus an event service of the same name; notify it after every publish.
SERVICE_PERCEPTION = "perception"

# Publish-subscribe of PredictionFrame (history 1: a late subscriber gets the newest frame), plus an event service of the same name notified after every frame and shortly before it (event ids FRAME_EVENT_*).
SERVICE_PREDICTIONS = "predictions"

# Event id on SERVICE_PREDICTIONS: a frame was published.
FRAME_EVENT_PUBLISHED = 0

# Event id on SERVICE_PREDICTIONS: a frame is about to be published (the daemon is predicting the tick's last vehicles); stay awake for it to take it at once.
FRAME_EVENT_SOON = 1

# Publish-subscribe of Heartbeat, about every 100 ms and after every frame.
SERVICE_HEARTBEAT = "heartbeat"

# Default deployment prefix (hatnd --prefix).
DEFAULT_PREFIX = "hatn"


class AgentState(ctypes.Structure):
    "One perceived agent, map frame (metres, m/s, radians)."
    _fields_ = [
        ("track_id", ctypes.c_uint32),
        ("kind", ctypes.c_uint8),
        ("_reserved", ctypes.c_uint8 * 3),
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("vx", ctypes.c_float),
        ("vy", ctypes.c_float),
        ("yaw", ctypes.c_float),
        ("length", ctypes.c_float),
        ("width", ctypes.c_float),
    ]


class PerceptionSnapshot(ctypes.Structure):
    "One perception cycle, written by the perception side (service PERCEPTION)."
    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("len", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("agents", AgentState * MAX_AGENTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "hatn.PerceptionSnapshot.v4"


class Mode(ctypes.Structure):
    "One predicted future of one agent, map frame."
    _fields_ = [
        ("probability", ctypes.c_float),
        ("route_id", ctypes.c_uint32),
        ("points", (ctypes.c_float * 2) * T_F),
        ("sigma", ctypes.c_float * T_F),
    ]


class AgentPrediction(ctypes.Structure):
    "The daemon's prediction for one agent."
    _fields_ = [
        ("track_id", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("num_modes", ctypes.c_uint32),
        ("num_insertion", ctypes.c_uint32),
        ("insertion", ctypes.c_float * MAX_DIA),
        ("goal_distance_m", ctypes.c_float),
        ("_reserved", ctypes.c_uint32),
        ("source_stamp_ns", ctypes.c_uint64),
        ("modes", Mode * MAX_MODES),
    ]

    @staticmethod
    def type_name() -> str:
        return "hatn.AgentPrediction.v4"


class PredictionFrame(ctypes.Structure):
    "All predictions made from one perception snapshot (service PREDICTIONS)."
    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("len", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("source_seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("rejected_agents", ctypes.c_uint32),
        ("instance", ctypes.c_uint64),
        ("published_ns", ctypes.c_uint64),
        ("input_wait_ns", ctypes.c_uint64),
        ("map_id", ctypes.c_uint64),
        ("agents", AgentPrediction * MAX_AGENTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "hatn.PredictionFrame.v4"


class Heartbeat(ctypes.Structure):
    "Daemon liveness and counters (service HEARTBEAT)."
    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("instance", ctypes.c_uint64),
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("ticks", ctypes.c_uint64),
        ("rejected_snapshots", ctypes.c_uint64),
        ("rejected_agents", ctypes.c_uint64),
        ("last_source_seq", ctypes.c_uint64),
        ("skipped_snapshots", ctypes.c_uint64),
        ("duplicate_snapshots", ctypes.c_uint64),
        ("tracked_agents", ctypes.c_uint32),
        ("projection", ctypes.c_uint32),
        ("map_id", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "hatn.Heartbeat.v4"


# name -> (size, alignment, {field: (offset, size)}), as rustc laid them out.
RUST_LAYOUT = {
    "AgentState": (36, 4, {
        "track_id": (0, 4),
        "kind": (4, 1),
        "_reserved": (5, 3),
        "x": (8, 4),
        "y": (12, 4),
        "vx": (16, 4),
        "vy": (20, 4),
        "yaw": (24, 4),
        "length": (28, 4),
        "width": (32, 4),
    }),
    "PerceptionSnapshot": (4632, 8, {
        "layout_version": (0, 4),
        "len": (4, 4),
        "seq": (8, 8),
        "stamp_ns": (16, 8),
        "agents": (24, 4608),
    }),
    "Mode": (368, 4, {
        "probability": (0, 4),
        "route_id": (4, 4),
        "points": (8, 240),
        "sigma": (248, 120),
    }),
    "AgentPrediction": (1168, 8, {
        "track_id": (0, 4),
        "status": (4, 4),
        "num_modes": (8, 4),
        "num_insertion": (12, 4),
        "insertion": (16, 32),
        "goal_distance_m": (48, 4),
        "_reserved": (52, 4),
        "source_stamp_ns": (56, 8),
        "modes": (64, 1104),
    }),
    "PredictionFrame": (149584, 8, {
        "layout_version": (0, 4),
        "len": (4, 4),
        "seq": (8, 8),
        "source_seq": (16, 8),
        "stamp_ns": (24, 8),
        "compute_ns": (32, 8),
        "flags": (40, 4),
        "rejected_agents": (44, 4),
        "instance": (48, 8),
        "published_ns": (56, 8),
        "input_wait_ns": (64, 8),
        "map_id": (72, 8),
        "agents": (80, 149504),
    }),
    "Heartbeat": (96, 8, {
        "layout_version": (0, 4),
        "pid": (4, 4),
        "instance": (8, 8),
        "seq": (16, 8),
        "stamp_ns": (24, 8),
        "ticks": (32, 8),
        "rejected_snapshots": (40, 8),
        "rejected_agents": (48, 8),
        "last_source_seq": (56, 8),
        "skipped_snapshots": (64, 8),
        "duplicate_snapshots": (72, 8),
        "tracked_agents": (80, 4),
        "projection": (84, 4),
        "map_id": (88, 8),
    }),
}


def check_layout():
    """Raises ImportError when ctypes lays a structure out differently from rustc."""
    for name, (size, align, fields) in RUST_LAYOUT.items():
        cls = globals()[name]
        got = (ctypes.sizeof(cls), ctypes.alignment(cls))
        if got != (size, align):
            raise ImportError(f"hatn_client: ctypes {name} has size/alignment {got}, hatn-types {(size, align)}")
        for field, (offset, fsize) in fields.items():
            d = getattr(cls, field)
            if (d.offset, d.size) != (offset, fsize):
                raise ImportError(
                    f"hatn_client: ctypes {name}.{field} at {(d.offset, d.size)}, hatn-types {(offset, fsize)}"
                )


check_layout()
