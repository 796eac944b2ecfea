#!/usr/bin/env python3
"""A Python perception writer: replays an INTERACTION CSV into a running hatnd and scores the
predictions it gets back, the same way ``hatn replay`` does.

    hatnd --map maps/DR_USA_Intersection_MA.osm --prefix hatn &
    python3 client/python/examples/replay_csv.py --prefix hatn \
        --tracks recorded_trackfiles/DR_USA_Intersection_MA/vehicle_tracks_012.csv \
        --map maps/DR_USA_Intersection_MA.osm --hatn target/release/hatn --rate max

Each frame of the recording is written in place into a loaned shared-memory snapshot,
published, and announced on the perception event service (so hatnd wakes at once); then the
answering frame is read in place. With --map and --hatn the scored samples are those of
``hatn eval`` / ``hatn replay`` (vehicles the map cannot assign are left out, as
``hatn inspect`` reports them); without them every window is scored.
"""

import argparse
import json
import os
import shutil
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import hatn_client as hc  # noqa: E402
from hatn_client.interaction import DataError, read_file  # noqa: E402
from hatn_client.replay import replay, unassigned_from_inspect  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", required=True, help="INTERACTION recording (.csv)")
    ap.add_argument("--prefix", default=hc.DEFAULT_PREFIX, help="service prefix of the running hatnd")
    ap.add_argument("--map", help="Lanelet2 map of the recording: score the hatn eval samples")
    ap.add_argument("--hatn", help="the hatn binary, for `hatn inspect` (default: hatn on PATH)")
    ap.add_argument("--rate", default="10", help="frames per second (10 is real time) or 'max'")
    ap.add_argument("--connect-timeout-s", type=float, default=10.0)
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    args = ap.parse_args()

    try:
        rate = None if args.rate.lower() == "max" else float(args.rate)
        if rate is not None and not 0 < rate <= 10_000:
            raise ValueError
    except ValueError:
        print(f"error: --rate '{args.rate}' is neither a rate in Hz (e.g. 10) nor 'max'", file=sys.stderr)
        return 2
    try:
        recs = read_file(args.tracks)
    except (OSError, DataError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if all(not r.tracks for r in recs):
        print(f"error: {args.tracks} has no vehicle tracks", file=sys.stderr)
        return 1
    unassigned = None
    if args.map:
        hatn = args.hatn or shutil.which("hatn")
        if not hatn:
            print("error: --map needs the hatn binary (--hatn PATH) to know the scored vehicles", file=sys.stderr)
            return 2
        try:
            unassigned = unassigned_from_inspect(hatn, args.map, args.tracks)
        except hc.ClientError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
    try:
        client = hc.connect(args.prefix, timeout_s=args.connect_timeout_s)
        report = replay(client, recs, unassigned, rate_hz=rate)
    except hc.ClientError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    report["map"] = args.map
    report["scored_samples"] = "the hatn eval samples" if args.map else "every window"
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"replay of {', '.join(report['recordings'])} ({report['vehicles']} vehicles) to hatnd on prefix '{args.prefix}'")
    print(
        f"  frames: {report['frames']} published, {report['answered']} answered, "
        f"{report['unanswered']} unanswered, {report['stale']} stale, {report['truncated']} truncated; "
        f"{report['wall_s']:.1f} s"
    )
    print(
        f"  samples: {report['samples']} scored ({report['scored_samples']}), "
        f"{report['missing_predictions']} without prediction; {report['mean_modes']:.2f} modes per prediction"
    )
    print(f"  {'error (m)':<18} {'ADE0.3s':>8} {'FDE0.3s':>8} {'ADE3s':>8} {'FDE3s':>8}")
    for name, key in (("online (hatnd)", "online"), ("best of modes", "online_best_of_modes")):
        s = report[key]
        if s:
            print(f"  {name:<18} {s['ade_0_3s']:>8.4f} {s['fde_0_3s']:>8.4f} {s['ade_3s']:>8.4f} {s['fde_3s']:>8.4f}")
    lat = report["latency"]
    print(f"  latency seen by the client (us): p50 {lat['p50_us']:.0f}  p99 {lat['p99_us']:.0f}  max {lat['max_us']:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
