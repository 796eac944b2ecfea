"""The Python names of the Rust client (``hatn_client._native``, compiled from ``hatn-client``).

Connecting, freshness, reconnecting and waiting are the Rust client's; this module gives them
their Python shape and the numpy views. A frame is held in shared memory by its iceoryx2
sample: :meth:`FrameRef.array`, :meth:`FrameRef.points` and :func:`points` are numpy views of
that memory (no copy, read-only), and every view keeps the sample alive. hatnd lets a client
borrow two samples, its newest and the next arriving: keep no frame older than the last one the
client returned (``frame = client.wait_next(...)`` in a loop does that), or the next call raises
:class:`TooManyFrames`.
"""

from __future__ import annotations

import dataclasses
import enum
import types
from typing import Iterator, Optional

import numpy as np

from . import _native

__all__ = [
    "FRESH",
    "AgentRef",
    "AgentState",
    "Client",
    "ClientConfig",
    "ClientStats",
    "DTYPES",
    "FrameRef",
    "Freshness",
    "PerceptionSnapshot",
    "SnapshotLoan",
    "StaleReason",
    "connect",
    "find",
    "is_predicted",
    "points",
    "predictions",
    "sigma",
]

_BASE = {"uint8_t": "u1", "uint32_t": "u4", "uint64_t": "u8", "float": "f4"}


def _dtypes() -> dict:
    """numpy record dtypes of the wire types, from the layout rustc computed (so they cannot
    drift from it); nested types are records too, for attribute access at every level."""
    out: dict = {}
    for name, size, fields in _native.layout():
        names, formats, offsets = [], [], []
        for field, c_type, dims, offset in fields:
            t = out[c_type[len("hatn_"):]] if c_type.startswith("hatn_") else np.dtype(_BASE[c_type])
            names.append(field)
            formats.append((t, tuple(dims)) if dims else t)
            offsets.append(offset)
        dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})
        out[name] = np.dtype((np.record, dt))
    return out


#: name -> numpy dtype of each wire type (``PredictionFrame``, ``AgentPrediction``, ...).
DTYPES = _dtypes()


def _record(name: str, **fields):
    """A zeroed wire struct of this process's memory, as a numpy record."""
    r = np.zeros(1, DTYPES[name]).view(np.recarray)[0]
    for k, v in fields.items():
        if k not in DTYPES[name].names:
            raise TypeError(f"{name} has no field '{k}'")
        setattr(r, k, v)
    return r


def PerceptionSnapshot(**fields):
    """An empty perception snapshot (a numpy record; set ``layout_version``, ``seq``,
    ``stamp_ns``, ``len`` and ``agents[i]``) for :meth:`Client.publish`."""
    return _record("PerceptionSnapshot", **fields)


def AgentState(**fields):
    """One perceived agent (a numpy record: track_id, kind, x, y, vx, vy, yaw, length, width)."""
    return _record("AgentState", **fields)


@dataclasses.dataclass
class ClientConfig:
    """How a :class:`Client` finds and judges its daemon (the Rust ``ClientConfig``)."""

    #: Service prefix of the deployment (``hatnd --prefix``).
    prefix: str = _native.DEFAULT_PREFIX
    #: How long :meth:`Client.connect` waits for the daemon and its first heartbeat (s).
    timeout_s: float = 5.0
    #: The daemon counts as gone after this long without a heartbeat (s).
    heartbeat_timeout_s: float = 0.5
    #: Frames older than this (daemon clock, publish to now) are stale (s).
    max_frame_age_s: float = 0.3
    #: Frames more than this many daemon ticks behind the newest heartbeat are stale.
    max_lag_ticks: int = 3
    #: After the daemon announces a frame, :meth:`Client.wait_next` stays runnable this long at
    #: most instead of sleeping (s); 0 sleeps throughout (``ClientConfig::spin_for_frame``).
    spin_for_frame_s: float = 0.002
    #: After :meth:`SnapshotLoan.send`, yield the CPU so a daemon polling for the snapshot
    #: takes it at once (``ClientConfig::yield_after_publish``).
    yield_after_send: bool = True
    #: The map (``Heartbeat.map_id``, as ``hatn inspect`` and ``hatnd --check`` print it: 16
    #: hex digits, or an int) whose frame this client's positions are in: a frame of another
    #: map, or of a daemon without one, is stale (``OTHER_MAP``). None takes any map.
    expect_map: Optional[object] = None


def _map_id(value) -> Optional[int]:
    if value is None or isinstance(value, int):
        return value
    return int(str(value).strip(), 16)


