"""The memory-mapped split cache gives exactly the tensors of the uncached loader, and is keyed by the data."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")


def _same(a, b) -> None:  # type: ignore[no-untyped-def]
    from perception.training.dataset import Frames

    assert isinstance(a, Frames) and isinstance(b, Frames)
    for k in ("rgb", "depth", "first_hit", "ray_valid", "target_dist"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape and torch.equal(x, y), k
    assert a.labels.keys() == b.labels.keys() and a.polar.keys() == b.polar.keys()
    for k in a.labels:
        assert torch.equal(a.labels[k], b.labels[k]) and torch.equal(a.polar[k], b.polar[k]), k
    assert a.meta == b.meta


def test_cache_gives_the_uncached_tensors(synth_data: Path, tmp_path: Path) -> None:
    from perception.training import dataset as ds

    plain = ds.load_split(synth_data, "train", (40, 64), stride=2)
    cache = tmp_path / "cache"
    built = ds.load_split(synth_data, "train", (40, 64), stride=2, cache=cache)
    (folder,) = [p for p in cache.iterdir() if not p.name.startswith(".")]
    assert (folder / "rgb.npy").exists() and (folder / "meta.json").exists()
    mapped = ds.load_split(synth_data, "train", (40, 64), stride=2, cache=cache)
    _same(plain, built)
    _same(plain, mapped)
    # another input size, selection or split is another cache entry
    ds.load_split(synth_data, "train", (40, 64), stride=1, cache=cache)
    ds.load_split(synth_data, "val", (40, 64), stride=2, cache=cache)
    ds.load_split(synth_data, "train", (36, 64), stride=2, cache=cache)
    assert len([p for p in cache.iterdir() if not p.name.startswith(".")]) == 4


def test_changed_data_is_not_read_from_a_stale_cache(synth_data: Path, tmp_path: Path) -> None:
    from perception.training import dataset as ds

    data = tmp_path / "data"
    shutil.copytree(synth_data, data)
    cache = tmp_path / "cache"
    before = ds.load_split(data, "train", (40, 64), cache=cache)
    man = json.loads((data / "manifest.json").read_text())
    f0 = next(f for f in man["frames"] if f["world"] in man["splits"]["train"])
    with np.load(data / f0["labels"]) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["structure"] = 1 - arrays["structure"]
    np.savez(data / f0["labels"], **arrays)
    after = ds.load_split(data, "train", (40, 64), cache=cache)
    _same(after, ds.load_split(data, "train", (40, 64)))
    assert not torch.equal(before.labels["structure"], after.labels["structure"])
