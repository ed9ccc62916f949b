"""Target coverage that means *seen*: the share of each target cluster's top area that has appeared in the camera.

Each target cluster's bed top is sampled once per world (`sample_tops`): a horizontal grid of
SAMPLE_SPACING_M (finer for small clusters, at least ~8 samples across) over the cluster's footprint, keeping
the points where some part of that cluster has a top surface above the seabed, at the highest (smallest depth)
top over the cluster's parts; each sample stands for its horizontal area (spacing²).

Per camera frame (`CoverageTracker.update`) a sample not seen before is *seen* when

- it projects inside the image (pinhole with the simulator's intrinsics, principal point at the image centre,
  in front of the camera),
- it lies in the BEV's footprint in the camera's level frame (`bus.frames.world_to_bev` with the camera's
  yaw): forward 0..DEFAULT_GRID.x_max_m (6.4 m), lateral |y| <= DEFAULT_GRID.y_half_m (3.2 m), and
- the first hit of a ray from the camera towards it (one batched `mj_multiRay`, the vehicle excluded) is a geom
  of that same target cluster, within HIT_TOL_M of the sample along the ray.

Seen samples accumulate over frames (a union, never reset). A cluster's seen share is the area of its seen
samples over its total top area; it counts as covered once the share reaches COVERED_SHARE. Clusters whose
footprint cannot reach the BEV rectangle, and samples already seen, cast no rays.
"""

from __future__ import annotations

import math

import numpy as np

from bus import frames
from bus.bev_grid import DEFAULT_GRID, BevGrid
from sim_shim.mujoco_gl import mujoco
from sim_shim.truth import _yaw_of
from sim_shim.vehicle_mujoco import ned_to_mj
from sim_shim.worlds.model import Target, World

COVERED_SHARE = 0.5  # a cluster is covered once this share of its top area has been seen
SAMPLE_SPACING_M = 0.05  # the top-area sampling grid (finer for small clusters, see sample_spacing)
MIN_SAMPLES_ACROSS = 8  # a cluster's footprint is at least this many samples across
HIT_TOL_M = 0.03  # a sample is seen when the first hit along its ray is this close to it
RAY_GROUPS = np.array([1, 1, 1, 0, 1, 1], np.uint8)  # MuJoCo geom group 3 is the vehicle


def _reach_m(t: Target) -> float:
    """Horizontal radius around the cluster's position that holds every part's footprint."""
    r = max((math.hypot(p.center[0] - t.position[0], p.center[1] - t.position[1]) + p.footprint_radius()
             for p in t.parts), default=0.0)
    return max(r, float(t.radius_m))


def sample_spacing(t: Target) -> float:
    return min(SAMPLE_SPACING_M, 2 * _reach_m(t) / MIN_SAMPLES_ACROSS)


def sample_tops(world: World, t: Target) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) NED points on the top surface of cluster t (the highest of its parts, where it lies above the
    seabed) on a horizontal grid, and the horizontal area (m²) each stands for."""
    reach, s = _reach_m(t), sample_spacing(t)
    k = int(math.ceil(reach / s))
    off = (np.arange(-k, k) + 0.5) * s
    n, e = np.meshgrid(t.position[0] + off, t.position[1] + off, indexing="ij")
    n, e = n.ravel(), e.ravel()
    top = np.full(n.shape, np.inf)
    for p in t.parts:
        top = np.minimum(top, p.top_at(n, e))
    keep = np.isfinite(top)
    keep[keep] = top[keep] < world.seabed.depth_at(n[keep], e[keep])  # a part's top buried in the seabed is no top
    pts = np.stack([n[keep], e[keep], top[keep]], axis=-1)
    return pts, np.full(len(pts), s * s)


def target_of_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Per MuJoCo geom: the id of the target cluster it belongs to (geom names `target<id>_<k>`), else -1."""
    out = np.full(model.ngeom, -1, np.int64)
    for i in range(model.ngeom):
        name = model.geom(i).name
        if name.startswith("target"):
            head = name[len("target"):].split("_", 1)[0]
            if head.isdigit():
                out[i] = int(head)
    return out


