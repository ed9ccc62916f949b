"""The executor state machine: every transition, abort from every state, each timeout."""

from __future__ import annotations

import pytest

from mission.config import ExecutorConfig
from mission.executor import Executor, MissionParams, Observation, State

S = 1_000_000_000
CFG = ExecutorConfig(
    arming_timeout_s=30, arm_retry_s=5, returning_timeout_s=100, surfacing_timeout_s=40, paused_timeout_s=60
)
PARAMS = MissionParams(time_limit_s=300.0, depth_m=1.0)


def ready(**kw: object) -> Observation:
    base = dict(link_ok=True, pose_valid=True, perception_alive=True, armed=False, mode="MANUAL", depth_m=0.0)
    base.update(kw)
    return Observation(**base)  # type: ignore[arg-type]


def to(state: State) -> tuple[Executor, int]:
    """An executor driven to `state` through the real transitions; returns it and the time."""
    ex = Executor(CFG)
    t = 1 * S
    if state is State.IDLE:
        return ex, t
    if state is State.PREFLIGHT:
        ex.state = State.PREFLIGHT  # PREFLIGHT lasts only inside start(); set it directly to test abort
        return ex, t
    ok, _r, acts = ex.start(t, PARAMS, ready())
    assert ok and acts == ["arm"]
    if state is State.ARMING:
        return ex, t
    t += S
    assert ex.tick(t, ready(armed=True, mode="GUIDED", depth_m=0.2)) == []  # descending
    t += S
    assert ex.tick(t, ready(armed=True, mode="GUIDED", depth_m=0.95)) == ["decide"]
    if state is State.EXPLORING:
        return ex, t
    if state is State.PAUSED:
        assert ex.pause(t)[0]
        return ex, t
    t += S
    ex.tick(t, ready(armed=True, mode="GUIDED", depth_m=1.0, exploration_done=True))
    if state is State.RETURNING:
        return ex, t
    t += S
    assert ex.tick(t, ready(armed=True, mode="GUIDED", depth_m=1.0, at_home=True)) == ["surface"]
    if state is State.SURFACING:
        return ex, t
    t += S
    assert ex.tick(t, ready(armed=True, mode="GUIDED", depth_m=0.1)) == ["disarm"]
    if state is State.DONE:
        return ex, t
    ex.abort(t, "test")
    return ex, t


def test_the_whole_mission_walks_every_transition_and_logs_each() -> None:
    ex, _t = to(State.DONE)
    path = [(tr.src, tr.dst) for tr in ex.transitions]
    assert path == [
        (State.IDLE, State.PREFLIGHT),
        (State.PREFLIGHT, State.ARMING),
        (State.ARMING, State.EXPLORING),
        (State.EXPLORING, State.RETURNING),
        (State.RETURNING, State.SURFACING),
        (State.SURFACING, State.DONE),
    ]
    assert all(tr.reason for tr in ex.transitions)
    assert [tr.stamp_ns for tr in ex.transitions] == sorted(tr.stamp_ns for tr in ex.transitions)


@pytest.mark.parametrize("failing", ["link_ok", "pose_valid", "perception_alive"])
def test_preflight_failure_refuses_the_start_and_returns_to_idle(failing: str) -> None:
    ex = Executor(CFG)
    ok, reason, acts = ex.start(S, PARAMS, ready(**{failing: False}))
    assert not ok and reason.startswith("preflight failed") and acts == []
    assert ex.state is State.IDLE
    assert [(t.src, t.dst) for t in ex.transitions] == [
        (State.IDLE, State.PREFLIGHT),
        (State.PREFLIGHT, State.IDLE),
    ]


def test_start_is_refused_while_a_mission_runs_and_allowed_after_done() -> None:
    ex, t = to(State.EXPLORING)
    assert ex.start(t, PARAMS, ready())[0] is False
    ex, t = to(State.DONE)
    assert ex.start(t, PARAMS, ready())[0] is True and ex.state is State.ARMING


def test_arming_retries_the_arm_request() -> None:
    ex, t = to(State.ARMING)
    assert ex.tick(t + 2 * S, ready()) == []
    assert ex.tick(t + 6 * S, ready()) == ["arm"]


