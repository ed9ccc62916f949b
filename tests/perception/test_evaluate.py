"""The evaluation protocol: metrics against hand-computed values, the FP causes, world maps, the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from bus.bev_grid import DEFAULT_GRID
from perception.training import evaluate as E
from perception.training import metrics as M
from tests.conftest import run_cli

G = DEFAULT_GRID


def test_field_metrics_hand_computed() -> None:
    y = np.zeros((4, 4))
    y[0, :2] = 1  # 2 true cells
    p = np.zeros((4, 4))
    p[0, 0], p[0, 2], p[1, 1] = 0.9, 0.8, 0.2  # 1 TP, 1 FP, 1 FN; 0.2 stays below the threshold
    mask = np.ones((4, 4))
    m = M.field_metrics(p, y, mask)
    assert m["iou"] == 1 / 3 and m["precision"] == 0.5 and m["recall"] == 0.5
    assert math.isclose(m["mass_ratio"], (0.9 + 0.8 + 0.2) / 2)
    mask[0, 2] = 0  # the FP cell was not observed: it does not count
    assert M.field_metrics(p, y, mask)["precision"] == 1.0
    assert math.isnan(M.field_metrics(np.zeros((4, 4)), np.zeros((4, 4)), mask)["iou"])


def test_false_positives_split_into_extent_range_and_hallucination() -> None:
    y = np.zeros(G.shape)
    y[40, 32] = 1  # a true cell straight ahead, 4 m
    p = np.zeros(G.shape)
    p[40, 34] = 1  # 0.2 m beside it: extent
    p[20, 32] = 1  # same bearing, 2 m nearer: range
    p[30, 10] = 1  # far off to the left: hallucination
    d = M.fp_decomposition(p, y, np.ones(G.shape), G)
    assert d == {"extent": 1, "range": 1, "hallucination": 1}
    nearer = np.zeros(G.shape)
    nearer[20, 32] = 1
    errs = M.same_bearing_range_error(nearer, y, np.ones(G.shape), G)
    assert len(errs) == 1 and abs(errs[0] - 2.0) < 0.05


def test_bootstrap_noise_floor_shrinks_with_more_frames() -> None:
    rng = np.random.default_rng(0)
    small, large = rng.random(20), rng.random(2000)
    assert M.bootstrap_std(large, 500) < M.bootstrap_std(small, 500)
    assert M.bootstrap_std(np.full(50, 0.3), 200) < 1e-12


def test_world_map_of_a_perfect_predictor_is_perfect(synth_data: Path) -> None:
    def truth(frame: dict, root: Path) -> dict[str, np.ndarray]:  # the truth where the camera saw
        lbl = E.read_labels(root, frame)
        return {k: v * lbl["observability"] for k, v in lbl.items()}

    r = E.evaluate(truth, synth_data, "test", bootstrap_n=50)
    for k in ("structure", "target"):
        assert r["per_frame"][k]["iou"] == 1.0 and r["per_frame"][k]["mass_ratio"] == 1.0
        assert r["world_maps"][k]["max_iou"] == 1.0 and r["world_maps"][k]["max_precision"] == 1.0
        assert r["fp_decomposition"][k]["false_positive_cells"] == 0
    assert r["noise_floor_iou"]["structure"] == 0.0


def test_labels_beyond_the_fan_are_not_scored(synth_data: Path, tmp_path: Path) -> None:
    """Cells in the grid's far corners (range > r_max) marked observed with structure by the simulator:
    the evaluation leaves them out, so the truth inside the fan still scores perfectly."""
    import json
    import shutil

    root = tmp_path / "data"
    shutil.copytree(synth_data, root)
    man = json.loads((root / "manifest.json").read_text())
    corner = ~G.in_fov() & (G.cell_polar[0] > G.r_max_m) & (np.abs(G.cell_polar[1]) < np.radians(40))
    assert corner.sum() > 100
    for f in man["frames"]:
        with np.load(root / f["labels"]) as z:
            lbl = {k: z[k].copy() for k in z.files}
        lbl["observability"][corner] = 1
        lbl["structure"][corner] = 1
        np.savez_compressed(root / f["labels"], **lbl)
    f0 = man["frames"][0]
    assert (E.read_labels(root, f0)["structure"][corner] == 1).all()
    assert not E.read_labels(root, f0, G)["structure"][~G.in_fov()].any()

    def truth(frame: dict, data: Path) -> dict[str, np.ndarray]:  # the truth inside the fan
        lbl = E.read_labels(data, frame)
        return {k: v * lbl["observability"] * G.in_fov() for k, v in lbl.items()}

    r = E.evaluate(truth, root, "test", bootstrap_n=10)
    assert r["per_frame"]["structure"]["recall"] == 1.0 and r["per_frame"]["structure"]["iou"] == 1.0


def test_paired_comparison_on_the_same_frames(synth_data: Path) -> None:
    """`paired`: the truth against a copy that misses every structure cell of the even frames' first half of rows:
    the difference is what that costs, frame by frame, and beyond its paired floor; the truth against itself
    differs by nothing, floor 0, not beyond."""

    def truth(frame: dict, root: Path) -> dict[str, np.ndarray]:
        lbl = E.read_labels(root, frame)
        return {k: v * lbl["observability"] for k, v in lbl.items()}

    def worse(frame: dict, root: Path) -> dict[str, np.ndarray]:
        out = truth(frame, root)
        if int(frame["index"]) % 2 == 0:
            out["structure"] = out["structure"].copy()
            out["structure"][: out["structure"].shape[0] // 2] = 0
        return out

    same = E.paired(truth, truth, synth_data, "test", bootstrap_n=50)
    assert same["fields"]["structure"]["delta"] == 0.0 and same["fields"]["structure"]["paired_floor"] == 0.0
    assert not same["fields"]["structure"]["beyond_floor"]
    r = E.paired(truth, worse, synth_data, "test", bootstrap_n=200)
    f = r["fields"]["structure"]
    alone = E.evaluate(worse, synth_data, "test", bootstrap_n=10)["per_frame"]["structure"]["iou"]
    assert f["iou"] == 1.0 and f["iou_against"] == alone < 1.0
    assert f["delta"] > 0 and f["beyond_floor"]
    assert r["fields"]["target"]["delta"] == 0.0  # the target untouched


def test_eval_cli_json_and_report(synth_data: Path, tmp_path: Path) -> None:
    r = run_cli(
        "eval",
        "depth:oracle",
        "--data",
        str(synth_data),
        "--json",
        "--bootstrap",
        "50",
        "--report",
        str(tmp_path / "rep"),
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["frames"] == 4 and out["model"] == "depth:oracle"
    assert 0 < out["per_frame"]["structure"]["iou"] <= 1 and 0 < out["per_frame"]["target"]["precision"] <= 1
    assert (tmp_path / "rep" / "eval.md").read_text().startswith("| arm |")
    bad = run_cli("eval", "depth:oracle", "--data", str(tmp_path))
    assert bad.returncode == 2 and "manifest.json" in bad.stderr and "Traceback" not in bad.stderr
    r = run_cli("eval", "depth:oracle", "--data", str(synth_data), "--against", "depth:oracle", "--json",
                "--bootstrap", "20")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["against"] == "depth:oracle" and out["fields"]["structure"]["delta"] == 0.0
    r = run_cli("eval", "depth:oracle", "--data", str(synth_data), "--against", "depth:oracle")
    assert r.returncode == 0 and "paired floor" in r.stdout


def test_ablation_writes_table_and_figure(synth_data: Path, tiny_onnx: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for arm in ("base", "nav"):
        (runs / arm).mkdir(parents=True)
        (runs / arm / "model.onnx").write_bytes(tiny_onnx.read_bytes())
    md = E.ablation(runs, synth_data, tmp_path / "rep", ["depth:oracle"], bootstrap_n=20, threads=1)
    lines = [ln for ln in md.splitlines() if ln.startswith("| AquaBEV") or ln.startswith("| depth")]
    assert [ln.split("|")[1].strip() for ln in lines[:3]] == [
        "AquaBEV (base)",
        "AquaBEV-Nav (full)",
        "depth:oracle",
    ]
    import cv2

    img = cv2.imread(str(tmp_path / "rep" / "ablation_bev.png"))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 4 * 192
