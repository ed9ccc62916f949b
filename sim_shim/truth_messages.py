"""Ground truth as bus messages: `sim/depth` and `sim/segmentation` (foxglove.RawImage, frame `camera`),
`sim/world_maps` (foxglove.Grid in frame `world`) and, for the truth front end, `perception/bev` (the
camera view's geometry labels as perception's foxglove.Grid in frame `bev`).

The Grid follows the mission's map/* grids exactly (mission/bus_messages.py `map_grid`): x (north) along columns,
y (east) along rows, origin at the map corner (x_min, y_min), float32 cells; here with two fields per cell,
`structure` at offset 0 and `target` at offset 4 (cell_stride 8), as bus/bev_grid.py packs several fields.
"""

from __future__ import annotations

import numpy as np

from bus import bev_grid
from bus.bev_grid import DEFAULT_GRID, BevGrid
from sim_shim.truth import world_maps
from sim_shim.worlds.model import World


def depth_image(stamp_ns: int, depth: np.ndarray):  # type: ignore[no-untyped-def]
    """Depth (m along the optical axis, inf = open water) → RawImage 32FC1 with 0 for open water."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    d = np.where(np.isfinite(depth), depth, 0.0).astype("<f4")
    h, w = d.shape
    msg = RawImage(frame_id="camera", width=w, height=h, encoding="32FC1", step=4 * w, data=d.tobytes())
    msg.timestamp.FromNanoseconds(stamp_ns)
    return msg


def segmentation_image(stamp_ns: int, seg: np.ndarray):  # type: ignore[no-untyped-def]
    """Class ids per pixel (0 water, 1 seabed, 2 structure, 3 target) → RawImage mono8."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    s = np.ascontiguousarray(seg, dtype=np.uint8)
    h, w = s.shape
    msg = RawImage(frame_id="camera", width=w, height=h, encoding="mono8", step=w, data=s.tobytes())
    msg.timestamp.FromNanoseconds(stamp_ns)
    return msg


def world_maps_grid(stamp_ns: int, world: World, cell_m: float = 0.1):  # type: ignore[no-untyped-def]
    """The true structure and target maps of the world (truth.world_maps, indexed [north, east])."""
    from foxglove_schemas_protobuf.Grid_pb2 import Grid
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField

    maps = world_maps(world, cell_m)
    names = ("structure", "target")
    nx, _ny = maps["structure"].shape
    stack = np.stack([maps[n].T.astype("<f4") for n in names], axis=-1)  # (rows = east, cols = north, 2)
    g = Grid(frame_id="world", column_count=nx, row_stride=nx * 4 * len(names), cell_stride=4 * len(names))
    g.timestamp.FromNanoseconds(stamp_ns)
    g.cell_size.x = g.cell_size.y = cell_m
    g.pose.position.x, g.pose.position.y = world.seabed.n0, world.seabed.e0
    g.pose.orientation.w = 1.0
    for i, n in enumerate(names):
        g.fields.append(PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32))
    g.data = np.ascontiguousarray(stack).tobytes()
    return g


def truth_bev_grid(stamp_ns: int, labels: dict[str, np.ndarray], grid: BevGrid = DEFAULT_GRID):  # type: ignore[no-untyped-def]
    """`perception/bev` of the truth front end: the labels (truth.view_labels, 0/1 per cell) as float32
    probabilities in perception's layout (perception/bev.py: bus.bev_grid.to_foxglove of the fields
    structure, target, observability in that order, frame `bev`)."""
    return bev_grid.to_foxglove({f: np.asarray(labels[f], np.float32) for f in bev_grid.FIELDS}, stamp_ns, grid)


def grid_fields(g) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """Inverse of world_maps_grid: each float32 field as a layer indexed [x (north), y (east)]."""
    nf = g.cell_stride // 4
    ny = len(g.data) // g.row_stride
    raw = np.frombuffer(g.data, "<f4").reshape(ny, g.column_count, nf)
    return {f.name: raw[:, :, f.offset // 4].T.copy() for f in g.fields}
