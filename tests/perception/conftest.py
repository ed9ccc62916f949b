"""Fixtures of the perception tests: a tiny generated dataset, a tiny training config, a tiny ONNX model."""

from __future__ import annotations

from pathlib import Path

import pytest

TINY_TOML = """
arm = "tiny"
[model]
input_w = 64
input_h = 40
width = 16
encoder = [8, 16]
heads = 2
causal_layers = 1
[train]
batch_size = 4
lr = 3e-3
threads = 1
base_epochs = 2
teacher_epochs = 1
nav_epochs = 2
flip = false
[weights]
rad = 1.0
sfp = 0.5
tgt = 0.5
distill = 0.5
"""


def micro_toml(arm: str, nav_epochs: int, weights: str = "") -> str:
    """The smallest training config (one base epoch, 4 frames) for tests that start several real runs."""
    return f"""
arm = "{arm}"
[model]
input_w = 64
input_h = 40
width = 8
encoder = [8, 8]
heads = 2
causal_layers = 1
[train]
batch_size = 4
threads = 1
base_epochs = 1
nav_epochs = {nav_epochs}
limit_frames = 4
{weights}"""


@pytest.fixture(scope="session")
def synth_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from perception.training import synth

    return synth.make_dataset(tmp_path_factory.mktemp("synth"), worlds=3, frames_per_traj=4)


@pytest.fixture(scope="session")
def tiny_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("cfg") / "tiny.toml"
    p.write_text(TINY_TOML)
    return p


@pytest.fixture(scope="session")
def tiny_onnx(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An exported (untrained, seeded) tiny network on a 128x72 camera: the runtime's contract, cheaply."""
    pytest.importorskip("torch")
    import torch

    from perception.training import export
    from perception.training.model import AquaBevNet, ModelConfig

    torch.manual_seed(0)
    net = AquaBevNet(ModelConfig(input_w=64, input_h=40, width=16, encoder=[8, 16], heads=2, causal_layers=1))
    d = tmp_path_factory.mktemp("onnx")
    ck = d / "tiny.pt"
    torch.save(
        {
            "model": net.state_dict(),
            "model_cfg": net.cfg.to_dict(),
            "arm": "tiny",
            "camera": {"width": 128, "height": 72},
        },
        ck,
    )
    out = d / "tiny.onnx"
    export.export(ck, out)
    return out
