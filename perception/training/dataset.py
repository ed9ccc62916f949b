"""Reads a dataset folder in the format of docs/interfaces.md into tensors for training and evaluation.

Per frame: the RGB image resized to the network input (with the graph's own resize), the true depth
(for the distillation teacher), the BEV labels from the renders (`structure`, `target`, `observability`;
occupancy = structure ∪ target), their polar versions on the rays of `bus/bev_grid.py`, the first-hit
range class per ray and the distance of every cell from the nearest true target cell (for L_sfp).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from bus.bev_grid import BevGrid

if TYPE_CHECKING:
    import torch

LABEL_KEYS = ("structure", "target", "observability")
DEPTH_CLIP_M = 8.0
CACHE_VERSION = 1  # bump when load_split's tensors change: old caches are then never read


class DatasetError(Exception):
    """A dataset folder that cannot be read. str() names the file and what is wrong."""


def load_manifest(root: Path) -> dict[str, Any]:
    path = root / "manifest.json"
    try:
        man = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: no manifest.json (is {root} a dataset folder?)") from None
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not valid JSON: {e}") from None
    for key in ("version", "grid", "camera", "splits", "frames"):
        if key not in man:
            raise DatasetError(f"{path}: missing key {key!r}")
    if man["version"] != 1:
        raise DatasetError(f"{path}: version {man['version']!r}, expected 1")
    return man


def grid_of(man: dict[str, Any], where: str = "manifest.json") -> BevGrid:
    try:
        return BevGrid(**man["grid"])
    except TypeError as e:
        raise DatasetError(f"{where}: grid: {e}") from None


class PolarLabeler:
    """BEV (rows, cols) 0/1 → polar (R, A): a bin is 1 if a cell inside it, or the cell at its centre, is."""

    def __init__(self, grid: BevGrid):
        self.grid = grid
        r, a = np.meshgrid(grid.range_centers_m, grid.azimuths_rad, indexing="ij")
        row, col, ok = grid.cell_of(r * np.cos(a), r * np.sin(a))
        self.c_row, self.c_col, self.c_ok = np.clip(row, 0, grid.rows - 1), np.clip(col, 0, grid.cols - 1), ok
        ri, ai = grid.polar_index_of_cells()
        self.in_fan = ri >= 0
        self.ri, self.ai = ri[self.in_fan], ai[self.in_fan]

    def __call__(self, bev: np.ndarray) -> np.ndarray:
        out = np.where(self.c_ok, bev[self.c_row, self.c_col], 0).astype(np.float32)
        np.maximum.at(out, (self.ri, self.ai), bev[self.in_fan].astype(np.float32))
        return out


def first_hit(occ_polar: np.ndarray, obs_polar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first occupied observed range bin per ray, or R for none; rays with any observed bin)."""
    n_r = occ_polar.shape[0]
    hit = (occ_polar > 0) & (obs_polar > 0)
    idx = np.where(hit.any(axis=0), hit.argmax(axis=0), n_r)
    return idx.astype(np.int64), obs_polar.any(axis=0)


def target_distance(target: np.ndarray, d_fill: float) -> np.ndarray:
    """Distance (cells) of each cell centre from the nearest true target cell; d_fill if there is none."""
    if not target.any():
        return np.full(target.shape, d_fill, dtype=np.float32)
    return cv2.distanceTransform((target == 0).astype(np.uint8), cv2.DIST_L2, 5).astype(np.float32)


def clean_depth(depth: np.ndarray) -> np.ndarray:
    """Water (inf, NaN or ≤ 0: no return) and far returns → DEPTH_CLIP_M."""
    d = np.nan_to_num(depth.astype(np.float32), nan=DEPTH_CLIP_M, posinf=DEPTH_CLIP_M, neginf=DEPTH_CLIP_M)
    d[d <= 0] = DEPTH_CLIP_M
    return d.clip(0, DEPTH_CLIP_M)


