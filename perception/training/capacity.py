"""Tooling of the capacity sweep (issue 17 item 3): candidate configs, and the latency of candidate ONNX models.

    python -m perception.training.capacity configs BASE.toml --widths 24,32,48 --inputs 160x90,224x126 --out DIR
        one config per (width, input size), [model] width and encoder scaled, every other key of BASE kept
    python -m perception.training.capacity time A.onnx B.onnx ... [--threads 2] [--frames 200] [--json OUT]
        per model the median and p90 of the whole runtime contract (perception/bev.py's BevModel, uint8 camera
        image in, logits out) on --threads intra-op threads, after a warm-up
    python -m perception.training.capacity time --configs DIR --camera 320x180 [--out DIR]
        the same for each config's network with random weights (exported to DIR first): the budget check before
        anything is trained (the latency does not depend on the weights)

The sweep on a dataset: `configs`, then `aquabev train` each (or `time --configs` first and drop those over
the 5 ms budget), `aquabev export`, `aquabev eval`, and `time` the exports; IoU against median ms goes into
docs/perception.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from perception.bev import BevModel, ModelError
from perception.training import settings


class CapacityError(Exception):
    pass


def _ints(text: str, what: str) -> list[int]:
    try:
        v = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CapacityError(f"{what} {text!r}: comma-separated integers") from None
    if not v or min(v) < 1:
        raise CapacityError(f"{what} {text!r}: positive integers")
    return v


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise CapacityError(f"{text!r}: a size is WxH, e.g. 160x90") from None
    if w < 16 or h < 16:
        raise CapacityError(f"{text!r}: at least 16x16")
    return w, h


def _toml(d: dict[str, Any]) -> str:
    def val(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    top = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    sections = [
        f"\n[{k}]\n" + "\n".join(f"{kk} = {val(vv)}" for kk, vv in v.items())
        for k, v in d.items()
        if isinstance(v, dict)
    ]
    return "\n".join(top) + "\n" + "\n".join(sections) + "\n"


def write_configs(base: Path, widths: list[int], inputs: list[tuple[int, int]], out: Path) -> list[Path]:
    """One config per (width, input): [model] width = W, encoder scaled by W / base width (rounded to 8)."""

    cfg, _ = settings.load(base)  # validates the base
    d = tomllib.loads(base.read_text())
    m = settings.to_dict(cfg)["model"]
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for w in widths:
        enc = [max(8, int(round(c * w / m["width"] / 8)) * 8) for c in m["encoder"]]
        for iw, ih in inputs:
            name = f"w{w}_{iw}x{ih}"
            d2 = {**d, "arm": f"{d.get('arm', 'arm')}-{name}"}
            d2["model"] = {**d.get("model", {}), "width": w, "encoder": enc, "input_w": iw, "input_h": ih}
            p = out / f"{name}.toml"
            p.write_text(f"# capacity sweep candidate from {base}: width {w}, input {iw}x{ih}\n" + _toml(d2))
            settings.load(p)  # the written file is a valid config
            paths.append(p)
    return paths


def random_onnx(config: Path, camera: tuple[int, int], out: Path, seed: int = 0) -> Path:
    """The config's network with random weights, exported as the runtime loads it."""
    import torch

    from perception.training import export, train
    from perception.training.model import AquaBevNet

    cfg, _ = settings.load(config)
    torch.manual_seed(seed)
    net = AquaBevNet(train.model_config(cfg))
    out.mkdir(parents=True, exist_ok=True)
    ck = out / f"{config.stem}.pt"
    torch.save(
        {
            "model": net.state_dict(),
            "model_cfg": net.cfg.to_dict(),
            "grid": train.grid_dict(net.grid),
            "arm": cfg.arm,
            "camera": {"width": camera[0], "height": camera[1]},
        },
        ck,
    )
    onnx = out / f"{config.stem}.onnx"
    export.export(ck, onnx)
    return onnx


def timeit(fn: Callable[[], object], n: int, warm: int = 10) -> dict[str, float]:
    for _ in range(warm):
        fn()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return {"median_ms": float(np.median(ts)), "p90_ms": float(np.percentile(ts, 90)), "n": n}


def time_models(models: list[Path], threads: int = 2, frames: int = 200) -> list[dict[str, Any]]:

    rows = []
    for p in models:
        try:
            model = BevModel(p, threads=threads)
        except ModelError as e:
            raise CapacityError(str(e)) from None
        h, w = model.info.input_hw
        img = np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)
        r = timeit(lambda m=model, i=img: m.logits(i), frames)
        rows.append(
            {"model": str(p), "camera": [w, h], "net_input": list(model.info.net_hw[::-1]), "threads": threads, **r}
        )
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| model | net input | median ms | p90 ms |", "|---|---|---|---|"]
    for r in rows:
        size = f"{r['net_input'][0]}x{r['net_input'][1]}"
        lines.append(f"| {Path(r['model']).name} | {size} | {r['median_ms']:.2f} | {r['p90_ms']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m perception.training.capacity", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("configs", help="write one config per width x input size")
    c.add_argument("base", type=Path)
    c.add_argument("--widths", required=True, help="comma-separated widths of the polar field, e.g. 24,32,48")
    c.add_argument("--inputs", required=True, help="comma-separated network input sizes WxH, e.g. 160x90,224x126")
    c.add_argument("--out", type=Path, required=True)
    t = sub.add_parser("time", help="median latency of ONNX models (or of configs with random weights)")
    t.add_argument("models", nargs="*", type=Path)
    t.add_argument("--configs", type=Path, help="time every *.toml here with random weights")
    t.add_argument("--camera", default="320x180", help="--configs: the camera image size WxH (default 320x180)")
    t.add_argument("--out", type=Path, help="--configs: where the random-weight exports go (default a temp folder)")
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--frames", type=int, default=200)
    t.add_argument("--json", type=Path, help="also write the rows as JSON here")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "configs":
            if not args.base.is_file():
                raise CapacityError(f"{args.base}: no such config")
            ws = _ints(args.widths, "--widths")
            ins = [_size(x) for x in args.inputs.split(",") if x.strip()]
            for p in write_configs(args.base, ws, ins, args.out):
                print(p)
            return 0
        models = list(args.models)
        if args.configs is not None:
            import tempfile

            if not args.configs.is_dir():
                raise CapacityError(f"{args.configs}: no such folder")
            cam = _size(args.camera)
            out = args.out or Path(tempfile.mkdtemp(prefix="capacity-"))
            models += [random_onnx(p, cam, out) for p in sorted(args.configs.glob("*.toml"))]
        if not models:
            raise CapacityError("time: give ONNX models or --configs DIR")
        for p in models:
            if not p.is_file():
                raise CapacityError(f"{p}: no such model")
        if args.threads < 1 or args.frames < 1:
            raise CapacityError("--threads and --frames: 1 or more")
        rows = time_models(models, args.threads, args.frames)
    except CapacityError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - a config the settings reject

        if isinstance(e, settings.ConfigError):
            print(f"error: {e}", file=sys.stderr)
            return 2
        raise
    print(table(rows), end="")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
