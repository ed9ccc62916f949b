"""`aquabev mission pool` over a real router: this test plays the stack (topics, liveliness, queryables).

It refuses to start with a sensor silent or the geofence missing, starts and follows the mission to its
end when everything is there, and Ctrl-C sends both aborts.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from aquabev import stack as profile_mod
from bus import codec, messages
from bus.config import BusConfig
from bus.session import Bus
from tests.conftest import REPO, child_env, run_cli, wait_for

RATES = {"camera/image": 10.0, "sonar/points": 5.0, "nav/pose": 20.0, "vehicle/state": 10.0, "perception/bev": 10.0}


def pool_profile(tmp_path: Path, drop_geofence: bool = False) -> Path:
    """config/pool.toml without credentials (the test router has none), a shorter window."""
    data = tomllib.loads(profile_mod.resolve("pool").read_text())
    data["bus"].pop("auth")
    data["bus"].pop("roles")
    data["preflight"]["window_s"] = 2.0
    if drop_geofence:
        data["vehicle"]["safety"].pop("geofence_polygon")
        data["vehicle"]["safety"].pop("geofence_box")
    p = tmp_path / "pool.toml"
    p.write_text(tomli_w.dumps(data))
    return p


class FakeStack:
    """Publishes the sensor topics at their catalog rates and serves the queryables, recording calls."""

    def __init__(self, endpoint: str, silent: tuple[str, ...] = ()):
        self.bus = Bus.open(BusConfig(router=endpoint))
        self.calls: list[tuple[str, dict[str, Any]]] = []
        self.state, self.mission_id = "IDLE", ""
        self.done_after: float | None = None
        self.start_delay_s = 0.0  # the start reply comes this late (a Ctrl-C can land while it is awaited)
        self.stop = threading.Event()
        self.bus.declare_alive("vehicle")
        self.bus.declare_alive("mission")
        for name in ("mission/cmd/status", "mission/cmd/start", "mission/cmd/abort", "vehicle/cmd/hold"):
            self.bus.queryable(name, lambda body, n=name: self.answer(n, body))
        fox = {
            t: codec.foxglove_class(codec.topics.schema_of(t))()
            for t in ("camera/image", "sonar/points", "perception/bev")
        }
        self.threads = [
            threading.Thread(target=self.publish, args=(t, hz, fox.get(t)), daemon=True)
            for t, hz in RATES.items()
            if t not in silent
        ]
        self.threads.append(threading.Thread(target=self.publish, args=("mission/status", 2.0, None), daemon=True))
        for th in self.threads:
            th.start()

    def answer(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        self.calls.append((name, body))
        if name == "mission/cmd/start":
            time.sleep(self.start_delay_s)
            self.state, self.mission_id = "EXPLORING", "mission-test"
            return {"ok": True, "mission_id": self.mission_id, "state": self.state, "time_limit_s": 30.0}
        if name == "mission/cmd/abort":
            self.state = "ABORTED"
            return {"ok": True, "state": self.state}
        if name == "vehicle/cmd/hold":
            return {"ok": True, "state": "HOLD", "link_up": True}
        return {"state": self.state, "mission_id": self.mission_id}

    def message(self, topic: str, proto: Any) -> Any:
        now = time.time_ns()
        if proto is not None:
            proto.timestamp.FromNanoseconds(now)
            return proto
        if topic == "nav/pose":
            return messages.NavState(stamp_ns=now, position=(0.1, 0.0, 0.6), valid=True)
        if topic == "vehicle/state":
            return messages.VehicleState(
                stamp_ns=now, depth_m=0.6, link=messages.LinkStats(up=True, heartbeat_age_s=0.3)
            )
        if self.done_after is not None and self.state == "EXPLORING" and time.monotonic() > self.done_after:
            self.state = "DONE"
        return messages.MissionStatus(stamp_ns=now, state=self.state, mission_id=self.mission_id, coverage_pct=42.0)

    def publish(self, topic: str, hz: float, proto: Any) -> None:
        while not self.stop.wait(1.0 / hz):
            self.bus.publish(topic, self.message(topic, proto))

    def names(self) -> list[str]:
        return [n for n, _ in self.calls]

    def close(self) -> None:
        self.stop.set()
        for th in self.threads:
            th.join(5)
        self.bus.close()


@pytest.fixture
def stack_factory(router: str) -> Iterator[Any]:
    made: list[FakeStack] = []

    def make(**kw: Any) -> FakeStack:
        made.append(FakeStack(router, **kw))
        return made[-1]

    yield make
    for s in made:
        s.close()


def test_refuses_a_profile_without_geofence(router: str, stack_factory: Any, tmp_path: Path) -> None:
    # A hardware profile without its fence would get the simulator's ±20 m box: refused at load (exit 2),
    # before anything is asked on the bus (issue #18: safe profiles).
    stack = stack_factory()
    prof = pool_profile(tmp_path, drop_geofence=True)
    r = run_cli("mission", "pool", "--profile", str(prof), "--json", endpoint=router, timeout=90)
    assert r.returncode == 2, r.stderr
    assert "key vehicle.safety.geofence_box" in r.stderr and "Traceback" not in r.stderr
    assert stack.names() == []  # nothing asked, nothing started


@pytest.mark.parametrize("case", ["silent sonar"])
def test_refuses_to_start(case: str, router: str, stack_factory: Any, tmp_path: Path) -> None:
    stack = stack_factory(silent=("sonar/points",) if case == "silent sonar" else ())
    prof = pool_profile(tmp_path)
    r = run_cli("mission", "pool", "--profile", str(prof), "--json", endpoint=router, timeout=90)
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    want = "sonar/points"
    assert out["preflight"]["failed"] == [want] and out["started"] is False
    assert "preflight failed" in r.stderr and want in r.stderr
    assert "mission/cmd/start" not in stack.names()
    assert "mission/cmd/status" in stack.names()  # the abort path was asked...
    assert "vehicle/cmd/hold" not in stack.names()  # ...without holding the vehicle


def test_starts_follows_and_ends(router: str, stack_factory: Any, tmp_path: Path) -> None:
    stack = stack_factory()
    stack.done_after = time.monotonic() + 6.0  # after the preflight window
    r = run_cli(
        "mission",
        "pool",
        "--profile",
        str(pool_profile(tmp_path)),
        "--json",
        "--time-limit",
        "30",
        endpoint=router,
        timeout=90,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["preflight"]["ok"] and out["started"] and out["ended"] == "ended"
    assert out["metrics"]["state"] == "DONE" and out["metrics"]["coverage_pct"] == 42.0
    assert ("mission/cmd/start", {"time_limit_s": 30.0}) in stack.calls
    assert "mission/cmd/abort" not in stack.names() and "vehicle/cmd/hold" not in stack.names()


@pytest.mark.parametrize("when", ["following", "during the start request"])
def test_ctrl_c_sends_both_aborts(when: str, router: str, stack_factory: Any, tmp_path: Path) -> None:
    stack = stack_factory()
    if when == "during the start request":
        stack.start_delay_s = 3.0
    proc = subprocess.Popen(
        [sys.executable, "-m", "aquabev", "mission", "pool", "--profile", str(pool_profile(tmp_path)), "--json"],
        cwd=REPO,
        env=child_env(router),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert wait_for(lambda: "mission/cmd/start" in stack.names(), 60), proc.stderr
        time.sleep(1.0)  # into the follow loop, or still waiting for the delayed start reply
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr
    out = json.loads(stdout)
    assert out["ended"] == "aborted"
    assert out["abort"]["mission"]["state"] == "ABORTED" and out["abort"]["vehicle"]["state"] == "HOLD"
    names = stack.names()
    assert "mission/cmd/abort" in names and "vehicle/cmd/hold" in names
    assert out["metrics"]["state"] == "ABORTED"
