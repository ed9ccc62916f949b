"""The learned-depth baseline's network: a small monocular depth net trained on the simulator's depth.

Trained by `aquabev train configs/depth.toml` (kind = "depth"): L1 on log depth over every pixel, water
and far returns clipped to max_depth_m (so the net learns "far" there). Exported by `aquabev export` with
the BEV model's input contract (uint8 RGB HxWx3, resize and normalise in the graph), one output `depth`
(h, w) in metres at half the network input, metadata `aquabev.kind = depth`. The depth front end
(perception/depth_frontend.py) runs it with onnxruntime.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
import torch.nn.functional as F
from torch import nn

from perception.training import dataset as ds
from perception.training import model as model_mod
from perception.training import settings

VERSION = "1"


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class DepthNet(nn.Module):
    """Encoder (strides 2, 4, 8, 16) and a decoder with skips back to stride 2: log-depth out."""

    def __init__(self, width: int = 24, max_depth_m: float = 8.0):
        super().__init__()
        w = width
        self.max_log = math.log(max_depth_m)
        self.e1, self.e2 = _conv(3, w, 2), _conv(w, 2 * w, 2)
        self.e3, self.e4 = _conv(2 * w, 3 * w, 2), _conv(3 * w, 4 * w, 2)
        self.d3, self.d2, self.d1 = _conv(7 * w, 3 * w), _conv(5 * w, 2 * w), _conv(3 * w, w)
        self.head = nn.Conv2d(w, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.e1(x)
        e2 = self.e2(e1)
        e3 = self.e3(e2)
        e4 = self.e4(e3)
        up = lambda a, b: F.interpolate(a, size=b.shape[-2:], mode="bilinear", align_corners=False)  # noqa: E731
        d3 = self.d3(torch.cat([up(e4, e3), e3], 1))
        d2 = self.d2(torch.cat([up(d3, e2), e2], 1))
        d1 = self.d1(torch.cat([up(d2, e1), e1], 1))
        return torch.sigmoid(self.head(d1)) * (self.max_log + 3.0) - 3.0  # log depth in [-3, log max]


def train(config: Path, data: Path, out: Path, seed: int = 0) -> Path:
    cfg, digest = settings.load(config)
    torch.set_num_threads(max(1, cfg.train.threads))
    torch.manual_seed(seed)
    out.mkdir(parents=True, exist_ok=True)
    hw = (cfg.model.input_h, cfg.model.input_w)
    fr = ds.load_split(data, "train", hw, cfg.train.limit_frames or None, stride=cfg.train.frame_stride)
    net = DepthNet(cfg.depth.width, cfg.depth.max_depth_m)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay)
    bs = cfg.train.batch_size
    steps = max(1, math.ceil(len(fr) / bs))
    total = cfg.train.max_steps or cfg.depth.epochs * steps
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.train.lr, total_steps=total, pct_start=0.15)
    rng = np.random.default_rng(seed)
    log = (out / "metrics.jsonl").open("a")
    step = 0
    for epoch in range(cfg.depth.epochs):
        order, t0, losses = rng.permutation(len(fr)), time.time(), []
        for s in range(steps):
            if step >= total:
                break
            idx = order[s * bs : (s + 1) * bs]
            x = ds.student_input(fr.rgb[idx])
            target = fr.depth[idx].float().clamp(0.05, cfg.depth.max_depth_m).log()
            pred = net(x)
            loss = (pred - F.interpolate(target, size=pred.shape[-2:], mode="area")).abs().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            losses.append(float(loss.detach()))
            log.write(
                json.dumps({"arm": cfg.arm, "stage": "depth", "epoch": epoch, "step": step, "loss": losses[-1]}) + "\n"
            )
        log.flush()
        print(
            f"[depth] epoch {epoch} L1(log depth) {np.mean(losses):.4f} ({time.time() - t0:.0f} s)",
            flush=True,
        )
    path = out / "model.pt"
    torch.save(
        {
            "kind": "depth",
            "model": net.state_dict(),
            "width": cfg.depth.width,
            "max_depth_m": cfg.depth.max_depth_m,
            "input_hw": hw,
            "config_digest": digest,
            "data_digest": ds.digest(data),
            "camera": ds.load_manifest(data)["camera"],
        },
        path,
    )
    log.close()
    return path


class ImageToDepth(nn.Module):
    def __init__(self, net: DepthNet, hw: tuple[int, int]):
        super().__init__()
        self.net, self.hw = net.eval(), hw

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = model_mod.resize(image.permute(2, 0, 1).unsqueeze(0).float(), *self.hw)
        return self.net(model_mod.normalise(x))[0, 0].exp()


def export(checkpoint: Path, out: Path) -> dict[str, Any]:
    import onnxruntime as ort

    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    net = DepthNet(ck["width"], ck["max_depth_m"])
    net.load_state_dict(ck["model"])
    wrapper = ImageToDepth(net, tuple(ck["input_hw"])).eval()
    cam_hw = (int(ck["camera"]["height"]), int(ck["camera"]["width"]))
    with warnings.catch_warnings():  # the tracer's notes on constant shapes are expected here
        warnings.simplefilter("ignore")
        torch.onnx.export(
            wrapper,
            (torch.zeros((*cam_hw, 3), dtype=torch.uint8),),
            str(out),
            input_names=["image"],
            output_names=["depth"],
            opset_version=17,
            dynamo=False,
        )
    m = onnx.load(str(out))
    for k, v in {
        "aquabev.kind": "depth",
        "aquabev.version": VERSION,
        "aquabev.input": json.dumps({"height": cam_hw[0], "width": cam_hw[1], "format": "uint8 RGB HWC"}),
        "aquabev.data_digest": ck["data_digest"],
        "aquabev.config_digest": ck["config_digest"],
    }.items():
        m.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))
    onnx.save(m, str(out))
    wrapper.eval()
    img = np.random.default_rng(0).integers(0, 256, (*cam_hw, 3), dtype=np.uint8)
    with torch.no_grad():
        ref = wrapper(torch.from_numpy(img)).numpy()
    got = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]).run(None, {"image": img})[0]
    return {"path": str(out), "bytes": out.stat().st_size, "max_abs_diff": float(np.abs(ref - got).max())}
