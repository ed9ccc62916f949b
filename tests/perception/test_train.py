"""Training smoke runs on a tiny generated dataset: the loss goes down, runs resume, bad input is refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from tests.conftest import run_cli  # noqa: E402


def test_a_few_steps_reduce_the_loss(synth_data: Path, tiny_config: Path, tmp_path: Path) -> None:
    from perception.training import dataset as ds
    from perception.training import settings, train
    from perception.training.model import AquaBevNet

    cfg, _ = settings.load(tiny_config)
    torch.manual_seed(0)
    fr = ds.load_split(synth_data, "train", (40, 64))
    net = AquaBevNet(train.model_config(cfg))
    frozen = AquaBevNet(train.model_config(cfg)).eval()
    teacher = AquaBevNet(train.model_config(cfg, in_channels=4)).eval()
    obj = train.Objective("nav", cfg, net.grid, frozen, teacher)
    batch = train.make_batch(fr, np.arange(len(fr)))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    first, parts = obj(net, batch)
    assert {
        "task_structure",
        "task_target",
        "task_observability",
        "anchor",
        "rad",
        "sfp",
        "tgt",
        "distill",
        "range_ce",
    } <= set(parts)
    losses = []
    for _ in range(20):
        loss, _ = obj(net, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-3:]) < 0.75 * float(first.detach()), losses


def test_cli_trains_resumes_and_logs(synth_data: Path, tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_cli("train", str(tiny_config), "--data", str(synth_data), "--out", str(out), "--seed", "1", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    for f in ("base.pt", "teacher.pt", "nav.pt", "model.pt", "metrics.jsonl"):
        assert (out / f).exists(), f
    recs = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert {r["stage"] for r in recs} == {"base", "teacher", "nav"}
    assert any("val_structure_iou" in r for r in recs)
    ck = torch.load(out / "model.pt", weights_only=False)
    assert len(ck["data_digest"]) == 64 and ck["arm"] == "tiny" and ck["camera"]["width"] == 128
    # a second run finds every stage done and does not train again
    n = len(recs)
    r = run_cli("train", str(tiny_config), "--data", str(synth_data), "--out", str(out), timeout=300)
    assert r.returncode == 0 and "already trained" in r.stdout
    assert len((out / "metrics.jsonl").read_text().splitlines()) == n


def test_train_refuses_bad_config_and_data(synth_data: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('arm = "x"\n[weights]\nradial = 1.0\n')
    r = run_cli("train", str(bad), "--data", str(synth_data), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "radial" in r.stderr and "Traceback" not in r.stderr
    good = tmp_path / "good.toml"
    good.write_text('arm = "x"\n')
    r = run_cli("train", str(good), "--data", str(tmp_path), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "manifest.json" in r.stderr and "Traceback" not in r.stderr
