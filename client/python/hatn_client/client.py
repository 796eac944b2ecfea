"""The Python counterpart of the Rust crate ``hatn-client``.

Everything goes through iceoryx2 shared memory, read and written in place:

- :meth:`Client.latest` borrows the newest :class:`PredictionFrame` (a ctypes view of the
  sample's memory, no copy), :meth:`Client.get` one agent's prediction in it,
  :meth:`Client.wait_next` blocks until the daemon publishes the next frame;
- :meth:`Client.loan_snapshot` / :meth:`Client.publish` feed perception snapshots in, each
  followed by a notification of the perception event service, so hatnd wakes at once;
- every frame comes with a :class:`Freshness` judged from the daemon's heartbeat, exactly as the
  Rust client judges it.

A borrowed frame (and every ctypes object or numpy array taken from it) keeps its iceoryx2
sample alive, so the memory cannot change under it. hatnd lets a subscriber borrow two samples
at once, the client's newest and the next one arriving: keep no frame older than the last one
the client returned (``frame = client.wait_next(...)`` in a loop does that), or the next call
raises :class:`ClientError` asking you to drop it.
"""

from __future__ import annotations

import ctypes
import dataclasses
import enum
import os
import pwd
import re
import time
from typing import Iterator, Optional

import iceoryx2 as iox2

from . import _wire as w
from ._wire import AgentPrediction, AgentState, Heartbeat, PerceptionSnapshot, PredictionFrame

try:  # numpy is optional for the client itself; the views need it.
    import numpy as np
except ImportError:  # pragma: no cover
    np = None

__all__ = [
    "AgentRef",
    "Client",
    "ClientConfig",
    "ClientError",
    "ClientStats",
    "FrameRef",
    "Freshness",
    "IncompatibleLayout",
    "InvalidPrefix",
    "OtherUser",
    "SnapshotLoan",
    "StaleReason",
    "Timeout",
    "connect",
]

#: How long one poll sleeps while waiting, so heartbeats and restarts are noticed (s).
WAIT_SLICE_S = 0.020
#: Least time between two attempts to rebuild broken ports (s).
REBUILD_INTERVAL_S = 0.100


class ClientError(Exception):
    """Why a call failed; ``str()`` is one line a user can act on."""


class Timeout(ClientError):
    def __init__(self, prefix: str, waited_s: float):
        super().__init__(
            f"no hatnd answered on prefix '{prefix}' within {waited_s:.3f} s "
            f"(is hatnd running with --prefix {prefix}?)"
        )
        self.prefix = prefix
        self.waited_s = waited_s


class IncompatibleLayout(ClientError):
    def __init__(self, prefix: str, service: str):
        super().__init__(
            f"hatnd on prefix '{prefix}' uses another wire layout than this client "
            f"(layout v{w.LAYOUT_VERSION}, service '{service}'): use the hatn_client generated "
            "from the same hatn-types as the daemon"
        )
        self.prefix = prefix
        self.service = service


class InvalidPrefix(ClientError):
    def __init__(self, prefix: str):
        super().__init__(f"invalid service prefix '{prefix}' (use letters, digits, '-', '_' and '/')")


class OtherUser(ClientError):
    """iceoryx2's files belong to another user: iceoryx2 0.10 lets only their owner use them,
    so every process of a deployment runs as one user (the Rust ``ClientError::OtherUser``)."""

    def __init__(self, root: str, owner_uid: int, uid: int):
        def named(u: int) -> str:
            try:
                return f"'{pwd.getpwuid(u).pw_name}' (uid {u})"
            except KeyError:
                return f"uid {u}"

        try:
            owner = pwd.getpwuid(owner_uid).pw_name
        except KeyError:
            owner = str(owner_uid)
        super().__init__(
            f"iceoryx2's shared memory ({root}) belongs to user {named(owner_uid)} and this "
            f"process runs as {named(uid)}: iceoryx2 0.10 lets only its owner use it, so run "
            f"hatnd and every planner, perception and tool process of this deployment as "
            f"'{owner}' (or, when none runs, remove {root} and start them all as one user)"
        )
        self.root = root
        self.owner_uid = owner_uid
        self.uid = uid


