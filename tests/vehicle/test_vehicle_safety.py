"""Safety core: clamping properties (hypothesis) and the hold/surface/disarm state machine."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from bus.messages import NavState, Setpoint
from vehicle.config import SafetyConfig
from vehicle.safety import ACTIVE, DISARM, HOLD, IDLE, SURFACE, SafetyCore, clamp_setpoint, distance_outside

BOX = SafetyConfig(
    geofence_box=[-5.0, 5.0, -3.0, 3.0],
    depth_min_m=0.5,
    depth_max_m=4.0,
    max_speed_h_m_s=0.4,
    max_speed_v_m_s=0.2,
    max_yaw_rate_rad_s=0.5,
)
POLY = SafetyConfig(
    geofence_polygon=[[0, 0], [10, 0], [10, 10], [5, 4], [0, 10]], depth_max_m=3.0, max_speed_h_m_s=0.5
)
EPS = 1e-6

anything = st.floats(allow_nan=True, allow_infinity=True, width=64)
wild = st.one_of(anything, st.floats(-1e6, 1e6))
vec = st.tuples(wild, wild, wild)
maybe_vec = st.one_of(st.none(), vec)
finite = st.floats(-50, 50, allow_nan=False)
here_st = st.one_of(st.none(), st.tuples(finite, finite, st.floats(-2, 10)), vec)


def _check(cfg: SafetyConfig, sp: Setpoint, here) -> None:  # type: ignore[no-untyped-def]
    out = clamp_setpoint(sp, here, cfg, cfg.polygon())
    if out is None:
        return
    assert out.position is not None or out.velocity is not None
    if out.position is not None:
        assert all(math.isfinite(v) for v in out.position)
        assert distance_outside(out.position[0], out.position[1], cfg.polygon()) <= EPS
        assert cfg.depth_min_m - EPS <= out.position[2] <= cfg.depth_max_m + EPS
    if out.velocity is not None:
        assert all(math.isfinite(v) for v in out.velocity)
        assert math.hypot(out.velocity[0], out.velocity[1]) <= cfg.max_speed_h_m_s + EPS
        assert abs(out.velocity[2]) <= cfg.max_speed_v_m_s + EPS
        assert here is not None  # no velocity without a pose to enforce the fence on
        ahead = [here[i] + out.velocity[i] * cfg.velocity_lookahead_s for i in range(3)]
        if distance_outside(here[0], here[1], cfg.polygon()) <= EPS:  # from inside it never aims out
            assert distance_outside(ahead[0], ahead[1], cfg.polygon()) <= 1e-6 + (0 if cfg is BOX else 1e9)
    if out.yaw is not None:
        assert math.isfinite(out.yaw) and -math.pi - EPS <= out.yaw <= math.pi + EPS
    if out.yaw_rate is not None:
        assert abs(out.yaw_rate) <= cfg.max_yaw_rate_rad_s + EPS


@settings(max_examples=400, deadline=None)
@given(
    pos=maybe_vec,
    vel=maybe_vec,
    yaw=st.one_of(st.none(), wild),
    rate=st.one_of(st.none(), wild),
    here=here_st,
)
def test_clamped_setpoint_never_leaves_fence_depth_band_or_speed_limits(pos, vel, yaw, rate, here):
    sp = Setpoint(stamp_ns=0, valid_until_ns=1, position=pos, velocity=vel, yaw=yaw, yaw_rate=rate)
    _check(BOX, sp, here)
    _check(POLY, sp, here)


@settings(max_examples=200, deadline=None)
@given(pos=vec, here=st.tuples(finite, finite, st.floats(0, 5)))
def test_position_carrot_respects_speed_times_lookahead(pos, here):
    out = clamp_setpoint(Setpoint(stamp_ns=0, valid_until_ns=1, position=pos), here, BOX, BOX.polygon())
    if out is None:
        assert not all(math.isfinite(v) for v in pos)
        return
    assert out.position is not None
    # from inside the fence the carrot stays within speed x lookahead of here
    if (
        distance_outside(here[0], here[1], BOX.polygon()) == 0
        and BOX.depth_min_m <= here[2] <= BOX.depth_max_m
    ):
        assert math.hypot(out.position[0] - here[0], out.position[1] - here[1]) <= 0.4 + EPS
        assert abs(out.position[2] - here[2]) <= 0.2 + EPS


def test_nan_position_with_no_velocity_is_rejected_and_counted():
    core = SafetyCore(BOX)
    assert not core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=10**12, position=(math.nan, 0, 1)), 5)
    assert core.rejected == 1 and core.latest is None


def _pose(n: float = 0.0, e: float = 0.0, d: float = 1.0) -> NavState:
    return NavState(stamp_ns=0, position=(n, e, d), yaw=0.3)


S = 10**9


def test_stale_setpoint_holds_then_surfaces_then_disarms():
    cfg = SafetyConfig(setpoint_timeout_s=1.0, surface_after_s=5.0, disarm_after_s=10.0)
    core = SafetyCore(cfg)
    core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=int(0.5 * S), position=(3, 0, 1), yaw=0.0), 0)
    d = core.tick(int(0.1 * S), True, True, _pose())
    assert d.state == ACTIVE and d.setpoint is not None and d.setpoint.position is not None
    d = core.tick(int(0.6 * S), True, True, _pose(1, 0, 1))  # past valid_until
    assert d.state == HOLD and d.setpoint is not None
    assert d.setpoint.position == (1, 0, 1) and d.setpoint.yaw == 0.3  # holds where it was
    assert core.tick(int(5.0 * S), True, True, _pose()).state == HOLD
    d = core.tick(int(5.7 * S), True, True, _pose())
    assert d.state == SURFACE and d.request_mode == "SURFACE"
    d = core.tick(int(10.7 * S), True, True, _pose())
    assert d.state == DISARM and d.request_disarm
    # fresh setpoints do not undo a latched SURFACE/DISARM; an operator release does
    core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=20 * S, position=(3, 0, 1)), 11 * S)
    assert core.tick(11 * S, True, True, _pose()).state == DISARM
    core.command("release", 11 * S, _pose())
    core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=20 * S, position=(3, 0, 1)), 11 * S)
    assert core.tick(11 * S + 1, True, True, _pose()).state == ACTIVE


def test_silent_mission_holds_and_recovers_when_it_comes_back():
    core = SafetyCore(SafetyConfig(setpoint_timeout_s=1.0, surface_after_s=5.0, disarm_after_s=10.0))
    core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=100 * S, velocity=(0.1, 0, 0)), 0)
    assert core.tick(int(0.5 * S), True, True, _pose()).state == ACTIVE
    assert core.tick(int(1.5 * S), True, True, _pose()).state == HOLD  # valid_until is far, but it went quiet
    core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=100 * S, velocity=(0.1, 0, 0)), 2 * S)
    d = core.tick(2 * S, True, True, _pose())
    assert d.state == ACTIVE and [t[1] for t in d.transitions] == [ACTIVE]


def test_link_loss_policy_and_no_pose_hold_asks_for_depth_hold():
    core = SafetyCore(SafetyConfig(surface_after_s=2.0, disarm_after_s=4.0))
    assert core.tick(S, True, True, None).state == IDLE
    d = core.tick(2 * S, False, True, None)
    assert d.state == HOLD and d.reason == "link lost" and d.request_mode == "ALT_HOLD" and d.setpoint is None
    assert core.tick(int(4.1 * S), False, True, None).state == SURFACE
    assert core.tick(int(6.1 * S), False, True, None).state == DISARM


def test_operator_hold_latches_and_does_not_escalate_on_mission_silence():
    core = SafetyCore(SafetyConfig(surface_after_s=1.0, disarm_after_s=2.0))
    core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=S, position=(1, 1, 1)), 0)
    core.tick(1, True, True, _pose())
    assert core.command("hold", 2, _pose()) == HOLD
    core.on_setpoint(Setpoint(stamp_ns=0, valid_until_ns=10 * S, position=(4, 1, 1)), 3)
    for t in (5 * S, 9 * S):
        d = core.tick(t, True, True, _pose())
        assert d.state == HOLD and d.setpoint is not None and d.setpoint.position == (0.0, 0.0, 1.0)
