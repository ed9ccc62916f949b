"""The exploration core: everything the mission decides, as one pure, clock-free object.

Inputs come in with their time (`on_pose`, `on_bev`, `on_sonar`, `on_vehicle`, `on_truth`, the operator
commands `start`/`abort`/`pause`/`resume`); `step(now)` is the control tick and returns what the adapter
must do (`Outputs`: the setpoint, vehicle actions, a decision to run, a plan to publish). The maps, the
target tracker, the executor, decision points, waypoint bookkeeping, the stuck/scan/home logic and the
MDDP local planner all live here. `mission/service.py` is the thin adapter (subscriptions, timers,
queryables, worker threads, persistence); the lockstep regression test and the in-process closed loop
(`aquabev/closed_loop.py`) drive this same object.

Decisions: the planner may be an HTTP endpoint, so by default a decision is handed out
(`Outputs.decision`, a `DecisionContext`) for the adapter to run with `run_decision` on a worker thread,
and its result comes back through `decision_done`. With `inline=True` the decision runs inside the step
that asked for it, which makes a run a pure function of its inputs (the lockstep and closed-loop harnesses).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from bus.messages import SimTruth, VehicleState
from mission import bus_messages, render
from mission.config import MissionConfig
from mission.executor import ACTIVE, Executor, MissionParams, Observation, State
from mission.grid import astar, clearance, reachable
from mission.maps import Pose2D, PoseHistory, WorldMaps
from mission.mddp import ESCAPE_BAND_M, Mddp, UnicycleState
from mission.metrics import Metrics
from mission.planner import DecisionContext, Planner, Waypoint, make_planner
from mission.targets import TargetTracker
from mission.verifier import Decision, Verifier, decide

STILL_TICKS = 10  # control cycles standing still short of the goal before turning towards the path
PARKED_S = 3.0  # moved less than PARKED_M in this long, short of the goal: parked (a stall, not a turn)
PARKED_M = 0.1
RECOVERY_S = 8.0  # the longest a recovery (out to a comfortable cell) lasts before the path is planned anew
RECOVERY_RADIUS_M = 1.5
RECOVERY_ALIGN_RAD = 0.3  # heading error beyond which the recovery turns on the spot first
RECOVERY_SPEED_M_S = 0.15
CHOKE_AHEAD_M = (0.2, 1.2)  # parked: the stretch of the way ahead it could not pass (m from the vehicle)
CHOKE_RADIUS_M = 0.45  # … marked impassable to the grid planner this far around it
MAX_PENDING_FRAMES = 64  # BEV frames waiting for a pose after their stamp; older ones are skipped

Log = Callable[[str, str], None]  # (level, message)


@dataclass
class Command:
    """The setpoint the adapter publishes: forward speed v, yaw rate w (unicycle), vertical speed vz, at
    heading yaw."""

    stamp_ns: int
    v: float
    w: float
    vz: float
    yaw: float

    def velocity_ned(self) -> tuple[float, float, float]:
        return (self.v * math.cos(self.yaw), self.v * math.sin(self.yaw), self.vz)


@dataclass
class Plan:
    """A new waypoint, for mission/plan."""

    stamp_ns: int
    depth_m: float
    waypoint: tuple[float, float]
    path: np.ndarray | None
    chain: list[Any]


@dataclass
class Outputs:
    command: Command | None = None
    actions: list[str] = field(default_factory=list)  # vehicle actions: arm, disarm, hold, surface
    decision: DecisionContext | None = None  # for the adapter to run (run_decision) and return
    plan: Plan | None = None


@dataclass
class Inputs:
    """Everything that arrived since the last step, for `step_with` (harnesses)."""

    poses: list[tuple[int, Pose2D | None, tuple[float, float]]] = field(default_factory=list)
    bevs: list[tuple[int, dict[str, np.ndarray]]] = field(default_factory=list)
    sonar: list[tuple[int, np.ndarray]] = field(default_factory=list)
    vehicle: VehicleState | None = None
    truth: SimTruth | None = None


def disc(shape: tuple[int, int], c: tuple[int, int] | None, r: int) -> np.ndarray:
    """A small square of cells around c: the vehicle's own surroundings count as passable for searches."""
    out = np.zeros(shape, bool)
    if c is not None:
        out[max(c[0] - r, 0) : c[0] + r + 1, max(c[1] - r, 0) : c[1] + r + 1] = True
    return out


