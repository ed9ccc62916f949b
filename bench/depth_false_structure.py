"""False structure of the oracle depth front end (the simulator's true depth) against the simulator's geometry
labels, for the former ground rule (`ground="ring"`, per-range-ring floor percentile) and the local ground
model (`ground="local"`, perception/depth_frontend.py's default).

    aquabev sim dataset --out /tmp/dfs_data --worlds L-1,S-1,O-1,K-1,E-1,E-2 --frames-per-world 20 --quiet
    PYTHONPATH=. python bench/depth_false_structure.py --data /tmp/dfs_data [--json OUT]

Every frame of the dataset (all splits) goes through `DepthFrontEnd.predict_frame` (true depth, the
simulator's segmentation), scored inside the grid's polar fan (`BevGrid.in_fov`) against the frame's
`geom_structure` / `geom_observability` labels (sim_shim/truth.py's ray-cast geometry labels):

- false structure: predicted structure cells farther than --tol-m from every true structure cell (as
  perception/training/metrics.py's fp_causes `range` + `hallucination`, not `extent`: walls the front end
  invents, not a structure drawn a cell too wide); `strict` counts every predicted cell the label lacks;
- missed structure: true structure cells (observed) with no predicted structure cell within --tol-m;
- structure IoU: per frame over the observed cells (as `aquabev eval`), the mean over frames where defined.

Areas in m² (cells × cell_m²); per frame = the mean over frames; % = of the summed true structure area.
Also the front end's median time per frame (`predict_frame`, reading the frame's files included). With
--depth-model the learned-depth front end (our depth network on the JPEG) is scored the same way. Results
go into docs/perception.md by hand.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

# name → DepthFrontEnd keyword arguments
VARIANTS: dict[str, dict[str, Any]] = {
    "ring (former)": {"ground": "ring"},
    "local (default)": {"ground": "local"},
    "local, no fit": {"ground": "local", "ground_fit": False},
}


def score(
    pred: np.ndarray, truth: np.ndarray, observed: np.ndarray, fan: np.ndarray, cell_m: float, tol_m: float
) -> dict[str, int]:
    """Cell counts of one frame: predicted, true, false (beyond tol_m of truth), strict false, missed, and the
    intersection and union of prediction and truth over the observed cells (the IoU of metrics.py)."""
    p, t = (pred > 0) & fan, (truth > 0) & fan & (observed > 0)
    seen = fan & (observed > 0)

    def dist_to(mask: np.ndarray) -> np.ndarray:
        if not mask.any():
            return np.full(mask.shape, np.inf)
        return cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5) * cell_m

    return {
        "pred": int(p.sum()),
        "true": int(t.sum()),
        "false": int((p & (dist_to(t) > tol_m)).sum()),
        "false_strict": int((p & ~t).sum()),
        "missed": int((t & (dist_to(p) > tol_m)).sum()),
        "inter": int((p & t).sum()),
        "union": int(((p & seen) | t).sum()),
    }


def run(data: Path, tol_m: float = 0.3, depth_model: Path | None = None, split: str | None = None) -> dict[str, Any]:
    from perception.depth_frontend import DepthFrontEnd
    from perception.training import dataset as ds

    man = ds.load_manifest(data)
    if split is not None:  # the frames of one split's worlds (the manifest's `splits`, by world)
        worlds = set((man.get("splits") or {}).get(split) or ())
        if not worlds:
            raise SystemExit(f"{data}: the manifest has no split {split!r} (splits: {sorted(man.get('splits') or {})})")
        man = {**man, "frames": [f for f in man["frames"] if f["world"] in worlds]}
    grid = ds.grid_of(man)
    fan = grid.in_fov()
    area = grid.cell_m**2
    out: dict[str, Any] = {
        "data": str(data),
        "frames": len(man["frames"]),
        "tol_m": tol_m,
        "split": split,
        "worlds": sorted({f["world"] for f in man["frames"]}),
        "depth": "oracle" if depth_model is None else str(depth_model),
        "ground": {},
    }
    for name, kw in VARIANTS.items():
        fe = DepthFrontEnd(depth_model, threads=2, grid=grid, **kw)
        sums = dict.fromkeys(("pred", "true", "false", "false_strict", "missed"), 0)
        frames_with_false, ms, ious = 0, [], []
        for f in man["frames"]:
            with np.load(data / f["labels"]) as z:
                truth, observed = z["geom_structure"], z["geom_observability"]
            t0 = time.perf_counter()
            pred = fe.predict_frame(f, data)["structure"]
            ms.append((time.perf_counter() - t0) * 1e3)
            s = score(pred, truth, observed, fan, grid.cell_m, tol_m)
            frames_with_false += int(s["false"] > 0)
            if s["union"]:
                ious.append(s["inter"] / s["union"])
            for k in sums:
                sums[k] += s[k]
        n = len(man["frames"])
        true_m2 = sums["true"] * area
        out["ground"][name] = {
            "false_m2_per_frame": sums["false"] * area / n,
            "false_pct_of_true": 100 * sums["false"] * area / true_m2 if true_m2 else float("nan"),
            "false_strict_m2_per_frame": sums["false_strict"] * area / n,
            "missed_m2_per_frame": sums["missed"] * area / n,
            "missed_pct_of_true": 100 * sums["missed"] * area / true_m2 if true_m2 else float("nan"),
            "true_m2_per_frame": true_m2 / n,
            "pred_m2_per_frame": sums["pred"] * area / n,
            "frames_with_false": frames_with_false,
            "structure_iou": float(np.mean(ious)) if ious else float("nan"),
            "median_ms_per_frame": float(np.median(ms)),  # predict_frame: reading the files included
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a dataset of `aquabev sim dataset`")
    ap.add_argument("--tol-m", type=float, default=0.3, help="false/missed beyond this distance (default 0.3)")
    ap.add_argument("--depth-model", type=Path, help="our depth network (ONNX) instead of the oracle's true depth")
    ap.add_argument("--split", help="only the frames of this split's worlds (e.g. test; default: every frame)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    res = run(args.data, args.tol_m, args.depth_model, args.split)
    print(f"{res['frames']} frames, worlds {','.join(res['worlds'])}, depth {res['depth']}, tolerance {res['tol_m']} m")
    print(
        "| ground | false m²/frame | false % of true | strict false m²/frame | missed m²/frame | missed % of true "
        "| true m²/frame | frames with false | structure IoU | median ms/frame |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for g, r in res["ground"].items():
        cells = [
            f"{r['false_m2_per_frame']:.3f}",
            f"{r['false_pct_of_true']:.1f}",
            f"{r['false_strict_m2_per_frame']:.3f}",
            f"{r['missed_m2_per_frame']:.3f}",
            f"{r['missed_pct_of_true']:.1f}",
            f"{r['true_m2_per_frame']:.3f}",
            f"{r['frames_with_false']}/{res['frames']}",
            f"{r['structure_iou']:.3f}",
            f"{r['median_ms_per_frame']:.1f}",
        ]
        print(f"| {g} | " + " | ".join(cells) + " |")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
