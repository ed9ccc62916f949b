"""The mission service end to end over real Zenoh: `python -m mission` as its own process on a router,
a stand-in vehicle in the test process publishing state, pose and BEV frames and serving the vehicle's
command queryables."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bus import bev_grid
from bus.messages import LinkStats, MissionStatus, NavState, Setpoint, VehicleState
from tests.conftest import REPO, child_env, wait_for


@pytest.fixture
def mission_proc(router: str, tmp_path: Path) -> Iterator[subprocess.Popen[str]]:
    log = open(tmp_path / "mission.log", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        [sys.executable, "-m", "mission", "--profile", str(REPO / "config" / "sim.toml")],
        cwd=tmp_path,
        env=child_env(router),
        stdout=log,
        stderr=subprocess.STDOUT,
        text=True,
    )
    yield proc
    proc.terminate()
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()
    print((tmp_path / "mission.log").read_text()[-3000:])


def ask(bus: Any, name: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
    """Query until the service answers (it may still be starting)."""
    end = time.monotonic() + 30
    while True:
        try:
            return bus.query(name, body or {}, timeout_s=5.0)
        except Exception:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


class FakeVehicle:
    """Publishes vehicle/state, nav/pose and perception/bev at 10 Hz; serves vehicle/cmd/*."""

    def __init__(self, bus: Any, blind: bool = False):
        self.bus, self.armed, self.mode, self.depth = bus, False, "MANUAL", 0.0
        self.blind = blind  # BEV frames that observe nothing: no frontier, nothing to go for
        self.calls: list[tuple[str, dict[str, Any]]] = []
        self.stop = threading.Event()
        for name in ("arm", "disarm", "hold", "surface"):
            bus.queryable(f"vehicle/cmd/{name}", self._handler(name))
        self.thread = threading.Thread(target=self.run, daemon=True)

    def _handler(self, name: str):  # type: ignore[no-untyped-def]
        def h(body: dict[str, Any]) -> dict[str, Any]:
            self.calls.append((name, body))
            if name == "arm":
                self.armed, self.mode = True, body.get("mode", "MANUAL")
            return {"ok": True, "armed": self.armed}

        return h

    def run(self) -> None:
        fields = {f: np.zeros(bev_grid.DEFAULT_GRID.shape, np.float32) for f in bev_grid.FIELDS}
        if not self.blind:
            fields["observability"][:] = 1.0
            fields["structure"][40:44, 30:34] = 1.0  # a post 4 m ahead
        while not self.stop.is_set():
            now = time.time_ns()
            if self.armed and self.depth < 1.0:
                self.depth = min(1.0, self.depth + 0.1)
            self.bus.publish(
                "vehicle/state",
                VehicleState(
                    stamp_ns=now,
                    armed=self.armed,
                    mode=self.mode,
                    depth_m=self.depth,
                    link=LinkStats(up=True),
                ),
            )
            self.bus.publish("nav/pose", NavState(stamp_ns=now, position=(0.0, 0.0, self.depth)))
            self.bus.publish("perception/bev", bev_grid.to_foxglove(fields, now - 20_000_000))
            time.sleep(0.1)


def test_status_answers_and_start_is_refused_when_preflight_fails(mission_proc, bus_client) -> None:  # type: ignore[no-untyped-def]
    bus = bus_client()
    st = ask(bus, "mission/cmd/status")
    assert st["state"] == "IDLE" and st["planner"]["backend"] == "offline"
    r = ask(bus, "mission/cmd/start", {})
    assert r["error_type"] == "Refused" and "preflight failed" in r["error"]
    assert "no vehicle link" in r["error"] and "no valid pose" in r["error"] and "perception" in r["error"]
    bad = ask(bus, "mission/cmd/start", {"depth_m": "deep"})
    assert bad["error_type"] == "BadRequest" and "depth_m" in bad["error"]
    bad = ask(bus, "mission/cmd/start", {"area": [0, 0, 100, 100]})
    assert bad["error_type"] == "BadRequest" and "geofence" in bad["error"]
    st = ask(bus, "mission/cmd/status")
    assert st["state"] == "IDLE" and [t["to"] for t in st["transitions"]] == ["PREFLIGHT", "IDLE"]
    assert ask(bus, "mission/cmd/pause")["error_type"] == "Refused"


def test_a_mission_arms_explores_pauses_and_aborts(mission_proc, bus_client) -> None:  # type: ignore[no-untyped-def]
    bus, obs_bus = bus_client(), bus_client()
    got: dict[str, list[Any]] = {"cmd/setpoint": [], "mission/status": [], "map/structure": []}
    for topic in got:
        obs_bus.subscribe(topic, lambda t, m, _r: got[t].append(m))
    veh = FakeVehicle(bus)
    veh.thread.start()
    try:
        ask(bus, "mission/cmd/status")
        r = wait_for(
            lambda: (x := ask(bus, "mission/cmd/start", {"time_limit_s": 120, "depth_m": 1.0})).get("ok") and x,
            timeout_s=30,
            period_s=0.5,
        )
        assert r and r["state"] == "ARMING" and r["depth_m"] == 1.0 and r["time_limit_s"] == 120
        assert wait_for(lambda: ("arm", {"mode": "GUIDED"}) in veh.calls, 20)
        assert wait_for(lambda: ask(bus, "mission/cmd/status")["state"] == "EXPLORING", 30)
        assert wait_for(lambda: len(got["cmd/setpoint"]) >= 5, 20)
        sp: Setpoint = got["cmd/setpoint"][-1]
        assert sp.velocity is not None and sp.yaw_rate is not None and sp.valid_until_ns > sp.stamp_ns
        assert wait_for(lambda: got["map/structure"], 20)
        g = got["map/structure"][-1]
        # the stand-in's structure 1.0, fused by the sim profile's evidence fusion: an obstacle, held below 1 by
        # the log-odds bound (mission/maps.py)
        smax = max(np.frombuffer(g.data, np.float32))
        assert g.frame_id == "world" and g.fields[0].name == "structure" and 0.9 < smax <= 1
        assert wait_for(lambda: got["mission/status"], 20)
        st: MissionStatus = got["mission/status"][-1]
        assert st.mission_id == r["mission_id"] and st.explored_area_m2 > 30
        assert ask(bus, "mission/cmd/pause")["state"] == "PAUSED"
        assert wait_for(lambda: ("hold", {}) in veh.calls, 20)
        assert ask(bus, "mission/cmd/resume")["state"] == "EXPLORING"
        assert ask(bus, "mission/cmd/abort", {"reason": "test over"})["state"] == "ABORTED"
        assert wait_for(lambda: ("surface", {}) in veh.calls, 20)
        st2 = ask(bus, "mission/cmd/status")
        assert st2["message"] == "test over" and st2["vlm_calls"] >= 1
    finally:
        veh.stop.set()
        veh.thread.join(5)


def test_a_restart_mid_mission_reloads_the_maps_and_comes_back_paused(router, bus_client, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from aquabev import stack as profile_mod

    # on_restart = "pause", the pool's choice (the sim profile resumes: tests/dryrun/test_restarts.py)
    prof = tmp_path / "paused.toml"
    profile_mod.derive("sim", {"mission": {"on_restart": "pause"}}, prof)

    def launch() -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, "-m", "mission", "--profile", str(prof)],
            cwd=tmp_path,
            env=child_env(router),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            text=True,
        )

    bus = bus_client()
    veh = FakeVehicle(bus)
    veh.thread.start()
    proc = launch()
    try:
        ask(bus, "mission/cmd/status")
        r = wait_for(lambda: (x := ask(bus, "mission/cmd/start", {})).get("ok") and x, timeout_s=30, period_s=0.5)
        assert r
        assert wait_for(lambda: ask(bus, "mission/cmd/status")["state"] == "EXPLORING", 30)
        fused = ask(bus, "mission/cmd/status")["maps"]["frames_fused"]
        assert fused > 0
        proc.terminate()  # SIGTERM: the service saves its maps and mission record on the way out
        assert proc.wait(20) == 0
        assert (tmp_path / "runs" / "sim" / "mission" / "maps.npz").exists()
        proc = launch()
        st = wait_for(lambda: (x := ask(bus, "mission/cmd/status")).get("mission_id") and x, 30)
        assert st["mission_id"] == r["mission_id"] and st["state"] == "PAUSED"
        assert st["maps"]["frames_fused"] >= fused and "restarted" in st["message"]
        assert ask(bus, "mission/cmd/resume")["state"] == "EXPLORING"
        assert ask(bus, "mission/cmd/abort")["state"] == "ABORTED"
    finally:
        veh.stop.set()
        veh.thread.join(5)
        proc.terminate()
        proc.wait(15)


def test_with_nothing_to_go_for_the_vehicle_scans_before_calling_exploration_complete(mission_proc, bus_client) -> None:  # type: ignore[no-untyped-def]
    bus, obs_bus = bus_client(), bus_client()
    got: dict[str, list[Any]] = {"cmd/setpoint": [], "mission/log": []}
    for topic in got:
        obs_bus.subscribe(topic, lambda t, m, _r: got[t].append(m))
    veh = FakeVehicle(bus, blind=True)
    veh.thread.start()
    try:
        ask(bus, "mission/cmd/status")
        assert wait_for(lambda: ask(bus, "mission/cmd/start", {"time_limit_s": 120}).get("ok"), 30, 0.5)
        assert wait_for(lambda: ask(bus, "mission/cmd/status")["state"] == "EXPLORING", 30)

        def turning() -> bool:
            return any(
                sp.yaw_rate and sp.yaw_rate > 0.1 and sp.velocity and abs(sp.velocity[0]) + abs(sp.velocity[1]) < 1e-9
                for sp in list(got["cmd/setpoint"])
            )

        assert wait_for(turning, 30)  # a turn on the spot: the look-around
        assert any("scanning" in str(m) for m in got["mission/log"])
        assert ask(bus, "mission/cmd/status")["state"] == "EXPLORING"  # not yet "exploration complete"
    finally:
        veh.stop.set()
        veh.thread.join(5)
