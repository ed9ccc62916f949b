"""`aquabev mission pool --manual-depth-hold`: the pool test without a position source.

GUIDED needs a horizontal position; without the DVL (or another source) the mission must not start. This
test needs none: its own checklist (`aquabev.preflight.evaluate_depth_hold`: link, depth, depth band, the way
up, no mission running), then `vehicle/cmd/arm` with mode ALT_HOLD. ALT_HOLD holds the depth at which it was
engaged; the pilot takes the vehicle to the test depth with QGC's joystick (throttle moves the depth target;
centred sticks hold it) and drives it horizontally. The script follows `vehicle/state`: it reports when the
vehicle is at the test depth and how well that depth is held, and surfaces it when it leaves the depth band.
After `--hold-time` seconds, or at Ctrl-C (the abort), it sends `vehicle/cmd/surface` (SURFACE needs no
position), waits for the surface and disarms. Nothing here asks for GUIDED and no setpoint is sent.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
import time
from pathlib import Path
from typing import Any

from bus.errors import CliError

COMMAND_TRIES = 3  # arm/disarm: an unconfirmed command (a heartbeat late on a slow link) is sent again
AT_DEPTH_M = 0.1  # "at the test depth" within this
SURFACE_WAIT_S = 30.0  # after the surface command: up to this long for the vehicle to come up


def check_args(args: argparse.Namespace) -> None:
    if args.hold_time is not None and not args.hold_time > 0:
        raise CliError(f"--hold-time must be positive, found {args.hold_time}", 2)
    if args.depth is not None and not args.depth >= 0:
        raise CliError(f"--depth must be a depth >= 0 m, found {args.depth}", 2)


def test_depth(prof: Any, args: argparse.Namespace) -> float:
    if args.depth is not None:
        return float(args.depth)
    return float(prof.mission.depth_m) if prof.mission is not None else 0.5


class DepthLog:
    """vehicle/state as it comes (Zenoh's threads): the latest, and the depths once at the test depth."""

    def __init__(self, bus: Any, target_m: float):
        self.target = target_m
        self.latest: Any = None
        self.at_depth_since: float | None = None
        self.depths: list[float] = []
        self.modes: set[str] = set()
        self._lock = threading.Lock()
        self.sub = bus.subscribe("vehicle/state", self._on_state)

    def _on_state(self, _t: str, vs: Any, _r: int) -> None:
        with self._lock:
            self.latest = vs
            self.modes.add(vs.mode)
            if vs.depth_m is None:
                return
            if self.at_depth_since is None and abs(vs.depth_m - self.target) <= AT_DEPTH_M:
                self.at_depth_since = time.monotonic()
            if self.at_depth_since is not None:
                self.depths.append(vs.depth_m)

    def summary(self) -> dict[str, Any]:
        with self._lock:
            d = list(self.depths)
            vs = self.latest
        out: dict[str, Any] = {"test_depth_m": self.target, "reached": bool(d), "modes_seen": sorted(self.modes)}
        if d:
            mean = sum(d) / len(d)
            out.update(
                depth_mean_m=round(mean, 3),
                depth_min_m=round(min(d), 3),
                depth_max_m=round(max(d), 3),
                depth_std_m=round((sum((x - mean) ** 2 for x in d) / len(d)) ** 0.5, 3),
            )
        if vs is not None:
            out.update(armed=vs.armed, mode=vs.mode, depth_m=vs.depth_m)
        return out


def _query(bus: Any, name: str, body: dict[str, Any], timeout_s: float) -> dict[str, Any] | None:
    from bus.session import QueryTimeout

    try:
        return dict(bus.query(name, body, timeout_s=timeout_s))
    except QueryTimeout:
        return None


def command_until(bus: Any, log: DepthLog, name: str, body: dict[str, Any], done: Any, timeout_s: float
                  ) -> dict[str, Any] | None:
    """Send `name` until vehicle/state shows `done(state)` (tries COMMAND_TRIES): the vehicle answers an error
    when the autopilot's heartbeat does not confirm in time, which on a slow link says nothing about the
    outcome (the arm may follow, without the mode that comes after it). Returns the last reply, with "ok" when
    the state confirms it."""
    reply: dict[str, Any] | None = None
    for _ in range(COMMAND_TRIES):
        reply = _query(bus, name, body, timeout_s)
        if reply is not None and "error" not in reply:
            return reply
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            vs = log.latest
            if vs is not None and done(vs):
                return {**(reply or {}), "ok": True, "confirmed_by": "vehicle/state"}
            time.sleep(0.1)
    return reply


def surface_and_disarm(bus: Any, log: DepthLog, reason: str, surface_depth_m: float, timeout_s: float
                       ) -> dict[str, Any]:
    """SURFACE (no position needed), wait until the depth is above surface_depth_m, then disarm."""
    out: dict[str, Any] = {"reason": reason}
    out["surface"] = _query(bus, "vehicle/cmd/surface", {"reason": reason}, timeout_s)
    end = time.monotonic() + SURFACE_WAIT_S
    while time.monotonic() < end:
        vs = log.latest
        if vs is not None and (not vs.armed or (vs.depth_m is not None and vs.depth_m <= surface_depth_m)):
            break
        time.sleep(0.2)
    vs = log.latest
    out["surfaced"] = vs is not None and vs.depth_m is not None and vs.depth_m <= surface_depth_m
    out["disarm"] = command_until(bus, log, "vehicle/cmd/disarm", {}, lambda vs: not vs.armed, max(timeout_s, 5.0))
    return out


def run(bus: Any, prof: Any, profile_path: Path, args: argparse.Namespace, wait_s: float) -> int:
    from aquabev.commands.mission import preflight, render_checklist
    from aquabev.preflight import evaluate_depth_hold

    quiet = bool(args.json)
    target = test_depth(prof, args)
    checklist = preflight(bus, prof, profile_path, wait_s, quiet, lambda o, c: evaluate_depth_hold(o, c, target))
    out: dict[str, Any] = {"profile": str(profile_path), "mode": "manual-depth-hold", "preflight": checklist.to_dict(),
                           "armed": False}
    if not quiet:
        render_checklist(checklist, "pool depth-hold preflight")
    if not checklist.ok:
        if quiet:
            print(json.dumps(out))
        raise CliError(f"preflight failed ({', '.join(checklist.failed)}): not arming", 1)
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda _s, _f: interrupted.set())
    try:
        return _arm_and_hold(bus, prof, args, out, target, interrupted)
    finally:
        signal.signal(signal.SIGINT, previous)