class StaleReason(enum.Enum):
    #: No heartbeat for ``detail`` seconds: the daemon is dead, hung or restarting.
    DAEMON_SILENT = "daemon_silent"
    #: The frame was written by another daemon instance (``detail``) than the one beating now.
    OTHER_INSTANCE = "other_instance"
    #: The frame is ``detail`` seconds old, older than ``max_frame_age_s``.
    TOO_OLD = "too_old"
    #: The daemon has ticked ``detail`` times since the frame, more than ``max_lag_ticks``.
    LAGGING = "lagging"
    #: The frame is in another map's frame (``detail``: its map id) than ``expect_map``.
    OTHER_MAP = "other_map"


@dataclasses.dataclass(frozen=True)
class Freshness:
    """``Fresh`` when ``reason`` is None; ``detail`` holds the number behind a stale reason."""

    reason: Optional[StaleReason] = None
    detail: float = 0.0

    @property
    def is_fresh(self) -> bool:
        return self.reason is None

    def __str__(self) -> str:
        return "fresh" if self.reason is None else f"stale ({self.reason.value}: {self.detail:g})"


FRESH = Freshness()


@dataclasses.dataclass
class ClientStats:
    frames_received: int = 0
    heartbeats_received: int = 0
    #: Daemon instances seen after the first (restarts).
    daemon_restarts: int = 0
    #: Port rebuilds after an IPC error.
    reconnects: int = 0
    #: Frames :meth:`Client.wait_next` found while staying awake after an announcement.
    frames_met_awake: int = 0


def predictions(frame) -> Iterator:
    """The valid ``AgentPrediction`` entries of a frame record (``len`` clamped), views."""
    agents = frame.agents
    for i in range(min(int(frame.len), _native.MAX_AGENTS)):
        yield agents[i]


def find(frame, track_id: int):
    """The entry of ``track_id`` in a frame record, or None."""
    n = min(int(frame.len), _native.MAX_AGENTS)
    rows = np.flatnonzero(frame["agents"]["track_id"][:n] == track_id)
    return frame.agents[rows[0]] if rows.size else None


def is_predicted(a) -> bool:
    """Whether the entry carries a usable prediction (no rejection bit, at least one mode)."""
    return int(a.status) & _native.STATUS_REJECTED_ANY == 0 and int(a.num_modes) > 0


def _mode(a, mode: int):
    if not 0 <= mode < min(int(a.num_modes), _native.MAX_MODES):
        raise IndexError(f"track {a.track_id} has {a.num_modes} modes, no mode {mode}")
    return a.modes[mode]


def points(a, mode: int = 0):
    """Mode ``mode``'s predicted positions, a (T_F, 2) float32 numpy view (no copy)."""
    return _mode(a, mode).points


def sigma(a, mode: int = 0):
    """Mode ``mode``'s one-sigma position uncertainty per step, a (T_F,) float32 view."""
    return _mode(a, mode).sigma


class FrameRef:
    """A frame held in shared memory, with its freshness judged when the client took it.

    The frame's header fields (``seq``, ``source_seq``, ``stamp_ns``, ``instance``, ``len``,
    ``map_id``, ...) are attributes; :attr:`frame` is the whole ``PredictionFrame`` as a
    read-only numpy record over the shared memory."""

    __slots__ = ("_native", "_frame")

    def __init__(self, native):
        self._native = native
        self._frame = None

    @property
    def frame(self):
        """The ``PredictionFrame`` record, a view of the shared memory (no copy)."""
        if self._frame is None:
            arr = np.frombuffer(self._native, dtype=DTYPES["PredictionFrame"], count=1)
            self._frame = arr.view(np.recarray)[0]
        return self._frame

    @property
    def freshness(self) -> Freshness:
        reason, detail = self._native.freshness
        return FRESH if reason is None else Freshness(StaleReason(reason), detail)

    @property
    def is_fresh(self) -> bool:
        return self._native.is_fresh

    @property
    def age_s(self) -> Optional[float]:
        """Seconds since the daemon published the frame, when the daemon that wrote it beats."""
        return self._native.age_s

    def __getattr__(self, name):
        return getattr(self._native, name)

    def agents(self) -> list:
        """The valid ``AgentPrediction`` entries, views into the frame."""
        return list(predictions(self.frame))

    def get(self, track_id: int):
        return find(self.frame, track_id)

    def points(self):
        """Every predicted point of the frame, a (MAX_AGENTS, MAX_MODES, T_F, 2) float32 numpy
        view of the shared memory (no copy); rows past ``len`` and modes past ``num_modes`` are
        not valid."""
        return self.frame["agents"]["modes"]["points"]

    def array(self):
        """The whole frame as a numpy structured record view (no copy): fields of a record
        are attributes (``frame.array().agents[0].track_id``), fields across an array of
        them items (``frame.array()["agents"]["status"]``)."""
        return self.frame

    def __repr__(self) -> str:
        n = self._native
        return (
            f"FrameRef(seq={n.seq}, source_seq={n.source_seq}, instance={n.instance}, "
            f"len={n.len}, {self.freshness})"
        )


