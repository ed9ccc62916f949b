"""Ground truth: per-frame BEV labels two independent ways, their agreement, true world maps, and SimTruth.

Labels live on bus/bev_grid.py's grid in the `bev` frame (camera position, camera heading, horizontal).
A cell is *observed* when a visible surface point (seabed, structure or target) of the world lies in it; it is
*structure* / *target* when such a visible point belongs to that class.

- From the renders: every depth pixel is lifted to 3-D with the intrinsics and the camera pose, classified by
  the segmentation render; each pixel also covers the surface between it and its same-class neighbours
  (its footprint), sampled at quarter steps, so far cells are not missed between pixel rows.
- From the geometry: aim points on the analytic top surface of every cell (2×2 per cell: seabed, target tops,
  structure tops) and points every 4 cm on each structure's surface are tested by MuJoCo ray casting
  (mj_multiRay) from the camera. A top-surface aim is seen if the first hit lies in its cell; a structure
  surface point if the ray reaches it and meets the surface less edge-on than GRAZING_COS; points outside the
  camera frustum are not seen. Classes come from the hit geom, never from the renders.
"""

from __future__ import annotations

import math

import numpy as np

from bus import frames, messages
from bus.bev_grid import DEFAULT_GRID, FIELDS, BevGrid
from sim_shim.mj import mujoco
from sim_shim.vehicle_mujoco import mj_to_ned, ned_to_mj
from sim_shim.worlds.mjcf import SEG_SEABED, SEG_STRUCTURE, SEG_TARGET, seg_class_of_name
from sim_shim.worlds.model import World
from sim_shim.worlds.surface import world_points

SURFACE_SPACING_M = 0.04  # structure surface sampling for the geometry labels
SURFACE_TOL_M = 0.01
TARGET_SUB = 4  # top-surface samples per cell side near targets (2 elsewhere)
GRAZING_COS = 0.2  # a surface seen this edge-on covers no pixel: not seen (silhouette slivers)


