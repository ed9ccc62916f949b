"""Ground truth: per-frame BEV labels two independent ways, their agreement, true world maps, and SimTruth.

Labels live on bus/bev_grid.py's grid in the `bev` frame (camera position, camera heading, horizontal). Both
methods measure the visible *apparent* area per cell and class (the surface area seen, times the cosine of
its incidence: what the camera's pixels cover, across the line of sight); one rule (`threshold`: area >
MIN_AREA_M2) then labels a cell *structure* / *target* (visible area of that class) and *observed* (of any
surface). Apparent area needs no surface normal in the render, and it makes an edge-on surface count
(almost) nothing in both methods without a cut-off.

- From the renders (`render_areas`): every depth pixel is lifted to 3-D with the intrinsics and the camera pose,
  classified by the segmentation render, and covers (z/fx)(z/fy)·cos θ, spread over RENDER_SUB² sub-pixel
  samples laid on the local surface (image-space derivatives from same-surface neighbours).
- From the geometry (`GeometryLabeler.areas`): aim points on the analytic top surface of every cell (2×2 per
  cell, 4×4 near targets: seabed, target tops, structure tops) and points every 2.5 cm on each structure's and
  target's surface, each standing for its share of the surface's area, are tested by MuJoCo ray casting
  (mj_multiRay) from the camera. A top-surface aim is seen if the first hit lies in its cell; a surface point
  if the first hit is the point itself. Incidence from the hit normal MuJoCo returns; points outside the camera
  frustum are not seen. Classes come from the hit geom, never from the renders.
"""

from __future__ import annotations

import math

import numpy as np

from bus import frames, messages
from bus.bev_grid import DEFAULT_GRID, FIELDS, BevGrid
from sim_shim.mujoco_gl import mujoco
from sim_shim.vehicle_mujoco import mj_to_ned, ned_to_mj
from sim_shim.worlds.mjcf import SEG_SEABED, SEG_STRUCTURE, SEG_TARGET, seg_class_of_name
from sim_shim.worlds.model import World
from sim_shim.worlds.surface import world_samples

SURFACE_SPACING_M = 0.025  # structure and target surface sampling for the geometry labels
SURFACE_TOL_M = 0.01  # a surface point is seen when the first hit is this close to it
TARGET_SUB = 4  # top-surface samples per cell side near targets (2 elsewhere)
MIN_AREA_M2 = 0.0005  # a cell is labelled when its visible area of the field exceeds this (5 % of a cell)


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


