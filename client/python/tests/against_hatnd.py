#!/usr/bin/env python3
"""The Python client's calls against a running hatnd (started by tests/tests/e2e/python.rs).

    python3 client/python/tests/against_hatnd.py PREFIX

Exits 0 when every check passes; each failed check raises with a message.
"""

import signal
import sys
import threading
import time

import numpy as np

import hatn_client as hc  # the installed binding (pip install ./client/python)

TICK_NS = 100_000_000


def answer(client, seq):
    """The frame answering snapshot ``seq`` (generous time-out, no timing asserted)."""
    for _ in range(50):
        f = client.wait_next(0.2)
        if f is not None and f.source_seq == seq:
            return f
    raise AssertionError(f"no frame answered snapshot {seq}")


def main(prefix: str) -> None:
    # Connecting to nobody: one clear line, no traceback needed.
    try:
        hc.connect(prefix + "-nobody", timeout_s=0.1)
        raise AssertionError("connect to a missing daemon succeeded")
    except hc.Timeout as e:
        assert "no hatnd answered" in str(e) and "\n" not in str(e), str(e)
    try:
        hc.connect("bad prefix", timeout_s=0.1)
        raise AssertionError("a prefix with a space was accepted")
    except hc.InvalidPrefix:
        pass

    client = hc.connect(prefix, timeout_s=20.0)
    assert client.daemon_alive()
    hb = client.last_heartbeat()
    assert hb.layout_version == hc.LAYOUT_VERSION, hb.layout_version
    assert client.wait_next(0.05) is None or True  # nothing published yet: None or history

    # Loaned snapshot written in place, published with the wake-up notification.
    seq = 0
    for step in range(1, 6):
        seq = step
        loan = client.loan_snapshot(seq, seq * TICK_NS)
        for tid in (1, 2):
            assert loan.push(track_id=tid, kind=hc.KIND_CAR, x=10.0 * step * 0.1, y=3.0 * tid,
                             vx=10.0, length=4.5, width=1.8)
        assert loan.send() == 1
        f = answer(client, seq)
        assert f.is_fresh, f.freshness
        assert f.len == 2 and {a.track_id for a in f.agents()} == {1, 2}
        f = None

    # get(): one track of the newest frame, borrowed in place.
    a = client.get(2)
    assert a is not None and a.is_fresh and hc.is_predicted(a.prediction)
    assert client.get(999) is None
    pts = a.points()
    assert pts.shape == (hc.T_F, 2) and pts.dtype == np.float32
    # A numpy view of the shared memory, not a copy: at the frame's own address (the frame
    # latest() returns is the same sample, nothing was published since), read-only, and kept
    # alive by the binding's frame object, which holds the iceoryx2 sample.
    f = client.latest()
    row = [x.track_id for x in f.agents()].index(2)
    dt = hc.DTYPES
    points_at = (
        dt["PredictionFrame"].fields["agents"][1]
        + row * dt["AgentPrediction"].itemsize
        + dt["AgentPrediction"].fields["modes"][1]
        + dt["Mode"].fields["points"][1]
    )
    assert pts.ctypes.data == f.address + points_at, (pts.ctypes.data, f.address)
    assert not pts.flags.owndata and not pts.flags.writeable
    base = pts
    while not isinstance(base, memoryview):
        base = base.base
    assert isinstance(base.obj, hc._native.Frame), type(base.obj)
    f = base = None  # a memoryview of a frame holds its sample too
    # Constant velocity along x: 10 m/s from x = 5 m.
    assert abs(float(pts[0, 0]) - 6.0) < 1e-3 and abs(float(pts[-1, 0]) - 35.0) < 1e-3, pts
    del a, pts

    # latest(): the whole frame, and its points as one numpy view.
    f = client.latest()
    allp = f.points()
    assert allp.shape == (hc.MAX_AGENTS, hc.MAX_MODES, hc.T_F, 2)
    assert allp.ctypes.data == f.address + points_at - row * dt["AgentPrediction"].itemsize
    f = allp = None

    # publish(): a snapshot record copied into shared memory.
    snap = hc.PerceptionSnapshot()
    snap.layout_version = hc.LAYOUT_VERSION
    seq += 1
    snap.seq, snap.stamp_ns, snap.len = seq, seq * TICK_NS, 1
    snap.agents[0] = hc.AgentState(track_id=7, kind=hc.KIND_CAR, x=1.0, y=-4.0, vx=0.0, vy=5.0,
                                   yaw=1.5707964, length=4.0, width=2.0)
    assert client.publish(snap) == 1
    f = answer(client, seq)
    assert [x.track_id for x in f.agents()] == [7]
    assert abs(hc.points(f.get(7))[-1, 1] - (-4.0 + 15.0)) < 1e-3
    f = None

    # Nothing new: wait_next times out with None, and does return, for time-outs under 1 us
    # and 1 ms too (no timing asserted beyond "well under a second": timings belong in benches).
    for timeout_s in (0.05, 0.0, 1e-9, 5e-7, 0.0015):
        t0 = time.monotonic()
        assert client.wait_next(timeout_s) is None
        took = time.monotonic() - t0
        assert took < 1.0, f"wait_next({timeout_s}) took {took:.3f} s"

    # A frame published while wait_next waits is returned by that wait. A second client sends
    # the snapshot from another thread, 0.2 s into the wait (which must release the GIL, or that
    # thread could not run); it does not yield after sending, which changes nothing but who
    # runs next.
    writer = hc.connect(prefix, timeout_s=20.0, yield_after_send=False)
    seq += 1
    waiting = threading.Event()

    def publish_later(seq=seq):
        waiting.wait()
        time.sleep(0.2)
        loan = writer.loan_snapshot(seq, seq * TICK_NS)
        assert loan.push(track_id=8, kind=hc.KIND_CAR, x=0.0, y=8.0, vx=5.0, length=4.5,
                         width=1.8)
        loan.send()

    publisher = threading.Thread(target=publish_later)
    publisher.start()
    waiting.set()
    f = client.wait_next(20.0)
    publisher.join()
    writer.close()
    assert f is not None and f.source_seq == seq, f
    assert [x.track_id for x in f.agents()] == [8]
    f = None

    # A signal whose Python handler returns does not end the wait or break the ports; a Ctrl-C
    # (SIGINT) raises KeyboardInterrupt out of it, and the client goes on working.
    reconnects = client.stats.reconnects
    main_thread = threading.main_thread().ident
    seen = []
    old_usr1 = signal.signal(signal.SIGUSR1, lambda sig, frame: seen.append(sig))

    def signal_later(sig):
        time.sleep(0.1)
        signal.pthread_kill(main_thread, sig)

    try:
        threading.Thread(target=signal_later, args=(signal.SIGUSR1,)).start()
        assert client.wait_next(0.3) is None
        assert seen == [signal.SIGUSR1], seen
    finally:
        signal.signal(signal.SIGUSR1, old_usr1)
    # Python's own Ctrl-C handler, also where this process was started with SIGINT ignored (a
    # background job of a non-interactive shell), in which case Python leaves it ignored.
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=signal_later, args=(signal.SIGINT,)).start()
    t0 = time.monotonic()
    try:
        client.wait_next(30.0)
        raise AssertionError("wait_next ran through a SIGINT")
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGINT, old_int)
    took = time.monotonic() - t0
    assert took < 10.0, f"a SIGINT ended wait_next(30) after {took:.3f} s"
    assert client.stats.reconnects == reconnects, client.stats
    assert client.daemon_alive() and client.wait_next(0.05) is None
    # hatnd announces every frame (FRAME_EVENT_SOON) before publishing it; a frame the client
    # was waiting for when it was announced is met awake (how many depends on who ran first).
    assert (hc.FRAME_EVENT_PUBLISHED, hc.FRAME_EVENT_SOON) == (0, 1)
    assert 0 <= client.stats.frames_met_awake <= client.stats.frames_received, client.stats

    # hatnd without a map: map id 0, no projection. A client that expects a map refuses its
    # frames (OTHER_MAP); one that expects no map (0) takes them.
    assert client.map() == (0, hc.PROJECTION_NONE), client.map()
    strict = hc.connect(prefix, timeout_s=20.0, expect_map="00000000000000ab")
    lenient = hc.connect(prefix, timeout_s=20.0, expect_map=0)
    seq += 1
    loan = client.loan_snapshot(seq, seq * TICK_NS)
    assert loan.push(track_id=1, kind=hc.KIND_CAR, x=1.0, y=3.0, vx=10.0, length=4.5, width=1.8)
    loan.send()
    f = answer(strict, seq)
    assert f.freshness.reason == hc.StaleReason.OTHER_MAP, f.freshness
    del f
    f = answer(lenient, seq)
    assert f.freshness.reason != hc.StaleReason.OTHER_MAP, f.freshness
    del f
    strict.close()
    lenient.close()

    # A client of another layout is refused by iceoryx2 itself, with one clear error.
    try:
        hc._native._probe_other_layout(prefix, 20.0)
        raise AssertionError("a client of another layout opened the predictions")
    except hc.IncompatibleLayout as e:
        assert "another wire layout" in str(e) and "\n" not in str(e), str(e)

    # Holding the newest frame (a view of it) while more frames queue up is allowed: the next
    # wait returns a newer one, and the rest once the old one is let go.
    seq += 1
    loan = client.loan_snapshot(seq, seq * TICK_NS)
    loan.push(track_id=1, kind=hc.KIND_CAR, x=1.0, y=3.0, vx=10.0, length=4.5, width=1.8)
    loan.send()
    kept = answer(client, seq).points()
    for _ in range(2):
        seq += 1
        loan = client.loan_snapshot(seq, seq * TICK_NS)
        loan.push(track_id=1, kind=hc.KIND_CAR, x=1.0, y=3.0, vx=10.0, length=4.5, width=1.8)
        loan.send()
        time.sleep(0.2)  # both answers queued before the next wait
    newer = client.wait_next(0.5)
    assert newer is not None and newer.source_seq > seq - 2, "no newer frame while one is held"
    del kept, newer
    assert answer(client, seq).source_seq == seq

    # A client holding frames older than its newest gets one clear error, not a reconnect.
    held = []
    try:
        for _ in range(4):
            seq += 1
            loan = client.loan_snapshot(seq, seq * TICK_NS)
            loan.push(track_id=1, kind=hc.KIND_CAR, x=1.0, y=3.0, vx=10.0, length=4.5, width=1.8)
            loan.send()
            held.append(answer(client, seq).points())
        raise AssertionError("four frames held at once")
    except hc.TooManyFrames as e:
        assert "drop frames" in str(e), str(e)
    del held
    assert client.wait_next(0.5) is not None or client.latest() is not None
    print("python client checks passed")


if __name__ == "__main__":
    main(sys.argv[1])