def plan_path(free: np.ndarray, spec: Any, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray | None:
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


def local_path(path: np.ndarray | None, pose: Pose2D, ahead_m: float = 4.0) -> np.ndarray | None:
    """The stretch of the path near the vehicle, to keep the path cost cheap."""
    if path is None or len(path) < 2:
        return path
    d = np.hypot(path[:, 0] - pose.x, path[:, 1] - pose.y)
    i = int(np.argmin(d))
    seg = path[i:][np.hypot(path[i:, 0] - pose.x, path[i:, 1] - pose.y) <= ahead_m]
    return seg if len(seg) >= 2 else path[max(0, len(path) - 2) :]


def run_decision(planner: Planner, verifier: Verifier, ctx: DecisionContext) -> tuple[Decision, np.ndarray | None]:
    """Ask the planner (checked by the verifier) and plan the grid path to its waypoint."""
    d = decide(planner, verifier, ctx)
    path = None
    if d.waypoint is not None:
        start = ctx.spec.cell_of(ctx.pose.x, ctx.pose.y)
        path = plan_path(
            ctx.free | disc(ctx.free.shape, start, 3), ctx.spec, (ctx.pose.x, ctx.pose.y), (d.waypoint.x, d.waypoint.y)
        )
    return d, path


class Explorer:
    def __init__(
        self,
        cfg: MissionConfig,
        planner: Planner | None = None,
        log: Log | None = None,
        count: Callable[[str], None] | None = None,
        inline: bool = False,
    ):
        self.cfg = cfg
        c = cfg
        self._log = log or (lambda _lvl, _msg: None)
        self._count = count or (lambda _name: None)
        self.inline = inline
        self.poses = PoseHistory(c.maps.pose_max_gap_s, c.maps.pose_history_s)
        self.maps = WorldMaps(c.maps)
        self.tracker = TargetTracker(c.targets, self.maps.spec)
        self.planner = planner or make_planner(c.planner, log=lambda m: self._log("warning", m))
        self.verifier = Verifier(c.verifier)
        self.mddp = Mddp(c.mddp)
        self.executor = Executor(c.executor, vehicle_grace_s=c.vehicle_restart_grace_s)
        self.metrics = Metrics(c.executor.sonar_collision_m)
        self.mission_id = ""
        self.home: tuple[float, float] = (0.0, 0.0)
        self.pending: list[tuple[int, dict[str, np.ndarray]]] = []  # BEV frames waiting for a later pose
        self.vehicle: VehicleState | None = None
        self.vehicle_ns = 0
        self.pose_ns = 0
        self.bev_ns = 0
        self.vel_ne = (0.0, 0.0)
        self.newly_covered: list[int] = []
        self.deciding = False  # a decision is out (with the adapter, or being made)
        # The vehicle service's process: alive (liveliness token held), dropped, or None (not told).
        self.vehicle_alive: bool | None = None
        self.vehicle_away = False  # went away, and no state with its link up has come from a new process yet
        # after this service's own restart: (params, elapsed_s, resume) until the clock runs, then the resume
        # deadline (ns) while on_restart = "resume" waits for the vehicle
        self._restoring: tuple[MissionParams, float, bool] | None = None
        self._resume_by_ns: int | None = None
        self._out = Outputs()
        self._reset_mission_state()

    def _reset_mission_state(self) -> None:
        self.waypoint: Waypoint | None = None
        self.path: np.ndarray | None = None
        self.exploration_done = False
        self.visited: list[tuple[float, float]] = []  # waypoints reached: not offered again
        self.progress: tuple[int, float] | None = None  # (since ns, best distance to the waypoint)
        self.last_w = 0.0
        self.local_failures = 0  # consecutive MDDP cycles without an admissible rollout
        self.still_ticks = 0  # consecutive cycles MDDP chose to stand still short of the goal
        self.anchor: tuple[int, float, float] | None = None  # (since ns, x, y): where the vehicle has stayed
        # the cells the vehicle's centre has flown through in this mission, and whether the way home follows
        # them because the map has closed every other (see trail_corridor)
        self.flown = np.zeros((self.maps.spec.nx, self.maps.spec.ny), dtype=np.uint8)
        self.home_by_trail = False
        # free_space's last (obstacles, clearance): the distance transform is redone only when the obstacle cells
        # changed (often the map's thresholded cells are those of the call before: 181 reuses in a 60 s L-1 run)
        self._clearance_of: tuple[np.ndarray, np.ndarray] | None = None
        self.clearance_reused = 0  # calls that reused it
        # Chokes: where the vehicle parked, the stretch of its way ahead, impassable to the grid planner from then
        # on (the grid's inflation passed a gap that no arc of MDDP could; planned again, the same path came back
        # and the vehicle parked there again: 24 times at one gap of K-2, 3 times on one way home of L-1)
        self.chokes = np.zeros((self.maps.spec.nx, self.maps.spec.ny), dtype=bool)
        self.recovery: tuple[int, tuple[float, float]] | None = None  # (until ns, the comfortable cell)
        self.empty_decisions = 0  # decisions in a row that gave no acceptable waypoint
        self.scan_until_ns = 0  # turning on the spot until then (after an empty decision)

    # --- inputs ---------------------------------------------------------------------------------
    def on_pose(self, stamp_ns: int, pose: Pose2D | None, vel_ne: tuple[float, float], now: int) -> None:
        self.poses.add(stamp_ns, pose)
        if pose is not None:
            self.metrics.on_pose(pose.x, pose.y, self.active())
            if self.active():
                c = self.maps.spec.cell_of(pose.x, pose.y)
                if c is not None:
                    self.flown[c] = 1
            self.pose_ns = now
            self.vel_ne = vel_ne
            self._fuse_pending(stamp_ns)

    def on_bev(self, stamp_ns: int, fields: dict[str, np.ndarray], now: int) -> None:
        """A BEV frame is fused with the pose at its stamp as soon as the pose history reaches past it
        (perception's latency normally guarantees that; a synchronous loop may deliver it first)."""
        self.bev_ns = now
        self.pending.append((stamp_ns, fields))
        if len(self.pending) > MAX_PENDING_FRAMES:
            self.pending.pop(0)
            self.maps.frames_skipped += 1
            self._count("bev_skipped_no_pose")
        latest = self.poses.latest()
        if latest is not None:
            self._fuse_pending(latest[0])

    def flush(self) -> None:
        """Fuse (or skip) every frame still waiting: the end of a recording."""
        self._fuse_pending(None)

    def _fuse_pending(self, upto_ns: int | None) -> None:
        keep = []
        for t, fields in self.pending:
            if upto_ns is not None and t > upto_ns:
                keep.append((t, fields))
                continue
            pose = self.poses.at(t)
            if pose is not None:  # the grid is drawn from the camera, not the vehicle's centre
                pose = bus_messages.offset_pose(pose, self.cfg.maps.bev_offset_m)
            if not self.maps.add_frame(fields, pose):
                self._count("bev_skipped_no_pose")
                continue
            latest = self.poses.latest()
            if latest is not None:
                p = latest[1]
                self.newly_covered += self.tracker.update_coverage(p.x, p.y, self.maps.observed_now)
        self.pending = keep

    def on_sonar(self, stamp_ns: int, pts: np.ndarray) -> None:
        """Sonar points (N, 3) in the sonar frame (x forward, y right, z down)."""
        pose = self.poses.at(stamp_ns) or (self.poses.latest() or (0, None))[1]
        if pose is None:
            self._count("sonar_skipped_no_pose")
            return
        band = np.abs(pts[:, 2]) <= self.cfg.maps.sonar_height_band_m
        rng = np.hypot(pts[band, 0], pts[band, 1])
        self.metrics.on_sonar_min_range(float(rng.min()) if rng.size else None, self.active())
        x, y, z = bus_messages.sonar_to_world(pts, pose, self.cfg.maps.sonar_offset_m)
        self.maps.add_sonar(stamp_ns, x, y, z, pose.z)

    def on_vehicle(self, msg: VehicleState, now: int) -> None:
        prev = self.vehicle
        if prev is not None and prev.link.up and not msg.link.up and msg.link.packets < prev.link.packets:
            # the link counters started again: a new vehicle process, not on the autopilot yet (its token's
            # drop was not seen)
            self._vehicle_gone("a new vehicle process, its link not up yet")
        elif self.vehicle_away and msg.link.up and self.vehicle_alive is not False:
            self.vehicle_away = False
            self._log("info", "vehicle service back, its link up")
        self.vehicle, self.vehicle_ns = msg, now

    def on_vehicle_alive(self, alive: bool) -> None:
        """The vehicle service's liveliness token: declared (a process holds it) or dropped (its process died:
        the last vehicle/state means nothing any more)."""
        self.vehicle_alive = alive
        if not alive:
            self._vehicle_gone("its liveliness token dropped")

    def _vehicle_gone(self, why: str) -> None:
        if not self.vehicle_away:
            self.vehicle_away = True
            self._log("warning", f"vehicle service went away ({why})")

    def on_truth(self, msg: SimTruth) -> None:
        self.metrics.on_truth(msg, self.active())

    def update_targets(self) -> list[Any]:
        """Re-cluster the target map into tracks (the adapter calls it at maps.publish_hz)."""
        return self.tracker.update(self.maps.target)

    # --- helpers --------------------------------------------------------------------------------
    def active(self) -> bool:
        return self.executor.state in ACTIVE

    def _fresh(self, t_ns: int, timeout_s: float, now: int) -> bool:
        return t_ns > 0 and (now - t_ns) / 1e9 <= timeout_s

    def observe(self, now: int) -> Observation:
        e, v = self.cfg.executor, self.vehicle
        latest = self.poses.latest()
        depth = v.depth_m if v is not None and v.depth_m is not None else (latest[1].z if latest else None)
        at_home = (
            latest is not None
            and math.hypot(latest[1].x - self.home[0], latest[1].y - self.home[1]) <= self.cfg.planner.arrival_radius_m
        )
        link = v is not None and v.link.up and self._fresh(self.vehicle_ns, e.link_timeout_s, now)
        return Observation(
            link_ok=link and not self.vehicle_away,
            vehicle_restarting=self.vehicle_away,
            pose_valid=latest is not None and self._fresh(self.pose_ns, e.pose_timeout_s, now),
            perception_alive=self._fresh(self.bev_ns, e.perception_timeout_s, now),
            armed=bool(v and v.armed),
            mode=v.mode if v else "",
            depth_m=depth,
            altitude_m=self.altitude(now),
            exploration_done=self.exploration_done,
            at_home=at_home,
        )

    def altitude(self, now: int) -> float | None:
        """The vehicle's height above the seabed, when its rangefinder reports one and the report is fresh."""
        v = self.vehicle
        if v is None or v.altitude_m is None or not math.isfinite(v.altitude_m):
            return None
        return v.altitude_m if self._fresh(self.vehicle_ns, self.cfg.executor.link_timeout_s, now) else None

    def geofence(self) -> tuple[float, float, float, float]:
        p = self.executor.params
        return p.area if p is not None and p.area is not None else self.cfg.verifier.geofence

    def depth(self) -> float:
        p = self.executor.params
        return p.depth_m if p is not None else self.cfg.depth_m

    def free_space(self) -> tuple[np.ndarray, np.ndarray]:
        """(clearance in metres, traversable cells). Obstacles under the vehicle's own footprint are kept: the
        map fuses only cells the camera observed, which at the mission altitude begin ~3 m ahead, so a structure
        mapped there was seen from afar, not invented in the near field. (Clearing the footprint, as before,
        erased a real structure the vehicle had drifted against, and MDDP then drove into it.) A vehicle inside
        the hull radius escapes: MDDP takes only rollouts that move it away (mission/mddp.py)."""
        obstacles = self.maps.obstacles()
        if self.home_by_trail:
            obstacles = obstacles & ~self.trail_corridor()
        last = self._clearance_of
        if last is not None and np.array_equal(last[0], obstacles):
            clr = last[1]
            self.clearance_reused += 1
        else:
            clr = clearance(obstacles, self.maps.spec.cell)
            clr.flags.writeable = False  # shared by the steps that reuse it
            self._clearance_of = (obstacles, clr)
        return clr, clr > self.cfg.mddp.hull_radius_m

    def trail_corridor(self) -> np.ndarray:
        """The cells within the hull radius plus `planner.path_margin_m` and a cell of where the vehicle's centre
        has flown in this mission. On the way home, when the map has closed every way back (low rocks and corals
        below the flight depth are structure to the 2D map: on L-1 a row of them 3 m from the start, mapped
        only after the vehicle had flown over it, walled the start off and the vehicle spent the RETURNING
        timeout searching for a gap), the way out is taken as free: the vehicle flew through it at this
        depth. Anything mapped there is below the hull or was mapped after the vehicle passed through it.
        The corridor is the hull's own sweep (`mddp.hull_half_width_m`, rounded to cells), not the hull radius
        plus the planner's margin: a structure beside the trail, which the hull never swept, stays an obstacle
        (K-2 with the oracle: a wider corridor cleared a structure 0.4-0.6 m beside the trail and the vehicle hit
        it on the way home; a corridor of the 0.40 m hull radius did the same at 0.3-0.4 m, hit by the corners
        of a vehicle turning on its trail). plan_space lets the grid path follow the trail itself with the
        hull's clearance."""
        sp = self.maps.spec
        r = max(1, int(round(self.cfg.mddp.hull_half_width_m / sp.cell)))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        return cv2.dilate(self.flown, kernel).astype(bool)

    def plan_space(self, chokes: bool = True) -> np.ndarray:
        """Cells for the grid planner and the decisions: the hull radius plus `planner.path_margin_m`, as a
        costmap's inflation, so the paths MDDP is asked to follow leave it room (a path through a gap exactly
        one hull wide is one no sampled arc can follow); less the chokes where the vehicle parked (unless
        chokes=False: the fallback when they close every way)."""
        clr, _traversable = self.free_space()
        free = clr > self.cfg.mddp.hull_radius_m + self.cfg.planner.path_margin_m
        if self.home_by_trail:  # home along the trail: where the centre flew (and a cell around, bridging poses
            # a cell apart), the clearance the hull flew it with is enough (its half-width: it flew there)
            flown = cv2.dilate(self.flown, np.ones((3, 3), np.uint8)).astype(bool)
            free |= flown & (clr > self.cfg.mddp.hull_half_width_m)
        return free & ~self.chokes if chokes else free

    def mark_choke(self, pose: Pose2D, goal: tuple[float, float]) -> None:
        """Parked short of the goal: the way ahead (the grid path's, else the straight line to the goal), from
        CHOKE_AHEAD_M[0] to [1] from the vehicle and CHOKE_RADIUS_M around, becomes a choke."""
        sp = self.maps.spec
        way = local_path(self.path, pose)
        if way is None or len(way) < 2:
            way = np.array([[pose.x, pose.y], [goal[0], goal[1]]])
        pts = [way[0]]  # densify to a cell, then keep the stretch ahead
        for a, b in zip(way[:-1], way[1:], strict=True):
            n = max(1, int(math.ceil(math.hypot(*(b - a)) / sp.cell)))
            pts += [a + (b - a) * k / n for k in range(1, n + 1)]
        pts_a = np.array(pts)
        d = np.hypot(pts_a[:, 0] - pose.x, pts_a[:, 1] - pose.y)
        ahead = pts_a[(d >= CHOKE_AHEAD_M[0]) & (d <= CHOKE_AHEAD_M[1])]
        r = max(1, int(round(CHOKE_RADIUS_M / sp.cell)))
        mark = np.zeros(self.chokes.shape, np.uint8)
        for x, y in ahead:
            c = sp.cell_of(float(x), float(y))
            if c is not None:
                cv2.circle(mark, (int(c[1]), int(c[0])), r, 1, -1)
        self.chokes |= mark.astype(bool)
        self._count("chokes")

    def escape_point(self, clr: np.ndarray, pose: Pose2D, radius_m: float = 1.5) -> tuple[float, float] | None:
        """Where to go first when the vehicle is within MDDP's escape band of an obstacle: the cell of most
        clearance within radius_m (the nearest of the best), else None. Going for the goal from there, every
        arc towards it may dip under the hull radius and the vehicle sits still (it did, on its way home)."""
        sp = self.maps.spec
        c = sp.cell_of(pose.x, pose.y)
        hull = self.cfg.mddp.hull_radius_m
        if c is None or clr[c] > hull + ESCAPE_BAND_M:
            return None
        r = int(round(radius_m / sp.cell))
        i0, j0 = max(c[0] - r, 0), max(c[1] - r, 0)
        sub = clr[i0 : c[0] + r + 1, j0 : c[1] + r + 1]
        ii, jj = np.mgrid[i0 : i0 + sub.shape[0], j0 : j0 + sub.shape[1]]
        inside = (ii - c[0]) ** 2 + (jj - c[1]) ** 2 <= r * r
        best = float(sub[inside].max())
        if best <= clr[c] + sp.cell:
            return None  # nothing clearly better nearby: leave it to MDDP
        k = np.nonzero(inside & (sub >= best - 1e-6))
        d = (ii[k] - c[0]) ** 2 + (jj[k] - c[1]) ** 2
        m = int(np.argmin(d))
        x, y = sp.center(ii[k][m], jj[k][m])
        return float(x), float(y)

    def _leave_waypoint(self) -> None:
        """Done with the current waypoint (reached, its target seen, or given up on): not offered again."""
        if self.waypoint is not None:
            self.visited.append((self.waypoint.x, self.waypoint.y))

    # --- operator commands ----------------------------------------------------------------------
    def start(self, params: MissionParams, now: int) -> tuple[bool, str, list[str]]:
        ok, reason, actions = self.executor.start(now, params, self.observe(now))
        if not ok:
            return ok, reason, actions
        latest = self.poses.latest()
        self.home = (latest[1].x, latest[1].y) if latest else (0.0, 0.0)
        self.mission_id = f"mission-{now}"
        self.maps = WorldMaps(self.cfg.maps)
        self.tracker = TargetTracker(self.cfg.targets, self.maps.spec, self.home)
        self.metrics.reset()
        self.newly_covered = []
        self._reset_mission_state()
        return ok, reason, self._decisions_of(actions, now)

    def abort(self, now: int, reason: str) -> list[str]:
        return self.executor.abort(now, reason)

    def pause(self, now: int) -> tuple[bool, str, list[str]]:
        return self.executor.pause(now)

    def resume(self, now: int, why: str = "operator resume") -> tuple[bool, str, list[str]]:
        ok, reason, actions = self.executor.resume(now, why)
        if ok:
            self.waypoint = None  # decide afresh: the world may have changed while paused
        self._resume_by_ns = None
        return ok, reason, self._decisions_of(actions, now)

    def restore(self, params: MissionParams, elapsed_s: float, now: int, saved_state: State) -> bool:
        """After this service's own restart mid-mission (the adapter has reloaded maps, tracks and home): PAUSED;
        with [mission].on_restart = "resume" and a mission that was running (an operator's pause outlives the
        restart), exploring again as soon as the vehicle's link and pose are fresh, within the grace period
        (else PAUSED for the operator). A followed clock that has not ticked yet reads 0: the mission's times
        wait for its first tick. Returns whether it will resume by itself."""
        resume = self.cfg.on_restart == "resume" and saved_state is not State.PAUSED
        self._restoring = (params, elapsed_s, resume)
        if now > 0:
            self._finish_restore(now)
        return resume

    @property
    def restoring(self) -> bool:
        """A restored mission waiting for the clock's first tick (the executor is not restored yet)."""
        return self._restoring is not None

    def _finish_restore(self, now: int) -> None:
        assert self._restoring is not None
        params, elapsed_s, resume = self._restoring
        self._restoring = None
        self.executor.restore(now, params, elapsed_s)
        if resume:
            self._resume_by_ns = now + int(self.cfg.vehicle_restart_grace_s * 1e9)

    def _auto_resume(self, now: int, obs: Observation) -> None:
        """on_restart = "resume": back to exploring once the vehicle is there; an operator command, or a vehicle
        not there within the grace period, leaves it to the operator."""
        if self._resume_by_ns is None:
            return
        if self.executor.state is not State.PAUSED:
            self._resume_by_ns = None
        elif obs.link_ok and obs.pose_valid:
            self._out.actions += self.resume(now, "mission service restarted: resumed (on_restart = resume)")[2]
        elif now > self._resume_by_ns:
            self._resume_by_ns = None
            self._log(
                "warning",
                f"no vehicle link and pose within {self.cfg.vehicle_restart_grace_s:g} s of the restart:"
                " PAUSED until resumed or aborted",
            )

    def _decisions_of(self, actions: list[str], now: int) -> list[str]:
        """The executor's "decide" action is ours; the rest are the vehicle's."""
        if "decide" in actions:
            self.request_decision("start" if self.waypoint is None else "arrival", now)
        return [a for a in actions if a != "decide"]

    # --- decisions ------------------------------------------------------------------------------
    def request_decision(self, reason: str, now: int) -> None:
        latest = self.poses.latest()
        if self.deciding or latest is None:
            return
        pose = latest[1]
        free = self.plan_space()
        start = self.maps.spec.cell_of(pose.x, pose.y)
        reach = reachable(free | disc(free.shape, start, 3), start) if start else np.zeros_like(free)
        ctx = DecisionContext(
            pose,
            reason,
            self.tracker.chain(),
            self.maps.spec,
            free,
            reach,
            self.maps.explored_mask(),
            self.geofence(),
            visited=list(self.visited),
            approach_m=self.cfg.planner.approach_m,
        )
        if self.planner.name != "offline":
            img = render.render(
                self.maps.spec,
                ~free,
                ctx.explored,
                self.maps.target >= self.cfg.targets.threshold,
                ctx.chain,
                pose,
                None,
                self.cfg.planner.image_px,
            )
            ctx.image_png = render.png(img)
        self._count("decisions")
        self.deciding = True
        if self.inline:
            self.decision_done(run_decision(self.planner, self.verifier, ctx), now)
        else:
            self._out.decision = ctx

    def decision_done(self, result: tuple[Decision, np.ndarray | None], now: int) -> None:
        d, path = result
        self.deciding = False
        if self.executor.state is not State.EXPLORING:
            return
        for v in d.rejections:
            self._log("info", f"verifier rejected a waypoint ({v.check}): {v.feedback}")
        self.waypoint, self.path, self.progress = d.waypoint, path, None
        if d.waypoint is None and self.chokes.any():
            # The chokes are a preference (not the way it parked at again), not walls: a vehicle that drifted into
            # its own choke (it starts 0.2 m ahead and is 0.45 m wide) saw no reachable cell beyond a few
            # around it, and called the reef explored (L-1, process loop, 60 s in, two clusters unseen)
            self.chokes[:] = False
            self._log("info", "no acceptable waypoint around the chokes where the vehicle parked: chokes cleared")
            self.request_decision("chokes cleared", now)
            return
        if d.waypoint is None:
            self.empty_decisions += 1
            pc = self.cfg.planner
            if self.empty_decisions >= pc.max_empty_decisions:
                self.exploration_done = True
                self._log(
                    "info",
                    f"no acceptable waypoint after {d.attempts} attempt(s), {self.empty_decisions} decisions"
                    " in a row with a scan between them: exploration complete",
                )
            else:
                # Nothing acceptable yet (empty maps at the start, or every proposal rejected): turn on the
                # spot for a look around, then decide again, before calling the exploration complete.
                self.scan_until_ns = now + int(pc.scan_s * 1e9)
                self._log(
                    "info",
                    f"no acceptable waypoint after {d.attempts} attempt(s): scanning {pc.scan_s:g} s,"
                    " then deciding again",
                )
            return
        self.empty_decisions = 0
        self._log(
            "info",
            f"waypoint ({d.waypoint.x:.2f}, {d.waypoint.y:.2f}) from {d.waypoint.source} after {d.attempts} attempt(s)",
        )
        self._out.plan = Plan(now, self.depth(), (d.waypoint.x, d.waypoint.y), path, self.tracker.chain())

    # --- the control tick -----------------------------------------------------------------------
    def step_with(self, inputs: Inputs, now: int) -> Outputs:
        """Apply what arrived, then run the control tick (harnesses)."""
        for stamp, pose, vel in inputs.poses:
            self.on_pose(stamp, pose, vel, now)
        for stamp, fields in inputs.bevs:
            self.on_bev(stamp, fields, now)
        for stamp, pts in inputs.sonar:
            self.on_sonar(stamp, pts)
        if inputs.vehicle is not None:
            self.on_vehicle(inputs.vehicle, now)
        if inputs.truth is not None:
            self.on_truth(inputs.truth)
        return self.step(now)

    def take_outputs(self) -> Outputs:
        """What commands and decision results produced outside a step (e.g. start's first decision)."""
        out, self._out = self._out, Outputs()
        return out

    def step(self, now: int) -> Outputs:
        if self._restoring is not None and now > 0:
            self._finish_restore(now)
        before, waiting = self.executor.state, self.executor.waiting_for_vehicle
        obs = self.observe(now)
        self._auto_resume(now, obs)
        self._out.actions += self._decisions_of(self.executor.tick(now, obs), now)
        if self.executor.waiting_for_vehicle and not waiting:
            self._log(
                "warning",
                f"vehicle service restarting: {self.executor.state.value} waits up to"
                f" {self.cfg.vehicle_restart_grace_s:g} s, no setpoints meanwhile",
            )
        elif waiting and not self.executor.waiting_for_vehicle and self.executor.state is before:
            self._log("info", f"vehicle service back: {self.executor.state.value} goes on")
        if self.executor.state is State.RETURNING and before is not State.RETURNING:
            self.head_home()
        if self.executor.state is not before:
            self._log(
                "info",
                f"{before.value} → {self.executor.state.value}: {self.executor.transitions[-1].reason}",
            )
        latest = self.poses.latest()
        if latest is None:
            return self.take_outputs()
        pose = latest[1]
        newly, self.newly_covered = self.newly_covered, []
        if self.active():
            newly += self.tracker.update_coverage(pose.x, pose.y, self.maps.observed_now)
            wp = self.waypoint
            if (
                wp is not None
                and wp.source == "chain"
                and not self.deciding
                and any(
                    math.hypot(t.x - wp.x, t.y - wp.y) <= self.cfg.planner.approach_m + 0.5
                    for t in (self.tracker.tracks.get(i) for i in newly)
                    if t is not None
                )
            ):
                # The target this waypoint went for is seen now: its job is done, choose the next one.
                self._leave_waypoint()
                self.request_decision("covered", now)
            m = self.metrics
            m.on_coverage(m.coverage(self.tracker.chain())[1], self.executor.elapsed_s(now))
            if m.truth_seen and m.truth_total and len(m.truth_covered) >= m.truth_total:
                self.exploration_done = True
        s = self.executor.state
        if self.executor.waiting_for_vehicle:
            return self.take_outputs()  # nobody to act on a setpoint but a vehicle that knows nothing yet
        if s is State.ARMING and obs.armed and obs.mode == "GUIDED":
            self._command(now, pose, obs.depth_m, 0.0, 0.0)
        elif s is State.EXPLORING:
            self.drive(now, pose, obs.depth_m, (self.waypoint.x, self.waypoint.y) if self.waypoint else None)
        elif s is State.RETURNING:
            self.drive(now, pose, obs.depth_m, self.home, returning=True)
        return self.take_outputs()

    def head_home(self) -> None:
        """On entering RETURNING: drop the waypoint and plan a grid path back to the start point."""
        latest = self.poses.latest()
        self.waypoint, self.progress, self.path = None, None, None
        if latest is not None:
            free = self.plan_space()
            p = latest[1]
            start = self.maps.spec.cell_of(p.x, p.y)
            self.path = plan_path(free | disc(free.shape, start, 3), self.maps.spec, (p.x, p.y), self.home)
            if self.path is None and self.chokes.any():  # the chokes closed every way home: try them again
                free = self.plan_space(chokes=False)
                self.path = plan_path(free | disc(free.shape, start, 3), self.maps.spec, (p.x, p.y), self.home)
            if self.path is None and not self.home_by_trail:
                self._home_by_trail("no way home on the map")
                self.head_home()

    def _home_by_trail(self, why: str) -> None:
        self.home_by_trail = True
        self._count("home_by_trail")
        self._log("info", f"RETURNING: {why}; home along the way the vehicle came (its trail is free at this depth)")

    def drive(
        self, now: int, pose: Pose2D, depth: float | None, goal: tuple[float, float] | None, returning: bool = False
    ) -> None:
        pc = self.cfg.planner
        if goal is None:
            self.anchor = self.recovery = None
            if not returning and now < self.scan_until_ns:
                self._command(now, pose, depth, 0.0, pc.scan_rate_rad_s)
                return
            self._command(now, pose, depth, 0.0, 0.0)
            if not returning and not self.deciding and not self.exploration_done:
                # the first decision may have found no pose yet; after a scan, decide again
                self.request_decision("start" if self.scan_until_ns == 0 else "scan", now)
            return
        dist = math.hypot(goal[0] - pose.x, goal[1] - pose.y)
        if dist <= pc.arrival_radius_m:
            self.anchor = self.recovery = None
            self._command(now, pose, depth, 0.0, 0.0)
            if not returning and not self.deciding:
                self._leave_waypoint()
                self.request_decision("arrival", now)
            return
        if self.progress is None or dist < self.progress[1] - pc.stuck_progress_m:
            self.progress = (now, dist)
        elif (now - self.progress[0]) / 1e9 > pc.stuck_window_s:
            self._count("stuck")
            self.progress = (now, dist)
            if not returning:
                self._leave_waypoint()
                self.request_decision("stuck", now)
            else:  # no progress home: plan the way home afresh on today's map, then along the way out
                if not self.home_by_trail:
                    self._home_by_trail("no progress towards home")
                self.head_home()
        clr, _free = self.free_space()
        fwd = math.cos(pose.yaw) * self.vel_ne[0] + math.sin(pose.yaw) * self.vel_ne[1]
        local_goal, path = goal, local_path(self.path, pose)
        self._watch_parked(now, pose, clr, goal, returning)
        if self.recovery is not None:  # parked beside an obstacle: out to the nearest comfortable cell first
            v, w = self.recovery_command(pose, self.recovery[1])
            self.last_w = w
            self._command(now, pose, depth, v, w)
            return
        escape = self.escape_point(clr, pose)
        if escape is not None:  # too close to an obstacle: first out to open water nearby, then on
            local_goal, path = escape, None
        res = self.mddp.plan(
            UnicycleState(pose.x, pose.y, pose.yaw, max(0.0, fwd), self.last_w),
            local_goal,
            clr,
            self.maps.spec,
            path,
        )
        if not res.ok:
            self._count("mddp_failures")
            self.local_failures += 1
            self._command(now, pose, depth, 0.0, 0.0)
            if not returning and self.local_failures >= pc.local_failure_ticks:
                # Only a persistent failure is a decision point; one blocked cycle is not.
                self.local_failures = 0
                self._leave_waypoint()
                self.request_decision("local_failure", now)
            return
        self.local_failures = 0
        v, w = res.v, res.w
        if v < 0.02 and abs(w) < 0.05:
            # MDDP's best is to stand still (every arc towards the goal dips under the hull radius): after a
            # second of that, turn on the spot towards where the path goes, which opens other arcs
            self.still_ticks += 1
            if self.still_ticks >= STILL_TICKS:
                aim = path[-1] if path is not None and len(path) else local_goal
                err = math.atan2(aim[1] - pose.y, aim[0] - pose.x) - pose.yaw
                err = (err + math.pi) % (2 * math.pi) - math.pi
                w = math.copysign(pc.scan_rate_rad_s, err) if abs(err) > 0.2 else 0.0
                v = 0.0
        else:
            self.still_ticks = 0
        self.last_w = w
        self._command(now, pose, depth, v, w)

    def _watch_parked(
        self, now: int, pose: Pose2D, clr: np.ndarray, goal: tuple[float, float], returning: bool
    ) -> None:
        """A vehicle that has not moved PARKED_M in PARKED_S, short of its goal, is parked: every arc
        towards the goal dips under the hull radius (it sat 0.42 m from a structure, just outside the
        escape band, for two minutes while waypoint after waypoint timed out). Recovery: straight to the
        nearest cell within RECOVERY_RADIUS_M whose clearance a grid path would have (hull radius plus
        `planner.path_margin_m` plus a cell), by turning on the spot and then creeping along a line checked
        against the hull radius (MDDP scores no heading within 0.3 m of its goal, so it would not turn round
        for a cell just behind); on arrival there, or after RECOVERY_S, the path to the goal is planned
        afresh from where the vehicle is, and MDDP takes over again."""
        sp, pc = self.maps.spec, self.cfg.planner
        if self.recovery is not None:
            until, cell = self.recovery
            if now >= until or math.hypot(cell[0] - pose.x, cell[1] - pose.y) <= sp.cell:
                self.recovery, self.anchor = None, (now, pose.x, pose.y)
                self._replan(pose, goal, returning)
            return
        a = self.anchor
        if a is None or math.hypot(pose.x - a[1], pose.y - a[2]) > PARKED_M:
            self.anchor = (now, pose.x, pose.y)
            return
        if (now - a[0]) / 1e9 < PARKED_S:
            return
        self.anchor = (now, pose.x, pose.y)
        if returning and not self.home_by_trail:
            # parked on the way home (a gap the map has narrowed since the vehicle came through it): home along
            # the way it came, which the vehicle flew at this depth, before any detour around the chokes
            self._count("parked")
            self._home_by_trail("parked on the way home")
            self.head_home()
            return
        want = self.cfg.mddp.hull_radius_m + pc.path_margin_m + sp.cell
        cell = self.comfortable_cell(clr, pose, want)
        self._count("parked")
        self.mark_choke(pose, goal)
        if cell is None:
            self._replan(pose, goal, returning)
            return
        self._log("info", f"parked at ({pose.x:.2f}, {pose.y:.2f}): recovering to ({cell[0]:.2f}, {cell[1]:.2f})")
        self.recovery = (now + int(RECOVERY_S * 1e9), cell)

    def comfortable_cell(self, clr: np.ndarray, pose: Pose2D, want_m: float) -> tuple[float, float] | None:
        """The nearest cell within RECOVERY_RADIUS_M with clearance of at least want_m that a straight line
        from the vehicle reaches without coming within the hull radius of anything, else None."""
        sp = self.maps.spec
        c = sp.cell_of(pose.x, pose.y)
        if c is None:
            return None
        r = int(round(RECOVERY_RADIUS_M / sp.cell))
        i0, j0 = max(c[0] - r, 0), max(c[1] - r, 0)
        sub = clr[i0 : c[0] + r + 1, j0 : c[1] + r + 1]
        ii, jj = np.mgrid[i0 : i0 + sub.shape[0], j0 : j0 + sub.shape[1]]
        d2 = (ii - c[0]) ** 2 + (jj - c[1]) ** 2
        k = np.nonzero((d2 <= r * r) & (sub >= want_m) & (d2 > 0))
        hull = self.cfg.mddp.hull_radius_m
        u = np.linspace(0.0, 1.0, 16)
        for m in np.argsort(d2[k], kind="stable")[:64]:
            x, y = (float(v) for v in sp.center(ii[k][m], jj[k][m]))
            ix, iy, inside = sp.index(pose.x + u * (x - pose.x), pose.y + u * (y - pose.y))
            if inside.all() and clr[ix, iy][1:].min() > hull:
                return x, y
        return None

    def recovery_command(self, pose: Pose2D, cell: tuple[float, float]) -> tuple[float, float]:
        """(v, w) to the recovery cell along the straight line comfortable_cell checked: turn on the spot
        until facing it, then slowly on, steering onto the line."""
        pc = self.cfg.planner
        err = math.atan2(cell[1] - pose.y, cell[0] - pose.x) - pose.yaw
        err = (err + math.pi) % (2 * math.pi) - math.pi
        if abs(err) > RECOVERY_ALIGN_RAD:
            return 0.0, math.copysign(pc.scan_rate_rad_s, err)
        dist = math.hypot(cell[0] - pose.x, cell[1] - pose.y)
        return min(RECOVERY_SPEED_M_S, dist), max(-pc.scan_rate_rad_s, min(pc.scan_rate_rad_s, 1.5 * err))

    def _replan(self, pose: Pose2D, goal: tuple[float, float], returning: bool) -> None:
        if returning:
            self.head_home()
            return
        start = self.maps.spec.cell_of(pose.x, pose.y)
        for chokes in (True, False):  # around the chokes first; through them only where nothing else goes
            free = self.plan_space(chokes)
            path = plan_path(free | disc(free.shape, start, 3), self.maps.spec, (pose.x, pose.y), goal)
            if path is not None:
                self.path = path
                return

    def _command(self, now: int, pose: Pose2D, depth: float | None, v: float, w: float) -> None:
        """The setpoint; vz holds the mission altitude above the seabed where one is set and reported
        (err > 0: too high, go down), else the mission depth."""
        e, p = self.cfg.executor, self.executor.params
        alt = self.altitude(now)
        if p is not None and p.altitude_m > 0 and alt is not None:
            err = alt - p.altitude_m
        else:
            err = (self.depth() - depth) if depth is not None else 0.0
        vz = max(-e.vz_max, min(e.vz_max, e.depth_gain * err))
        self._out.command = Command(now, v, w, vz, pose.yaw)
        self.metrics.on_command(now, w, self.active())
