"""The ONNX contract: uint8 HWC in, per-field logits out, metadata, and parity with PyTorch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

from bus.bev_grid import DEFAULT_GRID  # noqa: E402
from tests.conftest import run_cli  # noqa: E402


def test_exported_model_matches_pytorch(tiny_onnx: Path) -> None:
    from perception.training import export

    net, _ = export.load_checkpoint(tiny_onnx.with_suffix(".pt"))
    wrapper = export.ImageToBev(net).eval()
    sess = ort.InferenceSession(str(tiny_onnx), providers=["CPUExecutionProvider"])
    assert [(i.name, i.type, i.shape) for i in sess.get_inputs()] == [("image", "tensor(uint8)", [72, 128, 3])]
    assert [o.name for o in sess.get_outputs()] == ["occupancy", "structure", "target", "observability"]
    rng = np.random.default_rng(3)
    for _ in range(3):
        img = rng.integers(0, 256, (72, 128, 3), dtype=np.uint8)
        with torch.no_grad():
            ref = [t.numpy() for t in wrapper(torch.from_numpy(img))]
        got = sess.run(None, {"image": img})
        for a, b in zip(ref, got, strict=True):
            assert b.shape == DEFAULT_GRID.shape
            assert np.abs(a - b).max() <= export.PARITY_BOUND


def test_metadata_names_the_grid_fields_and_sizes(tiny_onnx: Path) -> None:
    props = ort.InferenceSession(str(tiny_onnx), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    grid = json.loads(props["aquabev.grid"])
    assert grid == {k: getattr(DEFAULT_GRID, k) for k in DEFAULT_GRID.__dataclass_fields__}
    assert json.loads(props["aquabev.fields"]) == ["occupancy", "structure", "target", "observability"]
    assert json.loads(props["aquabev.input"])["width"] == 128 and json.loads(props["aquabev.net_input"])["height"] == 40
    assert props["aquabev.version"] == "1" and props["aquabev.arm"] == "tiny"


def test_export_cli_refuses_bad_checkpoints(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    r = run_cli("export", str(junk), str(tmp_path / "o.onnx"))
    assert r.returncode == 2 and "junk.pt" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("export", str(tmp_path / "missing.pt"), str(tmp_path / "o.onnx"))
    assert r.returncode == 2 and "no such checkpoint" in r.stderr


def test_commands_say_to_install_the_train_extra_without_torch(tmp_path: Path) -> None:
    import subprocess
    import sys

    from tests.conftest import REPO, child_env

    code = (
        "import sys; sys.modules['torch'] = None; from aquabev.cli import main; "
        f"sys.exit(main(['export', '{tmp_path / 'a.pt'}', '{tmp_path / 'a.onnx'}']))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and "install the train extra" in r.stderr and "Traceback" not in r.stderr
