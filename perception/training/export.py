"""`aquabev export CHECKPOINT OUT.onnx`: the trained network as the ONNX contract the runtime reads.

Contract: input `image`, uint8 RGB (H, W, 3) at the camera size the model was trained on; resize and
normalisation happen inside the graph. Outputs: one logit map (rows, cols) per field, named as the field
(`occupancy`, `structure`, `target`, `observability`). Metadata (`aquabev.*` properties): grid geometry,
field names, camera input size, network input size, contract version, digests of training data and config.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from torch import nn

from bus.bev_grid import DEFAULT_GRID, BevGrid
from perception.training import model as model_mod
from perception.training.model import FIELDS, AquaBevNet, ModelConfig

CONTRACT_VERSION = "1"
OPSET = 17
PARITY_BOUND = 1e-3  # max |logit_torch − logit_onnxruntime| on any cell; checked after every export


class ExportError(Exception):
    pass


class ImageToBev(nn.Module):
    """uint8 RGB (H, W, 3) → per-field BEV logits (rows, cols): the whole runtime contract in one module."""

    def __init__(self, net: AquaBevNet):
        super().__init__()
        self.net = net.eval()

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, ...]:
        x = image.permute(2, 0, 1).unsqueeze(0).float()
        x = model_mod.resize(x, self.net.cfg.input_h, self.net.cfg.input_w)
        bev = self.net(model_mod.normalise(x))["bev"][0]
        return tuple(bev[i] for i in range(len(FIELDS)))


def load_checkpoint(path: Path) -> tuple[AquaBevNet, dict[str, Any]]:
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise ExportError(f"{path}: no such checkpoint") from None
    except Exception as e:
        raise ExportError(f"{path}: not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(ck, dict) or "model" not in ck or "model_cfg" not in ck:
        raise ExportError(f"{path}: not an AquaBEV checkpoint (no model / model_cfg)")
    if ck["model_cfg"].get("in_channels", 3) != 3:
        raise ExportError(f"{path}: a depth-fed teacher checkpoint cannot be exported (training only)")
    grid = BevGrid(**ck["grid"]) if "grid" in ck else DEFAULT_GRID
    net = AquaBevNet(ModelConfig.from_dict(ck["model_cfg"]), grid)
    net.load_state_dict(ck["model"])
    return net.eval(), ck


def metadata(net: AquaBevNet, ck: dict[str, Any], cam_hw: tuple[int, int]) -> dict[str, str]:
    g = net.grid
    return {
        "aquabev.version": CONTRACT_VERSION,
        "aquabev.grid": json.dumps({k: getattr(g, k) for k in g.__dataclass_fields__}),
        "aquabev.fields": json.dumps(list(FIELDS)),
        "aquabev.input": json.dumps(
            {"height": cam_hw[0], "width": cam_hw[1], "channels": 3, "format": "uint8 RGB HWC"}
        ),
        "aquabev.net_input": json.dumps({"height": net.cfg.input_h, "width": net.cfg.input_w}),
        "aquabev.arm": str(ck.get("arm", "")),
        "aquabev.data_digest": str(ck.get("data_digest", "")),
        "aquabev.config_digest": str(ck.get("config_digest", "")),
        "aquabev.camera": json.dumps(ck.get("camera", {})),
        "aquabev.camera_tilt_deg": str(float(ck.get("camera", {}).get("tilt_deg", 0.0))),  # the manifest's tilt
        "aquabev.parity_bound": str(PARITY_BOUND),
    }


def export(checkpoint: Path, out: Path, cam_hw: tuple[int, int] | None = None) -> dict[str, Any]:
    """Write OUT.onnx and check it against PyTorch; returns {"path", "max_abs_diff", "bytes"}."""
    net, ck = load_checkpoint(checkpoint)
    if cam_hw is None:
        cam = ck.get("camera") or {}
        if not cam:
            raise ExportError(f"{checkpoint}: no camera size in the checkpoint; pass one")
        cam_hw = (int(cam["height"]), int(cam["width"]))
    wrapper = ImageToBev(net).eval()
    dummy = torch.zeros((*cam_hw, 3), dtype=torch.uint8)
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():  # the tracer's notes on constant shapes are expected here
        warnings.simplefilter("ignore")
        torch.onnx.export(
            wrapper,
            (dummy,),
            str(out),
            input_names=["image"],
            output_names=list(FIELDS),
            opset_version=OPSET,
            dynamo=False,
            do_constant_folding=True,
        )
    m = onnx.load(str(out))
    for k, v in metadata(net, ck, cam_hw).items():
        m.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))
    m.producer_name = "aquabev export"
    onnx.checker.check_model(m)
    onnx.save(m, str(out))
    diff = parity(wrapper, out, cam_hw)
    if diff > PARITY_BOUND:
        raise ExportError(f"{out}: PyTorch and onnxruntime differ by {diff:.2e} > {PARITY_BOUND:g}")
    return {"path": str(out), "max_abs_diff": diff, "bytes": out.stat().st_size}


def parity(wrapper: ImageToBev, path: Path, cam_hw: tuple[int, int], seed: int = 0) -> float:
    """Max |logit| difference between PyTorch and onnxruntime on a random image."""
    import onnxruntime as ort

    wrapper.eval()  # the exporter restores the training flag it found
    img = np.random.default_rng(seed).integers(0, 256, size=(*cam_hw, 3), dtype=np.uint8)
    with torch.no_grad():
        ref = [t.numpy() for t in wrapper(torch.from_numpy(img))]
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    got = sess.run(list(FIELDS), {"image": img})
    return float(max(np.abs(a - b).max() for a, b in zip(ref, got, strict=True)))
