"""Replay an INTERACTION recording into a running hatnd and score what comes back.

The Python counterpart of ``hatn replay`` (daemon/src/cli/replay.rs), written so that both give
the same numbers on the same recording: every frame of the recording is published as one
perception snapshot (``Track::agent_state``: the CSV's x, y, vx, vy, psi_rad, length, width as
f32, tracks in id order), stamped 100 ms apart, cases 10 s apart; the answer to each snapshot
(the frame whose ``source_seq`` is its ``seq``) is awaited for up to 2 s; the most probable mode
is scored on the ``hatn eval`` samples (every vehicle window with T_H + T_F frames at stride 10,
without the vehicles the map cannot assign to a reference path), ADE and FDE at 0.3 s and 3 s.

Which vehicles the map assigns comes from ``hatn inspect --json`` (see :func:`unassigned_from_inspect`);
without it every window is scored.
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from typing import Dict, Iterable, List, Optional, Set

from . import _wire as w
from .client import Client, ClientError, find, is_predicted
from .interaction import Recording

FRAME_NS = 100_000_000
#: Seconds of silence between two recordings, so hatnd forgets the previous clip's tracks.
GAP_BETWEEN_RECORDINGS_NS = 10_000_000_000
MAX_UNANSWERED_IN_A_ROW = 20
DEFAULT_STRIDE = 10
SHORT_STEPS = 3


class Welford:
    """Running mean and population standard deviation, as the Rust ``eval::metrics::Welford``."""

    def __init__(self):
        self.n = 0.0
        self.mean = 0.0
        self.m2 = 0.0

    def add(self, x: float) -> None:
        self.n += 1.0
        d = x - self.mean
        self.mean += d / self.n
        self.m2 += d * (x - self.mean)

    def summary(self):
        if self.n == 0:
            return math.nan, math.nan
        return self.mean, math.sqrt(self.m2 / self.n)


class Errors:
    """ADE/FDE at 0.3 s and 3 s over samples (the Rust ``ErrorAccumulator``)."""

    def __init__(self):
        self.ade_3s, self.fde_3s, self.ade_0_3s, self.fde_0_3s = (Welford() for _ in range(4))

    def add(self, predicted, truth) -> None:
        e = [math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2) for p, q in zip(predicted, truth)]
        self.ade_3s.add(sum(e) / w.T_F)
        self.fde_3s.add(e[w.T_F - 1])
        self.ade_0_3s.add(sum(e[:SHORT_STEPS]) / SHORT_STEPS)
        self.fde_0_3s.add(e[SHORT_STEPS - 1])

    @property
    def samples(self) -> int:
        return int(self.ade_3s.n)

    def summary(self) -> Optional[dict]:
        if self.samples == 0:
            return None
        out = {}
        for name in ("ade_3s", "fde_3s", "ade_0_3s", "fde_0_3s"):
            mean, std = getattr(self, name).summary()
            out[name] = mean
            out[f"{name}_std"] = std
        return out


def scored_windows(rec: Recording, excluded: Set[int], stride: int = DEFAULT_STRIDE) -> Dict[int, List[tuple]]:
    """``hatn eval``'s samples by current frame: (track index, current index) of every window
    of T_H + T_F frames whose current frame is a multiple of ``stride``."""
    stride = max(stride, 1)
    by_frame: Dict[int, List[tuple]] = {}
    for ti, t in enumerate(rec.tracks):
        n = len(t.frames)
        if n < w.T_H + w.T_F or t.id in excluded:
            continue
        first = t.first_frame
        lo = first + (w.T_H - 1)
        hi = first + (n - 1 - w.T_F)
        f = lo + (stride - lo % stride) % stride
        while f <= hi:
            by_frame.setdefault(f, []).append((ti, f - first))
            f += stride
    return by_frame


def unassigned_from_inspect(hatn: str, map_path: str, tracks_path: str) -> Dict[str, Set[int]]:
    """Per recording name, the track ids the map cannot assign (``hatn inspect --json``)."""
    out = subprocess.run(
        [hatn, "inspect", "--map", map_path, "--tracks", tracks_path, "--json"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        raise ClientError(f"hatn inspect failed: {out.stderr.strip()}")
    report = json.loads(out.stdout)
    result = {}
    for r in report["per_recording"]:
        ids = set(r["unassigned_track_ids"])
        if len(ids) != r["vehicles"] - r["assigned_vehicles"]:
            raise ClientError(
                f"hatn inspect lists only {len(ids)} of the {r['vehicles'] - r['assigned_vehicles']} "
                f"unassigned vehicles of {r['name']}; cannot rebuild the scored sample set"
            )
        result[r["name"]] = ids
    return result


def _percentiles(values: List[float]) -> dict:
    if not values:
        return {"p50_us": 0.0, "p90_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "mean_us": 0.0}
    v = sorted(values)

    def q(p):
        return v[min(len(v) - 1, max(0, math.ceil(p * len(v)) - 1))]

    return {
        "p50_us": q(0.5),
        "p90_us": q(0.9),
        "p99_us": q(0.99),
        "max_us": v[-1],
        "mean_us": sum(v) / len(v),
    }


def replay(
    client: Client,
    recordings: Iterable[Recording],
    unassigned: Optional[Dict[str, Set[int]]] = None,
    rate_hz: Optional[float] = None,
    answer_timeout_s: float = 2.0,
) -> dict:
    """Publishes every frame of ``recordings`` through ``client`` and scores the answers;
    ``rate_hz`` None publishes as fast as hatnd answers. Returns a report with the keys of
    ``hatn replay --json`` it shares."""
    recs = list(recordings)
    start = time.monotonic()
    online, best = Errors(), Errors()
    latency_us: List[float] = []
    compute_us: List[float] = []
    restarts_before = client.stats.daemon_restarts
    report = {
        "recordings": [r.name for r in recs],
        "vehicles": sum(len(r.tracks) for r in recs),
        "frames": 0,
        "answered": 0,
        "unanswered": 0,
        "stale": 0,
        "truncated": 0,
        "samples": 0,
        "missing_predictions": 0,
        "model_predictions": 0,
        "route_predictions": 0,
        "fallback_predictions": 0,
    }
    modes_served = 0
    seq = 0
    stamp_base = FRAME_NS
    unanswered_in_a_row = 0
    period = None if rate_hz is None else 1.0 / rate_hz
    next_send = time.monotonic()

    for rec in recs:
        scored = scored_windows(rec, (unassigned or {}).get(rec.name, set()))
        first, last = rec.first_frame, rec.last_frame
        for f in range(first, last + 1):
            seq += 1
            stamp = stamp_base + (f - first) * FRAME_NS
            if period is not None:
                now = time.monotonic()
                if next_send > now:
                    time.sleep(next_send - now)
                next_send = max(next_send, now) + period
            sent = time.monotonic()
            loan = client.loan_snapshot(seq, stamp)
            full = False
            for t in rec.tracks:
                i = t.index(f)
                if i is None:
                    continue
                full |= not loan.push(
                    track_id=t.id,
                    kind=t.kind,
                    x=t.x[i],
                    y=t.y[i],
                    vx=t.vx[i],
                    vy=t.vy[i],
                    yaw=t.yaw[i],
                    length=t.length,
                    width=t.width,
                )
            report["truncated"] += int(full)
            loan.send()  # publishes, then notifies the perception event service
            del loan
            report["frames"] += 1

            deadline = sent + answer_timeout_s
            answered = False
            frame = a = None
            while time.monotonic() < deadline:
                frame = client.wait_next(max(deadline - time.monotonic(), 0.0))
                if frame is None:
                    break
                if frame.source_seq != seq:
                    continue
                answered = True
                latency_us.append(max((time.monotonic() - sent) * 1e6, 1.0))
                compute_us.append(max(frame.compute_ns / 1000.0, 1.0))
                report["answered"] += 1
                if not frame.is_fresh:
                    report["stale"] += 1
                for ti, cur in scored.get(f, ()):
                    t = rec.tracks[ti]
                    if cur + w.T_F >= len(t.frames):
                        continue
                    truth = [(t.x[k], t.y[k]) for k in range(cur + 1, cur + 1 + w.T_F)]
                    report["samples"] += 1
                    a = find(frame.frame, t.id)
                    if a is None or not is_predicted(a):
                        report["missing_predictions"] += 1
                        continue
                    if a.status & w.STATUS_MODEL:
                        report["model_predictions"] += 1
                    elif a.status & w.STATUS_KINEMATIC_FALLBACK:
                        report["fallback_predictions"] += 1
                    elif a.status & w.STATUS_ROUTE_INFERRED:
                        report["route_predictions"] += 1
                    best_mode, best_sum = None, None
                    for m in range(min(a.num_modes, w.MAX_MODES)):
                        pts = a.modes[m].points
                        pred = [(float(pts[k][0]), float(pts[k][1])) for k in range(w.T_F)]
                        pts = None  # a view into the frame: hold none past this frame
                        if m == 0:
                            online.add(pred, truth)
                        modes_served += 1
                        s = sum(
                            math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2)
                            for p, q in zip(pred, truth)
                        )
                        if best_sum is None or s < best_sum:
                            best_mode, best_sum = pred, s
                    if best_mode is not None:
                        best.add(best_mode, truth)
                break
            # Hold no view of this frame while the next one is received.
            frame = a = None
            if answered:
                unanswered_in_a_row = 0
            else:
                report["unanswered"] += 1
                unanswered_in_a_row += 1
                if unanswered_in_a_row >= MAX_UNANSWERED_IN_A_ROW:
                    raise ClientError(
                        f"hatnd on prefix '{client.config.prefix}' stopped answering "
                        f"({unanswered_in_a_row} snapshots in a row unanswered)"
                    )
        stamp_base += max(last - first, 0) * FRAME_NS + GAP_BETWEEN_RECORDINGS_NS
    report["online"] = online.summary()
    report["online_best_of_modes"] = best.summary()
    report["mean_modes"] = modes_served / max(online.samples, 1)
    report["latency"] = _percentiles(latency_us)
    report["daemon_compute"] = _percentiles(compute_us)
    report["wall_s"] = time.monotonic() - start
    report["daemon_restarts"] = client.stats.daemon_restarts - restarts_before
    return report