def read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(f"{path}: not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


@dataclass
class Frames:
    """One split held in memory, as tensors (N first)."""

    rgb: torch.Tensor  # (N, 3, h, w) uint8, resized to the network input
    depth: torch.Tensor  # (N, 1, h, w) float16 metres, clipped
    labels: dict[str, torch.Tensor]  # BEV (N, rows, cols) float32: occupancy, structure, target, observability
    polar: dict[str, torch.Tensor]  # polar (N, R, A) float32, same keys
    first_hit: torch.Tensor  # (N, A) int64
    ray_valid: torch.Tensor  # (N, A) bool
    target_dist: torch.Tensor  # (N, rows, cols) float32, cells
    meta: list[dict[str, Any]]  # the manifest's frame entries

    def __len__(self) -> int:
        return int(self.rgb.shape[0])


def load_split(
    root: Path,
    split: str,
    input_hw: tuple[int, int],
    limit: int | None = None,
    d_fill_cells: float = 1e3,
    stride: int = 1,
    cache: Path | None = None,
) -> Frames:
    """A split as tensors. With `cache` (a folder): the tensors are built once and kept there as .npy arrays
    under a key of the split's data digest, the input size and the selection, then memory-mapped
    (copy-on-write: runs side by side share the pages)."""
    if cache is None:
        return _load_split(root, split, input_hw, limit, d_fill_cells, stride)
    return _cached_split(Path(root), split, input_hw, limit, d_fill_cells, stride, Path(cache))


_ARRAYS = ("rgb", "depth", "first_hit", "ray_valid", "target_dist")


def cache_key(root: Path, split: str, input_hw: tuple[int, int], limit: int | None, d_fill: float, stride: int) -> str:
    sel = json.dumps([CACHE_VERSION, digest(root, (split,)), split, list(input_hw), limit or 0, d_fill, stride])
    return f"{split}-{input_hw[0]}x{input_hw[1]}-{hashlib.sha256(sel.encode()).hexdigest()[:20]}"


def _cached_split(
    root: Path, split: str, input_hw: tuple[int, int], limit: int | None, d_fill: float, stride: int, cache: Path
) -> Frames:
    import torch

    key = cache_key(root, split, input_hw, limit, d_fill, stride)
    folder = cache / key
    if not (folder / "meta.json").exists():
        fr = _load_split(root, split, input_hw, limit, d_fill, stride)
        arrays = {k: getattr(fr, k) for k in _ARRAYS}
        arrays |= {f"bev_{k}": v for k, v in fr.labels.items()} | {f"pol_{k}": v for k, v in fr.polar.items()}
        tmp: Path | None = None
        try:
            cache.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=cache))
            for name, t in arrays.items():
                np.save(tmp / f"{name}.npy", t.numpy())
            (tmp / "meta.json").write_text(json.dumps({"fields": list(fr.labels), "meta": fr.meta}))
            os.rename(tmp, folder)  # atomic; when a run side by side built it first, its copy stays
        except OSError as e:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
            if not (folder / "meta.json").exists():
                print(f"note: no frame cache in {cache} ({e.strerror or e}); the split stays in memory only")
        return fr
    meta = json.loads((folder / "meta.json").read_text())

    def arr(name: str) -> torch.Tensor:
        try:
            return torch.from_numpy(np.load(folder / f"{name}.npy", mmap_mode="c"))
        except (OSError, ValueError) as e:
            raise DatasetError(f"{folder / name}.npy: unreadable cache ({e}); delete {folder}") from None

    return Frames(
        **{k: arr(k) for k in _ARRAYS},
        labels={k: arr(f"bev_{k}") for k in meta["fields"]},
        polar={k: arr(f"pol_{k}") for k in meta["fields"]},
        meta=meta["meta"],
    )


def _load_split(
    root: Path,
    split: str,
    input_hw: tuple[int, int],
    limit: int | None = None,
    d_fill_cells: float = 1e3,
    stride: int = 1,
) -> Frames:
    import torch

    from perception.training import model as model_mod  # torch: only when a network is asked for

    root = Path(root)
    man = load_manifest(root)
    grid = grid_of(man, str(root / "manifest.json"))
    worlds = set(man["splits"].get(split, []))
    entries = [f for f in man["frames"] if f.get("world") in worlds]
    if not entries:
        raise DatasetError(f"{root / 'manifest.json'}: split {split!r} has no frames")
    entries = entries[:: max(1, stride)]
    if limit:
        entries = entries[:limit]
    lab = PolarLabeler(grid)
    h, w = input_hw
    rgbs, depths, bev = [], [], {k: [] for k in model_mod.FIELDS}
    pol = {k: [] for k in model_mod.FIELDS}
    hits, valids, dists = [], [], []
    for f in entries:
        try:
            rgb = read_rgb(root / f["rgb"])
            depth = np.load(root / f["depth"]).astype(np.float32)
            with np.load(root / f["labels"]) as z:
                lbl = {k: z[k].astype(np.float32) for k in LABEL_KEYS}
        except (KeyError, OSError, ValueError) as e:
            raise DatasetError(f"{root}: frame {f.get('world')}/{f.get('index')}: {e}") from None
        if lbl["structure"].shape != grid.shape:
            raise DatasetError(f"{root / f['labels']}: labels {lbl['structure'].shape}, grid is {grid.shape}")
        lbl["occupancy"] = np.maximum(lbl["structure"], lbl["target"])
        t = torch.from_numpy(rgb).permute(2, 0, 1)[None].float()
        rgbs.append(model_mod.resize(t, h, w).round().clamp(0, 255).to(torch.uint8)[0])
        depth = clean_depth(depth)
        depths.append(torch.from_numpy(cv2.resize(depth, (w, h), interpolation=cv2.INTER_AREA)).half()[None])
        for k in model_mod.FIELDS:
            bev[k].append(lbl[k])
            pol[k].append(lab(lbl[k]))
        fh, ok = first_hit(pol["structure"][-1], pol["observability"][-1])
        hits.append(fh)
        valids.append(ok)
        dists.append(target_distance(lbl["target"], d_fill_cells))
    return Frames(
        rgb=torch.stack(rgbs),
        depth=torch.stack(depths),
        labels={k: torch.from_numpy(np.stack(v)) for k, v in bev.items()},
        polar={k: torch.from_numpy(np.stack(v)) for k, v in pol.items()},
        first_hit=torch.from_numpy(np.stack(hits)),
        ray_valid=torch.from_numpy(np.stack(valids)),
        target_dist=torch.from_numpy(np.stack(dists)),
        meta=entries,
    )


def student_input(rgb_u8: torch.Tensor) -> torch.Tensor:
    from perception.training import model as model_mod  # torch: only when a network is asked for

    return model_mod.normalise(rgb_u8.float())


def teacher_input(rgb_u8: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    import torch

    d = depth.float() / DEPTH_CLIP_M * 2 - 1
    return torch.cat([student_input(rgb_u8), d], dim=1)


def digest(root: Path, splits: tuple[str, ...] = ("train", "val")) -> str:
    """sha256 over the manifest and every file of the given splits' frames: names the training data."""
    root = Path(root)
    man = load_manifest(root)
    worlds = {w for s in splits for w in man["splits"].get(s, [])}
    h = hashlib.sha256((root / "manifest.json").read_bytes())
    for f in man["frames"]:
        if f.get("world") in worlds:
            for key in ("rgb", "depth", "labels"):
                h.update(f[key].encode())
                h.update((root / f[key]).read_bytes())
    return h.hexdigest()
