"""The one definition of the local BEV grid the perception model predicts on.

Shared by the simulator's labels, the model (its polar rays and range bins) and the mission's map
fusion. The grid lies in the horizontal plane of the `bev` frame: the camera's position, x forward
along the camera's heading, y to the right (FRD-like, z down). Rows index x (forward), columns y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

FIELDS = ("structure", "target", "observability")


@dataclass(frozen=True)
class BevGrid:
    x_max_m: float = 6.4  # forward extent; x runs from 0 to x_max
    y_half_m: float = 3.2  # lateral extent; y runs from -y_half to +y_half
    cell_m: float = 0.1
    n_range: int = 32  # range bins of the polar representation, over [0, r_max]
    n_azimuth: int = 48  # one ray per azimuth bin, tied to image columns
    hfov_deg: float = 80.0  # the camera's horizontal field of view the rays span

    @property
    def rows(self) -> int:
        return int(round(self.x_max_m / self.cell_m))

    @property
    def cols(self) -> int:
        return int(round(2 * self.y_half_m / self.cell_m))

    @property
    def shape(self) -> tuple[int, int]:
        return self.rows, self.cols

    @property
    def r_max_m(self) -> float:
        return self.x_max_m

    @property
    def dr_m(self) -> float:
        return self.r_max_m / self.n_range

    @cached_property
    def cell_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates (x forward, y right), each of shape (rows, cols)."""
        x = (np.arange(self.rows) + 0.5) * self.cell_m
        y = -self.y_half_m + (np.arange(self.cols) + 0.5) * self.cell_m
        return np.meshgrid(x, y, indexing="ij")

    @cached_property
    def cell_polar(self) -> tuple[np.ndarray, np.ndarray]:
        """(range m, azimuth rad, positive to the right) of every cell centre."""
        x, y = self.cell_xy
        return np.hypot(x, y), np.arctan2(y, x)

    @cached_property
    def azimuths_rad(self) -> np.ndarray:
        """Centre azimuth of each ray, left (negative) to right, matching image columns left to right."""
        half = math.radians(self.hfov_deg) / 2
        edges = np.linspace(-half, half, self.n_azimuth + 1)
        return 0.5 * (edges[:-1] + edges[1:])

    @cached_property
    def range_centers_m(self) -> np.ndarray:
        return (np.arange(self.n_range) + 0.5) * self.dr_m

    def in_fov(self) -> np.ndarray:
        r, th = self.cell_polar
        return (np.abs(th) <= math.radians(self.hfov_deg) / 2) & (r <= self.r_max_m)

    def polar_index_of_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """(range bin, azimuth bin) of each cell, -1 where the cell is outside the polar fan."""
        r, th = self.cell_polar
        half = math.radians(self.hfov_deg) / 2
        ri = np.floor(r / self.dr_m).astype(int)
        ai = np.floor((th + half) / (2 * half) * self.n_azimuth).astype(int)
        bad = (ri < 0) | (ri >= self.n_range) | (ai < 0) | (ai >= self.n_azimuth)
        ri[bad] = -1
        ai[bad] = -1
        return ri, ai

    def cell_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row, column and an inside mask for points in the bev frame."""
        row = np.floor(np.asarray(x) / self.cell_m).astype(int)
        col = np.floor((np.asarray(y) + self.y_half_m) / self.cell_m).astype(int)
        ok = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return row, col, ok


DEFAULT_GRID = BevGrid()


def to_foxglove(fields: dict[str, np.ndarray], stamp_ns: int, grid: BevGrid = DEFAULT_GRID, frame_id: str = "bev"):  # type: ignore[no-untyped-def]
    """Fields (each (rows, cols) = (x forward, y right), float) → foxglove.Grid with float32 fields.

    Foxglove's Grid is row-major with x along columns: we store column = forward bin, row = lateral bin,
    origin at the grid corner (x=0, y=-y_half) of `frame_id`.
    """
    from foxglove_schemas_protobuf.Grid_pb2 import Grid
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField

    names = list(fields)
    stack = np.stack([np.asarray(fields[n], dtype=np.float32).T for n in names], axis=-1)  # (cols, rows, F)
    g = Grid(
        frame_id=frame_id, column_count=grid.rows, row_stride=grid.rows * 4 * len(names), cell_stride=4 * len(names)
    )
    g.timestamp.FromNanoseconds(stamp_ns)
    g.cell_size.x = grid.cell_m
    g.cell_size.y = grid.cell_m
    g.pose.position.x = 0.0
    g.pose.position.y = -grid.y_half_m
    g.pose.orientation.w = 1.0
    for i, n in enumerate(names):
        g.fields.append(PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32))
    g.data = np.ascontiguousarray(stack).tobytes()
    return g


def from_foxglove(g, grid: BevGrid = DEFAULT_GRID) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """Inverse of to_foxglove: field name → (rows, cols) float32 array. Raises ValueError if the shape
    or layout does not match the grid."""
    n_f = len(g.fields)
    if n_f == 0 or g.cell_stride != 4 * n_f or g.column_count != grid.rows:
        raise ValueError("grid layout does not match the BEV grid definition")
    arr = np.frombuffer(g.data, dtype=np.float32)
    if arr.size != grid.rows * grid.cols * n_f:
        raise ValueError(f"grid has {arr.size} values, expected {grid.rows * grid.cols * n_f}")
    for f in g.fields:  # each field a float32 inside the cell (a declared offset past it is a damaged grid)
        if f.offset % 4 or not 0 <= f.offset < 4 * n_f:
            raise ValueError(f"grid field {f.name!r} at byte offset {f.offset}, outside a {4 * n_f}-byte cell")
    arr = arr.reshape(grid.cols, grid.rows, n_f)
    return {f.name: arr[:, :, f.offset // 4].T.copy() for f in g.fields}
