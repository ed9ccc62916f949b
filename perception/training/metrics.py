"""The paper's evaluation metrics (numpy only): per-frame IoU, precision, recall and predicted-to-true mass;
accumulated world maps under max and mean fusion; false positives split into extent, range and
hallucination; same-bearing range error; a bootstrap noise floor over frame resamples.

Per-frame metrics count the cells the camera observed (the true observability mask) and threshold the
probabilities at 0.5; a metric whose denominator is empty in a frame is NaN there and left out of means.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import cv2
import numpy as np

from bus import frames
from bus.bev_grid import BevGrid

EVAL_FIELDS = ("occupancy", "structure", "target")
THRESHOLD = 0.5


def _div(a: float, b: float) -> float:
    return a / b if b > 0 else math.nan


def field_metrics(p: np.ndarray, y: np.ndarray, mask: np.ndarray, thr: float = THRESHOLD) -> dict[str, float]:
    m = mask > 0
    pb, yb = (p >= thr) & m, (y > 0) & m
    tp, fp, fn = float((pb & yb).sum()), float((pb & ~yb).sum()), float((~pb & yb).sum())
    return {
        "iou": _div(tp, tp + fp + fn),
        "precision": _div(tp, tp + fp),
        "recall": _div(tp, tp + fn),
        "mass_ratio": _div(float((p * m).sum()), float(yb.sum())),
    }


def frame_metrics(probs: dict[str, np.ndarray], labels: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    return {k: field_metrics(probs[k], labels[k], labels["observability"]) for k in EVAL_FIELDS if k in probs}


def nanmean(v: Iterable[float]) -> float:
    a = np.asarray(list(v), dtype=float)
    a = a[~np.isnan(a)]
    return float(a.mean()) if a.size else math.nan


def split_iou(probs: dict[str, np.ndarray], labels: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean per-frame IoU of each field over a split: arrays (N, rows, cols)."""
    out = {}
    for k in EVAL_FIELDS:
        if k in probs:
            out[k] = nanmean(
                field_metrics(probs[k][i], labels[k][i], labels["observability"][i])["iou"]
                for i in range(len(probs[k]))
            )
    return out


def bootstrap_std(values: np.ndarray, n: int = 2000, seed: int = 0) -> float:
    """Standard deviation of the mean over n resamples (with replacement) of the frames: the noise floor."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    if v.size < 2:
        return math.nan
    idx = np.random.default_rng(seed).integers(0, v.size, size=(n, v.size))
    return float(v[idx].mean(axis=1).std())


def fp_decomposition(
    p: np.ndarray,
    y: np.ndarray,
    mask: np.ndarray,
    grid: BevGrid,
    extent_m: float = 0.3,
    thr: float = THRESHOLD,
) -> dict[str, int]:
    """False-positive cells by cause: `extent` (within extent_m of a true cell: spill beyond the object),
    `range` (else, on a ray holding a true cell: misplaced along the bearing), `hallucination` (neither)."""
    m = mask > 0
    fp = (p >= thr) & (y == 0) & m
    if not fp.any():
        return {"extent": 0, "range": 0, "hallucination": 0}
    yt = (y > 0) & m
    if yt.any():
        dist = cv2.distanceTransform((~yt).astype(np.uint8), cv2.DIST_L2, 5) * grid.cell_m
    else:
        dist = np.full(y.shape, np.inf)
    extent = fp & (dist <= extent_m)
    _, ai = grid.polar_index_of_cells()
    rays_true = np.zeros(grid.n_azimuth + 1, bool)
    rays_true[ai[yt]] = True
    rays_true[-1] = False  # index -1: outside the fan
    on_true_ray = rays_true[ai]
    rng = fp & ~extent & on_true_ray
    return {
        "extent": int(extent.sum()),
        "range": int(rng.sum()),
        "hallucination": int((fp & ~extent & ~rng).sum()),
    }


def same_bearing_range_error(p: np.ndarray, y: np.ndarray, mask: np.ndarray, grid: BevGrid) -> list[float]:
    """Per ray holding both predicted and true mass: |range centroid of prediction − of truth| (m)."""
    ri, ai = grid.polar_index_of_cells()
    ok = (ri >= 0) & (mask > 0)
    r = grid.cell_polar[0]
    errs = []
    pm = np.zeros(grid.n_azimuth)
    pr = np.zeros(grid.n_azimuth)
    ym = np.zeros(grid.n_azimuth)
    yr = np.zeros(grid.n_azimuth)
    np.add.at(pm, ai[ok], p[ok])
    np.add.at(pr, ai[ok], (p * r)[ok])
    np.add.at(ym, ai[ok], (y > 0)[ok].astype(float))
    np.add.at(yr, ai[ok], ((y > 0) * r)[ok])
    for a in np.flatnonzero((pm > 0.5) & (ym > 0)):
        errs.append(abs(pr[a] / pm[a] - yr[a] / ym[a]))
    return errs


class WorldMap:
    """One trajectory's accumulated world maps of each field: max and mean fusion, and the true map."""

    def __init__(self, poses: list[dict[str, Any]], grid: BevGrid):
        self.grid = grid
        x, y = grid.cell_xy
        self.fan = grid.in_fov()
        pts = [
            frames.bev_to_world(x[self.fan], y[self.fan], p["position"][0], p["position"][1], p["yaw"]) for p in poses
        ]
        n = np.concatenate([q[0] for q in pts])
        e = np.concatenate([q[1] for q in pts])
        self.n0, self.e0 = n.min() - grid.cell_m, e.min() - grid.cell_m
        self.shape = (int((n.max() - self.n0) / grid.cell_m) + 2, int((e.max() - self.e0) / grid.cell_m) + 2)
        self.idx = [
            (((q[0] - self.n0) / grid.cell_m).astype(int), ((q[1] - self.e0) / grid.cell_m).astype(int)) for q in pts
        ]
        self.max: dict[str, np.ndarray] = {}
        self.sum: dict[str, np.ndarray] = {}
        self.count = np.zeros(self.shape)
        self.true: dict[str, np.ndarray] = {}
        self.seen = np.zeros(self.shape, bool)

    def add(self, i: int, probs: dict[str, np.ndarray], labels: dict[str, np.ndarray]) -> None:
        ix = self.idx[i]
        np.add.at(self.count, ix, 1.0)
        obs = labels["observability"][self.fan] > 0
        self.seen[ix[0][obs], ix[1][obs]] = True
        for k in EVAL_FIELDS:
            if k not in probs:
                continue
            mx = self.max.setdefault(k, np.zeros(self.shape))
            np.maximum.at(mx, ix, probs[k][self.fan])
            np.add.at(self.sum.setdefault(k, np.zeros(self.shape)), ix, probs[k][self.fan])
            t = self.true.setdefault(k, np.zeros(self.shape))
            np.maximum.at(t, (ix[0][obs], ix[1][obs]), labels[k][self.fan][obs].astype(float))

    def metrics(self) -> dict[str, dict[str, float]]:
        out = {}
        for k in self.max:
            mean = self.sum[k] / np.maximum(self.count, 1)
            mx = field_metrics(self.max[k], self.true[k], self.seen)
            mn = field_metrics(mean, self.true[k], self.seen)
            out[k] = {
                "max_iou": mx["iou"],
                "max_precision": mx["precision"],
                "mean_iou": mn["iou"],
                "mean_precision": mn["precision"],
            }
        return out


def json_safe(v: Any) -> Any:
    """A result for JSON: NaN (a metric with nothing to score) becomes null, in nested dicts and lists."""
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [json_safe(x) for x in v]
    if isinstance(v, float) and math.isnan(v):
        return None
    return v
