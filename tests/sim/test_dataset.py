"""Datasets: the manifest lists every file, splits are disjoint by world, runs are deterministic; labels agree."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tests.conftest import run_cli


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def test_dataset_manifest_and_splits(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    worlds = "L-1,S-2,pool"
    r = run_cli("sim", "dataset", "--out", str(out), "--worlds", worlds, "--frames-per-world", "6", "--quiet",
                timeout=300)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "manifest.json").read_text())
    assert set(m["files"]) == _files(out)  # every file listed, nothing listed that is not there
    assert m["version"] == 1 and m["grid"]["n_azimuth"] == 48 and m["camera"]["width"] == 320
    split_sets = [set(v) for v in m["splits"].values()]
    assert set().union(*split_sets) == set(worlds.split(","))
    assert sum(len(s) for s in split_sets) == 3  # disjoint
    assert {f["world"] for f in m["frames"]} <= set(worlds.split(","))
    f0 = m["frames"][0]
    for key in ("rgb", "depth", "seg", "labels"):
        assert (out / f0[key]).exists()
    lab = np.load(out / f0["labels"])
    assert set(lab.files) == {"structure", "target", "observability", "geom_structure", "geom_target",
                              "geom_observability"}
    assert lab["structure"].shape == (64, 64) and lab["structure"].dtype == np.uint8
    depth = np.load(out / f0["depth"])
    assert depth.dtype == np.float32 and depth.shape == (180, 320)
    # deterministic: the same command line gives the same bytes
    out2 = tmp_path / "ds2"
    r = run_cli("sim", "dataset", "--out", str(out2), "--worlds", worlds, "--frames-per-world", "6", "--quiet",
                timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads((out2 / "manifest.json").read_text()) == m
    for f in m["frames"]:
        assert (out2 / f["rgb"]).read_bytes() == (out / f["rgb"]).read_bytes()
        a, b = np.load(out / f["labels"]), np.load(out2 / f["labels"])  # npz zips carry a write time: compare arrays
        assert all(np.array_equal(a[k], b[k]) for k in a.files)
    # labels-check reads it back
    r = run_cli("sim", "labels-check", str(out), "--json")
    assert r.returncode == 0, r.stderr
    assert set(json.loads(r.stdout)["iou"]) == {"structure", "target", "observability"}


def test_paper_split_over_ten_worlds() -> None:
    from sim_shim.dataset import DEFAULT_WORLDS, splits_for

    s = splits_for(DEFAULT_WORLDS)
    assert (len(s["train"]), len(s["val"]), len(s["test"])) == (6, 2, 2)
    assert not (set(s["train"]) & set(s["val"]) or set(s["train"]) & set(s["test"]) or set(s["val"]) & set(s["test"]))


def test_bad_input_exits_2(tmp_path: Path) -> None:
    r = run_cli("sim", "dataset", "--out", str(tmp_path / "x"), "--worlds", "Q-1")
    assert r.returncode == 2 and "world id" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("sim", "labels-check", str(tmp_path / "nothing"))
    assert r.returncode == 2 and "manifest.json" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("sim", "world", "Z-9", "--out", str(tmp_path / "w"))
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_world_command_writes_description_mjcf_and_picture(tmp_path: Path) -> None:
    r = run_cli("sim", "world", "E-2", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    desc = json.loads((tmp_path / "E-2.json").read_text())
    assert desc["id"] == "E-2" and desc["targets"]
    assert (tmp_path / "E-2.xml").read_text().startswith("<mujoco")
    assert (tmp_path / "E-2_top.png").stat().st_size > 1000
