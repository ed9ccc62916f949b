"""`python -m mission`: the CORAL exploration service. Subscribes `perception/bev`, `nav/pose`,
`sonar/points`, `vehicle/state`, `sim/truth`; publishes `map/*`, `mission/status`, `mission/plan` and
`cmd/setpoint`; serves `mission/cmd/{start,abort,pause,resume,status}`; commands the vehicle through
its queryables (one adapter, `vehicle_call`). High-level decisions and vehicle calls run on worker
threads so the 10 Hz control loop never waits on an HTTP endpoint or a query.
"""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from bus import bev_grid
from bus.clock import Clock
from bus.messages import MissionStatus, NavState, Setpoint, SimTruth, VehicleState
from bus.service import Service
from bus.session import Bus, BusError
from mission import convert, render
from mission.config import MissionConfig
from mission.executor import ACTIVE, Executor, MissionParams, Observation, State
from mission.grid import astar, clearance, reachable
from mission.maps import Pose2D, PoseHistory, WorldMaps
from mission.mddp import Mddp, UnicycleState
from mission.metrics import Metrics
from mission.planner import DecisionContext, Waypoint, make_planner
from mission.targets import TargetTracker, Track
from mission.verifier import Decision, Verifier, decide

SERVICE = "mission"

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
    unknown = set(body) - {"time_limit_s", "depth_m", "area"}
    if unknown:
        raise BadRequest(
            f"unknown start parameter(s) {sorted(unknown)}; allowed: time_limit_s, depth_m, area"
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
            raise BadRequest(
                f"area: {area} is not inside the profile's geofence {list(cfg.verifier.geofence)}"
            )
        area = tuple(float(v) for v in area)
    return MissionParams(limit, depth, area)


class MissionService(Service):
    def __init__(self, bus: Bus | None = None, clock: Clock | None = None, config: Any = None):
        super().__init__(SERVICE, bus, clock, config)
        self.cfg: MissionConfig = getattr(self.profile, "mission", None) or MissionConfig()
        c = self.cfg
        self.poses = PoseHistory(c.maps.pose_max_gap_s, c.maps.pose_history_s)
        self.maps = WorldMaps(c.maps)
        self.tracker = TargetTracker(c.targets, self.maps.spec)
        self.planner = make_planner(c.planner, log=lambda m: self.log("warning", m))
        self.verifier = Verifier(c.verifier)
        self.mddp = Mddp(c.mddp)
        self.executor = Executor(c.executor)
        self.metrics = Metrics(c.executor.sonar_collision_m)
        self.mission_id = ""
        self.home: tuple[float, float] = (0.0, 0.0)
        self.waypoint: Waypoint | None = None
        self.path: np.ndarray | None = None
        self.exploration_done = False
        self.visited: list[tuple[float, float]] = []  # waypoints reached: not offered again
        self.progress: tuple[int, float] | None = None  # (since ns, best distance to the waypoint)
        self.vehicle: VehicleState | None = None
        self.vehicle_ns = 0
        self.pose_ns = 0
        self.bev_ns = 0
        self.last_w = 0.0
        self.local_failures = 0  # consecutive MDDP cycles without an admissible rollout
        self.empty_decisions = 0  # decisions in a row that gave no acceptable waypoint
        self.scan_until_ns = 0  # turning on the spot until then (after an empty decision)
        self.vel_ne = (0.0, 0.0)
        self.state_dir = Path(c.maps.state_dir)
        self._decider = ThreadPoolExecutor(1, thread_name_prefix="mission-decide")
        self._caller = ThreadPoolExecutor(1, thread_name_prefix="mission-vehicle")
        self._decision: Future[tuple[Decision, np.ndarray | None]] | None = None
        self._calls: list[tuple[str, Future[dict[str, Any]]]] = []
        self.subscribe("nav/pose", self.on_pose)
        self.subscribe("perception/bev", self.on_bev)
        self.subscribe("sonar/points", self.on_sonar, latest_only=True)
        self.subscribe("vehicle/state", self.on_vehicle, latest_only=True)
        self.subscribe("sim/truth", self.on_truth, latest_only=True)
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
        self.restore()

    # --- inputs ---------------------------------------------------------------------------------
    def on_pose(self, msg: NavState) -> None:
        pose = convert.pose_of(msg)
        self.poses.add(msg.stamp_ns, pose)
        if pose is not None:
            self.pose_ns = self.clock.now_ns()
            self.vel_ne = (float(msg.velocity[0]), float(msg.velocity[1]))

    def on_bev(self, msg: Any) -> None:
        try:
            fields = bev_grid.from_foxglove(msg)
        except ValueError as e:
            self.count("bev_bad")
            self.last_error = f"perception/bev: {e}"
            return
        self.bev_ns = self.clock.now_ns()
        if not self.maps.add_frame(fields, self.poses.at(msg.timestamp.ToNanoseconds())):
            self.count("bev_skipped_no_pose")

    def on_sonar(self, msg: Any) -> None:
        stamp = msg.timestamp.ToNanoseconds()
        pose = self.poses.at(stamp) or (self.poses.latest() or (0, None))[1]
        if pose is None:
            self.count("sonar_skipped_no_pose")
            return
        try:
            pts = convert.cloud_xyz(msg)
        except ValueError as e:
            self.count("sonar_bad")
            self.last_error = f"sonar/points: {e}"
            return
        band = np.abs(pts[:, 2]) <= self.cfg.maps.sonar_height_band_m
        rng = np.hypot(pts[band, 0], pts[band, 1])
        self.metrics.on_sonar_min_range(float(rng.min()) if rng.size else None, self._active())
        x, y, z = convert.sonar_to_world(pts, pose, self.cfg.maps.sonar_offset_m)
        self.maps.add_sonar(stamp, x, y, z, pose.z)

    def on_vehicle(self, msg: VehicleState) -> None:
        self.vehicle, self.vehicle_ns = msg, self.clock.now_ns()

    def on_truth(self, msg: SimTruth) -> None:
        self.metrics.on_truth(msg, self._active())

    # --- helpers --------------------------------------------------------------------------------
    def _active(self) -> bool:
        return self.executor.state in ACTIVE

    def _fresh(self, t_ns: int, timeout_s: float, now: int) -> bool:
        return t_ns > 0 and (now - t_ns) / 1e9 <= timeout_s

    def observe(self, now: int) -> Observation:
        e, v = self.cfg.executor, self.vehicle
        latest = self.poses.latest()
        depth = v.depth_m if v is not None and v.depth_m is not None else (latest[1].z if latest else None)
        at_home = (
            latest is not None
            and math.hypot(latest[1].x - self.home[0], latest[1].y - self.home[1])
            <= self.cfg.planner.arrival_radius_m
        )
        link = v is not None and v.link.up and self._fresh(self.vehicle_ns, e.link_timeout_s, now)
        return Observation(
            link_ok=link,
            pose_valid=latest is not None and self._fresh(self.pose_ns, e.pose_timeout_s, now),
            perception_alive=self._fresh(self.bev_ns, e.perception_timeout_s, now),
            armed=bool(v and v.armed),
            mode=v.mode if v else "",
            depth_m=depth,
            exploration_done=self.exploration_done,
            at_home=at_home,
        )

    def _geofence(self) -> tuple[float, float, float, float]:
        p = self.executor.params
        return p.area if p is not None and p.area is not None else self.cfg.verifier.geofence

    def _free(self) -> tuple[np.ndarray, np.ndarray]:
        obstacles = self.maps.obstacles()
        latest = self.poses.latest()
        if latest is not None:
            # The hull occupies its own footprint, so anything mapped there is a false positive (a
            # near-field prediction right in front of the camera): clear it, as robot costmaps do, or
            # every rollout would start "in collision" and the vehicle could never move.
            r = int(math.ceil(self.cfg.mddp.hull_radius_m / self.maps.spec.cell))
            obstacles = obstacles & ~_disc(obstacles.shape, self.maps.spec.cell_of(latest[1].x, latest[1].y), r)
        clr = clearance(obstacles, self.maps.spec.cell)
        return clr, clr > self.cfg.mddp.hull_radius_m

    def _act(self, actions: list[str]) -> None:
        for a in actions:
            if a == "decide":
                self.request_decision("start" if self.waypoint is None else "arrival")
            elif a in VEHICLE_ACTIONS:
                self._calls.append((a, self._caller.submit(vehicle_call, self.bus, a)))

    # --- decisions ------------------------------------------------------------------------------
    def request_decision(self, reason: str) -> None:
        latest = self.poses.latest()
        if self._decision is not None or latest is None:
            return
        pose = latest[1]
        _clr, free = self._free()
        start = self.maps.spec.cell_of(pose.x, pose.y)
        reach = reachable(free | _disc(free.shape, start, 3), start) if start else np.zeros_like(free)
        chain = self.tracker.chain()
        ctx = DecisionContext(
            pose, reason, chain, self.maps.spec, free, reach, self.maps.explored_mask(), self._geofence(),
            visited=list(self.visited),
            approach_m=self.cfg.planner.approach_m,
        )
        if self.planner.name != "offline":
            img = render.render(
                self.maps.spec,
                ~free,
                ctx.explored,
                self.maps.target >= self.cfg.targets.threshold,
                chain,
                pose,
                None,
                self.cfg.planner.image_px,
            )
            ctx.image_png = render.png(img)
        self.count("decisions")
        self._decision = self._decider.submit(self._decide, ctx)

    def _decide(self, ctx: DecisionContext) -> tuple[Decision, np.ndarray | None]:
        d = decide(self.planner, self.verifier, ctx)
        path = None
        if d.waypoint is not None:
            path = plan_path(
                ctx.free | _disc(ctx.free.shape, ctx.spec.cell_of(ctx.pose.x, ctx.pose.y), 3),
                ctx.spec,
                (ctx.pose.x, ctx.pose.y),
                (d.waypoint.x, d.waypoint.y),
            )
        return d, path

    def _collect(self, now: int) -> None:
        for a, f in [c for c in self._calls if c[1].done()]:
            self._calls.remove((a, f))
            reply = f.result()
            if "error" in reply:
                self.log("warning", f"vehicle {a} failed: {reply['error']}")
            else:
                self.log("info", f"vehicle {a}: ok")
        if self._decision is not None and self._decision.done():
            d, path = self._decision.result()
            self._decision = None
            if self.executor.state is not State.EXPLORING:
                return
            for v in d.rejections:
                self.log("info", f"verifier rejected a waypoint ({v.check}): {v.feedback}")
            self.waypoint, self.path, self.progress = d.waypoint, path, None
            if d.waypoint is None:
                self.empty_decisions += 1
                pc = self.cfg.planner
                if self.empty_decisions >= pc.max_empty_decisions:
                    self.exploration_done = True
                    self.log(
                        "info",
                        f"no acceptable waypoint after {d.attempts} attempt(s), {self.empty_decisions} decisions"
                        " in a row with a scan between them: exploration complete",
                    )
                else:
                    # Nothing acceptable yet (empty maps at the start, or every proposal rejected): turn on the
                    # spot for a look around, then decide again, before calling the exploration complete.
                    self.scan_until_ns = now + int(pc.scan_s * 1e9)
                    self.log(
                        "info",
                        f"no acceptable waypoint after {d.attempts} attempt(s): scanning {pc.scan_s:g} s,"
                        " then deciding again",
                    )
            else:
                self.empty_decisions = 0
                self.log(
                    "info",
                    f"waypoint ({d.waypoint.x:.2f}, {d.waypoint.y:.2f}) from {d.waypoint.source}"
                    f" after {d.attempts} attempt(s)",
                )
                self.publish(
                    "mission/plan",
                    convert.plan_scene(
                        now, self._depth(), (d.waypoint.x, d.waypoint.y), path, self.tracker.chain()
                    ),
                )

    def _leave_waypoint(self) -> None:
        """Done with the current waypoint (reached, its target seen, or given up on): not offered again."""
        if self.waypoint is not None:
            self.visited.append((self.waypoint.x, self.waypoint.y))

    def _depth(self) -> float:
        p = self.executor.params
        return p.depth_m if p is not None else self.cfg.depth_m

    # --- the 10 Hz loop -------------------------------------------------------------------------
    def control(self) -> None:
        now = self.clock.now_ns()
        self._collect(now)
        before = self.executor.state
        obs = self.observe(now)
        self._act(self.executor.tick(now, obs))
        if self.executor.state is State.RETURNING and before is not State.RETURNING:
            self.head_home()
        if self.executor.state is not before:
            self.log(
                "info",
                f"{before.value} → {self.executor.state.value}: {self.executor.transitions[-1].reason}",
            )
        latest = self.poses.latest()
        if latest is None:
            return
        pose = latest[1]
        if self._active():
            newly = self.tracker.update_coverage(pose.x, pose.y, self.maps.observed_now)
            wp = self.waypoint
            if (
                wp is not None
                and wp.source == "chain"
                and self._decision is None
                and any(
                    math.hypot(t.x - wp.x, t.y - wp.y) <= self.cfg.planner.approach_m + 0.5
                    for t in (self.tracker.tracks.get(i) for i in newly)
                    if t is not None
                )
            ):
                # The target this waypoint went for is seen now: its job is done, choose the next one.
                self._leave_waypoint()
                self.request_decision("covered")
            if (
                self.metrics.truth_seen
                and self.metrics.truth_total
                and len(self.metrics.truth_covered) >= self.metrics.truth_total
            ):
                self.exploration_done = True
        s = self.executor.state
        if s is State.ARMING and obs.armed and obs.mode == "GUIDED":
            self.send_setpoint(now, pose, obs.depth_m, 0.0, 0.0)
        elif s is State.EXPLORING:
            self.drive(now, pose, obs.depth_m, (self.waypoint.x, self.waypoint.y) if self.waypoint else None)
        elif s is State.RETURNING:
            self.drive(now, pose, obs.depth_m, self.home, returning=True)

    def head_home(self) -> None:
        """On entering RETURNING: drop the waypoint and plan a grid path back to the start point."""
        latest = self.poses.latest()
        self.waypoint, self.progress, self.path = None, None, None
        if latest is not None:
            _clr, free = self._free()
            p = latest[1]
            start = self.maps.spec.cell_of(p.x, p.y)
            self.path = plan_path(free | _disc(free.shape, start, 3), self.maps.spec, (p.x, p.y), self.home)

    def drive(
        self,
        now: int,
        pose: Pose2D,
        depth: float | None,
        goal: tuple[float, float] | None,
        returning: bool = False,
    ) -> None:
        if goal is None:
            if not returning and now < self.scan_until_ns:
                self.send_setpoint(now, pose, depth, 0.0, self.cfg.planner.scan_rate_rad_s)
                return
            self.send_setpoint(now, pose, depth, 0.0, 0.0)
            if not returning and self._decision is None and not self.exploration_done:
                # the first decision may have found no pose yet; after a scan, decide again
                self.request_decision("start" if self.scan_until_ns == 0 else "scan")
            return
        dist = math.hypot(goal[0] - pose.x, goal[1] - pose.y)
        if dist <= self.cfg.planner.arrival_radius_m:
            self.send_setpoint(now, pose, depth, 0.0, 0.0)
            if not returning and self._decision is None:
                self._leave_waypoint()
                self.request_decision("arrival")
            return
        pc = self.cfg.planner
        if self.progress is None or dist < self.progress[1] - pc.stuck_progress_m:
            self.progress = (now, dist)
        elif (now - self.progress[0]) / 1e9 > pc.stuck_window_s:
            self.count("stuck")
            self.progress = (now, dist)
            if not returning:
                self._leave_waypoint()
                self.request_decision("stuck")
        clr, _free = self._free()
        fwd = math.cos(pose.yaw) * self.vel_ne[0] + math.sin(pose.yaw) * self.vel_ne[1]
        res = self.mddp.plan(
            UnicycleState(pose.x, pose.y, pose.yaw, max(0.0, fwd), self.last_w),
            goal,
            clr,
            self.maps.spec,
            _local(self.path, pose),
        )
        if not res.ok:
            self.count("mddp_failures")
            self.local_failures += 1
            self.send_setpoint(now, pose, depth, 0.0, 0.0)
            if not returning and self.local_failures >= pc.local_failure_ticks:
                # Only a persistent failure is a decision point; one blocked cycle is not.
                self.local_failures = 0
                self._leave_waypoint()
                self.request_decision("local_failure")
            return
        self.local_failures = 0
        self.last_w = res.w
        self.send_setpoint(now, pose, depth, res.v, res.w)

    def send_setpoint(self, now: int, pose: Pose2D, depth: float | None, v: float, w: float) -> None:
        e = self.cfg.executor
        err = (self._depth() - depth) if depth is not None else 0.0
        vz = max(-e.vz_max, min(e.vz_max, e.depth_gain * err))
        self.publish(
            "cmd/setpoint",
            Setpoint(
                stamp_ns=now,
                valid_until_ns=now + int(e.setpoint_valid_s * 1e9),
                frame_id="world",
                velocity=(v * math.cos(pose.yaw), v * math.sin(pose.yaw), vz),
                yaw_rate=w,
                source=SERVICE,
            ),
        )

    # --- periodic outputs -----------------------------------------------------------------------
    def publish_maps(self) -> None:
        now = self.clock.now_ns()
        self.tracker.update(self.maps.target)
        for name, layer in (
            ("structure", self.maps.structure),
            ("target", self.maps.target),
            ("explored", self.maps.explored),
        ):
            self.publish(f"map/{name}", convert.map_grid(layer, self.maps.spec, name, now))

    def status(self) -> MissionStatus:
        now = self.clock.now_ns()
        pct, covered, total = self.metrics.coverage(self.tracker.chain())
        tr = self.executor.transitions
        return MissionStatus(
            stamp_ns=now,
            state=self.executor.state.value,
            mission_id=self.mission_id,
            coverage_pct=round(pct, 2),
            targets_total=total,
            targets_covered=covered,
            explored_area_m2=round(self.maps.explored_area_m2(), 3),
            elapsed_s=round(self.executor.elapsed_s(now), 3),
            collisions=self.metrics.collisions(),
            vlm_calls=self.planner.stats.calls,
            deviations=self.verifier.deviations,
            waypoint=(self.waypoint.x, self.waypoint.y) if self.waypoint else None,
            message=tr[-1].reason if tr else "",
        )

    def publish_status(self) -> None:
        self.publish("mission/status", self.status())

    # --- operator commands ----------------------------------------------------------------------
    def cmd_start(self, body: dict[str, Any]) -> dict[str, Any]:
        try:
            params = parse_start(body, self.cfg)
        except BadRequest as e:
            return {"error": str(e), "error_type": "BadRequest"}
        now = self.clock.now_ns()
        ok, reason, actions = self.executor.start(now, params, self.observe(now))
        if not ok:
            self.log("warning", f"start refused: {reason}")
            return {"error": reason, "error_type": "Refused", "state": self.executor.state.value}
        latest = self.poses.latest()
        self.home = (latest[1].x, latest[1].y) if latest else (0.0, 0.0)
        self.mission_id = f"mission-{now}"
        self.maps = WorldMaps(self.cfg.maps)
        self.tracker = TargetTracker(self.cfg.targets, self.maps.spec, self.home)
        self.metrics.reset()
        self.waypoint, self.path, self.exploration_done, self.progress = None, None, False, None
        self.visited, self.empty_decisions, self.scan_until_ns, self.local_failures = [], 0, 0, 0
        self.log("info", f"{self.mission_id} accepted: {params}")
        self._act(actions)
        return {
            "ok": True,
            "mission_id": self.mission_id,
            "state": self.executor.state.value,
            "time_limit_s": params.time_limit_s,
            "depth_m": params.depth_m,
            "area": list(params.area) if params.area else list(self._geofence()),
            "home": list(self.home),
        }

    def cmd_abort(self, body: dict[str, Any]) -> dict[str, Any]:
        reason = str(body.get("reason", "operator abort"))
        self._act(self.executor.abort(self.clock.now_ns(), reason))
        self.save()
        return {"ok": True, "state": self.executor.state.value}

    def cmd_pause(self, _body: dict[str, Any]) -> dict[str, Any]:
        ok, reason, actions = self.executor.pause(self.clock.now_ns())
        self._act(actions)
        return (
            {"ok": True, "state": self.executor.state.value}
            if ok
            else {"error": reason, "error_type": "Refused", "state": self.executor.state.value}
        )

    def cmd_resume(self, _body: dict[str, Any]) -> dict[str, Any]:
        ok, reason, actions = self.executor.resume(self.clock.now_ns())
        if ok:
            self.waypoint = None  # decide afresh: the world may have changed while paused
        self._act(actions)
        return (
            {"ok": True, "state": self.executor.state.value}
            if ok
            else {"error": reason, "error_type": "Refused", "state": self.executor.state.value}
        )

    def cmd_status(self, _body: dict[str, Any]) -> dict[str, Any]:
        import msgspec

        out = msgspec.to_builtins(self.status())
        out["transitions"] = [
            {"stamp_ns": t.stamp_ns, "from": t.src.value, "to": t.dst.value, "reason": t.reason}
            for t in self.executor.transitions[-20:]
        ]
        st = self.planner.stats
        out["planner"] = {
            "backend": self.planner.name,
            "calls": st.calls,
            "requests": st.requests,
            "invalid_answers": st.invalid_answers,
            "endpoint_failures": st.endpoint_failures,
            "fallbacks": st.fallbacks,
        }
        out["maps"] = {"frames_fused": self.maps.frames_fused, "frames_skipped": self.maps.frames_skipped}
        return out

    # --- persistence ----------------------------------------------------------------------------
    def save(self) -> None:
        if not self.mission_id:
            return
        self.maps.save(self.state_dir / "maps.npz")
        p = self.executor.params
        rec = {
            "mission_id": self.mission_id,
            "state": self.executor.state.value,
            "home": list(self.home),
            "elapsed_s": self.executor.elapsed_s(self.clock.now_ns()),
            "params": None
            if p is None
            else {
                "time_limit_s": p.time_limit_s,
                "depth_m": p.depth_m,
                "area": list(p.area) if p.area else None,
            },
            "tracks": [[t.id, t.x, t.y, t.covered] for t in self.tracker.tracks.values()],
            "next_id": self.tracker.next_id,
        }
        tmp = self.state_dir / "mission.json.tmp"
        tmp.write_text(json.dumps(rec))
        tmp.replace(self.state_dir / "mission.json")

    def restore(self) -> None:
        """Reload maps and the mission record saved by a previous run that stopped mid-mission."""
        path = self.state_dir / "mission.json"
        try:
            rec = json.loads(path.read_text())
            if rec.get("state") not in [s.value for s in ACTIVE] + [State.PAUSED.value] or not rec.get(
                "params"
            ):
                return
            self.maps.load(self.state_dir / "maps.npz")
        except FileNotFoundError:
            return
        except (OSError, ValueError, KeyError) as e:
            self.log("warning", f"cannot restore the saved mission from {self.state_dir}: {e}")
            return
        pr = rec["params"]
        params = MissionParams(pr["time_limit_s"], pr["depth_m"], tuple(pr["area"]) if pr["area"] else None)
        self.mission_id, self.home = rec["mission_id"], (rec["home"][0], rec["home"][1])
        self.tracker = TargetTracker(self.cfg.targets, self.maps.spec, self.home)
        for tid, x, y, cov in rec["tracks"]:
            self.tracker.tracks[tid] = Track(tid, x, y, covered=cov)
        self.tracker.next_id = rec["next_id"]
        self.executor.restore(self.clock.now_ns() or time.time_ns(), params, rec["elapsed_s"])
        self.log(
            "warning",
            f"restored {self.mission_id} from {self.state_dir} ({self.maps.frames_fused} frames):"
            " PAUSED until resumed or aborted",
        )

    def on_stop(self) -> None:
        self.save()
        self._decider.shutdown(wait=False, cancel_futures=True)
        self._caller.shutdown(wait=False, cancel_futures=True)


def _disc(shape: tuple[int, int], c: tuple[int, int] | None, r: int) -> np.ndarray:
    """A small disc of cells around c: the vehicle's own surroundings count as passable for searches."""
    out = np.zeros(shape, bool)
    if c is not None:
        out[max(c[0] - r, 0) : c[0] + r + 1, max(c[1] - r, 0) : c[1] + r + 1] = True
    return out


def plan_path(
    free: np.ndarray, spec: Any, start: tuple[float, float], goal: tuple[float, float]
) -> np.ndarray | None:
    """A grid path (world points, about every 0.5 m) from start to goal through free cells, or None."""
    a, b = spec.cell_of(*start), spec.cell_of(*goal)
    if a is None or b is None:
        return None
    cells = astar(free, a, b)
    if cells is None:
        return None
    step = max(1, int(round(0.5 / spec.cell)))
    pts = cells[::step] + ([cells[-1]] if (len(cells) - 1) % step else [])
    x, y = spec.center(np.array([p[0] for p in pts]), np.array([p[1] for p in pts]))
    return np.stack([x, y], axis=1)


def _local(path: np.ndarray | None, pose: Pose2D, ahead_m: float = 4.0) -> np.ndarray | None:
    """The stretch of the path near the vehicle, to keep the path cost cheap."""
    if path is None or len(path) < 2:
        return path
    d = np.hypot(path[:, 0] - pose.x, path[:, 1] - pose.y)
    i = int(np.argmin(d))
    seg = path[i:][np.hypot(path[i:, 0] - pose.x, path[i:, 1] - pose.y) <= ahead_m]
    return seg if len(seg) >= 2 else path[max(0, len(path) - 2) :]


def main(bus: Bus | None = None, clock: Clock | None = None, config: Any = None) -> int:
    svc = MissionService(bus, clock, config)
    return svc.run()
