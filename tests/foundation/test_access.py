"""Zenoh authentication and access control from [bus.auth] and [bus.roles]: only the operator commands,
only the mission publishes setpoints; no credentials, no session."""

from __future__ import annotations

import threading
import time

import pytest

from aquabev import stack as profile_mod
from bus import messages
from bus.router import Router
from bus.session import Bus, BusError, QueryTimeout
from tests.conftest import free_port, wait_for


@pytest.fixture
def secured(tmp_path, monkeypatch):
    creds = tmp_path / "creds"
    creds.write_text("operator:op-secret\nmission:mission-secret\nviewer:viewer-secret\nvehicle:veh-secret\n")
    monkeypatch.delenv("AQUABEV_ROUTER", raising=False)
    # The pool profile's own [bus.auth] and [bus.roles], with the test's credentials file and a free port.
    import tomllib

    pool = tomllib.loads((profile_mod.REPO_CONFIG / "pool.toml").read_text())
    bus = profile_mod.merge(
        pool["bus"], {"router": f"tcp/127.0.0.1:{free_port()}", "auth": {"credentials_file": str(creds)}}
    )
    assert "roles" in bus and bus["auth"]["user"] == "operator"
    prof = profile_mod.parse({"bus": bus}, "pool.toml (test copy)")
    router = Router(prof.bus)
    opened: list[Bus] = []

    def session(user: str | None, password: str | None = None) -> Bus:
        monkeypatch.setenv("AQUABEV_BUS_USER", user or "")
        if password is not None:
            monkeypatch.setenv("AQUABEV_BUS_PASSWORD", password)
        else:
            monkeypatch.delenv("AQUABEV_BUS_PASSWORD", raising=False)
        cfg = prof.bus
        if user is None:
            import msgspec

            cfg = msgspec.structs.replace(prof.bus, auth=None, roles=None)
        b = Bus.open(cfg)
        opened.append(b)
        return b

    yield session
    for b in opened:
        b.close()
    router.close()


def test_only_operator_commands_and_only_mission_sends_setpoints(secured):
    mission = secured("mission")
    calls: list[dict] = []
    mission.queryable("mission/cmd/start", lambda body: (calls.append(body), {"ok": True})[1])
    vehicle = secured("vehicle")
    vehicle.queryable("vehicle/cmd/hold", lambda body: {"ok": True})
    setpoints: list[messages.Setpoint] = []
    lock = threading.Lock()
    vehicle.subscribe("cmd/setpoint", lambda _t, m, _r: (lock.acquire(), setpoints.append(m), lock.release()))
    operator, viewer = secured("operator"), secured("viewer")
    time.sleep(0.5)

    assert operator.query("mission/cmd/start", {"by": "operator"}, timeout_s=5) == {"ok": True}
    assert operator.query("vehicle/cmd/hold", {}, timeout_s=5) == {"ok": True}
    assert mission.query("vehicle/cmd/hold", {}, timeout_s=5) == {"ok": True}  # the mission may hold/arm
    with pytest.raises(QueryTimeout):
        viewer.query("mission/cmd/start", {"by": "viewer"}, timeout_s=1.5)
    with pytest.raises(QueryTimeout):
        viewer.query("vehicle/cmd/hold", {}, timeout_s=1.5)
    with pytest.raises(QueryTimeout):  # the mission identity may not start missions (another session of it)
        secured("mission").query("mission/cmd/start", {"by": "mission"}, timeout_s=1.5)
    assert calls == [{"by": "operator"}]

    sp = messages.Setpoint(stamp_ns=1, valid_until_ns=2, velocity=(0.1, 0.0, 0.0))
    viewer.publish("cmd/setpoint", messages.Setpoint(stamp_ns=9, valid_until_ns=9))
    operator.publish("cmd/setpoint", messages.Setpoint(stamp_ns=8, valid_until_ns=8))
    mission.publish("cmd/setpoint", sp)
    assert wait_for(lambda: setpoints, 5)
    time.sleep(0.5)
    assert setpoints == [sp]

    # Data topics still flow for everyone.
    poses: list = []
    operator.subscribe("nav/pose", lambda _t, m, _r: poses.append(m))
    time.sleep(0.3)
    vehicle.publish("nav/pose", messages.NavState(stamp_ns=3))
    assert wait_for(lambda: poses, 5)


def test_sessions_without_valid_credentials_are_refused(secured):
    with pytest.raises(BusError):
        secured(None)  # no credentials at all
    with pytest.raises(BusError):
        secured("operator", password="wrong")
    with pytest.raises(BusError, match="no entry"):
        secured("stranger")
