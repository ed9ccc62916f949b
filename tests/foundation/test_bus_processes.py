"""Two real processes over Zenoh through the router: every message type, and request/reply."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from tests.conftest import REPO, child_env, wait_for
from tests.peers.samples import samples


def start_peer(endpoint: str) -> subprocess.Popen:
    p = subprocess.Popen(
        [sys.executable, "-m", "tests.peers.sample_peer"],
        cwd=REPO,
        env=child_env(endpoint),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None and p.stdout.readline().strip() == "READY"
    return p


def test_every_message_type_crosses_processes(router, bus_client):
    bus = bus_client()
    got: dict = {}
    lock = threading.Lock()
    expected = samples()
    for t in expected:
        bus.subscribe(t, lambda name, msg, _r: (lock.acquire(), got.__setitem__(name, msg), lock.release()))
    peer = start_peer(router)
    try:
        import time

        time.sleep(0.5)  # subscriptions propagate through the router
        peer.stdin.write("go\n")
        peer.stdin.flush()
        assert peer.stdout.readline().strip() == "SENT"
        assert wait_for(lambda: len(got) == len(expected), 15), sorted(set(expected) - set(got))
        for t, msg in expected.items():
            assert got[t] == msg, t
    finally:
        peer.stdin.write("done\n")
        peer.stdin.flush()
        peer.wait(10)


def test_request_reply_and_error_shape(router, bus_client):
    bus = bus_client()
    peer = start_peer(router)
    try:
        reply = bus.query("mission/cmd/status", {"q": 1}, timeout_s=5)
        assert reply == {"ok": True, "echo": {"q": 1}}
        err = bus.query("mission/cmd/start", {}, timeout_s=5)
        assert err == {"error": "preflight failed: no pose", "error_type": "PermissionError"}
    finally:
        peer.stdin.write("go\ndone\n")
        peer.stdin.flush()
        peer.wait(10)


def test_a_callback_that_answers_after_close_publishes_nothing_and_raises_nothing(router, bus_client):
    """The dry run's sim/sync callback acked a frame while its bus was closing, and Zenoh printed a "callback
    error" traceback (ZError: session closed). After close(), publish is a no-op, as the bus is gone."""
    from bus import messages

    a, b = bus_client(), bus_client()
    got: list = []
    b.subscribe("sim/sync", lambda _t, m, _r: got.append(m))

    def sent_and_got() -> bool:  # again until it comes: b's subscription takes a moment to reach the router
        a.publish("sim/sync", messages.SyncAck(node="test", stamp_ns=1))
        return bool(got)

    assert wait_for(sent_and_got, 10)
    a.close()
    a.publish("sim/sync", messages.SyncAck(node="test", stamp_ns=2))  # a new topic's publisher included
    a.publish("sim/clock", messages.SimClock(stamp_ns=2, wall_ns=2))
    time.sleep(1.0)  # what a live publisher would have delivered by now
    assert got and all(m.stamp_ns == 1 for m in got)
