"""The simulator core: one world in MuJoCo with the BlueROV2 Heavy, its camera and sonar, collisions and truth.

Pure: no bus, no clock reads. Time is the simulation's own (`t_ns`, advanced by `step`); the service decides
when to render and publish. The vehicle command (the normalised 6-axis command of docs/interfaces.md) is set by
whoever flies it: the embedded ArduSub emulator, a test, or a trajectory.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

from bus import frames, messages
from sim_shim import camera as cam_mod
from sim_shim import sonar_rays, truth
from sim_shim.config import SimConfig
from sim_shim.coverage import CoverageTracker
from sim_shim.mujoco_gl import mujoco
from sim_shim.vehicle_mujoco import MuJoCoVehicle, mj_to_ned
from sim_shim.worlds import make_world
from sim_shim.worlds.mjcf import SEG_STRUCTURE, seg_class_of_name, world_mjcf
from sim_shim.worlds.model import World

COLLISION_DEBOUNCE_S = 0.5  # contacts closer than this count as one collision
CAMERA_NOISE_STD = 0.01  # the sensor noise of the water_type look (the Jerlov look draws its own)
LABEL_SUPERSAMPLE = 2  # the render-based labels use depth and segmentation rendered at this scale each way


class Simulator:
    def __init__(self, config: SimConfig, world: World | None = None, start_ns: int = 0, render: bool = True,
                 camera_tilt_deg: float = 0.0):
        """`camera_tilt_deg`: the camera's downward tilt, the profile's `[camera].tilt_deg` (bus/config.py)."""
        self.config = config
        self.camera_tilt_deg = float(camera_tilt_deg)
        self.world = world if world is not None else make_world(config.world)
        self.model = mujoco.MjModel.from_xml_string(world_mjcf(self.world, config.vfov_deg(),
                                                               camera_tilt_deg=self.camera_tilt_deg))
        self.model.opt.timestep = config.physics_dt_s
        self.data = mujoco.MjData(self.model)
        self.vehicle = MuJoCoVehicle(self.model, self.data)
        n, e, d, yaw = self.world.start
        self.vehicle.reset((n, e, d), yaw)
        self.t_ns = start_ns
        self.command = np.zeros(6)
        self.lock = threading.RLock()  # the sonar provider and the emulator may read from other threads
        self.hull = {self.model.geom("rov_hull").id}
        self.structure_geoms = {i for i in range(self.model.ngeom)
                                if seg_class_of_name(self.model.geom(i).name) == SEG_STRUCTURE}
        self.collisions = 0
        self.in_contact = False
        self._last_contact_ns: int | None = None
        # coverage that means seen (sim_shim/coverage.py): the tracker's containers, updated in place
        self.coverage = CoverageTracker(self.world, self.model)
        self.covered: set[int] = self.coverage.covered  # ids with seen share >= COVERED_SHARE
        self.coverage_share: dict[int, float] = self.coverage.share  # id → seen share of its top area
        self.ever_in_view: set[int] = self.coverage.ever_in_view  # ids with any top sample seen
        self.rng = np.random.default_rng(config.seed)
        self.water = cam_mod.WATER_TYPES[config.water_type].at_visibility(config.visibility_m)
        self.jerlov = cam_mod.JerlovLook(config.jerlov, config.seed) if config.jerlov is not None else None
        self.camera = (cam_mod.Camera(self.model, "rov_cam", config.camera_width, config.camera_height)
                       if render else None)
        self._label_camera: cam_mod.Camera | None = None
        # [sim] jerlov forms the image from the segmentation as well: a second camera renders it, in its own GL
        # context on a thread of its own, while the colour pass renders (MuJoCo's render calls release the GIL, so
        # the two passes take both cores where they were one after the other). The same pixels as a segmentation
        # pass of the colour camera's scene (tests/sim/test_live_water.py).
        self._seg_pool: ThreadPoolExecutor | None = None
        self._seg_camera: cam_mod.Camera | None = None
        if render and self.jerlov is not None:
            self._seg_pool = ThreadPoolExecutor(1, thread_name_prefix="sim-segmentation")
            self._seg_camera = self._seg_pool.submit(cam_mod.Camera, self.model, "rov_cam", config.camera_width,
                                                     config.camera_height).result()
        self._frame_seg: np.ndarray | None = None  # the segmentation of the last render_rgb, while it is current
        self.prefetch_used = 0  # frames whose random numbers were drawn ahead (for the tests and benchmarks)
        self._prefetch: Future[tuple[dict[str, Any], object, dict[str, Any]]] | None = None  # prefetch_frame_draws
        self.sonar = sonar_rays.SonarRayProvider(config.sonar_mode)
        self.cam_id = self.model.camera("rov_cam").id
        self.sonar_site = self.model.site("rov_sonar").id

    # --- time ----------------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance dt_s of simulated time with the current command; track hull-structure contacts."""
        with self.lock:
            self.vehicle.step(dt_s, self.command)
            self.t_ns += int(round(max(1, round(dt_s / self.vehicle.dt)) * self.vehicle.dt * 1e9))
            self._track_contacts()

    def _track_contacts(self) -> None:
        d = self.data
        touching = False
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            pair = (g1 in self.hull and g2 in self.structure_geoms) or (g2 in self.hull and g1 in self.structure_geoms)
            if pair and c.dist <= 0.0:
                touching = True
                break
        if touching:
            if not self.in_contact and (self._last_contact_ns is None
                                        or self.t_ns - self._last_contact_ns > COLLISION_DEBOUNCE_S * 1e9):
                self.collisions += 1
            self._last_contact_ns = self.t_ns
        self.in_contact = touching

    # --- sensors ---------------------------------------------------------------------------------
    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return truth.camera_pose(self.model, self.data, self.cam_id)

    @property
    def frame_shape(self) -> tuple[int, int]:
        """The camera frame's (height, width)."""
        return self.config.camera_height, self.config.camera_width

    def render_rgb(self) -> tuple[np.ndarray, np.ndarray]:
        """(underwater RGB uint8, depth float32 m with inf for open water) of the camera now."""
        assert self.camera is not None, "simulator built with render=False"
        with self.lock:
            seg: np.ndarray | None = None
            draws = self._prefetched_draws()
            if self._seg_camera is not None and self._seg_pool is not None and self.jerlov is not None:
                # beside the colour pass: the same instant's segmentation, then (unless drawn ahead) the frame's
                # random numbers (noise, caustics, snow), from the simulator's generator in the order the image
                # formation takes them; nothing else draws from it meanwhile (the sonar's cast comes after)
                look, shape, ahead = self.jerlov, self.frame_shape, draws
                pending = self._seg_pool.submit(lambda: (self._seg_camera.render_segmentation(self.data),  # type: ignore[union-attr]
                                                         ahead if ahead is not None else look.draws(shape, self.rng)))
                try:
                    rgb, depth = self.camera.render(self.data)
                finally:
                    seg, draws = pending.result()
            else:
                rgb, depth = self.camera.render(self.data)
                if self.jerlov is not None:
                    seg = self.camera.render_segmentation(None)
            self._frame_seg = seg
        rng_m = self.camera.range_of(depth)
        if self.jerlov is not None and seg is not None:  # [sim] jerlov: the datasets' appearance model
            return self.jerlov.form(rgb, rng_m, seg, 1.0 / self.camera.ray_scale, self.rng, self.camera.fx,
                                    draws=draws), depth
        lamp = cam_mod.lamp_falloff(rng_m, 1.0 / self.camera.ray_scale) if self.config.lights else None
        return cam_mod.form_image(rgb, rng_m, self.water, lamp, CAMERA_NOISE_STD, self.rng), depth

    def skip_frame(self) -> None:
        """A camera frame nobody looks at (the in-process loop's truth front end labels from the geometry): its
        random numbers drawn (or the prefetch taken) exactly as render_rgb would, and no render, so the generator,
        and with it every later draw (the sonar's cast), is where render_rgb would have left it."""
        assert self.camera is not None, "simulator built with render=False"
        with self.lock:
            self._frame_seg = None  # a new instant: no segmentation of it
            draws = self._prefetched_draws()
            if self.jerlov is not None:
                if draws is None:
                    self.jerlov.draws(self.frame_shape, self.rng)
            elif CAMERA_NOISE_STD > 0:
                self.rng.standard_normal((*self.frame_shape, 3))  # form_image's sensor noise, as render_rgb's

    def prefetch_frame_draws(self) -> None:
        """[sim] jerlov: draw the next frame's random numbers now, on the segmentation thread, from a copy of the
        simulator's generator (the service calls this after a frame's tick, while it waits for the frame's
        consumers). The next render_rgb uses them only if the generator is still in the state they were drawn
        from, and then moves it on to where they end: whatever draws from it first (a sonar cast between two
        frames) simply makes the prefetch unused, and every number is the one drawn without it."""
        if self._seg_pool is None or self.jerlov is None or self._prefetch is not None:
            return
        look, shape = self.jerlov, self.frame_shape
        start = self.rng.bit_generator.state

        def ahead() -> tuple[dict[str, Any], object, dict[str, Any]]:
            g = np.random.Generator(type(self.rng.bit_generator)())
            g.bit_generator.state = start
            return start, look.draws(shape, g), g.bit_generator.state

        self._prefetch = self._seg_pool.submit(ahead)

    def _prefetched_draws(self) -> object:
        """The prefetch's draws if the generator has not moved since they were drawn (it is then moved to their
        end), else None."""
        pending, self._prefetch = self._prefetch, None
        if pending is None:
            return None
        start, draws, end = pending.result()
        if self.rng.bit_generator.state != start:
            return None
        self.rng.bit_generator.state = end
        self.prefetch_used += 1
        return draws

    def render_in_air(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(in-air RGB uint8, range along each ray in m with inf for open water, each ray's cosine to the optical
        axis) of the camera now: what sim_shim/appearance.py forms a randomized underwater image from."""
        assert self.camera is not None, "simulator built with render=False"
        with self.lock:
            self._frame_seg = None  # a new scene: the last render_rgb's segmentation is no longer its
            rgb, depth = self.camera.render(self.data)
        return rgb, self.camera.range_of(depth), 1.0 / self.camera.ray_scale

    def render_segmentation(self, reuse_scene: bool = False) -> np.ndarray:
        """Segmentation of the camera now; reuse_scene: of the scene the last render_rgb built (same instant,
        cheaper: no scene update)."""
        assert self.camera is not None
        with self.lock:
            if reuse_scene and self._frame_seg is not None:  # [sim] jerlov: render_rgb has it already
                return self._frame_seg.copy()
            if not reuse_scene:
                self._frame_seg = None  # a new scene
            return self.camera.render_segmentation(None if reuse_scene else self.data)

    def label_renders(self, scale: int = LABEL_SUPERSAMPLE) -> tuple[np.ndarray, np.ndarray, tuple[float, ...]]:
        """(depth, segmentation, (fx, fy, cx, cy)) of the camera now, rendered at `scale`× the camera's size each
        way for the render-based labels only (the published and saved images stay at the camera's size)."""
        w, h = self.config.camera_width * scale, self.config.camera_height * scale
        if self._label_camera is None or self._label_camera.width != w:
            if self._label_camera is not None:
                self._label_camera.close()
            self._label_camera = cam_mod.Camera(self.model, "rov_cam", w, h)
        fx, fy, cx, cy = self.config.intrinsics()
        with self.lock:
            _rgb, depth = self._label_camera.render(self.data)
            seg = self._label_camera.render_segmentation(None)
        return depth, seg, (fx * scale, fy * scale, cx * scale, cy * scale)

    def cast_sonar(self) -> sonar_rays.SonarImage:
        with self.lock:
            pos = mj_to_ned(self.data.site_xpos[self.sonar_site])
            r_mj = self.data.site_xmat[self.sonar_site].reshape(3, 3)
            flip = np.diag([1.0, -1.0, -1.0])
            img = sonar_rays.cast(self.model, self.data, pos, flip @ r_mj @ flip, self.sonar.mode, self.rng, self.t_ns,
                                  self.vehicle.body)
        self.sonar.update(img)
        return img

    def update_coverage(self) -> None:
        """One camera frame of coverage (sim_shim/coverage.py): accumulate the top-area samples of each target
        cluster this frame sees (in the image, in the BEV's 6.4 × 6.4 m footprint, first ray hit on the cluster
        itself); a cluster is covered once COVERED_SHARE (0.5) of its top area has been seen."""
        fx, fy, _, _ = self.config.intrinsics()
        with self.lock:
            pos, r = self.camera_pose()
            self.coverage.update(self.data, pos, r, fx, fy, self.config.camera_width, self.config.camera_height,
                                 self.vehicle.body)

    def reset_coverage(self) -> None:
        """Forget what the camera has seen (covered, coverage_share and ever_in_view are cleared in place)."""
        self.coverage.reset()

    def altitude(self) -> float:
        """Height of the vehicle above the seabed directly below it (a downward rangefinder's reading)."""
        with self.lock:
            n, e, d = self.vehicle.state().position_ned
        return float(self.world.seabed.depth_at(np.array([n]), np.array([e]))[0] - d)

    def truth(self) -> messages.SimTruth:
        with self.lock:
            st = self.vehicle.state()
        return truth.sim_truth(self.t_ns, self.world, st, self.collisions, self.in_contact, self.covered,
                               self.coverage_share)

    def set_pose(self, position_ned: tuple[float, float, float], yaw: float) -> None:
        """Place the vehicle (datasets, tests): at rest, kinematics updated."""
        with self.lock:
            self.vehicle.reset(position_ned, yaw)

    def yaw(self) -> float:
        return frames.euler_from_quat(self.vehicle.state().orientation)[2]

    def close(self) -> None:
        if self._seg_pool is not None:
            if self._seg_camera is not None:  # its GL context is its thread's
                self._seg_pool.submit(self._seg_camera.close).result()
                self._seg_camera = None
            self._seg_pool.shutdown(wait=True)
            self._seg_pool = None
        if self.camera is not None:
            self.camera.close()
        if self._label_camera is not None:
            self._label_camera.close()
