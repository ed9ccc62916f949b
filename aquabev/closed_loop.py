"""The closed loop in one process, synchronous: the simulator, a BEV front end and the mission's own core
(`mission.explorer.Explorer`), stepped together on simulated time with no bus and no wall clock.

What is real: the MuJoCo world, the BlueROV2 Heavy dynamics and thrusters, the underwater camera, the sonar
ray casting and the sonar driver's point conversion, the ArduSub emulator's mode controllers (fed the same
SET_POSITION_TARGET_LOCAL_NED the vehicle service sends, clamped by the vehicle's own safety rules), the
front ends (the shipped ONNX models, the depth pipeline, or the simulator's geometry labels), and every
decision the mission makes. What is not: Zenoh, the MAVLink sockets and the vehicle's EKF (the mission
sees the true pose), and perception's latency (a BEV frame arrives at its camera frame's instant).

The truth front end labels each frame from the geometry, so its frames are not rendered
(`Simulator.skip_frame` draws the frame's random numbers all the same): the same run as with the render, in
~40 % less time.

Every consumer gets every frame, and decisions run inline, so a run is a pure function of (world, front
end, seed, time limit): the same on any machine, at any load, at any speed. It is the harness for tuning
the mission; `aquabev dry-run` and `aquabev bench nav` run the real processes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aquabev.frontends import TABLE_ORDER
from bus.messages import LinkStats, VehicleState
from mission.config import MissionConfig
from mission.executor import MissionParams, State
from mission.explorer import Command, Explorer
from mission.maps import Pose2D
from sim_shim.schedule import Schedule

FRONTENDS = TABLE_ORDER
END_STATES = (State.DONE, State.ABORTED)


@dataclass
class LoopResult:
    world: str
    frontend: str
    state: str
    sim_s: float
    wall_s: float
    mission_s: float
    coverage_pct: float
    covered: int
    targets: int
    collisions: int
    explored_m2: float
    planner_calls: int
    path_m: float
    coverage_time_s: float  # when the final coverage was first reached (mission time)
    ever_in_view: int  # clusters the camera ever saw some of the bed of (covered: half of it; sim_shim/coverage.py)
    trajectory: list[tuple[float, float, float]] = field(default_factory=list)  # (t, n, e) at 1 Hz
    transitions: list[str] = field(default_factory=list)
    log: list[str] = field(default_factory=list)

    deviations: int = 0
    turn_jerk_rad_s2: float = 0.0  # mean |Δω| per second of the commanded yaw rate: zig-zag

    def metrics(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in ("trajectory", "log")}

    def row(self) -> dict[str, Any]:
        """The result as a row of `aquabev bench nav` (the keys the dry run reports, plus this loop's own)."""
        return {
            "world": self.world,
            "frontend": self.frontend,
            "state": self.state,
            "coverage_pct": self.coverage_pct,
            "targets_covered": self.covered,
            "targets_total": self.targets,
            "time_s": self.mission_s,
            "collisions": self.collisions,
            "vlm_calls": self.planner_calls,
            "deviations": self.deviations,
            "explored_area_m2": self.explored_m2,
            "wall_s": self.wall_s,
            "sim_s": self.sim_s,
            "real_time_factor": round(self.sim_s / self.wall_s, 2) if self.wall_s > 0 else None,
            "coverage_time_s": self.coverage_time_s,
            "path_m": self.path_m,
            "turn_jerk_rad_s2": self.turn_jerk_rad_s2,
            "explored_per_m": round(self.explored_m2 / self.path_m, 3) if self.path_m > 0 else 0.0,
            "ever_in_view": self.ever_in_view,
            "loop": "in-process",
            "trajectory": [[n, e] for _t, n, e in self.trajectory],
        }


def run_case(world: str, frontend: str, time_limit_s: float, out_dir: str | None = None) -> dict[str, Any]:
    """One closed-loop run as a bench row; with out_dir, its metrics, log and transitions are written there.
    A run that cannot start is a FAILED row with the error, not an exception."""
    import json

    try:
        res = ClosedLoop(world, frontend).run(time_limit_s)
    except (RuntimeError, ValueError, OSError) as e:
        return {"world": world, "frontend": frontend, "state": "FAILED", "error": f"{type(e).__name__}: {e}"}
    row = res.row()
    if out_dir is not None:
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        (d / "metrics.json").write_text(json.dumps(res.metrics(), indent=1))
        (d / "mission.log").write_text("\n".join(res.transitions + [""] + res.log) + "\n")
        row["run_dir"] = str(d)
    return row


class FrontEnd:
    """camera frame → BEV fields (structure, target, observability), from the simulator's state."""

    def __init__(self, name: str, sim: Any, pcfg: Any = None):
        import msgspec

        from perception.config import PerceptionConfig
        from sim_shim import truth

        self.name, self.sim = name, sim
        # the truth front end labels from the geometry: its frames need no image (Simulator.skip_frame)
        self.needs_image = name != "truth"
        cfg = sim.config
        if name == "truth":
            self.labeler = truth.ViewLabeler(sim.world, sim.model)  # what the simulator service publishes
        elif name in ("aquabev-nav", "aquabev", "oracle", "depth"):
            from perception.bev import BevCore, BevModel
            from perception.depth_frontend import DepthFrontEnd
            from perception.depth_live import DepthBevCore
            from sim_shim.service import calibration

            pc = msgspec.structs.replace(pcfg or PerceptionConfig(), frontend=name)
            if name in ("aquabev-nav", "aquabev"):
                self.core = BevCore(BevModel(pc.model_path(), threads=1))
            else:
                net = None if name == "oracle" else pc.model_path()
                self.dcore = DepthBevCore(DepthFrontEnd(net, threads=1, tilt_deg=sim.camera_tilt_deg),
                                          oracle=name == "oracle")
                self.calibration = calibration(0, cfg)
        else:
            raise ValueError(f"front end {name!r}: expected one of {', '.join(FRONTENDS)}")

    def fields(self, t_ns: int, rgb: np.ndarray | None, depth: np.ndarray | None) -> dict[str, np.ndarray]:
        """The frame's BEV fields; rgb and depth are None when the front end needs no image."""
        from sim_shim.truth import view_labels as truth_view_labels

        sim, cfg = self.sim, self.sim.config
        if self.name == "truth":
            lab = truth_view_labels(self.labeler, sim)
            return {k: lab[k].astype(np.float32) for k in ("structure", "target", "observability")}
        assert rgb is not None and depth is not None  # every other front end needs the image (needs_image)
        from bus import bev_grid
        from sim_shim.service import camera_image

        if self.name in ("aquabev-nav", "aquabev"):
            grid = self.core.process(camera_image(t_ns, rgb, cfg))
        else:  # the messages the simulator publishes for the depth front ends, through the same core
            from sim_shim.truth_messages import depth_image, segmentation_image

            msgs = {"segmentation": segmentation_image(t_ns, sim.render_segmentation(reuse_scene=True))}
            if self.name == "oracle":
                msgs["depth"] = depth_image(t_ns, depth)
            else:
                msgs["image"] = camera_image(t_ns, rgb, cfg)
            orient = tuple(float(v) for v in sim.vehicle.state().orientation)
            grid = self.dcore.process(msgs, self.calibration, orient)
        return bev_grid.from_foxglove(grid)


class ClosedLoop:
    def __init__(
        self,
        world: str,
        frontend: str = "truth",
        seed: int = 0,
        mission: MissionConfig | None = None,
        sim_overrides: dict[str, Any] | None = None,
        repo: Path | None = None,
    ):
        import msgspec

        from aquabev import stack as profile_mod
        from sim_shim.ardusub import modes as M
        from sim_shim.config import SimConfig
        from sim_shim.embedded_ardusub import SimVehicle
        from sim_shim.simulator import Simulator
        from vehicle.config import VehicleConfig

        prof = profile_mod.load("sim")
        self.repo = repo or Path(__file__).resolve().parents[1]
        scfg = getattr(prof, "sim", None) or SimConfig()
        scfg = msgspec.structs.replace(scfg, world=world, seed=seed, **(sim_overrides or {}))
        scfg.__post_init__()
        self.sim = Simulator(scfg, start_ns=0, camera_tilt_deg=prof.camera.tilt_deg)
        self.cfg: MissionConfig = mission or getattr(prof, "mission", None) or MissionConfig()
        vcfg: VehicleConfig = getattr(prof, "vehicle", None) or VehicleConfig()
        self.safety = vcfg.safety
        self.poly = self.safety.polygon()
        from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig

        n, e, d, yaw = self.sim.world.start
        self.emu = ArduSubEmulator([], SimVehicle(self.sim), EmulatorConfig(start_position=(n, e, d), start_yaw=yaw))
        self.M = M
        self.front = FrontEnd(frontend, self.sim, getattr(prof, "perception", None))
        self.log: list[str] = []
        self.x = Explorer(
            self.cfg, log=lambda lvl, msg: self.log.append(f"{self.sim.t_ns / 1e9:8.2f} {lvl}: {msg}"), inline=True
        )
        self.frontend, self.world = frontend, world
        self.schedule = Schedule()
        self.holding = False
        self._last_sp_ns: int | None = None  # the last setpoint sent (its interval leads the carrot)
        self.trajectory: list[tuple[float, float, float]] = []

    def _due(self, name: str, rate_hz: float) -> bool:
        return self.schedule.due(name, rate_hz, self.sim.t_ns)

    # --- the vehicle side: what the vehicle service does with the mission's calls and setpoints ------------
    def _vehicle_state(self) -> VehicleState:
        st = self.sim.vehicle.state()
        return VehicleState(
            stamp_ns=self.sim.t_ns,
            armed=self.emu.armed,
            mode=self.emu.mode_name,
            depth_m=float(st.position_ned[2]),
            altitude_m=self.sim.altitude(),
            link=LinkStats(up=True),
        )

    def _action(self, a: str) -> None:
        if a == "arm":
            self.emu.arm()
            self.emu.set_mode(self.M.GUIDED)
            self.holding = False
        elif a == "hold":
            self.holding = True
        elif a == "surface":
            self.emu.set_mode(self.M.SURFACE)
        elif a == "disarm":
            self.emu.disarm("mission")

    def _setpoint(self, c: Command) -> None:
        from bus import frames
        from bus.messages import Setpoint
        from vehicle.link import setpoint_message
        from vehicle.safety import MAX_UPDATE_S, clamp_setpoint, position_target

        if self.holding or self.emu.mode != self.M.GUIDED:
            return
        st = self.sim.vehicle.state()
        here = tuple(float(v) for v in st.position_ned)
        sp = Setpoint(
            stamp_ns=c.stamp_ns, valid_until_ns=c.stamp_ns + 500_000_000, velocity=c.velocity_ned(), yaw_rate=c.w
        )
        wire = clamp_setpoint(sp, here, self.safety, self.poly, c.stamp_ns)  # type: ignore[arg-type]
        if wire is None:
            return
        last, self._last_sp_ns = self._last_sp_ns, c.stamp_ns  # as the vehicle service: a carrot
        update_s = 0.0 if last is None else min(max(c.stamp_ns - last, 0) / 1e9, MAX_UPDATE_S)
        yaw = frames.euler_from_quat(tuple(st.orientation))[2]  # type: ignore[arg-type]
        wire = position_target(wire, here, yaw, self.safety, self.poly, update_s)  # type: ignore[arg-type]
        msg = setpoint_message(self.emu.mav, wire, c.stamp_ns, 1, 1)  # what the vehicle service sends
        self.emu._position_target(msg, self.emu.t_s)

    # --- the loop ---------------------------------------------------------------------------------------
    def _pose(self) -> tuple[Pose2D, tuple[float, float]]:
        from bus import frames

        st = self.sim.vehicle.state()
        n, e, d = (float(v) for v in st.position_ned)
        yaw = frames.euler_from_quat(tuple(st.orientation))[2]  # type: ignore[arg-type]
        return Pose2D(n, e, float(yaw), d), (float(st.velocity_ned[0]), float(st.velocity_ned[1]))

    def tick(self) -> None:
        sim, x, cfg = self.sim, self.x, self.sim.config
        self.emu.step(sim.t_ns)
        sim.command = np.asarray(self.emu.command6, dtype=float)
        sim.step(1.0 / cfg.clock_rate_hz)
        t = sim.t_ns
        if self._due("pose", 50.0):
            pose, vel = self._pose()
            x.on_pose(t, pose, vel, t)
        if self._due("vehicle", 10.0):
            x.on_vehicle(self._vehicle_state(), t)
        frame = self._due("camera", cfg.camera_rate_hz)
        if frame:
            rgb = depth = None
            if self.front.needs_image:
                rgb, depth = sim.render_rgb()
            else:
                sim.skip_frame()  # the same random numbers, no render
            sim.update_coverage()
            x.on_bev(t, self.front.fields(t, rgb, depth), t)
        if self._due("sonar", cfg.sonar_rate_hz):
            from sonar_driver.points import to_points

            img = sim.cast_sonar()
            pts = to_points(img.ranges, img.scale_m, math.degrees(img.fov_h_rad), math.degrees(img.fov_v_rad))
            x.on_sonar(t, pts[:, :3].astype(np.float64))
        if frame:  # the next frame's random numbers, drawn ahead on the simulator's thread while this one runs
            sim.prefetch_frame_draws()
        if self._due("truth", cfg.truth_rate_hz):
            x.on_truth(sim.truth())
        if self._due("targets", self.cfg.maps.publish_hz):
            x.update_targets()
        if self._due("track", 1.0) and x.active():
            p = x.poses.latest()
            if p is not None:
                self.trajectory.append((round(t / 1e9, 1), round(p[1].x, 2), round(p[1].y, 2)))
        if self._due("control", self.cfg.mddp.rate_hz):
            out = x.step(t)
            for a in out.actions:
                self._action(a)
            if out.command is not None:
                self._setpoint(out.command)

    def run(
        self,
        time_limit_s: float,
        depth_m: float | None = None,
        altitude_m: float | None = None,
        area: tuple[float, ...] | None = None,
        progress: Callable[[float, float], None] | None = None,
    ) -> LoopResult:
        """Settle, start the mission as `aquabev start` would, and step until it ends (or the sim time
        allowed for it runs out: the time limit, plus arming and the way home)."""
        wall0 = time.monotonic()
        x = self.x
        while self.sim.t_ns < 2e9:  # telemetry, pose and the first frames before the start request
            self.tick()
        if area is None:
            from aquabev.dryrun import world_area

            area = world_area(self.world, tuple(self.cfg.verifier.geofence))  # type: ignore[arg-type]
        params = MissionParams(
            time_limit_s,
            self.cfg.depth_m if depth_m is None else depth_m,
            tuple(area) if area else None,  # type: ignore[arg-type]
            self.cfg.altitude_m if altitude_m is None else altitude_m,
        )
        ok, reason, actions = x.start(params, self.sim.t_ns)
        if not ok:
            raise RuntimeError(f"start refused: {reason}")
        for a in actions:
            self._action(a)
        t_start = self.sim.t_ns
        budget = time_limit_s + self.cfg.executor.arming_timeout_s + self.cfg.executor.returning_timeout_s + 60
        while x.executor.state not in END_STATES and (self.sim.t_ns - t_start) / 1e9 < budget:
            self.tick()
            if progress is not None and self._due("progress", 1.0):
                progress((self.sim.t_ns - t_start) / 1e9, budget)
        now = self.sim.t_ns
        pct, covered, total = x.metrics.coverage(x.tracker.chain())
        trans = [
            f"{tr.stamp_ns / 1e9:.1f} s {tr.src.value} → {tr.dst.value}: {tr.reason}" for tr in x.executor.transitions
        ]
        self.sim.close()
        return LoopResult(
            world=self.world,
            frontend=self.frontend,
            state=x.executor.state.value,
            sim_s=round(now / 1e9, 2),
            wall_s=round(time.monotonic() - wall0, 1),
            mission_s=round(x.executor.elapsed_s(now), 2),
            coverage_pct=round(pct, 1),
            covered=covered,
            targets=total,
            collisions=x.metrics.collisions(),
            explored_m2=round(x.maps.explored_area_m2(), 1),
            planner_calls=x.planner.stats.calls,
            path_m=round(x.metrics.path_m, 1),
            coverage_time_s=round(x.metrics.coverage_time_s, 1),
            turn_jerk_rad_s2=round(x.metrics.turn_jerk(), 4),
            ever_in_view=len(self.sim.ever_in_view),
            trajectory=self.trajectory,
            transitions=trans,
            log=self.log,
        )
