"""A MAVLink link cut in the closed loop: a dry run (world L-1, the truth front end, free ports) with
`[sim.faults]` cutting the simulator's embedded ArduSub emulator off for a few simulated seconds while the
mission explores. What must happen (docs/vehicle.md, docs/mission.md, docs/hardening.md "Faults in the closed
loop"): the vehicle service reports the link lost (`vehicle/state` link.up false, within its `link_timeout_s`)
and goes to HOLD; the mission, active, aborts with "vehicle link lost"; on the vehicle the autopilot holds the
last GUIDED position target the service sent (a short carrot), so it is held within 0.5 s of the cut, and the
pilot-input failsafe then disarms it; the link comes back (link.up true); no collision; the flown speed while
exploring keeps to `max_speed_h_m_s`. Everything is read back from the run's recording."""

from __future__ import annotations

import math
import time
import tomllib
from pathlib import Path
from typing import Any

from aquabev.dryrun import DryRun, DryRunOptions
from bus import codec
from bus.mcap_read import iter_messages

CUT_AT_S, CUT_FOR_S = 20.0, 4.0  # simulated s since the simulator's first step; the mission explores from ~6 s
LINGER_S = 6.0  # simulated s the stack keeps running after the mission ended: the link's return, the vehicle at rest
CAMERA_HZ = 5.0  # half the profile's rate: half the frames to render, label and fuse; nothing here needs more
REST_SPEED_M_S = 0.15
HOLD_RADIUS_M = 0.2  # held: slower than REST_SPEED_M_S and staying this close to that point until the link returns
# The vehicle service streams position targets (a short carrot ahead, docs/vehicle.md), which ArduSub holds when
# the stream stops: the vehicle stops within a carrot of where it was (issue #18: within 0.5 s of the cut). The
# pilot-input failsafe (FS_PILOT_INPUT=2, FS_PILOT_TIMEOUT=3) then disarms it, at rest (docs/hardening.md).
HOLD_WITHIN_S = 0.5
REST_WITHIN_S = 1.0
MIN_SPEED_AT_CUT_M_S = 0.15  # the cut must come while the vehicle moves (0.2 m/s at 20 s), or holding proves nothing
SPEED_MARGIN = 1.1  # the flown horizontal speed in EXPLORING stays within max_speed_h_m_s times this
ACTIVE = ("ARMING", "EXPLORING", "RETURNING", "SURFACING")


class LingeringDryRun(DryRun):
    """The operator's dry run, kept alive `linger_s` simulated seconds after the mission has ended (the stack
    stops right after `metrics`): a link cut ends the mission at once, and what the vehicle does after that —
    the link's return, coming to rest — is what the test is about."""

    def __init__(self, opts: DryRunOptions, linger_s: float):
        super().__init__(opts)
        self.linger_s = linger_s

    def metrics(self, st: Any, wall_s: float, sim_s: float) -> dict[str, Any]:
        until = self.sim_ns + int(self.linger_s * 1e9)
        deadline = time.monotonic() + 60.0 + 10 * self.linger_s
        while self.sim_ns < until and time.monotonic() < deadline:
            time.sleep(0.2)
        return super().metrics(st, wall_s, sim_s)


def run_with_cut(out: Path, cut_at_s: float, cut_for_s: float, time_limit_s: float, linger_s: float,
                 camera_hz: float = CAMERA_HZ) -> dict:
    """A dry run with `[sim.faults]` cutting the link, set as any profile override is (DryRunOptions.extra)."""
    faults = {"link_cut_at_s": cut_at_s, "link_cut_for_s": cut_for_s}
    opts = DryRunOptions(world="L-1", frontend="truth", time_limit_s=time_limit_s, out_dir=out, quiet=True,
                         isolated=True, extra={"sim": {"faults": faults, "camera_rate_hz": camera_hz}})
    return LingeringDryRun(opts, linger_s).run()


