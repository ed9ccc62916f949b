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


@pytest.fixture(scope="module")
def base_and_sonar(synth_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the model.pt of one base run of the micro config on the generated set, a sonar-labelled copy of that set),
    shared by the fine-tunes below: `--base-from` takes the weights, and each fine-tune's own config (the same
    network, other loss weights) decides what it trains."""
    tmp = tmp_path_factory.mktemp("ft-base")
    cfg = tmp / "micro.toml"
    cfg.write_text(micro_toml("ft", 1))
    r = run_cli("train", str(cfg), "--data", str(synth_data), "--out", str(tmp / "base"), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return tmp / "base" / "model.pt", _sonar_labelled(synth_data, tmp / "sonar")


def _config(tmp_path: Path, extra: str) -> Path:
    """The micro config with `extra` after its [train] keys."""
    cfg = tmp_path / "micro.toml"
    cfg.write_text(micro_toml("ft", 1, extra))
    return cfg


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


def test_cli_fine_tunes_on_sonar_labels_with_those_terms_off(base_and_sonar: tuple[Path, Path],
                                                            tmp_path: Path) -> None:
    base, sonar = base_and_sonar
    cfg = _config(tmp_path, "[weights]\nsfp = 0.5\ntgt = 0.3\ndistill = 0.5\n")
    out = tmp_path / "ft"
    r = run_cli("train", str(cfg), "--data", str(sonar), "--base-from", str(base), "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "off: task_target, sfp, tgt, distill" in r.stdout
    assert not (out / "teacher.pt").exists() and not (out / "base.pt").exists()  # no teacher, no base stage
    ck = torch.load(out / "model.pt", weights_only=False)
    assert ck["config"]["task"]["target"] == 0.0 and ck["config"]["weights"]["distill"] == 0.0
    recs = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in recs if r.get("stage") == "nav" and "step" in r]
    keys = set().union(*steps)
    assert steps and "task_structure" in keys and not {"task_target", "sfp", "tgt", "distill"} & keys, keys


def test_the_unlabelled_anchor_holds_the_target_head_that_sonar_labels_cannot_supervise(
        synth_data: Path, tiny_config: Path) -> None:
    """With anchor_heads = "unlabelled" the nav objective on a sonar set pulls a target head that moved away from the
    frozen model back (the anchor's gradient reaches it); with the paper's occupancy anchor nothing does (stop 23's
    fine-tune lost its target IoU from the first epoch)."""
    from perception.training import dataset as ds
    from perception.training import settings, train
    from perception.training.model import AquaBevNet

    cfg, _ = settings.load(tiny_config)
    sonar_man = {"labels": {"fields": ["structure", "observability"]}}
    paper, _ = train.for_labels(cfg, sonar_man)
    d = settings.to_dict(paper)
    d["weights"]["anchor_heads"] = "unlabelled"
    held = settings.from_dict(d)
    torch.manual_seed(0)
    fr = ds.load_split(synth_data, "train", (40, 64))
    frozen = AquaBevNet(train.model_config(cfg)).eval()
    grads = {}
    for name, c in (("paper", paper), ("unlabelled", held)):
        net = AquaBevNet(train.model_config(cfg)).eval()
        net.load_state_dict(frozen.state_dict())
        with torch.no_grad():
            net.heads.bias[2] += 3.0  # the target head drifted
        idx = np.arange(len(fr))
        static = train.StaticTargets(fr, frozen, None, anchor_all=c.weights.anchor_heads == "unlabelled")
        batch = train.make_batch(fr, idx, None, static)
        loss, parts = train.Objective("nav", c, net.grid, frozen, None)(net, batch)
        net.zero_grad()
        loss.backward()
        grads[name] = float(net.heads.bias.grad[2])
        assert "anchor" in parts
    assert grads["paper"] == pytest.approx(0.0, abs=1e-7)
    assert grads["unlabelled"] > 1e-3  # the descent direction lowers the drifted bias


def test_the_shipped_fine_tune_config_holds_the_unlabelled_heads() -> None:
    from perception.training import settings

    REPO = Path(__file__).resolve().parents[2]
    cfg, _ = settings.load(REPO / "perception" / "training" / "configs" / "v2" / "finetune_sonar.toml")
    assert cfg.weights.anchor_heads == "unlabelled"
    shipped, _ = settings.load(REPO / "perception" / "training" / "configs" / "v2" / "tgt.toml")
    assert cfg.model == shipped.model and cfg.train.lr < shipped.train.lr and cfg.train.freeze_norm_stats


def test_replay_trains_the_labelled_set_beside_the_sonar_set_with_every_term(synth_data: Path,
                                                                             base_and_sonar: tuple[Path, Path],
                                                                             tmp_path: Path) -> None:
    """`train --base-from M --replay FULL`: each nav step adds a batch of FULL's train split under the config as
    written (target terms on), next to the sonar set's batch (target terms off); a replay set that lacks fields is
    refused in one line."""
    base, sonar = base_and_sonar
    cfg = _config(tmp_path, "[weights]\nsfp = 0.5\ntgt = 0.3\n")
    out = tmp_path / "ft"
    r = run_cli("train", str(cfg), "--data", str(sonar), "--base-from", str(base), "--replay", str(synth_data),
                "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "replay:" in r.stdout
    recs = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in recs if r.get("stage") == "nav" and "step" in r and "loss" in r]
    assert steps
    for s in steps:
        assert "task_structure" in s and "task_target" not in s  # the sonar batch
        assert {"replay_task_target", "replay_sfp", "replay_tgt", "replay_anchor"} <= set(s)  # the labelled batch
        parts = sum(v for k, v in s.items() if k.startswith(("task_", "replay_", "anchor", "rad", "range_ce")))
        assert s["loss"] == pytest.approx(parts, rel=1e-4)
    assert torch.load(out / "model.pt", weights_only=False)["replay"] == str(synth_data)
    r = run_cli("train", str(cfg), "--data", str(sonar), "--base-from", str(base), "--replay", str(sonar),
                "--out", str(tmp_path / "ft2"), timeout=300)
    assert r.returncode == 2
    assert "every field" in r.stderr and "Traceback" not in r.stderr


def test_frozen_norm_statistics_stay_those_of_the_starting_weights(base_and_sonar: tuple[Path, Path],
                                                                   tmp_path: Path) -> None:
    """`[train] freeze_norm_stats`: the nav stage normalises by the base weights' BatchNorm statistics and leaves
    them as they are (its scale and shift still learn); without it, the batches move them."""
    base, sonar = base_and_sonar
    start = torch.load(base, weights_only=False)["model"]
    moved = {}
    for freeze in (True, False):
        cfg = tmp_path / f"ft-{freeze}.toml"
        cfg.write_text(micro_toml("ft", 3, f"freeze_norm_stats = {str(freeze).lower()}\n"))  # 3 steps: one-cycle's
        # first step has next to no rate
        out = tmp_path / f"ft-{freeze}"
        r = run_cli("train", str(cfg), "--data", str(sonar), "--base-from", str(base), "--out", str(out),
                    timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        end = torch.load(out / "model.pt", weights_only=False)["model"]
        stats = [k for k in start if k.endswith(("running_mean", "running_var"))]
        affine = [k for k in start if k.endswith(".weight") and k.replace(".weight", ".running_mean") in start]
        assert stats and affine
        moved[freeze] = (max(float((end[k] - start[k]).abs().max()) for k in stats),
                         max(float((end[k] - start[k]).abs().max()) for k in affine))
    assert moved[True][0] == 0.0 and moved[True][1] > 0  # statistics held, the scale learnt
    assert moved[False][0] > 0
