"""Conversions between bus messages and the mission's cores: poses, sonar clouds, map grids, the plan
scene. The only module of `mission/` that knows Foxglove's protobuf layouts (besides bus/bev_grid)."""

from __future__ import annotations

import math

import numpy as np
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive

from bus.frames import euler_from_quat
from bus.messages import NavState
from mission.grid import GridSpec
from mission.maps import Pose2D
from mission.targets import Track

_NP = {PackedElementField.FLOAT32: "<f4", PackedElementField.FLOAT64: "<f8"}


def pose_of(msg: NavState) -> Pose2D | None:
    """The horizontal pose of a NavState; None when invalid or not finite."""
    x, y, z = msg.position
    if not msg.valid or not all(math.isfinite(v) for v in (x, y, z, msg.yaw)):
        return None
    return Pose2D(float(x), float(y), float(msg.yaw), float(z))


def cloud_xyz(msg: PointCloud) -> np.ndarray:
    """(N, 3) float64 points of a foxglove.PointCloud in its frame (the cloud's pose applied)."""
    fields = {f.name: f for f in msg.fields}
    if not all(k in fields for k in "xyz") or msg.point_stride <= 0:
        raise ValueError("point cloud needs float fields x, y, z and a point stride")
    n = len(msg.data) // msg.point_stride
    raw = np.frombuffer(msg.data[: n * msg.point_stride], np.uint8).reshape(n, msg.point_stride)
    cols = []
    for k in "xyz":
        f = fields[k]
        dt = _NP.get(f.type)
        if dt is None:
            raise ValueError(f"point cloud field {k} has an unsupported type {f.type}")
        size = np.dtype(dt).itemsize
        cols.append(raw[:, f.offset : f.offset + size].copy().view(dt).ravel().astype(np.float64))
    pts = np.stack(cols, axis=1)
    q = msg.pose.orientation
    if (q.x, q.y, q.z, q.w) != (0.0, 0.0, 0.0, 0.0):
        r, p, yw = euler_from_quat((q.x, q.y, q.z, q.w))
        pts = pts @ _rot(r, p, yw).T
    return pts + np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])


def _rot(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def sonar_to_world(pts: np.ndarray, pose: Pose2D, offset: tuple[float, float]) -> tuple[np.ndarray, ...]:
    """Sonar points (x forward, y right, z down, sonar level on the vehicle) → world NED x, y, z."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    bx, by = pts[:, 0] + offset[0], pts[:, 1] + offset[1]
    return pose.x + c * bx - s * by, pose.y + s * bx + c * by, pose.z + pts[:, 2]


def offset_pose(pose: Pose2D, offset: tuple[float, float]) -> Pose2D:
    """The pose of a point fixed on the vehicle at `offset` (forward, right) in base_link: same heading."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    f, r = offset
    return Pose2D(pose.x + c * f - s * r, pose.y + s * f + c * r, pose.yaw, pose.z)


def map_grid(layer: np.ndarray, spec: GridSpec, name: str, stamp_ns: int) -> Grid:
    """A world map layer (indexed [ix, iy]) → foxglove.Grid in frame `world`: columns along x (north),
    rows along y (east), origin at the map corner (x_min, y_min)."""
    g = Grid(frame_id="world", column_count=spec.nx, row_stride=spec.nx * 4, cell_stride=4)
    g.timestamp.FromNanoseconds(stamp_ns)
    g.cell_size.x = g.cell_size.y = spec.cell
    g.pose.position.x, g.pose.position.y = spec.x_min, spec.y_min
    g.pose.orientation.w = 1.0
    g.fields.append(PackedElementField(name=name, offset=0, type=PackedElementField.FLOAT32))
    g.data = np.ascontiguousarray(layer.T.astype(np.float32)).tobytes()
    return g


def grid_layer(g: Grid) -> np.ndarray:
    """Inverse of map_grid: the layer indexed [ix, iy]."""
    ny = len(g.data) // g.row_stride
    return np.frombuffer(g.data, np.float32).reshape(ny, g.column_count).T.copy()


def plan_scene(
    stamp_ns: int,
    depth: float,
    waypoint: tuple[float, float] | None,
    path: np.ndarray | None,
    chain: list[Track],
) -> SceneUpdate:
    su = SceneUpdate()
    e: SceneEntity = su.entities.add()
    e.timestamp.FromNanoseconds(stamp_ns)
    e.frame_id, e.id = "world", "mission_plan"
    if waypoint is not None:
        sp: SpherePrimitive = e.spheres.add()
        sp.pose.position.x, sp.pose.position.y, sp.pose.position.z = waypoint[0], waypoint[1], depth
        sp.pose.orientation.w = 1.0
        sp.size.x = sp.size.y = sp.size.z = 0.3
        sp.color.r, sp.color.b, sp.color.a = 1.0, 0.8, 1.0
    lines: list[tuple[np.ndarray | None, tuple[float, float, float]]] = [
        (path, (0.2, 0.6, 1.0)),
        (np.array([[t.x, t.y] for t in chain]) if chain else None, (1.0, 0.5, 0.0)),
    ]
    for pts, rgb in lines:
        if pts is None or len(pts) < 2:
            continue
        ln: LinePrimitive = e.lines.add()
        ln.type, ln.thickness, ln.scale_invariant = LinePrimitive.LINE_STRIP, 2.0, True
        ln.pose.orientation.w = 1.0
        ln.color.r, ln.color.g, ln.color.b, ln.color.a = *rgb, 1.0
        for x, y in pts:
            p = ln.points.add()
            p.x, p.y, p.z = float(x), float(y), depth
    for i, t in enumerate(chain):
        tx: TextPrimitive = e.texts.add()
        tx.pose.position.x, tx.pose.position.y, tx.pose.position.z = t.x, t.y, depth
        tx.pose.orientation.w = 1.0
        tx.billboard, tx.font_size, tx.scale_invariant, tx.text = (
            True,
            14.0,
            True,
            f"{i + 1}{'✓' if t.covered else ''}",
        )
        tx.color.r = tx.color.g = tx.color.b = tx.color.a = 1.0
    return su
