"""The ablation driver (real `aquabev train` processes on a tiny dataset) and `eval --ablation`'s summary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.conftest import run_cli
from tests.perception.conftest import micro_toml


def test_driver_runs_the_arms_then_skips_finished_runs(synth_data: Path, tmp_path: Path) -> None:
    pytest.importorskip("torch")
    cfgs = tmp_path / "configs"
    cfgs.mkdir()
    (cfgs / "base.toml").write_text(micro_toml("base", nav_epochs=2, weights="[weights]\nrad = 0.0\n"))
    (cfgs / "rad.toml").write_text(micro_toml("rad", nav_epochs=2, weights="[weights]\nrad = 1.0\n"))
    runs = tmp_path / "runs"
    args = ["train", "--ablation", str(runs), "--data", str(synth_data), "--configs", str(cfgs)]
    args += ["--seeds", "0,1", "--arms", "base,rad", "--jobs", "2", "--cache", str(tmp_path / "cache")]
    r = run_cli(*args, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    for s in (0, 1):
        for arm in ("base", "rad"):
            assert (runs / f"seed{s}" / arm / "model.pt").exists(), (s, arm)
        # the rad arm started from its seed's base stage: it trained no base stage of its own
        assert not (runs / f"seed{s}" / "rad" / "base.pt").exists()
        assert "--base-from" not in (runs / f"seed{s}" / "base" / "train.log").read_text()
        rad_log = (runs / f"seed{s}" / "rad" / "train.log").read_text()
        assert f"--base-from {runs / f'seed{s}' / 'base' / 'base.pt'}" in rad_log and f"--seed {s}" in rad_log
    assert "seed1/rad [nav] epoch 2/2" in r.stdout  # a progress line per epoch
    logs = {p: p.read_text() for p in runs.rglob("metrics.jsonl")}
    # everything finished: a second call trains nothing
    r = run_cli(*args, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count("skipped") == 4 and "started" not in r.stdout
    assert {p: p.read_text() for p in runs.rglob("metrics.jsonl")} == logs
    # a removed result is the only run redone
    (runs / "seed1" / "rad" / "model.pt").unlink()
    r = run_cli(*args, "--dry-run", timeout=60)
    assert r.returncode == 0 and r.stdout.count("skipped") == 3 and "seed1/rad: to run" in r.stdout
    # and the summary reads the runs' logs
    rep = tmp_path / "report"
    r = run_cli("eval", "--ablation", str(runs), "--report", str(rep), "--last-k", "2", "--bootstrap", "200")
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((rep / "ablation_seeds.json").read_text())
    assert s["seeds"] == [0, 1] and set(s["arms"]) == {"base", "rad"}
    assert s["epochs_used"]["rad/seed0"] == 2
    assert "± " in (rep / "ablation_seeds.md").read_text()


def test_ablation_refuses_bad_arms_and_seeds(synth_data: Path, tmp_path: Path) -> None:
    base = ["train", "--ablation", str(tmp_path / "r"), "--data", str(synth_data), "--dry-run"]
    r = run_cli(*base, "--arms", "base,foo")
    assert r.returncode == 2 and "foo" in r.stderr and "Traceback" not in r.stderr
    r = run_cli(*base, "--seeds", "0,x")
    assert r.returncode == 2 and "--seeds" in r.stderr and "Traceback" not in r.stderr


def _records(means: dict[str, list[float]], n_frames: int, spread: float) -> dict:
    """Synthetic nav-stage epoch records: arm → per-seed structure IoU; per-frame IoUs around the mean."""
    import numpy as np

    rng = np.random.default_rng(0)
    out = {}
    for arm, per_seed in means.items():
        for seed, m in enumerate(per_seed):
            frames = list(np.clip(m + spread * rng.standard_normal(n_frames), 0, 1))
            recs = []
            for e in range(6):
                v = m + (0.2 if e < 3 else 0.0)  # early epochs are off: only the last K count
                recs.append(
                    {
                        "epoch": e,
                        "val_structure_iou": v,
                        "val_target_iou": v,
                        "val_occupancy_iou": v,
                        "val_frame_iou": {k: frames for k in ("structure", "target", "occupancy")},
                    }
                )
            out[(arm, seed)] = recs
    return out


def test_floor_marks_small_differences_as_not_significant() -> None:
    from perception.training import ablation

    # per-frame spread 0.2 over 100 frames: a floor near 0.02
    recs = _records({"base": [0.50, 0.51, 0.49], "rad": [0.505, 0.515, 0.495], "tgt": [0.60, 0.61, 0.59]}, 100, 0.2)
    s = ablation.summarise(recs, last_k=3, bootstrap_n=500)
    floor = s["noise_floor_iou"]["structure"]
    assert 0.01 < floor < 0.04
    assert math.isclose(s["arms"]["base"]["structure"]["mean"], 0.50, abs_tol=1e-9)  # the early epochs left out
    assert math.isclose(s["arms"]["base"]["structure"]["std_over_seeds"], 0.01, abs_tol=1e-9)
    pairs = {(p["a"], p["b"]): p["structure"] for p in s["pairs"]}
    assert math.isclose(pairs[("base", "rad")]["delta"], 0.005, abs_tol=1e-9)
    assert pairs[("base", "rad")]["beyond_floor"] is False
    assert pairs[("base", "tgt")]["beyond_floor"] is True and pairs[("rad", "tgt")]["beyond_floor"] is True
    md = ablation.markdown(s)
    assert "| base | tgt | 10.0 ± 0.0 * |" in md and "| base | rad | 0.5 ± 0.0 |" in md
    # the same differences over fewer, noisier frames fall below the floor
    s = ablation.summarise(
        _records({"base": [0.5, 0.51, 0.49], "tgt": [0.6, 0.61, 0.59]}, 10, 0.5), last_k=3, bootstrap_n=500
    )
    assert s["noise_floor_iou"]["structure"] > 0.1
    assert s["pairs"][0]["structure"]["beyond_floor"] is False
