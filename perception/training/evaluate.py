"""`aquabev eval MODEL --data DIR [--json] [--report DIR]` and `aquabev eval --ablation RUNS ...`.

MODEL is an exported BEV model (`.onnx`, run exactly as the service runs it), a training checkpoint
(`.pt`), or a depth front end: `depth:oracle` (the simulator's true depth) or `depth:FILE.onnx` (our
monocular depth network). Every frame of the split is predicted from its full-size JPEG; the metrics are
perception/training/metrics.py's. The ablation writes `ablation.md` and BEV figures into the report folder.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bus.bev_grid import BevGrid
from perception import depth_frontend
from perception.bev import BevModel, ModelError
from perception.training import dataset as ds
from perception.training import metrics as M

Predictor = Callable[[dict[str, Any], Path], dict[str, np.ndarray]]
ARM_ORDER = ("base", "rad", "sfp", "tgt", "distill", "nav")
ARM_LABEL = {
    "base": "AquaBEV (base)",
    "rad": "+ L_rad",
    "sfp": "+ L_sfp",
    "tgt": "+ L_tgt",
    "distill": "+ distillation",
    "nav": "AquaBEV-Nav (full)",
}


class EvalError(Exception):
    pass


def load_predictor(spec: str, threads: int = 2) -> Predictor:
    if spec.startswith("depth:"):
        src = spec.removeprefix("depth:")
        front = depth_frontend.DepthFrontEnd(None if src == "oracle" else Path(src), threads=threads)
        return front.predict_frame
    path = Path(spec)
    if not path.exists():
        raise EvalError(f"{path}: no such model")
    if path.suffix == ".pt":
        return _checkpoint_predictor(path, threads)

    try:
        model = BevModel(path, threads=threads)
    except ModelError as e:
        raise EvalError(str(e)) from None

    def predict(frame: dict[str, Any], root: Path) -> dict[str, np.ndarray]:
        return model.probs(ds.read_rgb(root / frame["rgb"]))

    return predict


def _checkpoint_predictor(path: Path, threads: int) -> Predictor:
    import torch

    from perception.training import export  # torch: only for a .pt checkpoint

    torch.set_num_threads(threads)
    net, _ = export.load_checkpoint(path)
    wrapper = export.ImageToBev(net).eval()
    from perception.training.model import FIELDS  # torch: only for a .pt checkpoint

    def predict(frame: dict[str, Any], root: Path) -> dict[str, np.ndarray]:
        with torch.no_grad():
            outs = wrapper(torch.from_numpy(ds.read_rgb(root / frame["rgb"])))
        return {k: torch.sigmoid(o).numpy() for k, o in zip(FIELDS, outs, strict=True)}

    return predict


def read_labels(root: Path, frame: dict[str, Any], grid: BevGrid | None = None) -> dict[str, np.ndarray]:
    """A frame's labels (+ occupancy). With `grid`: restricted to its polar fan (`BevGrid.in_fov`), the
    cells any front end can report: the simulator also marks cells in the grid's far corners (range beyond
    r_max = x_max) observed, which no prediction on this grid can cover."""
    with np.load(root / frame["labels"]) as z:
        lbl = {k: z[k].astype(np.float32) for k in ds.LABEL_KEYS}
    if grid is not None:
        fan = grid.in_fov()
        lbl = {k: v * fan for k, v in lbl.items()}
    lbl["occupancy"] = np.maximum(lbl["structure"], lbl["target"])
    return lbl


def split_frames(data: Path, split: str) -> tuple[BevGrid, set[str], list[dict[str, Any]]]:
    """(the set's grid, the split's worlds, its frames); EvalError when the split has none."""
    man = ds.load_manifest(data)
    worlds = set(man["splits"].get(split, []))
    entries = [f for f in man["frames"] if f.get("world") in worlds]
    if not entries:
        raise EvalError(f"{data}: split {split!r} has no frames")
    return ds.grid_of(man), worlds, entries


def evaluate(
    predict: Predictor, data: Path, split: str = "test", bootstrap_n: int = 2000, keep: int = 0
) -> dict[str, Any]:
    """The protocol on one split. keep > 0 also returns that many frames' predictions (for figures)."""
    grid, worlds, entries = split_frames(data, split)
    per: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    fp: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    bearing: list[float] = []
    trajs: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for f in entries:
        trajs[(f["world"], int(f.get("traj", 0)))].append(f)
    kept: list[dict[str, Any]] = []
    world_metrics: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for frames in trajs.values():
        wm = M.WorldMap([f["pose"] for f in frames], grid)
        for i, f in enumerate(frames):
            probs = predict(f, data)
            lbl = read_labels(data, f, grid)
            for k, mets in M.frame_metrics(probs, lbl).items():
                for name, v in mets.items():
                    per[k][name].append(v)
            for k in ("structure", "target"):
                for cause, n in M.fp_decomposition(probs[k], lbl[k], lbl["observability"], grid).items():
                    fp[k][cause] += n
            bearing += M.same_bearing_range_error(probs["structure"], lbl["structure"], lbl["observability"], grid)
            wm.add(i, probs, lbl)
            if len(kept) < keep:
                kept.append({"frame": f, "probs": probs, "labels": lbl})
        for k, mets in wm.metrics().items():
            for name, v in mets.items():
                world_metrics[k][name].append(v)
    out: dict[str, Any] = {
        "split": split,
        "frames": len(entries),
        "trajectories": len(trajs),
        "worlds": sorted(worlds),
        "per_frame": {},
        "noise_floor_iou": {},
        "world_maps": {},
        "fp_decomposition": {},
    }
    for k, mets in per.items():
        out["per_frame"][k] = {name: M.nanmean(v) for name, v in mets.items()}
        out["noise_floor_iou"][k] = M.bootstrap_std(np.array(mets["iou"]), n=bootstrap_n)
    for k, mets in world_metrics.items():
        out["world_maps"][k] = {name: M.nanmean(v) for name, v in mets.items()}
    for k, causes in fp.items():
        total = sum(causes.values())
        out["fp_decomposition"][k] = {
            "false_positive_cells": total,
            **{c: (n / total if total else math.nan) for c, n in causes.items()},
        }
    out["same_bearing_range_error_m"] = float(np.median(bearing)) if bearing else math.nan
    if keep:
        out["_kept"] = kept
    return out


