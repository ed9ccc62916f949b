"""`python -m mission`: the CORAL exploration service, a thin adapter around `mission.explorer.Explorer`
(the pure core that decides everything). Subscribes `perception/bev`, `nav/pose`, `sonar/points`,
`vehicle/state`, `sim/truth`; publishes `map/*`, `mission/status`, `mission/plan` and `cmd/setpoint`;
serves `mission/cmd/{start,abort,pause,resume,status}`; commands the vehicle through its queryables (one
adapter, `vehicle_call`). High-level decisions and vehicle calls run on worker threads so the 10 Hz
control loop never waits on an HTTP endpoint or a query. The vehicle service's liveliness token tells the core
when that process dies and comes back (a launcher restart mid-mission is waited for, not aborted).
"""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from bus import bev_grid, topics
from bus.clock import Clock
from bus.messages import MissionStatus, NavState, Setpoint, SimTruth, SyncAck, VehicleState
from bus.service import Service
from bus.session import Bus, BusError
from mission import bus_messages
from mission.config import MissionConfig
from mission.executor import ACTIVE, MissionParams, State
from mission.explorer import Command, Explorer, Outputs, run_decision
from mission.targets import TargetTracker, Track
from mission.verifier import Decision
from sonar_driver.config import SonarConfig
from vehicle.config import VehicleConfig

SERVICE = "mission"
SYNC_WAIT_S = 2.0  # synchronous: wall seconds a frame waits for the vehicle's pose and state of it


def _sync_wanted(msg: SyncAck) -> bool:
    """The sim/sync messages `MissionService.on_sync` acts on (Zenoh's thread: the others never reach the loop)."""
    return (msg.node == "perception" and not msg.published) or (msg.node == "sonar_driver" and msg.phase == "sonar")


# The vehicle service's queryables for each executor action. GUIDED is requested with the arm call.
VEHICLE_ACTIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "arm": ("vehicle/cmd/arm", {"mode": "GUIDED"}),
    "disarm": ("vehicle/cmd/disarm", {}),
    "hold": ("vehicle/cmd/hold", {}),
    "surface": ("vehicle/cmd/surface", {}),
}


def vehicle_call(bus: Bus, action: str, timeout_s: float | None = None) -> dict[str, Any]:
    """The one adapter to the vehicle's command queryables; returns the reply (an error reply on failure)."""
    name, body = VEHICLE_ACTIONS[action]
    try:
        return bus.query(name, body, timeout_s=timeout_s)
    except BusError as e:
        return {"error": str(e), "error_type": type(e).__name__}


class BadRequest(ValueError):
    pass


def parse_start(body: dict[str, Any], cfg: MissionConfig) -> MissionParams:
    """Validate mission/cmd/start's optional {time_limit_s, depth_m, area} against the profile."""
    unknown = set(body) - {"time_limit_s", "depth_m", "altitude_m", "area"}
    if unknown:
        raise BadRequest(
            f"unknown start parameter(s) {sorted(unknown)}; allowed: time_limit_s, depth_m, altitude_m, area"
        )

    def num(key: str, default: float) -> float:
        v = body.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise BadRequest(f"{key}: expected a number, found {v!r}")
        return float(v)

    limit, depth = num("time_limit_s", cfg.time_limit_s), num("depth_m", cfg.depth_m)
    if limit <= 0:
        raise BadRequest(f"time_limit_s: expected a positive number, found {limit}")
    if depth < 0:
        raise BadRequest(f"depth_m: expected a depth >= 0 (down positive), found {depth}")
    altitude = num("altitude_m", cfg.altitude_m)
    if altitude < 0:
        raise BadRequest(f"altitude_m: expected a height above the seabed >= 0 (0: hold depth_m), found {altitude}")
    area = body.get("area")
    if area is not None:
        ok = (
            isinstance(area, list)
            and len(area) == 4
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in area)
        )
        if not ok or area[2] <= area[0] or area[3] <= area[1]:
            raise BadRequest(f"area: expected [x_min, y_min, x_max, y_max] in metres, found {area!r}")
        fx0, fy0, fx1, fy1 = cfg.verifier.geofence
        if area[0] < fx0 or area[1] < fy0 or area[2] > fx1 or area[3] > fy1:
            raise BadRequest(f"area: {area} is not inside the profile's geofence {list(cfg.verifier.geofence)}")
        area = tuple(float(v) for v in area)
    return MissionParams(limit, depth, area, altitude)