def _check_owner() -> None:
    """Raises :class:`OtherUser` when iceoryx2's root directory exists, belongs to another
    user and is not open to all, and this process is not root (as ``hatn_types::access``)."""
    root = iox2.config.global_config().global_cfg.root_path.to_string()
    try:
        st = os.stat(root.rstrip("/") or "/")
    except OSError:
        return  # not created yet: this process's to create
    uid = os.geteuid()
    if uid == 0 or st.st_uid == uid or st.st_mode & 0o002:
        return
    raise OtherUser(root, st.st_uid, uid)


@dataclasses.dataclass
class ClientConfig:
    """How a :class:`Client` finds and judges its daemon (the Rust ``ClientConfig``)."""

    #: Service prefix of the deployment (``hatnd --prefix``).
    prefix: str = w.DEFAULT_PREFIX
    #: How long :meth:`Client.connect` waits for the daemon and its first heartbeat (s).
    timeout_s: float = 5.0
    #: The daemon counts as gone after this long without a heartbeat (s).
    heartbeat_timeout_s: float = 0.5
    #: Frames older than this (daemon clock, publish to now) are stale (s).
    max_frame_age_s: float = 0.3
    #: Frames more than this many daemon ticks behind the newest heartbeat are stale.
    max_lag_ticks: int = 3
    #: After the daemon announces a frame (``FRAME_EVENT_SOON``), :meth:`Client.wait_next`
    #: stays runnable this long at most, polling and yielding its CPU, instead of sleeping
    #: until the frame's own notification (s); 0 sleeps throughout.
    spin_for_frame_s: float = 0.002
    #: After :meth:`SnapshotLoan.send`, yield the CPU (``os.sched_yield``): a daemon expecting
    #: the snapshot polls for it, runnable, and on two cores often on this CPU, so it takes
    #: the snapshot at once instead of when this thread next blocks. ``False`` carries on (a
    #: yield can give a busy process beside it the CPU for the rest of its time slice).
    yield_after_send: bool = True
    #: The map (``Heartbeat.map_id``, as ``hatn inspect`` and ``hatnd --check`` print it:
    #: 16 hex digits, or an int) whose frame this client's positions are in: a frame of
    #: another map, or of a daemon without one, is stale (``OTHER_MAP``). None takes any map.
    expect_map: Optional[object] = None


def _map_id(value) -> Optional[int]:
    if value is None or isinstance(value, int):
        return value
    return int(str(value).strip(), 16)


class StaleReason(enum.Enum):
    #: No heartbeat for ``silent_for_s``: the daemon is dead, hung or restarting.
    DAEMON_SILENT = "daemon_silent"
    #: The frame was written by another daemon instance than the one beating now.
    OTHER_INSTANCE = "other_instance"
    #: The frame is older than ``max_frame_age_s``.
    TOO_OLD = "too_old"
    #: The daemon has ticked more than ``max_lag_ticks`` times since the frame.
    LAGGING = "lagging"
    #: The frame is in another map's frame than ``expect_map`` (``detail``: its map id).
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


def _view(cls, sample):
    """A ctypes ``cls`` over the sample's payload that keeps the sample alive."""
    obj = cls.from_address(sample.payload_ptr)
    obj._hatn_sample = sample
    return obj


def predictions(frame: PredictionFrame) -> Iterator[AgentPrediction]:
    """The valid entries of ``frame`` (``len`` clamped), each a view into the frame."""
    for i in range(min(frame.len, w.MAX_AGENTS)):
        yield frame.agents[i]


def find(frame: PredictionFrame, track_id: int) -> Optional[AgentPrediction]:
    """The entry of ``track_id`` in ``frame``, or None."""
    for a in predictions(frame):
        if a.track_id == track_id:
            return a
    return None


