"""World-grid geometry and grid searches shared by the maps, planner, verifier and local planner.

Arrays are indexed [ix, iy]: ix along world x (north), iy along world y (east), cell centres at
`x_min + (ix + 0.5) * cell`. Pure numpy; no I/O.
"""

from __future__ import annotations

import heapq
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class GridSpec:
    x_min: float
    y_min: float
    cell: float
    nx: int
    ny: int

    @classmethod
    def from_extent(cls, x_min: float, x_max: float, y_min: float, y_max: float, cell: float) -> GridSpec:
        return cls(x_min, y_min, cell, int(round((x_max - x_min) / cell)), int(round((y_max - y_min) / cell)))

    @property
    def shape(self) -> tuple[int, int]:
        return self.nx, self.ny

    def index(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices of world points and a mask of those inside the grid."""
        ix = np.floor((np.asarray(x) - self.x_min) / self.cell).astype(int)
        iy = np.floor((np.asarray(y) - self.y_min) / self.cell).astype(int)
        ok = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        return ix, iy, ok

    def cell_of(self, x: float, y: float) -> tuple[int, int] | None:
        ix, iy, ok = self.index(x, y)
        return (int(ix), int(iy)) if bool(ok) else None

    def center(self, ix: np.ndarray | int, iy: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        return self.x_min + (np.asarray(ix) + 0.5) * self.cell, self.y_min + (np.asarray(iy) + 0.5) * self.cell


def clearance(obstacles: np.ndarray, cell: float) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest obstacle cell; large where there is none."""
    free = (~obstacles).astype(np.uint8)
    if free.all():
        return np.full(obstacles.shape, 1e6, dtype=np.float32)
    return cv2.distanceTransform(free, cv2.DIST_L2, 5).astype(np.float32) * cell


_N8 = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def reachable(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Cells connected to start through free cells (8-connected)."""
    out = np.zeros(free.shape, dtype=bool)
    if not free[start]:
        return out
    _n, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    return labels == labels[start]


def wavefront_distance(
    free: np.ndarray, start: tuple[int, int], goals: np.ndarray | None = None, max_steps: int = 600
) -> np.ndarray:
    """Steps from start through free cells (8-connected wavefront; a diagonal step counts one); -1 where
    not reached. Stops once every cell of `goals` is reached, the wave dies out, or after max_steps."""
    dist = np.full(free.shape, -1, dtype=np.int32)
    if not free[start]:
        return dist
    passable = free.astype(np.uint8)
    reached = np.zeros(free.shape, np.uint8)
    reached[start] = 1
    dist[start] = 0
    kernel = np.ones((3, 3), np.uint8)
    want = int(goals.sum()) if goals is not None else -1
    for step in range(1, max_steps + 1):
        grown = cv2.dilate(reached, kernel) & passable
        new = grown > reached
        if not new.any():
            break
        dist[new] = step
        reached = grown
        if want >= 0 and int((reached.astype(bool) & goals).sum()) >= want:
            break
    return dist


def bfs_distance(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Steps from start through free cells (4-connected); -1 where unreachable."""
    dist = np.full(free.shape, -1, dtype=np.int32)
    if not free[start]:
        return dist
    dist[start] = 0
    q: deque[tuple[int, int]] = deque([start])
    nx, ny = free.shape
    while q:
        i, j = q.popleft()
        d = dist[i, j] + 1
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < ny and free[a, b] and dist[a, b] < 0:
                dist[a, b] = d
                q.append((a, b))
    return dist


def astar(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """Shortest 8-connected path of free cells from start to goal, or None."""
    if not (free[start] and free[goal]):
        return None
    nx, ny = free.shape
    g = {start: 0.0}
    came: dict[tuple[int, int], tuple[int, int]] = {}
    openq: list[tuple[float, tuple[int, int]]] = [(0.0, start)]
    closed: set[tuple[int, int]] = set()
    while openq:
        _f, cur = heapq.heappop(openq)
        if cur == goal:
            path = [cur]
            while cur in came:
                cur = came[cur]
                path.append(cur)
            return path[::-1]
        if cur in closed:
            continue
        closed.add(cur)
        for di, dj in _N8:
            nb = (cur[0] + di, cur[1] + dj)
            if not (0 <= nb[0] < nx and 0 <= nb[1] < ny) or not free[nb] or nb in closed:
                continue
            if di and dj and not (free[cur[0] + di, cur[1]] and free[cur[0], cur[1] + dj]):
                continue  # no corner cutting past an obstacle
            ng = g[cur] + (1.4142 if di and dj else 1.0)
            if ng < g.get(nb, 1e18):
                g[nb] = ng
                came[nb] = cur
                h = float(np.hypot(goal[0] - nb[0], goal[1] - nb[1]))
                heapq.heappush(openq, (ng + h, nb))
    return None