def analyse(rec: Path) -> dict[str, Any]:
    """The link cut as the recording tells it; times in simulated seconds from the cut (the simulator's log)."""
    cut_ns = back_ns = None
    mission: list[tuple[int, str, str]] = []
    vehicle: list[tuple[int, bool, bool, str, str, str]] = []
    truth: list[tuple[int, float, float, int, tuple[float, float]]] = []
    for m in iter_messages(rec):
        if m.topic == "sim_shim/log":
            msg = codec.decode(m.topic, m.data)
            if "[sim.faults] MAVLink link cut" in msg.message:
                cut_ns = msg.timestamp.ToNanoseconds()
            elif "[sim.faults] MAVLink link restored" in msg.message:
                back_ns = msg.timestamp.ToNanoseconds()
        elif m.topic == "mission/status":
            s = codec.decode(m.topic, m.data)
            mission.append((s.stamp_ns, s.state, s.message))
        elif m.topic == "vehicle/state":
            v = codec.decode(m.topic, m.data)
            vehicle.append((v.stamp_ns, v.link.up, v.armed, v.safety_state, v.safety_reason, v.status_text))
        elif m.topic == "sim/truth":
            t = codec.decode(m.topic, m.data)
            truth.append((t.stamp_ns, math.hypot(t.velocity[0], t.velocity[1]), t.velocity[2], t.collisions,
                          (t.position[0], t.position[1])))
    assert cut_ns is not None and back_ns is not None, "the simulator logged no link cut and restore"

    def rel(ns: int | None) -> float | None:
        return None if ns is None else round((ns - cut_ns) / 1e9, 2)

    before = [s for s in mission if s[0] <= cut_ns]
    lost = next((v for v in vehicle if v[0] >= cut_ns and not v[1]), None)
    up = next((v for v in vehicle if v[0] >= back_ns and v[1]), None)
    end = next((s for s in mission if s[0] >= cut_ns and s[1] in ("DONE", "ABORTED")), None)
    # at rest: from here on, every truth sample is slow (horizontal and vertical)
    rest_ns = None
    for ns, h, vz, _, _ in reversed([t for t in truth if t[0] >= cut_ns]):
        if h >= REST_SPEED_M_S or abs(vz) >= REST_SPEED_M_S:
            break
        rest_ns = ns
    # held: the first sample after the cut slower than REST_SPEED_M_S from which the vehicle stays within
    # HOLD_RADIUS_M (horizontally) until the link returns
    during = [t for t in truth if cut_ns <= t[0] <= back_ns]
    held_ns = drift = None
    for i, (ns, h, _, _, p) in enumerate(during):
        if h < REST_SPEED_M_S:
            far = max(math.dist(p, q[4]) for q in during[i:])
            if far <= HOLD_RADIUS_M:
                held_ns, drift = ns, far
                break
    # the flown speed while the mission explored (statuses on both sides say EXPLORING), before the cut
    exploring = [
        (a[0], b[0])
        for a, b in zip(mission, mission[1:], strict=False)
        if a[1] == b[1] == "EXPLORING" and b[0] <= cut_ns
    ]
    fast = [t[1] for t in truth if any(lo <= t[0] <= hi for lo, hi in exploring)]
    at_cut = next((t for t in truth if t[0] >= cut_ns), None)
    travelled = math.dist(at_cut[4], next(t[4] for t in truth if t[0] >= held_ns)) if at_cut and held_ns else None
    ladder: list[tuple[float | None, str]] = []
    for v in vehicle:
        if v[0] >= cut_ns and (not ladder or ladder[-1][1] != v[3]):
            ladder.append((rel(v[0]), v[3]))
    states: list[tuple[float | None, str]] = []
    for s in mission:
        if not states or states[-1][1] != s[1]:
            states.append((rel(s[0]), s[1]))
    return {
        "cut_s": round((back_ns - cut_ns) / 1e9, 2),
        "mission_at_cut": before[-1][1] if before else None,
        "speed_at_cut_m_s": round(next((t[1] for t in truth if t[0] >= cut_ns), float("nan")), 2),
        "link_lost_after_s": rel(lost[0]) if lost else None,
        "safety_at_link_lost": lost[3] if lost else None,
        "armed_at_link_back": up[2] if up else None,
        "link_back_after_s": rel(up[0]) if up else None,
        "mission_end": (end[1], end[2], rel(end[0])) if end else None,
        "at_rest_after_s": rel(rest_ns),
        "held_after_s": rel(held_ns),
        "held_drift_m": None if drift is None else round(drift, 3),
        "travelled_after_cut_m": None if travelled is None else round(travelled, 3),
        "max_speed_exploring_m_s": round(max(fast), 3) if fast else None,
        "exploring_s": round(sum(hi - lo for lo, hi in exploring) / 1e9, 1),
        "safety_ladder": ladder,
        "mission_states": states,
        "status_text_at_link_back": up[5] if up else None,
        "collisions": max((t[3] for t in truth), default=0),
        "truth_after_s": rel(truth[-1][0]) if truth else None,
    }


def test_a_link_cut_mid_mission_holds_aborts_and_the_link_returns(tmp_path: Path) -> None:
    out = tmp_path / "cut"
    res = run_with_cut(out, CUT_AT_S, CUT_FOR_S, time_limit_s=40.0, linger_s=LINGER_S)
    a = analyse(out / "recording.mcap")
    assert a["mission_at_cut"] in ACTIVE, a  # the cut came while the mission flew the vehicle
    assert a["speed_at_cut_m_s"] >= MIN_SPEED_AT_CUT_M_S, a
    # the vehicle holds within HOLD_WITHIN_S of the cut (simulated time, from the recording), on what the
    # stack sent before it: ArduSub's GUIDED keeps the last position target
    assert a["held_after_s"] is not None and a["held_after_s"] <= HOLD_WITHIN_S, a
    # the speed limit holds: the flown speed, not only the commanded one
    limit = tomllib.loads((out / "profile.toml").read_text())["vehicle"]["safety"]["max_speed_h_m_s"]
    assert a["exploring_s"] >= 3.0 and a["max_speed_exploring_m_s"] <= limit * SPEED_MARGIN, a
    # the vehicle service saw the link go (heartbeat age beyond link_timeout_s = 3 s) and held
    assert a["link_lost_after_s"] is not None and 2.0 <= a["link_lost_after_s"] <= CUT_FOR_S + 1.0, a
    assert a["safety_at_link_lost"] in ("HOLD", "SURFACE", "DISARM"), a
    # the mission's documented answer to a lost link in an active state
    assert a["mission_end"] is not None and a["mission_end"][0] == "ABORTED", a
    assert a["mission_end"][1].startswith("vehicle link lost"), a
    assert res["state"] == "ABORTED" and res["collisions"] == 0 and a["collisions"] == 0, (res, a)
    # the link came back, and the vehicle came to rest
    assert a["link_back_after_s"] is not None and CUT_FOR_S <= a["link_back_after_s"] <= CUT_FOR_S + 3.0, a
    assert a["at_rest_after_s"] is not None and a["at_rest_after_s"] <= REST_WITHIN_S, a
    assert a["truth_after_s"] >= a["at_rest_after_s"] + 1.0, a  # and stayed so a while
