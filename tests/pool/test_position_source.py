"""The preflight's "position source" and the depth-hold-only test (`--manual-depth-hold`).

The core: the DVL's data arriving or a horizontal fix passes; neither fails, saying so and naming the
depth-hold test. The command over a real router (the test plays the stack): without a position source it
refuses to start, points at `--manual-depth-hold`, sends no start; with the DVL counted in vehicle/health the
check passes; `--manual-depth-hold` arms in ALT_HOLD, never asks for a hold (which may go GUIDED) nor sends a
setpoint, and surfaces and disarms at the end or at Ctrl-C.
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

from aquabev import stack as profile_mod
from aquabev.preflight import Observations, PreflightConfig, evaluate, evaluate_depth_hold
from bus import messages
from tests.conftest import REPO, child_env, run_cli, wait_for
from tests.pool.test_mission_cli import FakeStack, pool_profile
from tests.pool.test_preflight import good as good_observations
from vehicle.config import DvlConfig

DVL = "192.168.194.95:16171"


def _obs(**kw: Any) -> Observations:
    o = good_observations()
    for k, v in kw.items():
        setattr(o, k, v)
    return o


def _check(cl: Any, name: str) -> Any:
    return next(c for c in cl.checks if c.name == name)


# --- the core ---------------------------------------------------------------------------------------------
def test_dvl_data_is_a_position_source_without_a_fix() -> None:
    cl = evaluate(_obs(dvl_endpoint=DVL, dvl_rate_hz=8.0, pose_valid=False, pose_reason="no horizontal position"),
                  PreflightConfig())
    c = _check(cl, "position source")
    assert c.ok and "8.0 reports/s" in c.measured
    assert cl.failed == ["pose valid"]  # ArduSub has no position yet: the mission still does not start


def test_a_horizontal_fix_is_a_position_source_without_the_dvl() -> None:
    c = _check(evaluate(_obs(dvl_endpoint=None, pose_valid=True), PreflightConfig()), "position source")
    assert c.ok and "horizontal fix" in c.measured and "not configured" in c.measured


@pytest.mark.parametrize(
    ("dvl", "rate", "said"),
    [(None, None, "DVL not configured"), (DVL, 0.0, "configured, no data"), (DVL, None, "no vehicle/health")],
)
def test_no_position_source_fails_and_offers_the_depth_hold_test(dvl: str | None, rate: float | None,
                                                                  said: str) -> None:
    cl = evaluate(_obs(dvl_endpoint=dvl, dvl_rate_hz=rate, pose_valid=False, pose_reason="no horizontal position"),
                  PreflightConfig())
    c = _check(cl, "position source")
    assert not c.ok and "position source" in cl.failed
    assert c.measured.startswith("no position source") and said in c.measured and "no horizontal fix" in c.measured
    assert "--manual-depth-hold" in c.expected and "never GUIDED" in c.expected


def test_the_pool_profile_enables_the_dvl_with_the_a50_defaults() -> None:
    data = tomllib.loads(profile_mod.resolve("pool").read_text())
    assert data["vehicle"]["dvl"]["host"] == "192.168.194.95" and data["vehicle"]["dvl"]["port"] == 16171
    dvl = profile_mod.load("pool").vehicle.dvl
    assert dvl is not None and (dvl.host, dvl.port) == (DvlConfig().host, DvlConfig().port)


def test_the_depth_hold_checklist_needs_no_position() -> None:
    o = _obs(pose_valid=False, pose_reason="no horizontal position", dvl_endpoint=None, vehicle_depth_m=0.05,
             surface_declared=True, rates_hz={"vehicle/state": 10.0})
    cl = evaluate_depth_hold(o, PreflightConfig(), 0.6)
    assert cl.ok, cl.failed
    names = [c.name for c in cl.checks]
    assert "position source" not in names and "pose valid" not in names and "camera/image" not in names
    assert not evaluate_depth_hold(o, PreflightConfig(), 1.3).ok  # below the band
    busy = evaluate_depth_hold(_obs(**{**o.__dict__, "mission_status": {"state": "EXPLORING"}}), PreflightConfig(), 0.6)
    assert busy.failed == ["mission not running"]
    no_up = evaluate_depth_hold(_obs(**{**o.__dict__, "surface_declared": False}), PreflightConfig(), 0.6)
    assert no_up.failed == ["abort: vehicle surface"]


# --- the command over a real router -----------------------------------------------------------------------
class NoFixStack(FakeStack):
    """FakeStack whose pose has no horizontal fix; vehicle/health counts DVL reports when `dvl_hz` > 0; it
    serves arm/surface/disarm and its vehicle/state follows them (armed, mode, depth)."""

    def __init__(self, endpoint: str, dvl_hz: float = 0.0):
        self.dvl_hz, self.armed, self.mode, self.depth = dvl_hz, False, "MANUAL", 0.05
        self.setpoints = 0
        super().__init__(endpoint)
        for name in ("vehicle/cmd/arm", "vehicle/cmd/surface", "vehicle/cmd/disarm"):
            self.bus.queryable(name, lambda body, n=name: self.vehicle_answer(n, body))
        self.bus.subscribe("cmd/setpoint", lambda *_a: setattr(self, "setpoints", self.setpoints + 1))
        th = threading.Thread(target=self.health, daemon=True)
        th.start()
        self.threads.append(th)

    def vehicle_answer(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        self.calls.append((name, body))
        if name == "vehicle/cmd/arm":
            self.armed, self.mode, self.depth = True, str(body.get("mode", "GUIDED")), 0.6  # the pilot dives
        elif name == "vehicle/cmd/surface":
            self.mode, self.depth = "SURFACE", 0.05
        elif name == "vehicle/cmd/disarm":
            self.armed = False
        return {"ok": True, "armed": self.armed, "mode": self.mode}

    def message(self, topic: str, proto: Any) -> Any:
        now = time.time_ns()
        if topic == "nav/pose":
            return messages.NavState(stamp_ns=now, position=(0.0, 0.0, self.depth), valid=False,
                                     reason="no horizontal position")
        if topic == "vehicle/state":
            return messages.VehicleState(stamp_ns=now, armed=self.armed, mode=self.mode, depth_m=self.depth,
                                         link=messages.LinkStats(up=True, heartbeat_age_s=0.3))
        return super().message(topic, proto)

    def health(self) -> None:
        t0 = time.monotonic()
        while not self.stop.wait(0.5):
            n = int((time.monotonic() - t0) * self.dvl_hz)
            self.bus.publish("vehicle/health", messages.ServiceHealth(
                stamp_ns=time.time_ns(), service="vehicle", counters={"dvl_reports": n}))


@pytest.fixture
def no_fix(router: str) -> Iterator[Any]:
    made: list[NoFixStack] = []

    def make(**kw: Any) -> NoFixStack:
        made.append(NoFixStack(router, **kw))
        return made[-1]

    yield make
    for s in made:
        s.close()


def test_refuses_without_a_position_source_and_offers_depth_hold(router: str, no_fix: Any, tmp_path: Path) -> None:
    stack = no_fix()
    r = run_cli("mission", "pool", "--profile", str(pool_profile(tmp_path)), "--json", endpoint=router, timeout=90)
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert "position source" in out["preflight"]["failed"] and out["started"] is False
    c = next(c for c in out["preflight"]["checks"] if c["name"] == "position source")
    assert "DVL 192.168.194.95:16171: configured, no data" in c["measured"]
    assert "no position source" in r.stderr and "--manual-depth-hold" in r.stderr and "Traceback" not in r.stderr
    assert "mission/cmd/start" not in stack.names() and "vehicle/cmd/arm" not in stack.names()


def test_dvl_reports_in_vehicle_health_pass_the_check(router: str, no_fix: Any, tmp_path: Path) -> None:
    no_fix(dvl_hz=8.0)
    r = run_cli("mission", "pool", "--profile", str(pool_profile(tmp_path)), "--json", endpoint=router, timeout=90)
    out = json.loads(r.stdout)
    c = next(c for c in out["preflight"]["checks"] if c["name"] == "position source")
    assert c["ok"], c
    assert out["preflight"]["failed"] == ["pose valid"]


def test_manual_depth_hold_arms_in_alt_hold_and_surfaces(router: str, no_fix: Any, tmp_path: Path) -> None:
    stack = no_fix()
    r = run_cli("mission", "pool", "--profile", str(pool_profile(tmp_path)), "--manual-depth-hold",
                "--hold-time", "3", "--json", endpoint=router, timeout=90)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["preflight"]["ok"] and out["armed"] and out["ended"] == "time"
    assert out["depth"]["reached"] and out["abort"]["surfaced"]
    names = stack.names()
    assert ("vehicle/cmd/arm", {"mode": "ALT_HOLD"}) in stack.calls
    assert names.index("vehicle/cmd/surface") < names.index("vehicle/cmd/disarm")
    assert "vehicle/cmd/hold" not in names and "mission/cmd/start" not in names and stack.setpoints == 0
    assert "GUIDED" not in out["depth"]["modes_seen"]


def test_manual_depth_hold_ctrl_c_surfaces_and_disarms(router: str, no_fix: Any, tmp_path: Path) -> None:
    stack = no_fix()
    proc = subprocess.Popen(
        [sys.executable, "-m", "aquabev", "mission", "pool", "--profile", str(pool_profile(tmp_path)),
         "--manual-depth-hold", "--hold-time", "120", "--json"],
        cwd=REPO, env=child_env(router), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert wait_for(lambda: "vehicle/cmd/arm" in stack.names(), 60), proc.stderr
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr
    out = json.loads(stdout)
    assert out["ended"] == "aborted" and "operator abort" in out["abort"]["reason"]
    names = stack.names()
    assert "vehicle/cmd/surface" in names and "vehicle/cmd/disarm" in names and "vehicle/cmd/hold" not in names
    assert "Traceback" not in stderr
