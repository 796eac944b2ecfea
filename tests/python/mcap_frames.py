"""Reads a `hatn record` MCAP file with the mcap package (not hatn's writer) and prints, as
JSON, what it holds: messages per topic, channels' encodings, the summary's statistics and
chunk compression, and one prediction frame decoded field by field through the generated
Python mirror of the wire types.

usage: mcap_frames.py FILE.mcap FRAME_SEQ
"""

import ctypes
import json
import math
import pathlib
import sys

from mcap.reader import make_reader

# The generated mirror alone (the package's __init__ needs the compiled binding, which reading
# a file does not).
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "client/python/hatn_client"))
import _wire  # noqa: E402


def plain(v):
    """A ctypes value as JSON: structures as objects, arrays as lists, non-finite floats as
    strings (JSON has no NaN)."""
    if isinstance(v, ctypes.Structure):
        return {name: plain(getattr(v, name)) for name, _ in v._fields_}
    if isinstance(v, ctypes.Array):
        return [plain(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    return v


def main():
    path, want_seq = sys.argv[1], int(sys.argv[2])
    frame_topic = _wire.PredictionFrame.type_name()
    counts = {}
    channels = {}
    frame = None
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            channels[channel.topic] = {
                "message_encoding": channel.message_encoding,
                "schema": schema.name if schema else None,
                "schema_encoding": schema.encoding if schema else None,
                "metadata": dict(channel.metadata),
            }
            if channel.topic == frame_topic and frame is None:
                data = bytes(message.data)
                if len(data) != ctypes.sizeof(_wire.PredictionFrame):
                    raise SystemExit(f"frame of {len(data)} bytes")
                f_ = _wire.PredictionFrame.from_buffer_copy(data)
                if f_.seq == want_seq:
                    frame = plain(f_)
                    frame["agents"] = frame["agents"][: f_.len]
    stats = summary.statistics if summary else None
    out = {
        "counts": counts,
        "channels": channels,
        "statistics": None
        if stats is None
        else {
            "message_count": stats.message_count,
            "chunk_count": stats.chunk_count,
            "channel_message_counts": {str(k): v for k, v in stats.channel_message_counts.items()},
        },
        "chunk_compression": sorted({c.compression for c in summary.chunk_indexes}) if summary else [],
        "chunk_indexes": len(summary.chunk_indexes) if summary else 0,
        "frame": frame,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
