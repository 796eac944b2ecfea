"""hatn_client: what a Python planner (or perception writer) uses to talk to ``hatnd``.

The same calls as the Rust crate ``hatn-client``, on iceoryx2's Python binding::

    import hatn_client as hc

    client = hc.connect("hatn", timeout_s=5.0)
    while True:
        frame = client.wait_next(0.2)          # FrameRef or None on time-out
        if frame is None or not frame.is_fresh:
            continue
        for a in frame.agents():               # AgentPrediction views into shared memory
            if hc.is_predicted(a):
                xy = hc.points(a)              # (T_F, 2) float32 numpy view, no copy
                print(a.track_id, xy[-1])

The wire types (``PredictionFrame``, ``AgentPrediction``, ``PerceptionSnapshot``, ...) and
constants (``T_F``, ``MAX_AGENTS``, ``STATUS_*``, ...) come from ``hatn_client._wire``,
generated from the Rust crate hatn-types and checked against its layout.
"""

from ._wire import *  # noqa: F401,F403 - the wire types and constants
from .client import (  # noqa: F401
    FRESH,
    AgentRef,
    Client,
    ClientConfig,
    ClientError,
    ClientStats,
    FrameRef,
    Freshness,
    IncompatibleLayout,
    InvalidPrefix,
    OtherUser,
    SnapshotLoan,
    StaleReason,
    Timeout,
    connect,
    find,
    is_predicted,
    points,
    predictions,
    sigma,
)
