"""`aquabev train --seed`: the seed sets the initial weights and the batch order; the same seed repeats."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.perception.conftest import micro_toml

torch = pytest.importorskip("torch")

TOML = micro_toml("seedtest", nav_epochs=1)


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=False)["model"]


def test_seed_changes_the_init_and_repeats(synth_data: Path, tmp_path: Path) -> None:
    from perception.training import train

    cfg = tmp_path / "seed.toml"
    cfg.write_text(TOML)
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        runs[name] = train.train(cfg, synth_data, tmp_path / name, seed=seed, cache=tmp_path / "cache")
    a, b, c = (_weights(runs[k]) for k in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a), "the same seed gave different weights"
    assert any(not torch.equal(a[k], c[k]) for k in a if a[k].is_floating_point()), "seed 1 trained like seed 0"
    # the base stage's first step starts from the init: its logged loss differs between seeds too
    first = {}
    for k in "ac":
        line = (tmp_path / k / "metrics.jsonl").read_text().splitlines()[0]
        first[k] = __import__("json").loads(line)["loss"]
    assert first["a"] != first["c"]
    assert torch.load(runs["c"], weights_only=False)["seed"] == 1
