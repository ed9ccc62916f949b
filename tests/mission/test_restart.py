"""Restarts that need not end a mission, in the pure cores (no bus, no clock): a vehicle service that goes away
for less than `[mission].vehicle_restart_grace_s` is waited for without setpoints, longer is the abort it always
was; a mission service restarted mid-mission comes back PAUSED, or exploring again with `on_restart = "resume"`
once the vehicle is there."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from aquabev import stack as profile_mod
from bus.bev_grid import DEFAULT_GRID
from bus.messages import LinkStats, VehicleState
from mission.config import MapConfig, MissionConfig, VerifierConfig
from mission.executor import Executor, MissionParams, Observation, State
from mission.explorer import Explorer
from mission.maps import Pose2D
from tests.mission.test_mission_executor import CFG, ready, to

S = 1_000_000_000
FENCE = (-8.0, -8.0, 8.0, 8.0)
GUIDED = dict(armed=True, mode="GUIDED", depth_m=1.0)


# --- the executor ---------------------------------------------------------------------------------
def gone(**kw: object) -> Observation:
    return ready(link_ok=False, vehicle_restarting=True, **GUIDED, **kw)


@pytest.mark.parametrize("state", [State.ARMING, State.EXPLORING, State.RETURNING, State.SURFACING])
def test_a_vehicle_restart_within_the_grace_period_is_waited_for_in_every_active_state(state: State) -> None:
    ex, t = to(state)
    ex.vehicle_grace_s = 2.0
    for _ in range(10):  # gone for 1 s, ticked at 10 Hz
        t += S // 10
        assert ex.tick(t, gone()) == []
        assert ex.state is state and ex.waiting_for_vehicle
    t += S // 10
    ex.tick(t, ready(armed=True, mode="GUIDED", depth_m=0.5))  # back (still descending, or not surfaced yet)
    assert ex.state is state and not ex.waiting_for_vehicle
    assert ex.transitions[-1].dst is state  # no transition at all: the restart is not an event of the mission


def test_a_vehicle_gone_longer_than_the_grace_period_aborts_and_surfaces() -> None:
    ex, t = to(State.EXPLORING)
    ex.vehicle_grace_s = 2.0
    acts: list[str] = []
    while ex.state is State.EXPLORING:
        t += S // 10
        acts = ex.tick(t, gone())
        assert t < to(State.EXPLORING)[1] + 3 * S, "still waiting after 3 s"
    assert ex.state is State.ABORTED and acts == ["surface"]
    assert "not back within 2 s" in ex.transitions[-1].reason


def test_a_lost_link_of_a_running_vehicle_service_still_aborts_at_once() -> None:
    ex, t = to(State.EXPLORING)
    assert ex.tick(t + S // 10, ready(link_ok=False, **GUIDED)) == ["surface"]
    assert ex.state is State.ABORTED and ex.transitions[-1].reason == "vehicle link lost"


def test_the_grace_period_counts_from_the_first_tick_of_each_restart() -> None:
    ex, t = to(State.EXPLORING)
    ex.vehicle_grace_s = 2.0
    for _ in range(3):  # three restarts of 1.5 s, back in between: none of them aborts
        for _ in range(15):
            t += S // 10
            ex.tick(t, gone())
        t += S // 10
        ex.tick(t, ready(**GUIDED))
    assert ex.state is State.EXPLORING
    zero = Executor(CFG, vehicle_grace_s=0.0)  # no grace: the old behaviour
    zero.start(t, MissionParams(300.0, 1.0), ready())
    zero.tick(t + S, gone())
    assert zero.tick(t + 2 * S, gone()) == ["surface"] and zero.state is State.ABORTED


# --- the exploration core ---------------------------------------------------------------------------
def blank_bev() -> dict[str, np.ndarray]:
    return {f: np.zeros(DEFAULT_GRID.shape, np.float32) for f in ("structure", "target", "observability")}


class Rig:
    """An explorer at 10 Hz with a still vehicle at the origin, armed in GUIDED at 1 m; `vehicle=False` stops
    its states and poses (a dead vehicle process), `link_up=False` sends a new process' first states."""

    def __init__(self, **cfg: object):
        c = MissionConfig(
            maps=MapConfig(x_min_m=-10, x_max_m=10, y_min_m=-10, y_max_m=10),
            verifier=VerifierConfig(geofence=FENCE),
            **cfg,  # type: ignore[arg-type]
        )
        self.logs: list[str] = []
        self.x = Explorer(c, inline=True, log=lambda _lvl, m: self.logs.append(m))
        self.t = S
        self.packets = 100

    def feed(self, vehicle: bool = True, link_up: bool = True) -> None:
        x, t = self.x, self.t
        if vehicle:
            self.packets += 10
            x.on_pose(t, Pose2D(0.0, 0.0, 0.0, 1.0), (0.0, 0.0), t)
            x.on_vehicle(VehicleState(stamp_ns=t, armed=True, mode="GUIDED", depth_m=1.0,
                                      link=LinkStats(up=link_up, packets=self.packets)), t)
        x.on_bev(t - 1, blank_bev(), t)

    def step(self, vehicle: bool = True, link_up: bool = True):  # type: ignore[no-untyped-def]
        self.t += S // 10
        self.feed(vehicle, link_up)
        return self.x.step(self.t)

    def start(self) -> None:
        self.feed()
        ok, reason, _ = self.x.start(MissionParams(600.0, 1.0, FENCE), self.t)
        assert ok, reason
        for _ in range(5):
            self.step()
        assert self.x.executor.state is State.EXPLORING
        assert self.step().command is not None

    def restart_vehicle(self, away_s: float, ticks_link_down: int = 3) -> list:  # type: ignore[type-arg]
        """The vehicle's token drops, nothing for away_s, then a new process: its token, states with the link
        down (counters from zero), then up. Returns the outputs of every step."""
        outs = []
        self.x.on_vehicle_alive(False)
        for _ in range(int(round(away_s * 10))):
            outs.append(self.step(vehicle=False))
        self.x.on_vehicle_alive(True)
        self.packets = 0
        for _ in range(ticks_link_down):
            outs.append(self.step(link_up=False))
        for _ in range(3):
            outs.append(self.step())
        return outs