def camera_pose(model: mujoco.MjModel, data: mujoco.MjData, cam_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(camera position NED, rotation optical→NED 3×3) from MuJoCo's camera frame."""
    pos = mj_to_ned(data.cam_xpos[cam_id])
    r_mj = data.cam_xmat[cam_id].reshape(3, 3)  # columns: camera x (right), y (up), -z (back) in NWU
    flip = np.diag([1.0, -1.0, -1.0])
    # optical axes: x right = cam x, y down = -cam y, z forward = -cam z; then NWU → NED
    r = flip @ r_mj @ np.diag([1.0, -1.0, -1.0])
    return pos, r


def _yaw_of(r_opt_to_ned: np.ndarray) -> float:
    fwd = r_opt_to_ned[:, 2]
    return math.atan2(fwd[1], fwd[0])


def _mark(grid: BevGrid, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    out = np.zeros(grid.shape, np.uint8)
    row, col, ok = grid.cell_of(x, y)
    out[row[ok], col[ok]] = 1
    return out


def labels_from_renders(depth: np.ndarray, seg: np.ndarray, fx: float, fy: float, cx: float, cy: float,
                        cam_pos: np.ndarray, r_opt: np.ndarray, grid: BevGrid = DEFAULT_GRID) -> dict[str, np.ndarray]:
    h, w = depth.shape
    u = np.arange(w) + 0.5
    v = np.arange(h) + 0.5
    uu, vv = np.meshgrid(u, v)
    z = np.where(np.isfinite(depth), depth, np.nan)
    pts = np.stack([(uu - cx) / fx * z, (vv - cy) / fy * z, z], axis=-1) @ r_opt.T + cam_pos  # NED
    cls = np.where(np.isfinite(depth), seg, 0)
    samples = [(pts.reshape(-1, 3), cls.reshape(-1))]
    for axis in (0, 1):  # footprints: between neighbours on the same surface
        a = pts[:-1] if axis == 0 else pts[:, :-1]
        b = pts[1:] if axis == 0 else pts[:, 1:]
        ca = cls[:-1] if axis == 0 else cls[:, :-1]
        cb = cls[1:] if axis == 0 else cls[:, 1:]
        za = z[:-1] if axis == 0 else z[:, :-1]
        zb = z[1:] if axis == 0 else z[:, 1:]
        same = (ca == cb) & (ca > 0) & (np.abs(za - zb) < 0.08 * np.fmin(za, zb) + 0.03)
        for t in (0.25, 0.5, 0.75):
            p = a[same] * (1 - t) + b[same] * t
            samples.append((p, ca[same]))
    p = np.concatenate([s[0] for s in samples])
    c = np.concatenate([s[1] for s in samples])
    good = c > 0
    p, c = p[good], c[good]
    yaw = _yaw_of(r_opt)
    x, y = frames.world_to_bev(p[:, 0], p[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
    return {
        "structure": _mark(grid, x[c == SEG_STRUCTURE], y[c == SEG_STRUCTURE]),
        "target": _mark(grid, x[c == SEG_TARGET], y[c == SEG_TARGET]),
        "observability": _mark(grid, x, y),
    }


class GeometryLabeler:
    """Labels from the world geometry with visibility ray casting (independent of the renderer)."""

    def __init__(self, world: World, model: mujoco.MjModel, grid: BevGrid = DEFAULT_GRID, sub: int = 2):
        self.world, self.model, self.grid, self.sub = world, model, grid, sub
        self.geom_class = np.array([seg_class_of_name(model.geom(i).name) for i in range(model.ngeom)], np.int64)
        self.rov_body = model.body("rov").id
        # structure surfaces, sampled once: (N, 3) NED points
        self.all_parts = [p for s in world.structures for p in s.parts] + [p for t in world.targets for p in t.parts]
        pts = [world_points(p, SURFACE_SPACING_M) for s in world.structures for p in s.parts]
        self.struct_pts = np.concatenate(pts) if pts else np.zeros((0, 3))
        self.group = np.array([1, 1, 1, 0, 1, 1], np.uint8)  # group 3 is the vehicle

    def target_zone(self, n: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Samples whose cell may overlap a target cluster (decided per cell centre)."""
        g = self.grid
        cn = (np.floor(n / g.cell_m) + 0.5) * g.cell_m  # not grid-aligned, only a generous neighbourhood test
        ce = (np.floor(e / g.cell_m) + 0.5) * g.cell_m
        zone = np.zeros(n.shape, bool)
        for t in self.world.targets:
            zone |= np.hypot(cn - t.position[0], ce - t.position[1]) <= t.radius_m + 2 * g.cell_m
        return zone

    def _cell_samples(self, cam_pos: np.ndarray, yaw: float, k: int, keep) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
        """World (n, e) of k×k samples per grid cell; with keep, only the samples keep(n, e) selects."""
        g = self.grid
        off = (np.arange(k) + 0.5) / k * g.cell_m
        xs = (np.arange(g.rows)[:, None] * g.cell_m + off[None, :]).ravel()
        ys = (-g.y_half_m + np.arange(g.cols)[:, None] * g.cell_m + off[None, :]).ravel()
        bx, by = np.meshgrid(xs, ys, indexing="ij")
        n, e = frames.bev_to_world(bx.ravel(), by.ravel(), float(cam_pos[0]), float(cam_pos[1]), yaw)
        if keep is not None:
            m = keep(n, e)
            n, e = n[m], e[m]
        return n, e

    def labels(self, data: mujoco.MjData, cam_pos: np.ndarray, r_opt: np.ndarray, fx: float, fy: float,
               width: int, height: int) -> dict[str, np.ndarray]:
        g = self.grid
        yaw = _yaw_of(r_opt)
        n, e = self._cell_samples(cam_pos, yaw, self.sub, None)
        if self.world.targets:  # finer near targets: small flat patches whose edges cut through cells
            n2, e2 = self._cell_samples(cam_pos, yaw, TARGET_SUB, self.target_zone)
            coarse = ~self.target_zone(n, e)
            n, e = np.concatenate([n[coarse], n2]), np.concatenate([e[coarse], e2])
        d = self.world.seabed.depth_at(n, e)
        for p in self.all_parts:  # the analytic top surface: seabed, targets and structures, the highest
            d = np.minimum(d, p.top_at(n, e))
        aims = [np.stack([n, e, d], axis=-1)]
        kinds = [np.zeros(len(n), np.int8)]  # 0 surface aim, 1 structure column aim
        sx, sy = frames.world_to_bev(self.struct_pts[:, 0], self.struct_pts[:, 1], float(cam_pos[0]),
                                     float(cam_pos[1]), yaw)
        near = (sx > -g.cell_m) & (sx < g.x_max_m + g.cell_m) & (np.abs(sy) < g.y_half_m + g.cell_m)
        aims.append(self.struct_pts[near])
        kinds.append(np.ones(int(near.sum()), np.int8))
        aim = np.concatenate(aims)
        kind = np.concatenate(kinds)
        rel = aim - cam_pos
        # frustum: project into the image
        opt = rel @ r_opt  # NED → optical
        zc = opt[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = opt[:, 0] / zc * fx + width / 2
            v = opt[:, 1] / zc * fy + height / 2
        in_view = (zc > 0.05) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        aim, kind, rel = aim[in_view], kind[in_view], rel[in_view]
        dist_aim = np.linalg.norm(rel, axis=1)
        vec = ned_to_mj(rel / dist_aim[:, None])
        nray = len(vec)
        geomid = np.full(nray, -1, np.int32)
        dist = np.full(nray, -1.0)
        normal = np.zeros(3 * nray)
        if nray:
            mujoco.mj_multiRay(self.model, data, ned_to_mj(cam_pos), np.ascontiguousarray(vec.ravel()), self.group, 1,
                               self.rov_body, geomid, dist, normal, nray, 60.0)
        facing = np.abs(np.einsum("ij,ij->i", normal.reshape(-1, 3), vec)) >= GRAZING_COS
        hit = geomid >= 0
        cls = np.where(hit, self.geom_class[np.clip(geomid, 0, None)], 0)
        hitp = cam_pos + rel / dist_aim[:, None] * np.where(hit, dist, 0)[:, None]
        hx, hy = frames.world_to_bev(hitp[:, 0], hitp[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
        ax, ay = frames.world_to_bev(aim[:, 0], aim[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
        hr, hc, hok = g.cell_of(hx, hy)
        ar, ac, aok = g.cell_of(ax, ay)
        # a top-surface aim is seen when the first hit lies in the aimed cell; a structure surface point when the
        # ray reaches it (nothing nearer than it by more than the tolerance)
        top_vis = (kind == 0) & hit & (cls > 0) & hok & aok & (hr == ar) & (hc == ac)
        surf_vis = (kind == 1) & hit & (cls == SEG_STRUCTURE) & (dist >= dist_aim - SURFACE_TOL_M) & facing
        vis = top_vis | surf_vis
        sx, sy = ax[vis], ay[vis]
        vc = cls[vis]
        return {
            "structure": _mark(g, sx[vc == SEG_STRUCTURE], sy[vc == SEG_STRUCTURE]),
            "target": _mark(g, sx[vc == SEG_TARGET], sy[vc == SEG_TARGET]),
            "observability": _mark(g, sx, sy),
        }


def iou(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    """(intersection, union) cell counts."""
    a, b = a.astype(bool), b.astype(bool)
    return int((a & b).sum()), int((a | b).sum())


def agreement(pairs: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]]) -> dict[str, float]:
    """IoU per field over many frames (summed intersections over summed unions); 1.0 for an empty field."""
    out = {}
    for f in FIELDS:
        inter = union = 0
        for a, b in pairs:
            i, u = iou(a[f], b[f])
            inter, union = inter + i, union + u
        out[f] = inter / union if union else 1.0
    return out


def world_maps(world: World, cell_m: float = 0.1) -> dict[str, np.ndarray]:
    """True world maps on a north × east grid over the world's seabed, origin (seabed.n0, seabed.e0):
    structure footprints, target footprints and the observable (navigable) area."""
    sb = world.seabed
    nrow = int(math.ceil((sb.n1 - sb.n0) / cell_m))
    ncol = int(math.ceil((sb.e1 - sb.e0) / cell_m))
    n = sb.n0 + (np.arange(nrow) + 0.5) * cell_m
    e = sb.e0 + (np.arange(ncol) + 0.5) * cell_m
    nn, ee = np.meshgrid(n, e, indexing="ij")
    structure = np.zeros(nn.shape, bool)
    for s in world.structures:
        for p in s.parts:
            structure |= _footprint(p, nn, ee)
    target = np.zeros(nn.shape, bool)
    for t in world.targets:
        target |= np.hypot(nn - t.position[0], ee - t.position[1]) <= t.radius_m
    b = world.bounds
    inside = (nn >= b[0]) & (nn <= b[1]) & (ee >= b[2]) & (ee <= b[3])
    if world.kind == "pool":
        inside &= np.hypot(nn, ee) <= max(abs(b[0]), abs(b[1])) + 0.4
    return {"structure": structure.astype(np.uint8), "target": target.astype(np.uint8),
            "observability": (inside & ~structure).astype(np.uint8)}


def _footprint(p, nn: np.ndarray, ee: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    dn, de = nn - p.center[0], ee - p.center[1]
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    lx, ly = c * dn + s * de, -s * dn + c * de
    if p.shape == "ellipsoid":
        return (lx / p.size[0]) ** 2 + (ly / p.size[1]) ** 2 <= 1
    if p.shape == "box":
        return (np.abs(lx) <= p.size[0]) & (np.abs(ly) <= p.size[1])
    return np.hypot(dn, de) <= p.size[0]


def _floats(v) -> tuple:  # type: ignore[no-untyped-def]
    return tuple(float(x) for x in v)


def sim_truth(stamp_ns: int, world: World, state, collisions: int, in_contact: bool,  # type: ignore[no-untyped-def]
              covered: set[int]) -> messages.SimTruth:
    return messages.SimTruth(
        stamp_ns=stamp_ns, world_id=world.id, position=_floats(state.position_ned),
        orientation=_floats(state.orientation), velocity=_floats(state.velocity_ned), collisions=collisions,
        in_contact=in_contact,
        targets=[messages.TargetTruth(id=t.id, position=_floats(t.position), radius_m=float(t.radius_m),
                                      covered=t.id in covered)
                 for t in world.targets],
    )


__all__ = ["GeometryLabeler", "agreement", "camera_pose", "labels_from_renders", "sim_truth", "world_maps",
           "SEG_SEABED"]
