"""INTERACTION CSV recordings, read the way ``hatn`` reads them (daemon/src/data/reader.rs).

Columns are found by name (``track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,
length,width``, optionally a leading ``case_id``). A plain file is one recording; in the
``case_id`` layout each case is its own recording named ``<stem>_case<case>`` with track ids
``case * 1000 + track``. Only vehicles are kept (as ``hatn replay`` does), tracks are sorted by
id and must be contiguous in frames. A malformed line raises :class:`DataError` naming the file
and line.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from typing import Dict, List, Optional

from . import _wire as w

#: INTERACTION ``agent_type`` strings -> AgentState.kind.
KINDS = {
    "car": w.KIND_CAR,
    "truck": w.KIND_TRUCK,
    "truck_bus": w.KIND_TRUCK,
    "bus": w.KIND_BUS,
    "motorcycle": w.KIND_MOTORCYCLE,
    "bicycle": w.KIND_BICYCLE,
    "pedestrian": w.KIND_PEDESTRIAN,
    "pedestrian/bicycle": w.KIND_PEDESTRIAN,
}
VEHICLE_KINDS = {w.KIND_CAR, w.KIND_TRUCK, w.KIND_BUS, w.KIND_MOTORCYCLE}
CASE_TRACK_ID_LIMIT = 1000
DEFAULT_SIZE_M = 1.0


class DataError(Exception):
    pass


@dataclasses.dataclass
class Track:
    id: int
    kind: int
    length: float
    width: float
    #: One row per frame, contiguous: (frame, timestamp_ms, x, y, vx, vy, yaw).
    frames: List[int]
    x: List[float]
    y: List[float]
    vx: List[float]
    vy: List[float]
    yaw: List[float]

    @property
    def first_frame(self) -> int:
        return self.frames[0]

    @property
    def last_frame(self) -> int:
        return self.frames[-1]

    def index(self, frame: int) -> Optional[int]:
        i = frame - self.frames[0]
        return i if 0 <= i < len(self.frames) else None


@dataclasses.dataclass
class Recording:
    name: str
    path: str
    #: Sorted by track id.
    tracks: List[Track]

    @property
    def first_frame(self) -> int:
        return min((t.first_frame for t in self.tracks), default=0)

    @property
    def last_frame(self) -> int:
        return max((t.last_frame for t in self.tracks), default=-1)


def _finite(s: str, name: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise ValueError(f"`{name}` is not a number: {s!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"`{name}` is not finite: {s!r}")
    return v


def _integer(s: str, name: str) -> int:
    try:
        return int(s)
    except ValueError:
        pass
    try:
        v = float(s)
    except ValueError:
        raise ValueError(f"`{name}` is not an integer: {s!r}") from None
    if math.isfinite(v) and v == int(v) and abs(v) < 9.0e15:
        return int(v)
    raise ValueError(f"`{name}` is not an integer: {s!r}")


def read_file(path: str) -> List[Recording]:
    """The recordings of one INTERACTION CSV file (one, or one per case)."""
    stem = os.path.splitext(os.path.basename(path))[0]
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise DataError(f"{path}: empty file: no header line") from None
        lower = [h.lower() for h in header]

        def find(name):
            return lower.index(name) if name in lower else None

        def need(name):
            i = find(name)
            if i is None:
                raise DataError(f"{path}:1: header lacks column `{name}`")
            return i

        c_case = find("case_id")
        c_track, c_frame, c_ts = need("track_id"), need("frame_id"), need("timestamp_ms")
        c_type, c_x, c_y, c_vx, c_vy = (need(n) for n in ("agent_type", "x", "y", "vx", "vy"))
        c_psi, c_len, c_wid = find("psi_rad"), find("length"), find("width")
        sizes = [c_psi, c_len, c_wid]
        if any(c is not None for c in sizes) and any(c is None for c in sizes):
            raise DataError(f"{path}:1: header has some but not all of `psi_rad,length,width`")

        # case -> track id -> rows (line, kind, length, width, frame, ts, x, y, vx, vy, yaw)
        cases: Dict[int, Dict[int, list]] = {}
        for line_no, rec in enumerate(reader, start=2):
            if not rec:
                continue
            rec = [f.strip() for f in rec]
            try:
                if len(rec) != len(header):
                    raise ValueError(
                        f"expected {len(header)} fields as in the header, found {len(rec)}"
                    )
                kind = KINDS.get(rec[c_type])
                if kind is None:
                    raise ValueError(f"unknown agent_type {rec[c_type]!r}")
                tid = rec[c_track]
                if kind not in VEHICLE_KINDS and tid[:1] in ("P", "p"):
                    tid = tid[1:]
                track = int(tid)
                if not 0 <= track <= 0xFFFFFFFF:
                    raise ValueError(f"`track_id` {track} is out of range")
                case = _integer(rec[c_case], "case_id") if c_case is not None else None
                frame = _integer(rec[c_frame], "frame_id")
                ts = _integer(rec[c_ts], "timestamp_ms")
                x, y = _finite(rec[c_x], "x"), _finite(rec[c_y], "y")
                vx, vy = _finite(rec[c_vx], "vx"), _finite(rec[c_vy], "vy")
                if c_psi is not None:
                    yaw = _finite(rec[c_psi], "psi_rad")
                    length = _finite(rec[c_len], "length")
                    width = _finite(rec[c_wid], "width")
                else:
                    yaw, length, width = math.atan2(vy, vx), DEFAULT_SIZE_M, DEFAULT_SIZE_M
                if length <= 0 or width <= 0:
                    raise ValueError("footprint must be positive")
            except ValueError as e:
                raise DataError(f"{path}:{line_no}: {e}") from None
            if case is not None:
                if track >= CASE_TRACK_ID_LIMIT or case * CASE_TRACK_ID_LIMIT + track > 0xFFFFFFFF:
                    raise DataError(f"{path}:{line_no}: track_id {track} of case {case} too large")
                tid_full = case * CASE_TRACK_ID_LIMIT + track
            else:
                tid_full = track
            row = (line_no, kind, length, width, frame, ts, x, y, vx, vy, yaw)
            cases.setdefault(case if case is not None else 0, {}).setdefault(tid_full, []).append(row)
    if not cases:
        cases[0] = {}
    out = []
    for case in sorted(cases):
        tracks = []
        for tid in sorted(cases[case]):
            rows = sorted(cases[case][tid], key=lambda r: r[4])  # stable, like Rust
            for a, b in zip(rows, rows[1:]):
                if b[4] == a[4]:
                    raise DataError(f"{path}:{max(a[0], b[0])}: track {tid} has frame {b[4]} twice")
                if b[4] != a[4] + 1:
                    raise DataError(f"{path}:{b[0]}: track {tid} jumps from frame {a[4]} to {b[4]}")
                if b[1] != rows[0][1]:
                    raise DataError(f"{path}:{b[0]}: track {tid} changes agent_type")
            first = rows[0]
            if first[1] not in VEHICLE_KINDS:
                continue
            tracks.append(
                Track(
                    id=tid,
                    kind=first[1],
                    length=first[2],
                    width=first[3],
                    frames=[r[4] for r in rows],
                    x=[r[6] for r in rows],
                    y=[r[7] for r in rows],
                    vx=[r[8] for r in rows],
                    vy=[r[9] for r in rows],
                    yaw=[r[10] for r in rows],
                )
            )
        name = f"{stem}_case{case}" if c_case is not None else stem
        out.append(Recording(name=name, path=path, tracks=tracks))
    return out