def _arm_and_hold(bus: Any, prof: Any, args: argparse.Namespace, out: dict[str, Any], target: float,
                  interrupted: threading.Event) -> int:
    quiet = bool(args.json)
    timeout = max(5.0, prof.bus.query_timeout_s)
    band = prof.vehicle.safety if prof.vehicle is not None else None
    surface_m = prof.mission.executor.surface_depth_m if prof.mission is not None else 0.15
    log = DepthLog(bus, target)
    reply = command_until(bus, log, "vehicle/cmd/arm", {"mode": "ALT_HOLD"},
                          lambda vs: vs.armed and vs.mode == "ALT_HOLD", timeout)
    out["arm"] = reply
    if reply is None or not reply.get("ok"):
        why = "no answer" if reply is None else reply.get("error", "not armed in ALT_HOLD")
        out["abort"] = surface_and_disarm(bus, log, f"arm failed: {why}", surface_m, timeout)
        if quiet:
            print(json.dumps(out))
        raise CliError(f"arming in ALT_HOLD failed: {why}", 1)
    out["armed"] = True
    if not quiet:
        print(f"armed in {reply.get('mode', '?')}: take the vehicle to {target:g} m with the joystick; "
              f"surfacing in {args.hold_time:g} s, Ctrl-C surfaces now", flush=True)
    armed_at = time.monotonic()
    end = armed_at + args.hold_time
    how = "time"
    reached_said = False
    while time.monotonic() < end:
        if interrupted.wait(0.5):
            how = "aborted"
            break
        vs = log.latest
        if vs is not None and band is not None and vs.depth_m is not None and vs.depth_m > band.depth_max_m:
            how = f"below the depth band ({vs.depth_m:.2f} m > {band.depth_max_m:g} m)"
            break
        if vs is not None and not vs.armed and time.monotonic() - armed_at > 3.0:
            how = "disarmed"  # the pilot, or a failsafe
            break
        if not quiet and log.at_depth_since is not None and not reached_said:
            print(f"at the test depth ({vs.depth_m:.2f} m)", flush=True)
            reached_said = True
    reason = {"time": "depth-hold test over", "aborted": "operator abort (Ctrl-C)"}.get(how, how)
    out["ended"] = how
    out["abort"] = surface_and_disarm(bus, log, reason, surface_m, timeout)
    out["depth"] = log.summary()
    log.sub.undeclare()
    if quiet:
        print(json.dumps(out))
    else:
        for k, v in out["depth"].items():
            print(f"{k}: {v}")
    if how == "time":
        return 0
    raise CliError(f"the depth-hold test ended early: {reason}", 1)
