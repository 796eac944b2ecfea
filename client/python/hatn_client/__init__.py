"""hatn_client: what a Python planner (or perception writer) uses to talk to ``hatnd``.

A compiled binding of the Rust crate ``hatn-client`` (``pip install ./client/python``), with
its calls::

    import hatn_client as hc

    client = hc.connect("hatn", timeout_s=5.0)
    while True:
        frame = client.wait_next(0.2)          # FrameRef or None on time-out
        if frame is None or not frame.is_fresh:
            continue
        for a in frame.agents():               # AgentPrediction records in shared memory
            if hc.is_predicted(a):
                xy = hc.points(a)              # (T_F, 2) float32 numpy view, no copy
                print(a.track_id, xy[-1])

The constants (``T_F``, ``MAX_AGENTS``, ``STATUS_*``, ``KIND_*``, ...) and the numpy dtypes of
the wire types (``DTYPES``) come from ``hatn-types`` through the binding. ``_wire.py`` is the
generated ctypes mirror of the same layout, for reading recorded messages (MCAP) without the
binding; the client does not use it.
"""

from . import _native
from ._native import (  # noqa: F401
    BrokenService,
    ClientError,
    IncompatibleLayout,
    InvalidPrefix,
    OtherUser,
    Timeout,
    TooManyFrames,
)
from .client import (  # noqa: F401
    DTYPES,
    FRESH,
    AgentRef,
    AgentState,
    Client,
    ClientConfig,
    ClientStats,
    FrameRef,
    Freshness,
    PerceptionSnapshot,
    SnapshotLoan,
    StaleReason,
    connect,
    find,
    is_predicted,
    points,
    predictions,
    sigma,
)

# The wire constants of hatn-types (LAYOUT_VERSION, T_F, DT_S, STATUS_*, SERVICE_*, ...).
globals().update({k: v for k, v in vars(_native).items() if k.isupper()})