def is_predicted(a: AgentPrediction) -> bool:
    """Whether the entry carries a usable prediction (no rejection bit, at least one mode)."""
    return a.status & w.STATUS_REJECTED_ANY == 0 and a.num_modes > 0


def points(a: AgentPrediction, mode: int = 0):
    """Mode ``mode``'s predicted positions, a (T_F, 2) float32 numpy view (no copy)."""
    if not 0 <= mode < min(a.num_modes, w.MAX_MODES):
        raise IndexError(f"track {a.track_id} has {a.num_modes} modes, no mode {mode}")
    return np.ctypeslib.as_array(a.modes[mode].points)


def sigma(a: AgentPrediction, mode: int = 0):
    """Mode ``mode``'s one-sigma position uncertainty per step, a (T_F,) float32 view."""
    if not 0 <= mode < min(a.num_modes, w.MAX_MODES):
        raise IndexError(f"track {a.track_id} has {a.num_modes} modes, no mode {mode}")
    return np.ctypeslib.as_array(a.modes[mode].sigma)


class FrameRef:
    """A frame borrowed in place from shared memory, with its freshness judged at borrow time."""

    __slots__ = ("_sample", "frame", "freshness", "age_s")

    def __init__(self, sample, frame: PredictionFrame, freshness: Freshness, age_s):
        self._sample = sample
        #: The :class:`PredictionFrame` itself, a ctypes view of the shared memory.
        self.frame = frame
        self.freshness = freshness
        #: Seconds since the daemon published the frame, when the daemon that wrote it beats.
        self.age_s = age_s

    @property
    def is_fresh(self) -> bool:
        return self.freshness.is_fresh

    def __getattr__(self, name):
        # seq, source_seq, stamp_ns, compute_ns, instance, ... of the frame.
        return getattr(self.frame, name)

    def agents(self) -> list:
        """The valid :class:`AgentPrediction` entries, views into the frame."""
        return list(predictions(self.frame))

    def get(self, track_id: int) -> Optional[AgentPrediction]:
        return find(self.frame, track_id)

    def points(self):
        """Every predicted point of the frame, a (MAX_AGENTS, MAX_MODES, T_F, 2) float32 numpy
        view of the shared memory (no copy); rows past ``len`` and modes past ``num_modes`` are
        not valid."""
        return _frame_array(self.frame)["agents"]["modes"]["points"]

    def array(self):
        """The whole frame as a numpy structured array view (no copy)."""
        return _frame_array(self.frame)

    def __repr__(self) -> str:
        f = self.frame
        return (
            f"FrameRef(seq={f.seq}, source_seq={f.source_seq}, instance={f.instance}, "
            f"len={f.len}, {self.freshness})"
        )


def _frame_array(frame: PredictionFrame):
    if np is None:
        raise ClientError("numpy is not installed: pip install numpy")
    buf = (ctypes.c_char * ctypes.sizeof(PredictionFrame)).from_address(ctypes.addressof(frame))
    buf._hatn_base = frame  # keeps the sample alive as long as the array
    return np.frombuffer(buf, dtype=np.dtype(PredictionFrame), count=1)[0]


@dataclasses.dataclass
class AgentRef:
    """One agent's prediction borrowed in place from the newest frame."""

    prediction: AgentPrediction
    freshness: Freshness

    @property
    def is_fresh(self) -> bool:
        return self.freshness.is_fresh

    def __getattr__(self, name):
        return getattr(self.prediction, name)

    def points(self, mode: int = 0):
        return points(self.prediction, mode)