class MissionService(Service):
    # [vehicle] for its `sync` only: in synchronous mode the mission answers a frame after the vehicle
    # [sonar] for its `sync` only: with the sonar inside the barrier a frame's step waits for its sonar/points
    profile_tables = {"mission": MissionConfig, "vehicle": VehicleConfig, "sonar": SonarConfig}
    description = (
        "Run the CORAL exploration service: world maps from perception/bev, nav/pose and sonar/points; the target"
        " chain; the high-level planner and verifier; the MDDP local planner on cmd/setpoint; and the"
        " mission/cmd/{start,abort,pause,resume,status} queryables."
    )
    subscribes = ("nav/pose", "perception/bev", "vehicle/state")
    # the sonar's structure is fused when there is one; sim/truth: coverage of the true targets (simulator)
    subscribes_optional = ("sonar/points", "sim/truth", "sim/sync")
    publishes = (
        "cmd/setpoint", "mission/plan", "mission/status", "map/structure", "map/target", "map/explored", "sim/sync",
    )
    queryables = (
        "mission/cmd/start", "mission/cmd/abort", "mission/cmd/pause", "mission/cmd/resume", "mission/cmd/status",
    )

    def __init__(self, bus: Bus | None = None, clock: Clock | None = None, config: Any = None):
        super().__init__(SERVICE, bus, clock, config)
        self.cfg: MissionConfig = getattr(self.profile, "mission", None) or MissionConfig()
        c = self.cfg
        # synchronous mode: decisions inline, one control step per camera frame, each frame answered
        self.x = Explorer(c, log=self.log, count=self.count, inline=c.sync)
        self._next_targets_ns = 0
        self.state_dir = Path(c.maps.state_dir)
        self._decider = ThreadPoolExecutor(1, thread_name_prefix="mission-decide")
        self._caller = ThreadPoolExecutor(1, thread_name_prefix="mission-vehicle")
        self._decision: Future[tuple[Decision, np.ndarray | None]] | None = None
        self._calls: list[tuple[str, Future[dict[str, Any]]]] = []
        self._vehicle_calls = self._setpoints = 0  # made so far: synchronous, the vehicle waits for them (sim/sync)
        self._saved_state = self.x.executor.state  # the state saved last: a transition saves at once
        self._maps_saved: tuple[Any, ...] | None = None  # (mission, maps object, its version) on disk
        self.subscribe("nav/pose", self.on_pose)
        self.subscribe("perception/bev", self.on_bev)
        # synchronous: every cloud, in order (the newest only would depend on how fast the mission runs)
        self.subscribe("sonar/points", self.on_sonar, latest_only=not c.sync)
        # synchronous, in order with nav/pose and perception/bev: the frame's step sees the state of its frame
        self.subscribe("vehicle/state", self.on_vehicle, latest_only=not c.sync)
        # synchronous: in order, each applied at the step of the next frame (see sync_step)
        self.subscribe("sim/truth", self.on_truth, latest_only=not c.sync)
        self._truths: list[SimTruth] = []
        if c.sync:
            # of every frame's ~7 sim/sync messages only these two reach the loop (on_sync ignores the rest)
            self.subscribe("sim/sync", self.on_sync, accept=_sync_wanted)
            # the vehicle inside the barrier too ([vehicle].sync): a frame's step waits for its pose and state
            self._wait_vehicle = bool(getattr(getattr(self.profile, "vehicle", None), "sync", False))
            # the sonar inside the barrier too ([sonar].sync): the clouds the driver had published before a frame
            # (its pre-frame answer says how many) are fused right before that frame's step, in order
            self._wait_sonar = bool(getattr(getattr(self.profile, "sonar", None), "sync", False))
            self._sonar_rx: list[tuple[int, np.ndarray | None]] = []  # received, not fused yet (None: bad)
            self._sonar_fused = 0  # clouds fused (or given up on) so far
            self._sonar_ack = (0, 0)  # the driver's newest pre-frame answer: (frame stamp, clouds published)
            self._due: list[tuple[int, float]] = []  # frames to step: (stamp, wall time they came)
            self._pose_stamp = self._state_stamp = 0
            self.every(0.05, self._step_due, wall=True)  # a pose that never comes: step after SYNC_WAIT_S
        else:
            self.every(1.0 / c.mddp.rate_hz, self.control)
        self.every(1.0 / c.maps.publish_hz, self.publish_maps)
        self.every(1.0, self.publish_status)
        self.every(c.maps.save_period_s, self.save)
        for name, fn in (
            ("start", self.cmd_start),
            ("abort", self.cmd_abort),
            ("pause", self.cmd_pause),
            ("resume", self.cmd_resume),
            ("status", self.cmd_status),
        ):
            self.queryable(f"mission/cmd/{name}", fn)
        self._vehicle_token = self.bus.session.liveliness().declare_subscriber(
            topics.alive_key(self.bus.vehicle, "vehicle"), self._on_vehicle_token, history=True
        )
        self.restore()

    # --- inputs ---------------------------------------------------------------------------------
    def on_pose(self, msg: NavState) -> None:
        velocity = (float(msg.velocity[0]), float(msg.velocity[1]))
        self.x.on_pose(msg.stamp_ns, bus_messages.pose_of(msg), velocity, self.clock.now_ns())
        if self.cfg.sync:
            self._pose_stamp = max(self._pose_stamp, msg.stamp_ns)
            self._step_due()

    def on_bev(self, msg: Any) -> None:
        try:
            fields = bev_grid.from_foxglove(msg)
        except ValueError as e:
            self.count("bev_bad")
            self.last_error = f"perception/bev: {e}"
            return
        stamp = msg.timestamp.ToNanoseconds()
        self.x.on_bev(stamp, fields, self.clock.now_ns())
        if self.cfg.sync:
            self._due.append((stamp, time.monotonic()))
            self._step_due()

    def on_sync(self, msg: SyncAck) -> None:
        """Synchronous mode: a frame perception skipped still gets its control step (and its answer)."""
        if msg.node == "perception" and not msg.published:
            self._due.append((msg.stamp_ns, time.monotonic()))
            self._step_due()
        elif msg.node == "sonar_driver" and msg.phase == "sonar" and msg.stamp_ns > self._sonar_ack[0]:
            if msg.sonar_points < self._sonar_ack[1]:  # a new driver process counts from 0: count from it
                self.count("sonar_driver_restarts")
                self._fuse_sonar(self._sonar_fused + len(self._sonar_rx))
                self._sonar_fused = msg.sonar_points
            self._sonar_ack = (msg.stamp_ns, msg.sonar_points)
            self._step_due()

    def _step_due(self) -> None:
        """Synchronous: step each frame once the vehicle's nav/pose and vehicle/state of it are in (they come on
        their own Zenoh threads, in no set order with the frame), and with the sonar in the barrier the driver's
        answer to the frame and the sonar/points it counts, or after SYNC_WAIT_S without them (counted)."""
        while self._due:
            stamp, since = self._due[0]
            if self._wait_vehicle and min(self._pose_stamp, self._state_stamp) < stamp:
                if time.monotonic() - since < SYNC_WAIT_S:
                    return
                self.count("sync_pose_timeouts")
            if self._wait_sonar:
                ack_stamp, clouds = self._sonar_ack
                if ack_stamp < stamp or self._sonar_fused + len(self._sonar_rx) < clouds:
                    if time.monotonic() - since < SYNC_WAIT_S:
                        return
                    self.count("sync_sonar_timeouts")
                self._fuse_sonar(clouds if ack_stamp >= stamp else self._sonar_fused)
            self._due.pop(0)
            self.sync_step(stamp)

    def _fuse_sonar(self, upto: int) -> None:
        """Synchronous: fuse the received clouds, in order, until `upto` have been (those the driver published
        before the frame; a later one waits for the next frame's step)."""
        while self._sonar_fused < upto and self._sonar_rx:
            stamp, pts = self._sonar_rx.pop(0)
            self._sonar_fused += 1
            if pts is not None:
                self.x.on_sonar(stamp, pts)
        self._sonar_fused = max(self._sonar_fused, upto)  # lost on the way (a timeout): counted once, not waited for

    def sync_step(self, stamp_ns: int) -> None:
        """One camera frame in synchronous mode, on the frame's own time: targets re-clustered at the publish
        period, finished vehicle calls collected, the control step, then the answer the simulator waits for."""
        self._apply_truths(stamp_ns)
        if stamp_ns >= self._next_targets_ns:
            self.x.update_targets()
            self._next_targets_ns = stamp_ns + int(1e9 / self.cfg.maps.publish_hz)
        self._collect(stamp_ns)
        self._apply(self.x.step(stamp_ns))
        self._save_on_transition()
        self.publish("sim/sync", SyncAck(node=SERVICE, stamp_ns=stamp_ns, vehicle_calls=self._vehicle_calls,
                                         setpoints=self._setpoints))

    def on_sonar(self, msg: Any) -> None:
        try:
            pts = bus_messages.cloud_xyz(msg)
        except ValueError as e:
            self.count("sonar_bad")
            self.last_error = f"sonar/points: {e}"
            pts = None
        stamp = msg.timestamp.ToNanoseconds()
        if self.cfg.sync and self._wait_sonar:  # fused at the step of the frame the driver counted it before
            self._sonar_rx.append((stamp, pts))
            self._step_due()
        elif pts is not None:
            self.x.on_sonar(stamp, pts)

    def on_vehicle(self, msg: VehicleState) -> None:
        self.x.on_vehicle(msg, self.clock.now_ns())
        if self.cfg.sync:
            self._state_stamp = max(self._state_stamp, msg.stamp_ns)
            self._step_due()

    def on_truth(self, msg: SimTruth) -> None:
        if self.cfg.sync:
            self._truths.append(msg)
        else:
            self.x.on_truth(msg)

    def _apply_truths(self, before_ns: int) -> None:
        """Synchronous: the simulator's truth (coverage of the true targets, collisions) stamped before the frame,
        in order. The truth of a frame's own tick goes out after its image and may or may not be in by its step,
        so it waits for the next step: which frame first counts a target must not depend on delivery."""
        while self._truths and self._truths[0].stamp_ns < before_ns:
            self.x.on_truth(self._truths.pop(0))

    def _on_vehicle_token(self, sample: Any) -> None:
        """Zenoh's thread: the vehicle's token declared (PUT) or dropped (DELETE), onto the service loop in
        order with the messages (a state the dead process sent just before must not count as it being back)."""
        import zenoh

        alive = sample.kind == zenoh.SampleKind.PUT
        try:
            self._inbox.put_nowait((self.x.on_vehicle_alive, (alive,)))
        except Exception:  # queue.Full: the loop is hopelessly behind; counted like any inbox overflow
            self.count("inbox_overflow")

    # --- outputs --------------------------------------------------------------------------------
    def _apply(self, out: Outputs) -> None:
        """Carry out what the core asked for: vehicle calls, a decision, a plan, the setpoint."""
        self._vehicle_calls += len(out.actions)
        for a in out.actions:
            self._calls.append((a, self._caller.submit(vehicle_call, self.bus, a)))
        if out.decision is not None:
            self._decision = self._decider.submit(run_decision, self.x.planner, self.x.verifier, out.decision)
        if out.plan is not None:
            p = out.plan
            self.publish("mission/plan", bus_messages.plan_scene(p.stamp_ns, p.depth_m, p.waypoint, p.path, p.chain))
        if out.command is not None:
            self.send_setpoint(out.command)

    def _collect(self, now: int) -> None:
        for a, f in [c for c in self._calls if c[1].done()]:
            self._calls.remove((a, f))
            reply = f.result()
            if "error" in reply:
                self.log("warning", f"vehicle {a} failed: {reply['error']}")
            else:
                self.log("info", f"vehicle {a}: ok")
        if self._decision is not None and self._decision.done():
            result = self._decision.result()
            self._decision = None
            self.x.decision_done(result, now)

    def control(self) -> None:
        """The 10 Hz loop: finished calls and decisions back into the core, then the core's tick."""
        now = self.clock.now_ns()
        self._collect(now)
        self._apply(self.x.step(now))
        self._save_on_transition()

    def _save_on_transition(self) -> None:
        """A new executor state is saved at once, not at the next save period: a restart right after the
        vehicle reached its depth still finds the mission."""
        if self.x.executor.state is not self._saved_state:
            self._saved_state = self.x.executor.state
            self.save()

    def send_setpoint(self, c: Command) -> None:
        e = self.cfg.executor
        self._setpoints += 1
        self.publish(
            "cmd/setpoint",
            Setpoint(
                stamp_ns=c.stamp_ns,
                valid_until_ns=c.stamp_ns + int(e.setpoint_valid_s * 1e9),
                frame_id="world",
                velocity=c.velocity_ned(),
                yaw_rate=c.w,
                source=SERVICE,
            ),
        )

    # --- periodic outputs -----------------------------------------------------------------------
    def publish_maps(self) -> None:
        now = self.clock.now_ns()
        if not self.cfg.sync:  # synchronous, the tracker runs on frame time (sync_step), not on this timer
            self.x.update_targets()
        m = self.x.maps
        for name, layer in (("structure", m.structure), ("target", m.target), ("explored", m.explored)):
            self.publish(f"map/{name}", bus_messages.map_grid(layer, m.spec, name, now))

    def status(self) -> MissionStatus:
        now = self.clock.now_ns()
        x = self.x
        pct, covered, total = x.metrics.coverage(x.tracker.chain())
        tr = x.executor.transitions
        return MissionStatus(
            stamp_ns=now,
            state=x.executor.state.value,
            mission_id=x.mission_id,
            coverage_pct=round(pct, 2),
            targets_total=total,
            targets_covered=covered,
            explored_area_m2=round(x.maps.explored_area_m2(), 3),
            elapsed_s=round(x.executor.elapsed_s(now), 3),
            collisions=x.metrics.collisions(),
            vlm_calls=x.planner.stats.calls,
            deviations=x.verifier.deviations,
            waypoint=(x.waypoint.x, x.waypoint.y) if x.waypoint else None,
            message=tr[-1].reason if tr else "",
            coverage_time_s=round(x.metrics.coverage_time_s, 2),
            path_m=round(x.metrics.path_m, 2),
            turn_jerk_rad_s2=round(x.metrics.turn_jerk(), 4),
            explored_per_m=round(x.maps.explored_area_m2() / x.metrics.path_m, 3) if x.metrics.path_m > 0 else 0.0,
        )

    def publish_status(self) -> None:
        self.publish("mission/status", self.status())

    # --- operator commands ----------------------------------------------------------------------
    def _answer(self, ok: bool, reason: str, actions: list[str]) -> dict[str, Any]:
        self._apply(Outputs(actions=actions))
        self._apply(self.x.take_outputs())
        state = self.x.executor.state.value
        return {"ok": True, "state": state} if ok else {"error": reason, "error_type": "Refused", "state": state}

    def cmd_start(self, body: dict[str, Any]) -> dict[str, Any]:
        try:
            params = parse_start(body, self.cfg)
        except BadRequest as e:
            return {"error": str(e), "error_type": "BadRequest"}
        now = self.clock.now_ns()
        ok, reason, actions = self.x.start(params, now)
        if not ok:
            self.log("warning", f"start refused: {reason}")
            return {"error": reason, "error_type": "Refused", "state": self.x.executor.state.value}
        self.log("info", f"{self.x.mission_id} accepted: {params}")
        self._answer(ok, reason, actions)
        return {
            "ok": True,
            "mission_id": self.x.mission_id,
            "state": self.x.executor.state.value,
            "time_limit_s": params.time_limit_s,
            "depth_m": params.depth_m,
            "altitude_m": params.altitude_m,
            "area": list(params.area) if params.area else list(self.x.geofence()),
            "home": list(self.x.home),
        }

    def cmd_abort(self, body: dict[str, Any]) -> dict[str, Any]:
        reason = str(body.get("reason", "operator abort"))
        out = self._answer(True, "", self.x.abort(self.clock.now_ns(), reason))
        self.save()
        return out

    def cmd_pause(self, _body: dict[str, Any]) -> dict[str, Any]:
        return self._answer(*self.x.pause(self.clock.now_ns()))

    def cmd_resume(self, _body: dict[str, Any]) -> dict[str, Any]:
        return self._answer(*self.x.resume(self.clock.now_ns()))

    def cmd_status(self, _body: dict[str, Any]) -> dict[str, Any]:
        import msgspec

        x = self.x
        out = msgspec.to_builtins(self.status())
        out["transitions"] = [
            {"stamp_ns": t.stamp_ns, "from": t.src.value, "to": t.dst.value, "reason": t.reason}
            for t in x.executor.transitions[-20:]
        ]
        st = x.planner.stats
        out["planner"] = {
            "backend": x.planner.name,
            "calls": st.calls,
            "requests": st.requests,
            "invalid_answers": st.invalid_answers,
            "endpoint_failures": st.endpoint_failures,
            "fallbacks": st.fallbacks,
        }
        out["maps"] = {
            "frames_fused": x.maps.frames_fused,
            "frames_skipped": x.maps.frames_skipped,
            "frames_rejected": x.maps.frames_rejected,  # of the skipped: NaN or inf in a field
        }
        return out

    # --- persistence ----------------------------------------------------------------------------
    def save(self) -> None:
        x = self.x
        if not x.mission_id or x.restoring:  # a restored record waiting for the clock is still the one on disk
            return
        key = (x.mission_id, id(x.maps), x.maps.version)
        if key != self._maps_saved or not (self.state_dir / "maps.npz").exists():  # maps saved on change only
            x.maps.save(self.state_dir / "maps.npz")
            self._maps_saved = key
        p = x.executor.params
        rec = {
            "mission_id": x.mission_id,
            "state": x.executor.state.value,
            "home": list(x.home),
            "elapsed_s": x.executor.elapsed_s(self.clock.now_ns()),
            "params": None
            if p is None
            else {
                "time_limit_s": p.time_limit_s,
                "depth_m": p.depth_m,
                "altitude_m": p.altitude_m,
                "area": list(p.area) if p.area else None,
            },
            "tracks": [[t.id, t.x, t.y, t.covered] for t in x.tracker.tracks.values()],
            "next_id": x.tracker.next_id,
        }
        tmp = self.state_dir / "mission.json.tmp"
        tmp.write_text(json.dumps(rec))
        tmp.replace(self.state_dir / "mission.json")

    def restore(self) -> None:
        """Reload maps and the mission record saved by a previous run that stopped mid-mission."""
        x = self.x
        path = self.state_dir / "mission.json"
        try:
            rec = json.loads(path.read_text())
            if rec.get("state") not in [s.value for s in ACTIVE] + [State.PAUSED.value] or not rec.get("params"):
                return
            x.maps.load(self.state_dir / "maps.npz")
        except FileNotFoundError:
            return
        except (OSError, ValueError, KeyError) as e:
            self.log("warning", f"cannot restore the saved mission from {self.state_dir}: {e}")
            return
        pr = rec["params"]
        area = tuple(pr["area"]) if pr["area"] else None
        params = MissionParams(pr["time_limit_s"], pr["depth_m"], area, float(pr.get("altitude_m", 0.0)))
        x.mission_id, x.home = rec["mission_id"], (rec["home"][0], rec["home"][1])
        x.tracker = TargetTracker(self.cfg.targets, x.maps.spec, x.home)
        for tid, tx, ty, cov in rec["tracks"]:
            x.tracker.tracks[tid] = Track(tid, tx, ty, covered=cov)
        x.tracker.next_id = rec["next_id"]
        resume = x.restore(params, float(rec["elapsed_s"]), self.clock.now_ns(), State(rec["state"]))
        self._saved_state = State.PAUSED
        then = (
            f"exploring again once the vehicle's link and pose are fresh (within {self.cfg.vehicle_restart_grace_s:g}"
            " s), else PAUSED (on_restart = resume)"
            if resume
            else f"PAUSED until resumed or aborted (on_restart = {self.cfg.on_restart}, saved {rec['state']})"
        )
        self.log("warning", f"restored {x.mission_id} from {self.state_dir} ({x.maps.frames_fused} frames): {then}")

    def on_stop(self) -> None:
        self.save()
        self._vehicle_token.undeclare()
        self._decider.shutdown(wait=False, cancel_futures=True)
        self._caller.shutdown(wait=False, cancel_futures=True)