def paired(
    predict: Predictor, against: Predictor, data: Path, split: str = "test", bootstrap_n: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """Two predictors on the same frames: per field the mean per-frame IoU of each, their difference (predict −
    against, over the frames where both are defined) and its paired noise floor, the bootstrap std of the mean
    difference over frame resamples drawn for both at once. Far tighter than either one's own floor, since the
    frames' own difficulty cancels; beyond the floor when the difference's magnitude exceeds it (the ablation's
    rule)."""
    grid, worlds, entries = split_frames(data, split)
    ious: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for f in entries:
        lbl = read_labels(data, f, grid)
        a, b = M.frame_metrics(predict(f, data), lbl), M.frame_metrics(against(f, data), lbl)
        for k in a:
            ious[k].append((a[k]["iou"], b[k]["iou"]))
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {"split": split, "frames": len(entries), "fields": {}}
    for k, pairs in ious.items():
        v = np.array(pairs, float)
        both = v[~np.isnan(v).any(axis=1)]
        d = both[:, 0] - both[:, 1]
        means = [d[rng.integers(0, len(d), len(d))].mean() for _ in range(bootstrap_n)] if len(d) else []
        floor = float(np.std(means)) if means else math.nan
        delta = float(d.mean()) if len(d) else math.nan
        out["fields"][k] = {
            "iou": M.nanmean(v[:, 0]),
            "iou_against": M.nanmean(v[:, 1]),
            "delta": delta,
            "paired_floor": floor,
            "beyond_floor": bool(len(d) and abs(delta) > floor),
            "frames_compared": int(len(d)),
        }
    return out


def paired_table(name: str, against: str, r: dict[str, Any]) -> str:
    lines = [
        f"{name} against {against}, split {r['split']} ({r['frames']} frames): mean per-frame IoU %, the difference "
        "over the frames where both are defined, its paired noise floor (bootstrap std); * beyond the floor",
        "",
        "| field | model | against | difference | paired floor |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k, f in r["fields"].items():
        star = " *" if f["beyond_floor"] else ""
        lines.append(
            f"| {k} | {pct(f['iou'])} | {pct(f['iou_against'])} | {f['delta'] * 100:+.2f}{star}"
            f" | ± {f['paired_floor'] * 100:.2f} |"
        )
    return "\n".join(lines) + "\n"


def pct(v: float) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.1f}"


def table(rows: list[tuple[str, dict[str, Any]]]) -> str:
    """Markdown: per-frame IoU/P/R (%) of each field, mass ratio, noise floor, world maps, FP split."""
    lines = [
        "| arm | occ IoU | occ P | occ R | str IoU | str P | str R | str mass | tgt IoU | tgt P | tgt R |"
        " tgt mass |"
        " ±str | ±tgt |",
        "|" + "---|" * 14,
    ]
    for name, r in rows:
        pf, nf = r["per_frame"], r["noise_floor_iou"]
        cells = []
        for k in ("occupancy", "structure", "target"):
            m = pf.get(k, {})
            cells += [
                pct(m.get("iou", math.nan)),
                pct(m.get("precision", math.nan)),
                pct(m.get("recall", math.nan)),
            ]
            if k != "occupancy":
                cells.append(f"{m.get('mass_ratio', math.nan):.2f}")
        cells += [pct(nf.get("structure", math.nan)), pct(nf.get("target", math.nan))]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Accumulated world maps (mean over trajectories), %:",
        "",
        "| arm | str max IoU | str max P | str mean IoU | str mean P | tgt max IoU | tgt max P |"
        " tgt mean IoU |"
        " tgt mean P |",
        "|" + "---|" * 9,
    ]
    for name, r in rows:
        w = r["world_maps"]
        cells = [
            pct(w.get(k, {}).get(m, math.nan))
            for k in ("structure", "target")
            for m in ("max_iou", "max_precision", "mean_iou", "mean_precision")
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "False positives by cause (% of FP cells) and same-bearing range error:",
        "",
        "| arm | str extent | str range | str halluc. | tgt extent | tgt range | tgt halluc. | str range err m |",
        "|" + "---|" * 8,
    ]
    for name, r in rows:
        d = r["fp_decomposition"]
        cells = [
            pct(d.get(k, {}).get(c, math.nan))
            for k in ("structure", "target")
            for c in ("extent", "range", "hallucination")
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {r['same_bearing_range_error_m']:.2f} |")
    return "\n".join(lines) + "\n"


def _bev_rgb(fields: dict[str, np.ndarray], scale: int = 3) -> np.ndarray:
    """Structure red, target green, observability grey; forward up."""
    obs, s, t = (fields[k][::-1] for k in ("observability", "structure", "target"))
    img = np.stack([obs * 60 + s * 195, obs * 60 + t * 195, obs * 60], axis=-1).clip(0, 255).astype(np.uint8)
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def figure(data: Path, kept_by_arm: list[tuple[str, list[dict[str, Any]]]], out: Path) -> None:
    """Rows: frames; columns: camera image, truth, each arm's prediction."""
    rows, widths = [], []
    n = min(len(k) for _, k in kept_by_arm)
    for i in range(n):
        first = kept_by_arm[0][1][i]
        bev = _bev_rgb(first["labels"])
        h = bev.shape[0]
        rgb = ds.read_rgb(data / first["frame"]["rgb"])
        rgb = cv2.resize(rgb, (int(rgb.shape[1] * h / rgb.shape[0]), h))
        cells = [
            np.pad(c, ((2, 2), (2, 2), (0, 0))) for c in [rgb, bev] + [_bev_rgb(k[i]["probs"]) for _, k in kept_by_arm]
        ]
        widths = [c.shape[1] for c in cells]
        rows.append(np.concatenate(cells, axis=1))
    header = np.zeros((24, rows[0].shape[1], 3), np.uint8)
    x = 0
    for name, w in zip(["camera", "truth"] + [a for a, _ in kept_by_arm], widths, strict=True):
        cv2.putText(header, name[:22], (x + 4, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        x += w
    img = np.concatenate([header, *rows], axis=0)
    cv2.imwrite(str(out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def _json_ready(r: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in r.items() if not k.startswith("_")}


def ablation(
    runs: Path,
    data: Path,
    report: Path,
    baselines: list[str],
    split: str = "test",
    bootstrap_n: int = 2000,
    threads: int = 2,
) -> str:
    """Evaluate RUNS/<arm>/model.onnx (else model.pt) for each arm of ARM_ORDER there, then the baselines."""
    arms = [runs / a for a in ARM_ORDER if (runs / a).is_dir()]
    specs: list[tuple[str, str]] = []
    for d in arms:
        m = d / "model.onnx" if (d / "model.onnx").exists() else d / "model.pt"
        if m.exists():
            specs.append((ARM_LABEL.get(d.name, d.name), str(m)))
    specs += [(b, b) for b in baselines]
    if not specs:
        raise EvalError(f"{runs}: no arm folders with model.onnx or model.pt")
    report.mkdir(parents=True, exist_ok=True)
    rows, kept = [], []
    for name, spec in specs:
        r = evaluate(load_predictor(spec, threads), data, split, bootstrap_n, keep=4)
        kept.append((name, r.pop("_kept")))
        rows.append((name, r))
        print(
            f"evaluated {name}: structure IoU {pct(r['per_frame']['structure']['iou'])}, "
            f"target IoU {pct(r['per_frame']['target']['iou'])}",
            flush=True,
        )
    md = f"# Objective ablation on `{data.name}` ({split} split)\n\n" + table(rows)
    (report / "ablation.md").write_text(md)
    (report / "ablation.json").write_text(json.dumps({n: r for n, r in rows}, indent=1))
    figure(data, kept, report / "ablation_bev.png")
    return md
