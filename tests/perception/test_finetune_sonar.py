"""Fine-tuning on a set with sonar labels (structure and observability only): the terms that need target labels
or the true depth are off, so the zeros in the unlabelled fields teach nothing; a set with every field keeps them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from tests.conftest import run_cli  # noqa: E402
from tests.perception.conftest import micro_toml  # noqa: E402


def _sonar_labelled(src: Path, dst: Path) -> Path:
    """A copy of a generated set whose manifest says its labels are the sonar's (structure, observability)."""
    shutil.copytree(src, dst)
    man = json.loads((dst / "manifest.json").read_text())
    man["labels"] = {"source": "sonar", "fields": ["structure", "observability"], "depth": "none (zeros)"}
    (dst / "manifest.json").write_text(json.dumps(man))
    return dst


def test_target_and_distillation_terms_are_off_without_target_labels(synth_data: Path, tiny_config: Path,
                                                                     tmp_path: Path) -> None:
    from perception.training import dataset as ds
    from perception.training import settings, train
    from perception.training.model import AquaBevNet

    cfg, _ = settings.load(tiny_config)
    full_man = ds.load_manifest(synth_data)
    assert train.for_labels(cfg, full_man) == (cfg, [])  # every field labelled: unchanged
    sonar = _sonar_labelled(synth_data, tmp_path / "sonar")
    masked, off = train.for_labels(cfg, ds.load_manifest(sonar))
    assert set(off) == {"task_target", "sfp", "tgt", "distill"}  # the tiny config's occupancy task weight is 0
    assert masked.weights.rad == cfg.weights.rad and masked.weights.anchor == cfg.weights.anchor

    torch.manual_seed(0)
    fr = ds.load_split(synth_data, "train", (40, 64))
    net = AquaBevNet(train.model_config(cfg)).eval()
    frozen = AquaBevNet(train.model_config(cfg)).eval()
    teacher = AquaBevNet(train.model_config(cfg, in_channels=4)).eval()
    batch = train.make_batch(fr, np.arange(len(fr)))
    assert float(batch["bev_target"].sum()) > 0  # the generated set has targets
    no_target = dict(batch)
    no_target["bev_target"] = torch.zeros_like(batch["bev_target"])
    no_target["pol_target"] = torch.zeros_like(batch["pol_target"])
    no_target["target_dist"] = torch.full_like(batch["target_dist"], 1e3)
    no_target["depth"] = torch.zeros_like(batch["depth"])
    with torch.no_grad():
        full = train.Objective("nav", cfg, net.grid, frozen, teacher)
        loss_a, parts = full(net, batch)
        loss_b, _ = full(net, no_target)
        assert {"task_target", "sfp", "tgt", "distill"} <= set(parts)
        assert abs(float(loss_a) - float(loss_b)) > 1e-4  # with every term, zeroed targets change the loss
        part = train.Objective("nav", masked, net.grid, frozen, teacher)
        loss_a, parts = part(net, batch)
        loss_b, _ = part(net, no_target)
        assert not {"task_target", "sfp", "tgt", "distill"} & set(parts)
        assert {"task_structure", "task_observability", "anchor", "rad", "range_ce"} <= set(parts)
        assert float(loss_a) == pytest.approx(float(loss_b), abs=1e-6)  # the target labels and depth teach nothing


def test_cli_fine_tunes_on_sonar_labels_with_those_terms_off(synth_data: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "micro.toml"
    cfg.write_text(micro_toml("ft", 1, "[weights]\nsfp = 0.5\ntgt = 0.3\ndistill = 0.5\n"))
    base = tmp_path / "base"
    r = run_cli("train", str(cfg), "--data", str(synth_data), "--out", str(base), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    sonar = _sonar_labelled(synth_data, tmp_path / "sonar")
    out = tmp_path / "ft"
    r = run_cli("train", str(cfg), "--data", str(sonar), "--base-from", str(base / "model.pt"), "--out", str(out),
                timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "off: task_target, sfp, tgt, distill" in r.stdout
    assert not (out / "teacher.pt").exists() and not (out / "base.pt").exists()  # no teacher, no base stage
    ck = torch.load(out / "model.pt", weights_only=False)
    assert ck["config"]["task"]["target"] == 0.0 and ck["config"]["weights"]["distill"] == 0.0
    recs = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in recs if r.get("stage") == "nav" and "step" in r]
    keys = set().union(*steps)
    assert steps and "task_structure" in keys and not {"task_target", "sfp", "tgt", "distill"} & keys, keys
