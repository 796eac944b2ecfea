#!/usr/bin/env python3
"""A Python planner: reads hatnd's predictions in place and prints the nearest conflict.

    python3 client/python/examples/planner.py --prefix hatn [--ego TRACK_ID] [--frames N]

For every fresh frame, each predicted vehicle's most probable future (a numpy view of the
shared memory, no copy) is compared step by step with the ego's; the nearest conflict is the
earliest step at which another vehicle comes within --radius metres of the ego (ties: the
closest). Without --ego the vehicle with the lowest track id of each frame is the ego.
"""

import argparse
import sys

import numpy as np

import hatn_client as hc  # the installed binding (pip install ./client/python)


def nearest_conflict(frame: hc.FrameRef, ego_id, radius: float):
    """(ego id, other id, step, distance, (x, y)) of the earliest close approach, or None
    (ego id alone when there is no conflict)."""
    n = min(frame.len, hc.MAX_AGENTS)
    arr = frame.array()["agents"][:n]  # structured numpy view of the valid rows, no copy
    ok = ((arr["status"] & hc.STATUS_REJECTED_ANY) == 0) & (arr["num_modes"] > 0)
    ids = arr["track_id"]
    if not ok.any():
        return None
    if ego_id is None:
        ego_id = int(ids[ok].min())
    ego = np.flatnonzero(ok & (ids == ego_id))
    if ego.size == 0:
        return None
    pts = arr["modes"]["points"][:, 0]  # (n, T_F, 2): most probable mode of every row
    d = np.linalg.norm(pts - pts[ego[0]], axis=-1)  # (n, T_F) distance to the ego per step
    d[~ok] = np.inf
    d[ego[0]] = np.inf
    close = d < radius
    if not close.any():
        return (ego_id, None, None, None, None)
    first = np.where(close.any(axis=1), close.argmax(axis=1), hc.T_F)
    k = int(first.min())
    rows = np.flatnonzero(first == k)
    j = int(rows[np.argmin(d[rows, k])])
    x, y = (float(v) for v in pts[j, k])
    return (ego_id, int(ids[j]), k, float(d[j, k]), (x, y))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prefix", default=hc.DEFAULT_PREFIX)
    ap.add_argument("--ego", type=int, help="ego track id (default: lowest id of each frame)")
    ap.add_argument("--radius", type=float, default=3.0, help="conflict distance, metres")
    ap.add_argument("--frames", type=int, default=0, help="stop after this many frames (0: never)")
    ap.add_argument("--timeout-s", type=float, default=5.0, help="connect time-out")
    args = ap.parse_args()
    try:
        client = hc.connect(args.prefix, timeout_s=args.timeout_s)
    except hc.ClientError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    seen = 0
    while args.frames == 0 or seen < args.frames:
        frame = client.wait_next(0.5)
        if frame is None:
            alive = "alive" if client.daemon_alive() else "silent"
            print(f"no prediction for 500 ms (hatnd {alive})", flush=True)
            continue
        seen += 1
        if not frame.is_fresh:
            print(f"frame {frame.seq}: {frame.freshness}, ignored", flush=True)
            continue
        c = nearest_conflict(frame, args.ego, args.radius)
        if c is None:
            print(f"frame {frame.seq}: no predicted ego", flush=True)
        elif c[1] is None:
            print(f"frame {frame.seq}: ego {c[0]}: no conflict within {args.radius:g} m in {hc.T_F * hc.DT_S:.1f} s", flush=True)
        else:
            ego, other, k, dist, (x, y) = c
            t = (k + 1) * hc.DT_S
            print(
                f"frame {frame.seq}: ego {ego}: nearest conflict with track {other} in {t:.1f} s "
                f"at ({x:.1f}, {y:.1f}), {dist:.1f} m apart",
                flush=True,
            )
        frame = None  # hold no frame while waiting for the next
    return 0


if __name__ == "__main__":
    sys.exit(main())