def test_pause_and_resume_return_to_the_paused_state() -> None:
    for st in (State.ARMING, State.EXPLORING, State.RETURNING, State.SURFACING):
        ex, t = to(st)
        ok, _r, acts = ex.pause(t)
        assert ok and acts == ["hold"] and ex.state is State.PAUSED
        ok, _r, _a = ex.resume(t + S)
        assert ok and ex.state is st
        assert [(x.src, x.dst) for x in ex.transitions[-2:]] == [(st, State.PAUSED), (State.PAUSED, st)]


def test_pause_is_refused_where_nothing_runs() -> None:
    for st in (State.IDLE, State.DONE, State.ABORTED, State.PAUSED):
        ex, t = to(st)
        assert ex.pause(t)[0] is False and ex.state is st
    ex, t = to(State.EXPLORING)
    assert ex.resume(t)[0] is False


@pytest.mark.parametrize("state", list(State))
def test_abort_from_every_state(state: State) -> None:
    ex, t = to(state)
    assert ex.state is state
    acts = ex.abort(t + S, "operator abort")
    assert ex.state is State.ABORTED
    active = state in (State.ARMING, State.EXPLORING, State.RETURNING, State.SURFACING, State.PAUSED)
    assert acts == (["surface"] if active else [])
    if state is not State.ABORTED:
        assert (ex.transitions[-1].src, ex.transitions[-1].dst) == (state, State.ABORTED)


def test_arming_timeout_aborts() -> None:
    ex, t = to(State.ARMING)
    ex.tick(t + 29 * S, ready())
    assert ex.state is State.ARMING
    ex.tick(t + 31 * S, ready())
    assert ex.state is State.ABORTED and "ARMING timed out" in ex.transitions[-1].reason


def test_mission_time_limit_ends_exploring() -> None:
    ex, t = to(State.EXPLORING)
    start = ex.started_ns
    ex.tick(start + 299 * S, ready(armed=True, mode="GUIDED", depth_m=1.0))
    assert ex.state is State.EXPLORING
    ex.tick(start + 301 * S, ready(armed=True, mode="GUIDED", depth_m=1.0))
    assert ex.state is State.RETURNING and "time limit" in ex.transitions[-1].reason


def test_paused_time_does_not_count_against_the_time_limit() -> None:
    ex, t = to(State.EXPLORING)
    ex.pause(t)
    ex.resume(t + 50 * S)
    assert ex.elapsed_s(t + 50 * S) == pytest.approx((t - ex.started_ns) / S)


def test_returning_timeout_surfaces_anyway() -> None:
    ex, t = to(State.RETURNING)
    assert ex.tick(t + 101 * S, ready(armed=True, mode="GUIDED", depth_m=1.0)) == ["surface"]
    assert ex.state is State.SURFACING and "RETURNING timed out" in ex.transitions[-1].reason


def test_surfacing_timeout_aborts() -> None:
    ex, t = to(State.SURFACING)
    ex.tick(t + 41 * S, ready(armed=True, mode="GUIDED", depth_m=1.0))
    assert ex.state is State.ABORTED and "SURFACING timed out" in ex.transitions[-1].reason


def test_paused_timeout_aborts() -> None:
    ex, t = to(State.PAUSED)
    ex.tick(t + 59 * S, ready())
    assert ex.state is State.PAUSED
    ex.tick(t + 61 * S, ready())
    assert ex.state is State.ABORTED and "PAUSED timed out" in ex.transitions[-1].reason


def test_lost_vehicle_link_aborts_an_active_mission() -> None:
    ex, t = to(State.EXPLORING)
    assert ex.tick(t + S, ready(link_ok=False)) == ["surface"]
    assert ex.state is State.ABORTED and "link" in ex.transitions[-1].reason


def test_restore_comes_back_paused_and_resumes_exploring() -> None:
    ex = Executor(CFG)
    ex.restore(100 * S, PARAMS, elapsed_s=42.0)
    assert ex.state is State.PAUSED and ex.elapsed_s(100 * S) == pytest.approx(42.0)
    assert ex.resume(101 * S)[2] == ["decide"] and ex.state is State.EXPLORING