@dataclasses.dataclass
class AgentRef:
    """One agent's prediction in the newest frame (``prediction``: its record, a view)."""

    prediction: object
    freshness: Freshness

    @property
    def is_fresh(self) -> bool:
        return self.freshness.is_fresh

    def __getattr__(self, name):
        return getattr(self.prediction, name)

    def points(self, mode: int = 0):
        return points(self.prediction, mode)


class SnapshotLoan:
    """A perception snapshot loaned in shared memory: :meth:`push` agents into it in place,
    then :meth:`send`. Dropping the loan unsent returns the memory."""

    __slots__ = ("_native",)

    def __init__(self, native):
        self._native = native

    def push(self, agent=None, **fields) -> bool:
        """Appends ``agent`` (an :func:`AgentState` record) or an agent of keyword fields
        (track_id, kind, x, y, vx, vy, yaw, length, width); ``False`` when full."""
        if agent is not None:
            return self._native.push(agent.tobytes())
        return self._native.push(**fields)

    @property
    def len(self) -> int:
        return self._native.len

    def send(self) -> int:
        """Publishes the snapshot and wakes the daemon; returns how many daemons received it."""
        return self._native.send()


class Client:
    """A connection to ``hatnd``: the Rust ``hatn_client::Client``. Calls may come from any
    thread (one at a time); a blocking call releases the GIL."""

    __slots__ = ("_native", "_config")

    def __init__(self, native, config: ClientConfig):
        self._native = native
        self._config = config

    @classmethod
    def connect(cls, config: Optional[ClientConfig] = None) -> "Client":
        """Opens the daemon's services under ``config.prefix``, waiting up to
        ``config.timeout_s`` for the daemon and its first heartbeat. Raises :class:`Timeout`,
        or :class:`IncompatibleLayout` when the daemon speaks another wire layout."""
        config = config or ClientConfig()
        native = _native.connect(
            config.prefix,
            config.timeout_s,
            config.heartbeat_timeout_s,
            config.max_frame_age_s,
            config.max_lag_ticks,
            config.spin_for_frame_s,
            config.yield_after_send,
            _map_id(config.expect_map),
        )
        return cls(native, config)

    @property
    def config(self) -> ClientConfig:
        return self._config

    @property
    def stats(self) -> ClientStats:
        return ClientStats(*self._native.stats())

    def last_heartbeat(self):
        """A copy of the newest heartbeat (its fields as attributes), or None."""
        d = self._native.last_heartbeat()
        return None if d is None else types.SimpleNamespace(**d)

    def map(self) -> Optional[tuple]:
        """``(map_id, projection)`` of the daemon beating now (0 and ``PROJECTION_NONE``
        without a map), or None before its first heartbeat."""
        return self._native.map()

    def daemon_alive(self) -> bool:
        """Whether the daemon beat within ``heartbeat_timeout_s``."""
        return self._native.daemon_alive()

    def latest(self) -> Optional[FrameRef]:
        """The newest frame, or None before the first frame arrived."""
        f = self._native.latest()
        return None if f is None else FrameRef(f)

    def get(self, track_id: int) -> Optional[AgentRef]:
        """The newest prediction of one track, or None."""
        got = self._native.get(track_id)
        if got is None:
            return None
        native, i = got
        f = FrameRef(native)
        return AgentRef(f.frame.agents[i], f.freshness)

    def wait_next(self, timeout_s: float) -> Optional[FrameRef]:
        """Waits up to ``timeout_s`` for a frame newer than the last one this call returned;
        None on time-out. A Ctrl-C raises KeyboardInterrupt out of the wait (within 50 ms); a
        signal whose handler returns does not end it."""
        f = self._native.wait_next(timeout_s)
        return None if f is None else FrameRef(f)

    def loan_snapshot(self, seq: int, stamp_ns: int) -> SnapshotLoan:
        """Loans an empty snapshot (this layout version, ``seq``, ``stamp_ns``) in shared
        memory, so the perception side writes its agents in place."""
        return SnapshotLoan(self._native.loan_snapshot(seq, stamp_ns))

    def publish(self, snapshot) -> int:
        """Copies ``snapshot`` (a :func:`PerceptionSnapshot` record) into shared memory,
        publishes it and notifies the daemon; returns how many daemons received it."""
        return self._native.publish(snapshot.tobytes())

    def close(self) -> None:
        """Releases the ports (also done when the client is collected); frames still held
        stay valid."""
        self._native.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def connect(prefix: str = _native.DEFAULT_PREFIX, timeout_s: float = 5.0, **settings) -> Client:
    """``Client.connect(ClientConfig(prefix, timeout_s, ...))``."""
    return Client.connect(ClientConfig(prefix=prefix, timeout_s=timeout_s, **settings))

