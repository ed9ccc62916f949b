"""Targets: clusters of the target map → centroids → tracks with stable ids → an ordered chain.

A track is updated by the nearest centroid within a gate, with exponential smoothing. When two
tracks fall inside one cluster (two blobs grew together) the older id survives and the other is
merged into it; when a cluster splits, the nearest piece keeps the id and the other gets a new one.
A track is covered once the vehicle came within the capture radius while the target was observed.
The chain orders tracks by greedy nearest neighbour from the mission's start point. Pure.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from mission.config import TargetConfig
from mission.grid import GridSpec


@dataclass
class Cluster:
    x: float
    y: float
    cells: int
    label: int


@dataclass
class Track:
    id: int
    x: float
    y: float
    cells: int = 0
    seen: int = 1
    missed: int = 0
    covered: bool = False


def clusters(target: np.ndarray, spec: GridSpec, threshold: float, min_cells: int) -> tuple[list[Cluster], np.ndarray]:
    """Connected clusters of cells at or above threshold, with probability-weighted centroids."""
    mask = (target >= threshold).astype(np.uint8)
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    out: list[Cluster] = []
    if n <= 1:
        return out, labels
    ix, iy = np.nonzero(labels)
    lab = labels[ix, iy]
    w = target[ix, iy].astype(np.float64)
    cx, cy = spec.center(ix, iy)
    sw = np.bincount(lab, w, n)
    sx = np.bincount(lab, w * cx, n)
    sy = np.bincount(lab, w * cy, n)
    cnt = np.bincount(lab, None, n)
    for k in range(1, n):
        if cnt[k] >= min_cells and sw[k] > 0:
            out.append(Cluster(float(sx[k] / sw[k]), float(sy[k] / sw[k]), int(cnt[k]), k))
    return out, labels


class TargetTracker:
    def __init__(self, cfg: TargetConfig, spec: GridSpec, origin: tuple[float, float] = (0.0, 0.0)):
        self.cfg = cfg
        self.spec = spec
        self.origin = origin
        self.tracks: dict[int, Track] = {}
        self.next_id = 1
        self.merged: list[tuple[int, int]] = []  # (absorbed id, surviving id)

    def update(self, target_map: np.ndarray) -> list[Track]:
        found, labels = clusters(target_map, self.spec, self.cfg.threshold, self.cfg.min_cells)
        by_label = {c.label: c for c in found}
        # Tracks sitting inside the same cluster: the oldest (lowest id) absorbs the others.
        owners: dict[int, int] = {}
        for tid in sorted(self.tracks):
            t = self.tracks[tid]
            cell = self.spec.cell_of(t.x, t.y)
            lab = int(labels[cell]) if cell is not None else 0
            if lab in by_label:
                if lab in owners:
                    keep = self.tracks[owners[lab]]
                    keep.covered = keep.covered or t.covered
                    self.merged.append((tid, keep.id))
                    del self.tracks[tid]
                else:
                    owners[lab] = tid
        # Greedy nearest association of the remaining clusters and tracks within the gate.
        pairs = []
        for c in found:
            for t in self.tracks.values():
                d = math.hypot(c.x - t.x, c.y - t.y)
                if owners.get(c.label) == t.id:
                    d = 0.0  # a track inside its cluster belongs to it
                if d <= self.cfg.gate_m:
                    pairs.append((d, t.id, c.label))
        used_t: set[int] = set()
        used_c: set[int] = set()
        a = self.cfg.smoothing
        for _d, tid, lab in sorted(pairs):
            if tid in used_t or lab in used_c:
                continue
            used_t.add(tid)
            used_c.add(lab)
            t, c = self.tracks[tid], by_label[lab]
            t.x, t.y = (1 - a) * t.x + a * c.x, (1 - a) * t.y + a * c.y
            t.cells, t.seen, t.missed = c.cells, t.seen + 1, 0
        for tid in list(self.tracks):
            if tid not in used_t:
                t = self.tracks[tid]
                t.missed += 1
                if t.missed > self.cfg.max_missed and not t.covered:
                    del self.tracks[tid]
        for c in found:
            if c.label not in used_c:
                self.tracks[self.next_id] = Track(self.next_id, c.x, c.y, c.cells)
                self.next_id += 1
        return self.chain()

    def update_coverage(self, x: float, y: float, observed: Callable[[float, float], bool]) -> list[int]:
        """Mark tracks within the capture radius of (x, y) whose target is observed; returns new ids."""
        newly = []
        for t in self.tracks.values():
            if not t.covered and math.hypot(t.x - x, t.y - y) <= self.cfg.capture_radius_m and observed(t.x, t.y):
                t.covered = True
                newly.append(t.id)
        return newly

    def chain(self) -> list[Track]:
        """Tracks in chain order: greedy nearest neighbour from the mission's origin."""
        left = dict(self.tracks)
        out: list[Track] = []
        px, py = self.origin
        while left:
            tid = min(left, key=lambda k: (math.hypot(left[k].x - px, left[k].y - py), k))
            t = left.pop(tid)
            out.append(t)
            px, py = t.x, t.y
        return out

    def next_uncovered(self) -> Track | None:
        return next((t for t in self.chain() if not t.covered), None)
