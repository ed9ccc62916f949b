"""Inference time per frame of the shipped AquaBEV-Nav model, measured in one run against the same network
in PyTorch eager and against the depth front end's network (and the whole depth front end).

    PYTHONPATH=. python bench/perception_inference.py [--threads 2] [--frames 200] [--json OUT]

onnxruntime runs as the service runs it (perception/bev.py: intra-op threads, spinning off); PyTorch gets
torch.set_num_threads(threads). Each timing is the median (and p90) over --frames calls after a warm-up,
of the whole contract: uint8 image in (resize and normalisation included), logits out. Results go into
docs/perception.md by hand; the JSON is written with --json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from perception.training.capacity import timeit  # the one timing loop (median and p90 after a warm-up)

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=REPO / "perception/models/aquabev_nav.onnx")
    ap.add_argument(
        "--checkpoint",
        type=Path,
        default=REPO / "perception/models/aquabev_nav.pt",
        help="the same network's PyTorch checkpoint (for the eager timing)",
    )
    ap.add_argument("--depth-model", type=Path, default=REPO / "perception/models/depth_net.onnx")
    ap.add_argument("--image", type=Path, help="a JPEG frame (default: a random image of the model's size)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    from perception.bev import BevModel
    from perception.depth_frontend import DepthFrontEnd, DepthNetRunner

    model = BevModel(args.model, threads=args.threads)
    h, w = model.info.input_hw
    if args.image:
        from perception.bev import decode_jpeg

        img = decode_jpeg(args.image.read_bytes())
    else:
        img = np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)
    res: dict[str, object] = {
        "threads": args.threads,
        "input": [w, h],
        "net_input": list(model.info.net_hw[::-1]),
    }
    res["onnxruntime"] = timeit(lambda: model.logits(img), args.frames)
    if args.checkpoint.exists():
        import torch

        from perception.training import export

        torch.set_num_threads(args.threads)
        net, _ = export.load_checkpoint(args.checkpoint)
        wrapper = export.ImageToBev(net).eval()
        timg = torch.from_numpy(img)

        def eager() -> object:
            with torch.no_grad():
                return wrapper(timg)

        res["pytorch_eager"] = timeit(eager, args.frames)
    if args.depth_model.exists():
        runner = DepthNetRunner(args.depth_model, threads=args.threads)
        res["depth_net_onnxruntime"] = timeit(lambda: runner(img), args.frames)
        fe = DepthFrontEnd(args.depth_model, threads=args.threads)
        cam = {
            "width": w,
            "height": h,
            "fx": w / 2 / np.tan(np.radians(40)),
            "fy": w / 2 / np.tan(np.radians(40)),
            "cx": w / 2,
            "cy": h / 2,
        }
        seg = np.ones((h, w), np.uint8)

        def front_end() -> object:
            d = fe.net(img)  # type: ignore[misc]
            s = seg[:: h // d.shape[0], :: w // d.shape[1]][: d.shape[0], : d.shape[1]]
            return fe.fields(d, s, cam, (0.0, 0.0, 0.0, 1.0))

        res["depth_front_end_total"] = timeit(front_end, args.frames)
    base = res["onnxruntime"]["median_ms"]  # type: ignore[index]
    for k in ("pytorch_eager", "depth_net_onnxruntime", "depth_front_end_total"):
        if k in res:
            res[f"ratio_{k}_over_onnxruntime"] = res[k]["median_ms"] / base  # type: ignore[index]
    print(json.dumps(res, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
