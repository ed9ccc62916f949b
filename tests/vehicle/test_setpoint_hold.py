"""What the vehicle service streams makes the vehicle hold when the stream stops (issue #18), and the flown
speed keeps to the speed limit. The safety core's decision goes through the real SET_POSITION_TARGET_LOCAL_NED
builder into the ArduSub emulator's GUIDED handling, which flies the MuJoCo BlueROV2 Heavy (as
aquabev/closed_loop.py does; no sockets). Simulated time only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bus import frames
from bus.messages import NavState, Setpoint
from sim_shim.ardusub import modes as M
from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
from sim_shim.config import SimConfig
from sim_shim.embedded_ardusub import SimVehicle
from sim_shim.simulator import Simulator
from vehicle.config import SafetyConfig
from vehicle.link import MASK_POS_YAW, setpoint_message
from vehicle.safety import ACTIVE, SafetyCore, clamp_setpoint, distance_outside, position_target

S = 10**9
CFG = SafetyConfig(geofence_box=[-30.0, 30.0, -30.0, 30.0], depth_min_m=0.5, depth_max_m=4.0, max_speed_h_m_s=0.5)
HOLD_SPEED_M_S, HOLD_RADIUS_M = 0.15, 0.2  # as tests/dryrun/test_link_cut.py


def _fly(velocity: tuple[float, float, float], yaw_rate: float | None, stop_s: float, end_s: float,
         period_s: float = 0.1, carrots: bool = True) -> list[tuple[float, tuple[float, ...], tuple[float, ...]]]:
    """The mission asks for `velocity` every `period_s` until `stop_s` (the link is cut there: nothing more
    reaches the autopilot); returns (t, position, velocity) of the vehicle every 10 ms until `end_s`."""
    sim = Simulator(SimConfig(world="L-2"), render=False)
    _, e0, _, _ = sim.world.start
    sim.vehicle.reset((-3.0, e0 - 4.0, 1.5), 0.0)
    emu = ArduSubEmulator([], SimVehicle(sim), EmulatorConfig(start_position=(-3.0, e0 - 4.0, 1.5), start_yaw=0.0))
    emu.arm()
    emu.set_mode(M.GUIDED)
    core = SafetyCore(CFG)
    out, next_sp = [], 0.0
    while sim.t_ns < end_s * S:
        t = sim.t_ns / S
        st = sim.vehicle.state()
        if t >= next_sp and t < stop_s:
            next_sp += period_s
            n, e, d = (float(v) for v in st.position_ned)
            pose = NavState(stamp_ns=sim.t_ns, position=(n, e, d), yaw=frames.euler_from_quat(st.orientation)[2])
            core.on_setpoint(Setpoint(stamp_ns=sim.t_ns, valid_until_ns=sim.t_ns + S // 2, velocity=velocity,
                                      yaw_rate=yaw_rate), sim.t_ns)
            dec = core.tick(sim.t_ns, True, True, pose)
            assert dec.state == ACTIVE and dec.setpoint is not None
            wire = dec.setpoint
            if not carrots and core.latest is not None:  # what the service sent before: the clamped velocity
                wire = clamp_setpoint(core.latest, pose.position, CFG, CFG.polygon(), sim.t_ns) or wire
            emu._position_target(setpoint_message(emu.mav, wire, sim.t_ns, 1, 1), emu.t_s)
        emu.step(sim.t_ns)
        sim.command = np.asarray(emu.command6, dtype=float)
        sim.step(0.01)
        st = sim.vehicle.state()
        out.append((sim.t_ns / S, tuple(st.position_ned), tuple(st.velocity_ned)))
    return out


def _held_after(log, stop_s: float) -> float | None:  # type: ignore[no-untyped-def]
    after = [r for r in log if r[0] >= stop_s]
    for i, (t, p, v) in enumerate(after):
        if math.hypot(v[0], v[1]) < HOLD_SPEED_M_S and all(
            math.dist(p[:2], q[1][:2]) <= HOLD_RADIUS_M for q in after[i:]
        ):
            return t - stop_s
    return None


def test_a_velocity_goes_out_as_a_position_carrot_and_a_heading():
    core = SafetyCore(CFG)
    here = (1.0, 2.0, 1.5)
    pose = NavState(stamp_ns=0, position=here, yaw=0.5)
    for k in range(5):  # a 10 Hz stream: its interval is measured
        core.on_setpoint(Setpoint(stamp_ns=k, valid_until_ns=10 * S, velocity=(0.3, 0.4, 0.1), yaw_rate=0.3),
                         k * S // 10)
    d = core.tick(4 * S // 10, True, True, pose)
    w = d.setpoint
    assert w is not None and w.velocity is None and w.yaw_rate is None and w.type_mask() == MASK_POS_YAW
    lead = CFG.carrot_lead_s + 0.05  # half the 0.1 s interval
    assert w.position == pytest.approx((1.0 + 0.3 * lead, 2.0 + 0.4 * lead, 1.5 + 0.1 * CFG.carrot_lead_v_s))
    assert w.yaw == pytest.approx(0.5 + 0.3 * CFG.yaw_lead_s)
    assert d.command_velocity == pytest.approx((0.3, 0.4, 0.1))  # the EKF's command prior


def test_a_carrot_stays_inside_the_fence_and_the_depth_band():
    cfg = SafetyConfig(geofence_polygon=[[0, 0], [10, 0], [10, 10], [5, 4], [0, 10]], depth_max_m=3.0)
    poly = cfg.polygon()
    for here in [(5.0, 3.9, 2.9), (9.99, 5.0, 0.0), (1.0, 9.0, 1.0)]:
        for vel in [(1.0, 0.0, 1.0), (0.0, 1.0, -1.0), (-1.0, -1.0, 0.3), (0.7, 0.7, 0.0)]:
            w = clamp_setpoint(Setpoint(stamp_ns=0, valid_until_ns=1, velocity=vel), here, cfg, poly)
            assert w is not None
            p = position_target(w, here, 0.0, cfg, poly, update_s=0.5).position
            assert p is not None and distance_outside(p[0], p[1], poly) <= 1e-9
            assert cfg.depth_min_m <= p[2] <= cfg.depth_max_m


def test_the_vehicle_holds_within_half_a_second_when_the_stream_stops():
    log = _fly((0.6, 0.0, 0.0), 0.2, stop_s=6.0, end_s=9.0)  # asks for more than max_speed_h_m_s
    cruise = [math.hypot(v[0], v[1]) for t, _, v in log if 4.0 < t < 6.0]
    assert min(cruise) > 0.4  # it flew close to the limit ...
    assert max(math.hypot(v[0], v[1]) for _, _, v in log) <= CFG.max_speed_h_m_s * 1.1  # ... and kept to it
    held = _held_after(log, 6.0)
    assert held is not None and held <= 0.5, held


def test_a_velocity_target_would_fly_on_for_seconds():
    """The reason for the carrots: ArduSub keeps a GUIDED velocity target for 3 s (GUIDED_VEL_TIMEOUT)."""
    log = _fly((0.5, 0.0, 0.0), None, stop_s=6.0, end_s=10.0, carrots=False)
    assert max(math.hypot(v[0], v[1]) for t, _, v in log if t > 4.0) <= CFG.max_speed_h_m_s * 1.1
    held = _held_after(log, 6.0)
    assert held is None or held > 2.5, held