class SnapshotLoan:
    """A perception snapshot loaned in shared memory: fill it, then :meth:`send`.

    ``snapshot`` is the :class:`PerceptionSnapshot` in the loaned memory, already cleared
    (this layout version, ``seq``, ``stamp_ns``, no agents). Dropping the loan unsent returns
    the memory.
    """

    def __init__(self, sample, notifier, yield_after: bool = True):
        self._sample = sample
        self._notifier = notifier
        self._yield_after = yield_after
        self.snapshot: PerceptionSnapshot = PerceptionSnapshot.from_address(sample.payload_ptr)

    def push(self, agent: Optional[AgentState] = None, **fields) -> bool:
        """Appends ``agent`` (or an agent built from keyword fields: track_id, kind, x, y, vx,
        vy, yaw, length, width); ``False`` when the snapshot is full."""
        s = self.snapshot
        i = s.len
        if i >= w.MAX_AGENTS:
            return False
        slot = s.agents[i]
        if agent is not None:
            ctypes.memmove(ctypes.addressof(slot), ctypes.addressof(agent), ctypes.sizeof(AgentState))
        else:
            ctypes.memset(ctypes.addressof(slot), 0, ctypes.sizeof(AgentState))
            for k, v in fields.items():
                setattr(slot, k, v)
        s.len = i + 1
        return True

    def send(self) -> int:
        """Publishes the snapshot and wakes the daemon; returns how many daemons received it."""
        if self._sample is None:
            raise ClientError("snapshot already sent")
        sample, self._sample = self._sample, None
        self.snapshot = None
        try:
            n = sample.assume_init().send()
        except Exception as e:  # noqa: BLE001 - iceoryx2 raises its own exception types
            raise ClientError(f"iceoryx2: sending a snapshot failed: {e!r}") from e
        # Wake the daemon; a lost wake-up only delays the tick to its next poll.
        try:
            self._notifier.notify()
        except Exception:  # noqa: BLE001
            pass
        # See ClientConfig.yield_after_send.
        if self._yield_after and hasattr(os, "sched_yield"):
            os.sched_yield()
        return n


_PREFIX_RE = re.compile(r"^[A-Za-z0-9_./-]+$")


def _check_prefix(prefix: str) -> None:
    if not _PREFIX_RE.match(prefix or ""):
        raise InvalidPrefix(prefix)


def _service_name(prefix: str, leaf: str):
    try:
        return iox2.ServiceName.new(f"{prefix}/{leaf}")
    except Exception as e:  # noqa: BLE001
        raise InvalidPrefix(prefix) from e


def _error_kind(e: Exception) -> str:
    return str(e.args[0]) if e.args else type(e).__name__


#: Open errors that mean "the daemon has not created it (yet)".
_NOT_YET = {
    "DoesNotExist",
    "IsMarkedForDestruction",
    "HangsInCreation",
    "ServiceInCorruptedState",
    "InternalFailure",
}


class _Ports:
    __slots__ = (
        "predictions",
        "frame_guard",
        "waitset",
        "frame_events",
        "heartbeat",
        "perception",
        "notifier",
    )

    def __init__(self, predictions, frame_events, waitset, frame_guard, heartbeat):
        self.predictions = predictions
        self.frame_events = frame_events
        #: The WaitSet that waits for ``frame_events`` (see Client.wait_next), and the guard
        #: that keeps the listener attached to it.
        self.waitset = waitset
        self.frame_guard = frame_guard
        self.heartbeat = heartbeat
        self.perception = None
        self.notifier = None

    def release(self) -> None:
        """Detaches the listener from the WaitSet and releases both now; the other ports go
        with the last reference to this object."""
        guard, self.frame_guard = self.frame_guard, None
        waitset, self.waitset = self.waitset, None
        for obj in (guard, waitset):  # the guard first: it works on the WaitSet
            if obj is not None:
                try:
                    obj.delete()
                except Exception:  # noqa: BLE001 - released either way
                    pass


def _open_pubsub(node, prefix: str, leaf: str, payload):
    """The port factory, or None while the daemon has not created the service. Opens only
    (hatnd creates the services and owns their QoS), so no setting can conflict."""
    try:
        return node.service_builder(_service_name(prefix, leaf)).publish_subscribe(payload).open()
    except iox2.PublishSubscribeOpenError as e:
        kind = _error_kind(e)
        if kind == "IncompatibleTypes":
            raise IncompatibleLayout(prefix, f"{prefix}/{leaf}") from e
        if kind in _NOT_YET:
            return None
        raise ClientError(f"iceoryx2: opening '{prefix}/{leaf}' failed: {kind}") from e