def test_explorer_waits_for_a_vehicle_gone_1_s_without_setpoints_and_goes_on_exploring() -> None:
    r = Rig(vehicle_restart_grace_s=2.0)
    r.start()
    outs = r.restart_vehicle(away_s=0.7, ticks_link_down=3)  # 1 s without a usable vehicle
    waiting, back = outs[:10], outs[10:]
    assert all(o.command is None and not o.actions for o in waiting), "a setpoint or action while it was away"
    assert r.x.executor.state is State.EXPLORING
    assert all(o.command is not None for o in back)
    assert any("vehicle service went away" in m for m in r.logs)
    assert any("vehicle service back: EXPLORING goes on" in m for m in r.logs)


def test_explorer_aborts_when_the_vehicle_is_gone_3_s() -> None:
    r = Rig(vehicle_restart_grace_s=2.0)
    r.start()
    outs = r.restart_vehicle(away_s=2.5, ticks_link_down=5)  # 3 s
    assert r.x.executor.state is State.ABORTED
    assert any(o.actions == ["surface"] for o in outs)
    assert "not back within 2 s" in r.x.executor.transitions[-1].reason
    assert all(o.command is None for o in outs)  # not a setpoint from the moment the vehicle went away


def test_a_new_vehicle_process_is_recognised_by_its_counters_when_the_token_drop_was_missed() -> None:
    r = Rig(vehicle_restart_grace_s=2.0)
    r.start()
    r.packets = 0  # no token news: just a new process' first states (link down, counters from zero)
    for _ in range(5):
        assert r.step(link_up=False).command is None
    assert r.x.executor.state is State.EXPLORING and r.x.vehicle_away
    assert r.step().command is not None and not r.x.vehicle_away
    # the same process losing its autopilot (counters go on) is a lost link, as always
    r.step(link_up=False)
    assert r.x.executor.state is State.ABORTED and r.x.executor.transitions[-1].reason == "vehicle link lost"


def restored(on_restart: str, vehicle_after_s: float, saved: State = State.EXPLORING) -> Rig:
    """A fresh explorer given a saved mission (as the service's restore does), its clock not yet ticking,
    then the vehicle's states from vehicle_after_s on."""
    r = Rig(vehicle_restart_grace_s=2.0, on_restart=on_restart)
    r.x.mission_id = "mission-1"
    will = r.x.restore(MissionParams(600.0, 1.0, FENCE), 42.0, 0, saved)
    assert will == (on_restart == "resume" and saved is not State.PAUSED)
    assert r.x.executor.state is State.IDLE  # no time yet (a followed clock before its first tick)
    for i in range(60):
        r.step(vehicle=i * 0.1 >= vehicle_after_s)
    return r


def test_a_restarted_mission_resumes_exploring_when_on_restart_is_resume() -> None:
    r = restored("resume", vehicle_after_s=0.5)
    ex = r.x.executor
    assert ex.state is State.EXPLORING
    assert [t.dst for t in ex.transitions] == [State.PAUSED, State.EXPLORING]
    assert "on_restart = resume" in ex.transitions[-1].reason
    assert 42.0 <= ex.elapsed_s(r.t) <= 42.0 + 6.5  # the saved mission time goes on
    assert r.step().command is not None


def test_a_restarted_mission_waits_paused_when_on_restart_is_pause() -> None:
    r = restored("pause", vehicle_after_s=0.0)
    assert r.x.executor.state is State.PAUSED and r.step().command is None
    ok, _reason, _acts = r.x.resume(r.t)
    assert ok and r.x.executor.state is State.EXPLORING


def test_a_mission_the_operator_had_paused_stays_paused_after_a_restart_even_with_resume() -> None:
    r = restored("resume", vehicle_after_s=0.0, saved=State.PAUSED)
    assert r.x.executor.state is State.PAUSED


def test_a_restarted_mission_stays_paused_when_the_vehicle_is_not_back_within_the_grace_period() -> None:
    r = restored("resume", vehicle_after_s=3.0)
    assert r.x.executor.state is State.PAUSED
    assert any("PAUSED until resumed or aborted" in m for m in r.logs)


# --- the settings -----------------------------------------------------------------------------------
def test_restart_settings_defaults_profiles_and_bad_values() -> None:
    c = MissionConfig()
    assert c.vehicle_restart_grace_s == 2.0 and c.on_restart == "pause"
    assert profile_mod.load("sim").mission.on_restart == "resume"  # type: ignore[attr-defined]
    assert profile_mod.load("pool").mission.on_restart == "pause"  # type: ignore[attr-defined]
    with pytest.raises(msgspec.ValidationError, match="on_restart"):
        msgspec.convert({"on_restart": "later"}, MissionConfig)
    with pytest.raises((msgspec.ValidationError, ValueError), match="vehicle_restart_grace_s"):
        msgspec.convert({"vehicle_restart_grace_s": -1.0}, MissionConfig)
