#!/usr/bin/env python3
"""Replay an INTERACTION CSV into a running hatnd with ``hatn replay`` and follow the answers
from Python, as a planner beside the perception side would.

    hatnd --map maps/DR_USA_Intersection_MA.osm --prefix hatn &
    python3 client/python/examples/replay_csv.py --prefix hatn \
        --tracks recorded_trackfiles/DR_USA_Intersection_MA/vehicle_tracks_012.csv \
        --map maps/DR_USA_Intersection_MA.osm --hatn target/release/hatn --rate max \
        [--model DIR, the directory hatnd serves: hatn replay scores it offline beside]

Reading the recording, publishing it and scoring what comes back are ``hatn replay``'s (one
implementation, in Rust); this script starts it, reads the frames it causes through the
binding meanwhile (each a numpy view of the shared memory), and prints ``hatn replay``'s report
with what the Python side saw added under ``python``.
"""

import argparse
import json
import shutil
import subprocess
import sys
import threading

import hatn_client as hc  # the installed binding (pip install ./client/python)


def count(frame: hc.FrameRef, seen: dict) -> None:
    """Adds one frame to ``seen``. Its views die when this returns: a view keeps its frame
    borrowed, and hatnd lends a client only two (the next ``wait_next`` needs one)."""
    seen["frames"] += 1
    if frame.is_fresh:
        seen["fresh"] += 1
        n = min(frame.len, hc.MAX_AGENTS)
        agents = frame.array()["agents"][:n]  # a view of the valid rows, no copy
        ok = ((agents["status"] & hc.STATUS_REJECTED_ANY) == 0) & (agents["num_modes"] > 0)
        seen["predicted_agents"] += int(ok.sum())


def follow(client: hc.Client, stop: threading.Event, seen: dict) -> None:
    """Counts the frames, the fresh ones and the predicted agents until ``stop``."""
    while not stop.is_set():
        frame = client.wait_next(0.1)
        if frame is not None:
            count(frame, seen)
        frame = None  # hold no frame while waiting for the next

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", required=True, help="INTERACTION recording (.csv)")
    ap.add_argument("--prefix", default=hc.DEFAULT_PREFIX, help="service prefix of the running hatnd")
    ap.add_argument("--map", help="Lanelet2 map of the recording: score the hatn eval samples")
    ap.add_argument("--model", help="the model directory hatnd serves: also score it offline beside")
    ap.add_argument("--hatn", help="the hatn binary (default: hatn on PATH)")
    ap.add_argument("--rate", default="10", help="frames per second (10 is real time) or 'max'")
    ap.add_argument("--connect-timeout-s", type=float, default=10.0)
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    args = ap.parse_args()

    hatn = args.hatn or shutil.which("hatn")
    if not hatn:
        print("error: no hatn binary (--hatn PATH)", file=sys.stderr)
        return 2
    try:
        client = hc.connect(args.prefix, timeout_s=args.connect_timeout_s)
    except hc.ClientError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    cmd = [hatn, "replay", "--tracks", args.tracks, "--rate", args.rate, "--json"]
    cmd += ["--prefix", args.prefix, "--connect-timeout-s", str(args.connect_timeout_s)]
    if args.map:
        cmd += ["--map", args.map]
    if args.model:
        cmd += ["--model", args.model]
    seen = {"frames": 0, "fresh": 0, "predicted_agents": 0}
    stop = threading.Event()
    follower = threading.Thread(target=follow, args=(client, stop, seen))
    follower.start()
    try:
        out = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
    finally:
        stop.set()
        follower.join()
        client.close()
    if out.returncode != 0:
        return out.returncode  # hatn replay said why on stderr
    report = json.loads(out.stdout)
    report["python"] = seen
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"hatn replay: {report['frames']} frames, {report['answered']} answered, {report['samples']} samples scored")
    for name, key in (
        ("online (hatnd)", "online"),
        ("best of modes", "online_best_of_modes"),
        ("offline, the model", "offline_hatn"),
    ):
        s = report.get(key)
        if s:
            print(f"  {name:<18} ADE3s {s['ade_3s']:.4f} m  FDE3s {s['fde_3s']:.4f} m")
    print(
        f"python: {seen['frames']} frames read ({seen['fresh']} fresh), "
        f"{seen['predicted_agents']} predicted agents"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