def _area(grid: BevGrid, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Summed sample areas (m²) per cell of the samples at bev (x, y)."""
    row, col, ok = grid.cell_of(x, y)
    n = grid.rows * grid.cols
    return np.bincount(row[ok] * grid.cols + col[ok], weights=w[ok], minlength=n).reshape(grid.shape)


def _areas(grid: BevGrid, x: np.ndarray, y: np.ndarray, cls: np.ndarray, w: np.ndarray) -> dict[str, np.ndarray]:
    """Visible surface area per cell: of structure, of target, of any surface (observability)."""
    return {"structure": _area(grid, x[cls == SEG_STRUCTURE], y[cls == SEG_STRUCTURE], w[cls == SEG_STRUCTURE]),
            "target": _area(grid, x[cls == SEG_TARGET], y[cls == SEG_TARGET], w[cls == SEG_TARGET]),
            "observability": _area(grid, x, y, w)}


def threshold(areas: dict[str, np.ndarray], min_area_m2: float | None = None) -> dict[str, np.ndarray]:
    """Labels from visible areas: a cell is set when its visible area of the field passes min_area_m2 (the same
    rule for both methods); None: MIN_AREA_M2."""
    a = MIN_AREA_M2 if min_area_m2 is None else min_area_m2
    return {f: (v > a).astype(np.uint8) for f, v in areas.items()}


RENDER_SUB = 3  # sub-pixel samples per pixel side in the render-based labels


def render_areas(depth: np.ndarray, seg: np.ndarray, fx: float, fy: float, cx: float, cy: float,
                 cam_pos: np.ndarray, r_opt: np.ndarray, grid: BevGrid = DEFAULT_GRID) -> dict[str, np.ndarray]:
    """Visible (apparent) area per cell and field from the depth and segmentation renders alone.

    Each pixel covers (z/fx)(z/fy)·cos θ across its line of sight (θ the ray's off-axis angle). That area is
    spread over RENDER_SUB² samples on the pixel's own footprint, placed on the local surface: the pixel's
    3-D point plus sub-pixel offsets along the surface's image-space derivatives, taken from the neighbours on
    the same surface (central where both sides are, one-sided where one is) or, with none, across the line of
    sight at the pixel's own depth."""
    h, w = depth.shape
    uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = np.where(np.isfinite(depth), depth, np.nan)
    ray = np.stack([(uu - cx) / fx, (vv - cy) / fy, np.ones_like(uu)], axis=-1)
    pts = (ray * z[..., None]) @ r_opt.T + cam_pos  # NED
    cls = np.where(np.isfinite(depth), seg, 0)
    area = np.where(np.isfinite(z), z, 0.0) ** 2 / (fx * fy) / np.linalg.norm(ray, axis=-1)
    derivs = []
    for axis, f in ((1, fx), (0, fy)):  # d/du (along columns), d/dv (along rows)
        nxt = np.roll(pts, -1, axis=axis) - pts
        prv = pts - np.roll(pts, 1, axis=axis)
        zn, zp = np.roll(z, -1, axis=axis), np.roll(z, 1, axis=axis)
        cn, cp = np.roll(cls, -1, axis=axis), np.roll(cls, 1, axis=axis)
        ok_n = (cn == cls) & (cls > 0) & (np.abs(zn - z) < 0.08 * np.fmin(zn, z) + 0.03)
        ok_p = (cp == cls) & (cls > 0) & (np.abs(zp - z) < 0.08 * np.fmin(zp, z) + 0.03)
        if axis == 1:
            ok_n[:, -1], ok_p[:, 0] = False, False
        else:
            ok_n[-1], ok_p[0] = False, False
        step = np.zeros(3)
        step[1 if axis == 0 else 0] = 1.0 / f
        flat = (np.where(np.isfinite(z), z, 0.0)[..., None] * step) @ r_opt.T  # one pixel across the ray
        both = ok_n & ok_p
        d = np.where(both[..., None], (nxt + prv) / 2,
                     np.where(ok_n[..., None], nxt, np.where(ok_p[..., None], prv, flat)))
        derivs.append(d)
    du, dv = derivs
    fin = np.isfinite(z) & (cls > 0)
    p0, c0, a0, du0, dv0 = pts[fin], cls[fin], area[fin] / RENDER_SUB**2, du[fin], dv[fin]
    offs = (np.arange(RENDER_SUB) + 0.5) / RENDER_SUB - 0.5
    p = np.concatenate([p0 + a * du0 + b * dv0 for a in offs for b in offs])
    c = np.tile(c0, RENDER_SUB**2)
    wt = np.tile(a0, RENDER_SUB**2)
    yaw = _yaw_of(r_opt)
    x, y = frames.world_to_bev(p[:, 0], p[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
    return _areas(grid, x, y, c, wt)


def labels_from_renders(depth: np.ndarray, seg: np.ndarray, fx: float, fy: float, cx: float, cy: float,
                        cam_pos: np.ndarray, r_opt: np.ndarray, grid: BevGrid = DEFAULT_GRID,
                        min_area_m2: float | None = None) -> dict[str, np.ndarray]:
    return threshold(render_areas(depth, seg, fx, fy, cx, cy, cam_pos, r_opt, grid), min_area_m2)


class GeometryLabeler:
    """Labels from the world geometry with visibility ray casting (independent of the renderer)."""

    def __init__(self, world: World, model: mujoco.MjModel, grid: BevGrid = DEFAULT_GRID, sub: int = 2):
        self.world, self.model, self.grid, self.sub = world, model, grid, sub
        self.geom_class = np.array([seg_class_of_name(model.geom(i).name) for i in range(model.ngeom)], np.int64)
        self.rov_body = model.body("rov").id
        # structure surfaces, sampled once: (N, 3) NED points
        self.all_parts = [p for s in world.structures for p in s.parts] + [p for t in world.targets for p in t.parts]
        # every structure's and target's surface, sampled once: (N, 3) NED points, the area each stands for
        # and its class
        samples = [(world_samples(p, SURFACE_SPACING_M), SEG_STRUCTURE) for s in world.structures for p in s.parts]
        samples += [(world_samples(p, SURFACE_SPACING_M), SEG_TARGET) for t in world.targets for p in t.parts]
        self.struct_pts = np.concatenate([s[0][0] for s in samples]) if samples else np.zeros((0, 3))
        self.struct_w = np.concatenate([s[0][1] for s in samples]) if samples else np.zeros(0)
        self.struct_cls = (np.concatenate([np.full(len(s[0][1]), s[1]) for s in samples]) if samples
                           else np.zeros(0, int))
        self.group = np.array([1, 1, 1, 0, 1, 1], np.uint8)  # group 3 is the vehicle
        self._bev_samples: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # k → bev (x, y) of k×k samples a cell

    def target_zone(self, n: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Samples whose cell may overlap a target cluster (decided per cell centre)."""
        g = self.grid
        cn = (np.floor(n / g.cell_m) + 0.5) * g.cell_m  # not grid-aligned, only a generous neighbourhood test
        ce = (np.floor(e / g.cell_m) + 0.5) * g.cell_m
        zone = np.zeros(n.shape, bool)
        for t in self.world.targets:
            reach = t.radius_m + 2 * g.cell_m
            # hypot(a, b) >= max(|a|, |b|) (hypot is faithfully rounded), so only the samples in the cluster's
            # bounding square can pass: the same test, with hypot on those alone
            dn, de = cn - t.position[0], ce - t.position[1]
            box = np.flatnonzero((np.abs(dn) <= reach) & (np.abs(de) <= reach))
            zone[box[np.hypot(dn[box], de[box]) <= reach]] = True
        return zone

    def _cell_samples(self, cam_pos: np.ndarray, yaw: float, k: int, keep) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
        """World (n, e) of k×k samples per grid cell; with keep, only the samples keep(n, e) selects."""
        grid = self._bev_samples.get(k)
        if grid is None:  # the samples' places in the bev frame: the same for every frame
            g = self.grid
            off = (np.arange(k) + 0.5) / k * g.cell_m
            xs = (np.arange(g.rows)[:, None] * g.cell_m + off[None, :]).ravel()
            ys = (-g.y_half_m + np.arange(g.cols)[:, None] * g.cell_m + off[None, :]).ravel()
            bx, by = np.meshgrid(xs, ys, indexing="ij")
            grid = self._bev_samples[k] = (bx.ravel(), by.ravel())
        n, e = frames.bev_to_world(grid[0], grid[1], float(cam_pos[0]), float(cam_pos[1]), yaw)
        if keep is not None:
            m = keep(n, e)
            n, e = n[m], e[m]
        return n, e

    def labels(self, data: mujoco.MjData, cam_pos: np.ndarray, r_opt: np.ndarray, fx: float, fy: float,
               width: int, height: int, min_area_m2: float | None = None) -> dict[str, np.ndarray]:
        return threshold(self.areas(data, cam_pos, r_opt, fx, fy, width, height), min_area_m2)

    def areas(self, data: mujoco.MjData, cam_pos: np.ndarray, r_opt: np.ndarray, fx: float, fy: float,
              width: int, height: int) -> dict[str, np.ndarray]:
        """Visible surface area per cell and field from the world geometry and ray casting alone."""
        g = self.grid
        yaw = _yaw_of(r_opt)
        n, e = self._cell_samples(cam_pos, yaw, self.sub, None)
        if self.world.targets:  # finer near targets: small flat patches whose edges cut through cells
            n2, e2 = self._cell_samples(cam_pos, yaw, TARGET_SUB, self.target_zone)
            coarse = ~self.target_zone(n, e)
            n, e = np.concatenate([n[coarse], n2]), np.concatenate([e[coarse], e2])
            top_w = np.concatenate([np.full(int(coarse.sum()), (g.cell_m / self.sub) ** 2),
                                    np.full(len(n2), (g.cell_m / TARGET_SUB) ** 2)])
        else:
            top_w = np.full(len(n), (g.cell_m / self.sub) ** 2)
        d = self.world.seabed.depth_at(n, e)
        for p in self.all_parts:  # the analytic top surface: seabed, targets and structures, the highest
            d = np.minimum(d, p.top_at(n, e))
        aims = [np.stack([n, e, d], axis=-1)]
        kinds = [np.zeros(len(n), np.int8)]  # 0 top-surface aim, 1 structure or target surface point
        sx, sy = frames.world_to_bev(self.struct_pts[:, 0], self.struct_pts[:, 1], float(cam_pos[0]),
                                     float(cam_pos[1]), yaw)
        near = (sx > -g.cell_m) & (sx < g.x_max_m + g.cell_m) & (np.abs(sy) < g.y_half_m + g.cell_m)
        aims.append(self.struct_pts[near])
        kinds.append(np.ones(int(near.sum()), np.int8))
        aim = np.concatenate(aims)
        kind = np.concatenate(kinds)
        weight = np.concatenate([top_w, self.struct_w[near]])
        pcls = np.concatenate([np.zeros(len(n), np.int64), self.struct_cls[near]])  # a surface point's own class
        rel = aim - cam_pos
        # frustum: project into the image
        opt = rel @ r_opt  # NED → optical
        zc = opt[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = opt[:, 0] / zc * fx + width / 2
            v = opt[:, 1] / zc * fy + height / 2
        in_view = (zc > 0.05) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        aim, kind, rel, weight, pcls = aim[in_view], kind[in_view], rel[in_view], weight[in_view], pcls[in_view]
        dist_aim = np.linalg.norm(rel, axis=1)
        vec = ned_to_mj(rel / dist_aim[:, None])
        nray = len(vec)
        geomid = np.full(nray, -1, np.int32)
        dist = np.full(nray, -1.0)
        normal = np.zeros(3 * nray)
        if nray:
            mujoco.mj_multiRay(self.model, data, ned_to_mj(cam_pos), np.ascontiguousarray(vec.ravel()), self.group, 1,
                               self.rov_body, geomid, dist, normal, nray, 60.0)
        nrm = normal.reshape(-1, 3)
        cos_i = np.abs(np.einsum("ij,ij->i", nrm, vec))  # the hit surface against the line of sight
        hit = geomid >= 0
        cls = np.where(hit, self.geom_class[np.clip(geomid, 0, None)], 0)
        hitp = cam_pos + rel / dist_aim[:, None] * np.where(hit, dist, 0)[:, None]
        hx, hy = frames.world_to_bev(hitp[:, 0], hitp[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
        ax, ay = frames.world_to_bev(aim[:, 0], aim[:, 1], float(cam_pos[0]), float(cam_pos[1]), yaw)
        hr, hc, hok = g.cell_of(hx, hy)
        ar, ac, aok = g.cell_of(ax, ay)
        # a top-surface aim is seen when the first hit lies in the aimed cell; a surface point when the first hit
        # is the point itself (within the tolerance) on a part of its own class: a ray that grazes past its part
        # and ends on something behind it has not seen it
        top_vis = (kind == 0) & hit & (cls > 0) & hok & aok & (hr == ar) & (hc == ac)
        surf_vis = (kind == 1) & hit & (cls == pcls) & (np.abs(dist - dist_aim) <= SURFACE_TOL_M)
        vis = top_vis | surf_vis
        # apparent area, as the render measures it: a top aim stands for its share of the cell's horizontal
        # area, i.e. 1/|n_z| of surface, a structure point for its share of the surface; either times cos i
        weight = weight * cos_i / np.where(kind == 0, np.maximum(np.abs(nrm[:, 2]), 0.05), 1.0)
        out = _areas(g, ax[vis], ay[vis], cls[vis], weight[vis])
        # structure and target areas from their surface points alone (top aims on them would count them twice)
        for field, c in (("structure", SEG_STRUCTURE), ("target", SEG_TARGET)):
            sv = surf_vis & (pcls == c)
            out[field] = _area(g, ax[sv], ay[sv], weight[sv])
        return out


class ViewLabeler(GeometryLabeler):
    """GeometryLabeler's labels, bit for bit, made cheaper for labelling one camera view at a time (the truth
    front end, `[sim].truth_bev`): per frame only the parts and target clusters within reach of the grid enter
    the top-surface and target-zone tests. Both are per-sample tests that nothing farther away can pass (a part
    is +inf outside its footprint, `Part.footprint_radius` bounds it; a cluster marks samples within its radius
    plus two cells), and every aim lies in the grid, within hypot(x_max, y_half) of the camera; so the areas
    are identical (tests/sim/test_truth_frontend.py) and the cost of those two tests drops from all parts of
    the world to the few in view, each part evaluated only on the samples inside its footprint's bounding
    square. The ray casting is unchanged."""

    REACH_MARGIN_M = 0.5  # beyond the bounds above (a cell diagonal and two cells of the target zone)

    def __init__(self, world: World, model: mujoco.MjModel, grid: BevGrid = DEFAULT_GRID, sub: int = 2):
        super().__init__(world, model, grid, sub)
        self._world, self._parts = self.world, list(self.all_parts)
        self._part_ne = np.array([p.center[:2] for p in self._parts], float).reshape(-1, 2)
        self._part_r = np.array([p.footprint_radius() for p in self._parts], float)
        self._tgt_ne = np.array([t.position for t in world.targets], float).reshape(-1, 2)
        self._tgt_r = np.array([t.radius_m for t in world.targets], float)

    def _reach_m(self) -> float:
        g = self.grid
        return math.hypot(g.x_max_m, g.y_half_m) + 2 * g.cell_m + self.REACH_MARGIN_M

    def areas(self, data: mujoco.MjData, cam_pos: np.ndarray, r_opt: np.ndarray, fx: float, fy: float,
              width: int, height: int) -> dict[str, np.ndarray]:
        import dataclasses
        from typing import Any

        c, reach = np.asarray(cam_pos[:2], float), self._reach_m()
        near_p = np.hypot(*(self._part_ne - c).T) <= reach + self._part_r
        near_t = np.hypot(*(self._tgt_ne - c).T) <= reach + self._tgt_r
        boxed: list[Any] = [_BoxedTop(p, r) for p, r, k in zip(self._parts, self._part_r, near_p, strict=True) if k]
        self.all_parts = boxed  # areas() only calls their top_at
        self.world = dataclasses.replace(
            self._world, targets=[t for t, k in zip(self._world.targets, near_t, strict=True) if k])
        try:
            return super().areas(data, cam_pos, r_opt, fx, fy, width, height)
        finally:
            self.world, self.all_parts = self._world, self._parts


class _BoxedTop:
    """A part whose top_at evaluates only the samples inside its footprint's bounding square (the others are
    +inf anyway): the same values, elementwise, for a fraction of the samples."""

    def __init__(self, part, radius_m: float):  # type: ignore[no-untyped-def]
        self.part, self.r = part, float(radius_m) * (1 + 1e-6) + 1e-6  # slack for rounding at the rim

    def top_at(self, n: np.ndarray, e: np.ndarray) -> np.ndarray:
        cn, ce = self.part.center[0], self.part.center[1]
        m = (np.abs(n - cn) <= self.r) & (np.abs(e - ce) <= self.r)
        out = np.full(np.shape(n), np.inf)
        if m.any():
            out[m] = self.part.top_at(n[m], e[m])
        return out


def view_labels(labeler: GeometryLabeler, sim) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """The labels of `sim`'s (a sim_shim.simulator.Simulator) camera view now, exactly as `aquabev sim dataset`
    labels its frames' `geom_*` arrays: GeometryLabeler.labels at the camera pose, with the camera's intrinsics
    and size and the default threshold (MIN_AREA_M2)."""
    cfg = sim.config
    fx, fy, _cx, _cy = cfg.intrinsics()
    with sim.lock:
        pos, r = sim.camera_pose()
        return labeler.labels(sim.data, pos, r, fx, fy, cfg.camera_width, cfg.camera_height)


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
              covered: set[int], shares: dict[int, float] | None = None) -> messages.SimTruth:
    """The truth message; covered and shares (seen share of each cluster's top area) from sim_shim/coverage.py."""
    shares = shares or {}
    return messages.SimTruth(
        stamp_ns=stamp_ns, world_id=world.id, position=_floats(state.position_ned),
        orientation=_floats(state.orientation), velocity=_floats(state.velocity_ned), collisions=collisions,
        in_contact=in_contact,
        targets=[messages.TargetTruth(id=t.id, position=_floats(t.position), radius_m=float(t.radius_m),
                                      covered=t.id in covered, seen_share=round(float(shares.get(t.id, 0.0)), 4))
                 for t in world.targets],
    )


__all__ = ["GeometryLabeler", "agreement", "camera_pose", "labels_from_renders", "sim_truth", "world_maps",
           "SEG_SEABED"]