class CoverageTracker:
    """Accumulated seen top area per target cluster, and the covered set derived from it (module docstring)."""

    def __init__(self, world: World, model: mujoco.MjModel, grid: BevGrid = DEFAULT_GRID,
                 covered_share: float = COVERED_SHARE):
        self.world, self.model, self.grid, self.covered_share = world, model, grid, covered_share
        self.ids = [t.id for t in world.targets]
        samples = [sample_tops(world, t) for t in world.targets]
        self.pts = np.concatenate([p for p, _w in samples]) if samples else np.zeros((0, 3))
        self.w = np.concatenate([w for _p, w in samples]) if samples else np.zeros(0)
        self.owner = (np.concatenate([np.full(len(w), i) for i, (_p, w) in enumerate(samples)]) if samples
                      else np.zeros(0, np.int64))
        self.owner_id = np.array(self.ids, np.int64)[self.owner] if samples else np.zeros(0, np.int64)
        self.total_m2 = np.array([float(w.sum()) for _p, w in samples])
        self.centre = np.array([t.position for t in world.targets], float).reshape(-1, 2)
        self.reach = np.array([_reach_m(t) for t in world.targets], float)
        self.geom_target = target_of_geoms(model)
        self.seen = np.zeros(len(self.w), bool)
        self.seen_m2 = np.zeros(len(self.ids))
        self.share: dict[int, float] = {i: 0.0 for i in self.ids}
        self.ever_in_view: set[int] = set()
        self.covered: set[int] = set()
        self.last_rays = 0  # rays cast by the last update (for cost measurements)

    def reset(self) -> None:
        """Nothing seen yet; the containers (share, ever_in_view, covered) are cleared in place."""
        self.seen[:] = False
        self.seen_m2[:] = 0.0
        self.share.update(dict.fromkeys(self.ids, 0.0))
        self.ever_in_view.clear()
        self.covered.clear()
        self.last_rays = 0

    def candidates(self, cam_pos: np.ndarray, yaw: float) -> np.ndarray:
        """Per cluster: its footprint can reach the BEV rectangle, and some of its top is still unseen."""
        g = self.grid
        x, y = frames.world_to_bev(self.centre[:, 0], self.centre[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
        near = (x > -self.reach) & (x < g.x_max_m + self.reach) & (np.abs(y) < g.y_half_m + self.reach)
        return near & (self.seen_m2 < self.total_m2 - 1e-12)

    def update(self, data: mujoco.MjData, cam_pos: np.ndarray, r_opt: np.ndarray, fx: float, fy: float,
               width: int, height: int, body_exclude: int = -1) -> None:
        """One camera frame: mark the samples it sees, then update shares, ever-in-view and covered."""
        self.last_rays = 0
        if not len(self.w):
            return
        g = self.grid
        yaw = _yaw_of(r_opt)
        cand = self.candidates(cam_pos, yaw)
        if not cand.any():
            return
        idx = np.flatnonzero(cand[self.owner] & ~self.seen)
        p = self.pts[idx]
        x, y = frames.world_to_bev(p[:, 0], p[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
        rel = p - cam_pos
        opt = rel @ r_opt  # NED → optical
        zc = opt[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = opt[:, 0] / zc * fx + width / 2
            v = opt[:, 1] / zc * fy + height / 2
        ok = ((x >= 0) & (x <= g.x_max_m) & (np.abs(y) <= g.y_half_m)
              & (zc > 0.05) & (u >= 0) & (u < width) & (v >= 0) & (v < height))
        idx, rel = idx[ok], rel[ok]
        nray = len(idx)
        self.last_rays = nray
        if not nray:
            return
        dist_aim = np.linalg.norm(rel, axis=1)
        vec = np.ascontiguousarray(ned_to_mj(rel / dist_aim[:, None]).ravel())
        geomid = np.full(nray, -1, np.int32)
        dist = np.full(nray, -1.0)
        mujoco.mj_multiRay(self.model, data, ned_to_mj(cam_pos), vec, RAY_GROUPS, 1, body_exclude, geomid, dist,
                           None, nray, float(dist_aim.max()) + 1.0)
        hit_target = np.where(geomid >= 0, self.geom_target[np.clip(geomid, 0, None)], -1)
        vis = (hit_target == self.owner_id[idx]) & (np.abs(dist - dist_aim) <= HIT_TOL_M)
        new = idx[vis]
        if not len(new):
            return
        self.seen[new] = True
        touched = np.unique(self.owner[new])
        self.seen_m2[touched] = np.bincount(self.owner[self.seen], weights=self.w[self.seen],
                                            minlength=len(self.ids))[touched]
        for i in touched:
            tid = self.ids[i]
            self.ever_in_view.add(tid)
            self.share[tid] = float(min(1.0, self.seen_m2[i] / self.total_m2[i]))
            if self.share[tid] >= self.covered_share - 1e-9:
                self.covered.add(tid)