def _open_event(node, prefix: str, leaf: str):
    try:
        return node.service_builder(_service_name(prefix, leaf)).event().open()
    except iox2.EventOpenError:
        return None


def _open_ports(node, prefix: str) -> Optional[_Ports]:
    hb = _open_pubsub(node, prefix, w.SERVICE_HEARTBEAT, Heartbeat)
    if hb is None:
        return None
    pred = _open_pubsub(node, prefix, w.SERVICE_PREDICTIONS, PredictionFrame)
    if pred is None:
        return None
    events = _open_event(node, prefix, w.SERVICE_PREDICTIONS)
    if events is None:
        return None
    try:
        listener = events.listener_builder().create()
        # wait_next waits through a WaitSet with the listener attached, not with the listener's
        # own timed_wait: that ends on a socket time-out the kernel rounds up to its tick,
        # milliseconds late. Signal handling off: a library must not take the application's
        # SIGINT/SIGTERM (a Ctrl-C stays Python's KeyboardInterrupt).
        waitset = (
            iox2.WaitSetBuilder.new()
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        return _Ports(
            predictions=pred.subscriber_builder().create(),
            frame_events=listener,
            waitset=waitset,
            frame_guard=waitset.attach_notification(listener),
            heartbeat=hb.subscriber_builder().create(),
        )
    except Exception as e:  # noqa: BLE001
        raise ClientError(f"iceoryx2: creating the client ports failed: {e!r}") from e


class Client:
    """A connection to ``hatnd`` (the Rust ``hatn_client::Client``). Not thread-safe: use one
    per thread."""

    def __init__(self, config: ClientConfig, node, ports: _Ports):
        self._config = config
        self._node = node
        self._ports: Optional[_Ports] = ports
        self._held = None  # (sample, PredictionFrame view)
        self._last_returned = None  # (instance, seq)
        self._heartbeat: Optional[Heartbeat] = None
        self._last_rebuild_try = None
        self._cleaned_for_silence = False
        self.stats = ClientStats()

    # -- connecting ---------------------------------------------------------------------------

    @classmethod
    def connect(cls, config: Optional[ClientConfig] = None) -> "Client":
        """Opens the daemon's services under ``config.prefix``, waiting up to
        ``config.timeout_s`` for the daemon and its first heartbeat. Raises :class:`Timeout`,
        or :class:`IncompatibleLayout` when the daemon speaks another wire layout."""
        config = config or ClientConfig()
        _check_prefix(config.prefix)
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        # iceoryx2 says only "InternalError" to a process of another user than its files'.
        _check_owner()
        try:
            node = (
                iox2.NodeBuilder.new()
                # A library must not take the application's SIGINT/SIGTERM.
                .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                .create(iox2.ServiceType.Ipc)
            )
        except Exception as e:  # noqa: BLE001
            raise ClientError(f"iceoryx2: creating a node failed: {e!r}") from e
        # A crashed process leaves its ports behind; clear them before opening.
        node.try_cleanup_dead_nodes()
        start = time.monotonic()
        while True:
            ports = _open_ports(node, config.prefix)
            if ports is not None:
                break
            if time.monotonic() - start >= config.timeout_s:
                raise Timeout(config.prefix, config.timeout_s)
            time.sleep(WAIT_SLICE_S)
        client = cls(config, node, ports)
        while client._heartbeat is None:
            client._pump_heartbeat()
            if client._heartbeat is not None:
                break
            if time.monotonic() - start >= config.timeout_s:
                raise Timeout(config.prefix, config.timeout_s)
            time.sleep(WAIT_SLICE_S)
        if client._heartbeat.layout_version != w.LAYOUT_VERSION:
            raise IncompatibleLayout(config.prefix, f"{config.prefix}/{w.SERVICE_HEARTBEAT}")
        return client

    @property
    def config(self) -> ClientConfig:
        return self._config

    def last_heartbeat(self) -> Optional[Heartbeat]:
        """A copy of the newest heartbeat seen, if any."""
        return self._heartbeat

    def map(self) -> Optional[tuple]:
        """``(map_id, projection)`` of the daemon beating now (``Heartbeat.map_id``, 0 without
        a map; ``Heartbeat.projection``, a ``PROJECTION_*`` value), or None before its first
        heartbeat."""
        hb = self._heartbeat
        return None if hb is None else (hb.map_id, hb.projection)

    def daemon_alive(self) -> bool:
        """Whether the daemon beat within ``heartbeat_timeout_s``."""
        self._pump_heartbeat()
        return (
            self._heartbeat is not None
            and self._silent_for() <= self._config.heartbeat_timeout_s
        )

    # -- reading ------------------------------------------------------------------------------

    def latest(self) -> Optional[FrameRef]:
        """The newest frame, borrowed in place, or None before the first frame arrived."""
        self._pump()
        return self._held_ref()

    def get(self, track_id: int) -> Optional[AgentRef]:
        """The newest prediction of one track, borrowed in place, or None."""
        self._pump()
        ref = self._held_ref()
        if ref is None:
            return None
        a = find(ref.frame, track_id)
        return None if a is None else AgentRef(a, ref.freshness)

    def wait_next(self, timeout_s: float) -> Optional[FrameRef]:
        """Waits up to ``timeout_s`` for a frame newer than the last one this call returned;
        None on time-out, which ends on time (0.1-0.2 ms after it). A Ctrl-C raises
        KeyboardInterrupt out of the wait; a signal whose handler returns does not end it."""
        deadline = time.monotonic() + max(timeout_s, 0.0)
        awake_until = None
        while True:
            self._pump()
            key = None
            if self._held is not None:
                f = self._held[1]
                key = (f.instance, f.seq)
            if key is not None and key != self._last_returned:
                self._last_returned = key
                if awake_until is not None:
                    self.stats.frames_met_awake += 1
                return self._held_ref()
            now = time.monotonic()
            if now >= deadline:
                return None
            if awake_until is not None and now < awake_until:
                # Runnable behind the daemon's threads, as the Rust client (see its wait_next).
                os.sched_yield()
                continue
            awake_until = None
            slice_s = min(deadline - now, WAIT_SLICE_S)
            # The WaitSet waits in epoll_wait, whose time-out is whole milliseconds rounded up:
            # the slice is cut down to whole milliseconds so it ends on time. (Time-outs of 0
            # and under 1 us return, unlike Listener.timed_wait's, so no least wait is needed.)
            slice_ms = int(slice_s * 1e3)
            ports = self._ports
            if ports is not None and slice_ms > 0:
                # Woken by the daemon's notification, or at the slice's end.
                try:
                    ready, _ = ports.waitset.wait_and_process_with_timeout(
                        iox2.Duration.from_millis(slice_ms)
                    )
                    # The WaitSet only reports readiness: drain the notifications (or the
                    # next wait wakes at once) and read their ids.
                    seen = ports.frame_events.try_wait() if ready else ()
                except Exception:  # noqa: BLE001
                    self._break_ports("waiting for a frame")
                    continue
                # Its WaitSetRunResult is not needed: without signal handling it is Interrupt
                # only after a signal whose Python handler returned (a Ctrl-C has raised
                # KeyboardInterrupt out of the call instead), and the loop just waits on.
                announced = any(a.id.as_value == w.FRAME_EVENT_SOON for a in seen)
                if announced and self._config.spin_for_frame_s > 0:
                    awake_until = time.monotonic() + self._config.spin_for_frame_s
            else:
                # No ports, or under 1 ms left, which a WaitSet cannot end on time: sleep it
                # (time.sleep ends on time), then poll; a frame published meanwhile is taken
                # by the pump above, at most that sub-millisecond rest late.
                time.sleep(slice_s)

    # -- writing ------------------------------------------------------------------------------

    def loan_snapshot(self, seq: int, stamp_ns: int) -> SnapshotLoan:
        """Loans an empty snapshot (this layout version, ``seq``, ``stamp_ns``) in shared
        memory, so the perception side writes its agents in place."""
        self._ensure_ports()
        ports = self._ports
        if ports is None:
            raise Timeout(self._config.prefix, 0.0)
        if ports.perception is None:
            self._open_perception(ports)
        try:
            sample = ports.perception.loan_uninit()
        except Exception as e:  # noqa: BLE001
            raise ClientError(f"iceoryx2: loaning a snapshot failed: {e!r}") from e
        size = ctypes.sizeof(PerceptionSnapshot)
        ctypes.memset(sample.payload_ptr, 0, size)
        snap = PerceptionSnapshot.from_address(sample.payload_ptr)
        snap.layout_version = w.LAYOUT_VERSION
        snap.len = 0
        snap.seq = seq
        snap.stamp_ns = stamp_ns
        return SnapshotLoan(sample, ports.notifier, self._config.yield_after_send)

    def publish(self, snapshot: PerceptionSnapshot) -> int:
        """Copies ``snapshot`` into shared memory, publishes it and notifies the daemon;
        returns how many daemons received it."""
        loan = self.loan_snapshot(snapshot.seq, snapshot.stamp_ns)
        ctypes.memmove(
            ctypes.addressof(loan.snapshot), ctypes.addressof(snapshot), ctypes.sizeof(PerceptionSnapshot)
        )
        return loan.send()

    # -- internals ----------------------------------------------------------------------------

    def _open_perception(self, ports: _Ports) -> None:
        prefix = self._config.prefix
        f = _open_pubsub(self._node, prefix, w.SERVICE_PERCEPTION, PerceptionSnapshot)
        ev = _open_event(self._node, prefix, w.SERVICE_PERCEPTION)
        if f is None or ev is None:
            raise Timeout(prefix, 0.0)
        try:
            ports.perception = f.publisher_builder().create()
            ports.notifier = ev.notifier_builder().create()
        except Exception as e:  # noqa: BLE001
            ports.perception = None
            raise ClientError(f"iceoryx2: creating the perception publisher failed: {e!r}") from e

    def _held_ref(self) -> Optional[FrameRef]:
        if self._held is None:
            return None
        sample, frame = self._held
        freshness, age = self._judge(frame)
        return FrameRef(sample, frame, freshness, age)

    def _silent_for(self) -> float:
        """Seconds since the newest heartbeat was *sent*: the daemon stamps with the machine's
        CLOCK_MONOTONIC, which time.monotonic_ns() reads too (a beat that sat in the queue
        while the daemon was stopped must not make it look alive)."""
        hb = self._heartbeat
        if hb is None:
            return float("inf")
        return max(time.monotonic_ns() - hb.stamp_ns, 0) * 1e-9

    def _judge(self, frame: PredictionFrame):
        hb = self._heartbeat
        if hb is None:
            return Freshness(StaleReason.DAEMON_SILENT, float("inf")), None
        now_ns = time.monotonic_ns()
        silent_for = max(now_ns - hb.stamp_ns, 0) * 1e-9
        cfg = self._config
        if silent_for > cfg.heartbeat_timeout_s:
            return Freshness(StaleReason.DAEMON_SILENT, silent_for), None
        if frame.instance != hb.instance:
            return Freshness(StaleReason.OTHER_INSTANCE, float(frame.instance)), None
        expected = _map_id(cfg.expect_map)
        if expected is not None and frame.map_id != expected:
            return Freshness(StaleReason.OTHER_MAP, float(frame.map_id)), None
        # Since the snapshot reached the daemon: publish to now, the compute time, and at most
        # the snapshot's wait in the daemon's queue (large after a stall).
        age = (
            max(now_ns - frame.published_ns, 0) + frame.compute_ns + frame.input_wait_ns
        ) * 1e-9
        if age > cfg.max_frame_age_s:
            return Freshness(StaleReason.TOO_OLD, age), age
        lag = max(hb.ticks - frame.seq, 0)
        if lag > cfg.max_lag_ticks:
            return Freshness(StaleReason.LAGGING, float(lag)), age
        return FRESH, age

    def _pump(self) -> None:
        """Takes in everything that arrived: the newest heartbeat and the newest frame."""
        try:
            self._ensure_ports()
        except ClientError:
            return
        self._pump_heartbeat()
        ports = self._ports
        if ports is None:
            return
        try:
            if not ports.predictions.has_samples():
                return
        except Exception:  # noqa: BLE001
            self._break_ports("receiving a frame")
            return
        # Let go of our reference first: if the caller holds no view of it, the sample goes
        # back to the daemon now and cannot count against the subscriber's borrow limit.
        previous, self._held = self._held, None
        newest = None
        try:
            while ports.predictions.has_samples():
                if newest is not None:
                    newest.delete()  # superseded before anyone saw it
                    newest = None
                s = ports.predictions.receive()
                if s is None:
                    break
                self.stats.frames_received += 1
                newest = s
        except iox2.ReceiveError as e:
            kind = _error_kind(e)
            if "Borrow" in kind or "borrow" in kind:
                self._held = previous
                raise ClientError(
                    "you hold too many frames: hatnd lets a subscriber borrow 2 samples; drop "
                    "older FrameRef/AgentRef objects and the numpy views taken from them"
                ) from e
            self._held = previous
            self._break_ports("receiving a frame")
            return
        if newest is None:
            self._held = previous
        else:
            self._held = (newest, _view(PredictionFrame, newest))
        del previous

    def _pump_heartbeat(self) -> None:
        ports = self._ports
        if ports is not None:
            try:
                while True:
                    s = ports.heartbeat.receive()
                    if s is None:
                        break
                    beat = Heartbeat.from_buffer_copy(
                        (ctypes.c_char * ctypes.sizeof(Heartbeat)).from_address(s.payload_ptr)
                    )
                    s.delete()
                    self.stats.heartbeats_received += 1
                    if self._heartbeat is not None and self._heartbeat.instance != beat.instance:
                        self.stats.daemon_restarts += 1
                    self._heartbeat = beat
                    self._cleaned_for_silence = False
            except Exception:  # noqa: BLE001
                self._break_ports("receiving a heartbeat")
        # A silent daemon may have died: clear its ports so a restarted one attaches cleanly.
        if (
            not self._cleaned_for_silence
            and self._heartbeat is not None
            and self._silent_for() > self._config.heartbeat_timeout_s
        ):
            self._cleaned_for_silence = True
            self._node.try_cleanup_dead_nodes()

    def _break_ports(self, what: str) -> None:
        ports, self._ports = self._ports, None
        if ports is not None:
            ports.release()

    def _ensure_ports(self) -> None:
        """Rebuilds the ports after an error, at most every REBUILD_INTERVAL_S, without waiting."""
        if self._ports is not None:
            return
        now = time.monotonic()
        if self._last_rebuild_try is not None and now - self._last_rebuild_try < REBUILD_INTERVAL_S:
            raise Timeout(self._config.prefix, 0.0)
        self._last_rebuild_try = now
        self._node.try_cleanup_dead_nodes()
        ports = _open_ports(self._node, self._config.prefix)
        if ports is None:
            raise Timeout(self._config.prefix, 0.0)
        self._ports = ports
        self.stats.reconnects += 1

    def close(self) -> None:
        """Releases the held frame and every port (also done when the client is collected)."""
        self._held = None
        ports, self._ports = self._ports, None
        if ports is not None:
            ports.release()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def connect(prefix: str = w.DEFAULT_PREFIX, timeout_s: float = 5.0, **settings) -> Client:
    """``Client.connect(ClientConfig(prefix, timeout_s, ...))``."""
    return Client.connect(ClientConfig(prefix=prefix, timeout_s=timeout_s, **settings))
