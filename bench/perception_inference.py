"""Inference time per frame of the shipped AquaBEV-Nav model, measured in one run against the same network
in PyTorch eager, against the depth front end's network (and the whole depth front end), and against the
Depth Anything V2 Small architecture.

    PYTHONPATH=. python bench/perception_inference.py [--threads 2] [--frames 200] [--json OUT]
        [--[no-]depth-anything] [--da-frames 20] [--da-rounds 5]

onnxruntime runs as the service runs it (perception/bev.py: intra-op threads, spinning off); PyTorch gets
torch.set_num_threads(threads). Each timing is the median (and p90) over --frames calls after a warm-up,
of the whole contract: uint8 image in (resize and normalisation included), logits out. Results go into
docs/perception.md by hand; the JSON is written with --json.

Depth Anything V2 Small (issue 17's reference) is built from its configuration with random weights through
transformers (the `bench` extra; on by default when transformers imports, a note when it does not; timing does
not depend on the weights) and timed on the network alone (a float tensor in, depth out: no resize or
normalisation, which favours it) at two sizes rounded to its 14-px patch: our network's input and the camera's
frame; in PyTorch eager and, exported to ONNX, in onnxruntime with the service's session options. Its timings
are interleaved with the shipped model's in --da-rounds rounds (the same `timeit` loop per round), so a change
of machine load between them hits both; each ratio is the median over rounds of the two round medians' ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from perception.training.capacity import timeit  # the one timing loop (median and p90 after a warm-up)

REPO = Path(__file__).resolve().parents[1]
PATCH = 14  # Depth Anything V2's ViT-S/14 patch
# Depth Anything V2 Small as published (depth-anything/Depth-Anything-V2-Small-hf's config.json; the original's
# vits: features 64, out_channels [48, 96, 192, 384]): DINOv2 ViT-S/14 backbone taking layers 3, 6, 9, 12 into a
# DPT neck and the relative-depth head. 24.8 M parameters.
DA_V2_SMALL = {
    "backbone": {
        "image_size": 518,
        "patch_size": PATCH,
        "hidden_size": 384,
        "num_hidden_layers": 12,
        "num_attention_heads": 6,
        "out_indices": [3, 6, 9, 12],
        "reshape_hidden_states": False,
    },
    "reassemble_hidden_size": 384,
    "reassemble_factors": [4, 2, 1, 0.5],
    "neck_hidden_sizes": [48, 96, 192, 384],
    "fusion_hidden_size": 64,
    "head_hidden_size": 32,
    "depth_estimation_type": "relative",
}


def patch_hw(hw: tuple[int, int]) -> tuple[int, int]:
    """The nearest multiple of the patch in each dimension (90 x 160 -> 84 x 154, 180 x 320 -> 182 x 322)."""
    return tuple(max(1, int(v / PATCH + 0.5)) * PATCH for v in hw)  # type: ignore[return-value]


def depth_anything_v2_small(threads: int) -> object:
    """The architecture with random weights (seeded), eval mode, on `threads` PyTorch threads."""
    import torch
    import transformers
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

    transformers.logging.set_verbosity_error()
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = {k: v for k, v in DA_V2_SMALL.items() if k != "backbone"}
    config = DepthAnythingConfig(backbone_config=Dinov2Config(**DA_V2_SMALL["backbone"]), **cfg)  # type: ignore[arg-type]
    return DepthAnythingForDepthEstimation(config).eval()


def depth_anything_timers(threads: int, sizes: dict[str, tuple[int, int]], tmp: Path) -> tuple[dict, dict]:
    """{name: call} for the eager network and its ONNX export at each size; and notes (parameters, export)."""
    import warnings

    import onnxruntime as ort
    import torch

    net = depth_anything_v2_small(threads)
    notes: dict[str, object] = {"parameters": sum(p.numel() for p in net.parameters())}  # type: ignore[attr-defined]

    class Depth(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.net(pixel_values=x).predicted_depth  # type: ignore[operator]

    wrapper = Depth().eval()
    fns: dict[str, Callable[[], object]] = {}
    for tag, (h, w) in sizes.items():
        x = torch.randn(1, 3, h, w, generator=torch.Generator().manual_seed(1))

        def eager(x: torch.Tensor = x) -> object:
            with torch.no_grad():
                return wrapper(x)

        fns[f"pytorch_eager_{tag}"] = eager
        out = tmp / f"da_v2_small_{tag}.onnx"
        try:
            with warnings.catch_warnings(), torch.no_grad():
                warnings.simplefilter("ignore")
                torch.onnx.export(
                    wrapper,
                    (x,),
                    str(out),
                    input_names=["pixel_values"],
                    output_names=["depth"],
                    opset_version=17,
                    dynamo=False,
                    do_constant_folding=True,
                )
            opts = ort.SessionOptions()  # as perception/bev.py makes the service's session
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
            opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
            opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
            sess = ort.InferenceSession(str(out), opts, providers=["CPUExecutionProvider"])
            feed = {"pixel_values": x.numpy()}

            def run(s: ort.InferenceSession = sess, f: dict = feed) -> object:
                return s.run(None, f)

            fns[f"onnxruntime_{tag}"] = run
        except Exception as e:  # the export is optional: say why it is missing
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            notes[f"onnx_export_{tag}"] = f"failed: {first}"
    return fns, notes


def interleaved(
    ref: Callable[[], object], fns: dict[str, Callable[[], object]], ref_frames: int, frames: int, rounds: int
) -> tuple[dict, dict]:
    """Each round times `ref` then every call in `fns` with `timeit`; per call the median of its round medians
    and the median over rounds of (its round median / ref's round median)."""
    per: dict[str, list[float]] = {k: [] for k in ["ref", *fns]}
    n = max(1, frames // rounds)
    for r in range(rounds):
        per["ref"].append(timeit(ref, max(1, ref_frames // rounds))["median_ms"])
        for k, fn in fns.items():
            per[k].append(timeit(fn, n, warm=3 if r == 0 else 1)["median_ms"])
    out = {
        k: {"median_ms": float(np.median(v)), "round_medians_ms": v, "n": n * rounds}
        for k, v in per.items()
        if k != "ref"
    }
    ratios = {k: float(np.median(np.array(per[k]) / np.array(per["ref"]))) for k in fns}
    return {"ref_round_medians_ms": per["ref"], **out}, ratios


LATENCY_TARGET_MS = 5.0  # issue 17: median on 2 threads
DA_RATIO_TARGET = 40.0  # issue 17: at least this much faster than Depth Anything V2 Small at the same input size


def targets(res: dict) -> dict:
    """Issue 17's two inference targets, as docs/perception.md reads them: the median latency of the whole
    contract (the camera frame in, logits out), and the ratio to Depth Anything V2 Small given the same camera
    frame (the size both graphs take as input: ours reduces it to its 160×90 in its first layer, Depth Anything
    cuts it into 14-px patches in its). The ratio at our network's internal size is reported beside it."""
    out: dict = {"median_ms": res["onnxruntime"]["median_ms"], "latency_target_ms": LATENCY_TARGET_MS}
    out["latency_met"] = out["median_ms"] <= LATENCY_TARGET_MS
    ratios = (res.get("depth_anything_v2_small") or {}).get("ratio_over_onnxruntime") or {}
    if "onnxruntime_camera" in ratios:
        out["depth_anything_ratio_at_the_camera_frame"] = ratios["onnxruntime_camera"]
        out["depth_anything_ratio_at_the_internal_size"] = ratios.get("onnxruntime_net_input")
        out["ratio_target"] = DA_RATIO_TARGET
        out["ratio_met"] = ratios["onnxruntime_camera"] >= DA_RATIO_TARGET
    return out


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
    ap.add_argument(
        "--depth-anything",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="time Depth Anything V2 Small side by side (default: when transformers imports; the bench extra)",
    )
    ap.add_argument("--da-frames", type=int, default=20, help="Depth Anything calls per timing, over all rounds")
    ap.add_argument("--da-rounds", type=int, default=5, help="rounds the Depth Anything timings are interleaved in")
    args = ap.parse_args()
    if args.frames < 1 or args.da_frames < 1 or args.da_rounds < 1 or args.threads < 1:
        print("error: --frames, --da-frames, --da-rounds and --threads must be at least 1", file=sys.stderr)
        return 2
    da_note = None
    if args.depth_anything is not False:
        try:
            import transformers  # noqa: F401
        except ImportError:
            da_note = "transformers is not installed (pip install -e '.[bench]')"
            if args.depth_anything:
                print(f"error: --depth-anything: {da_note}", file=sys.stderr)
                return 2
            print(f"note: Depth Anything V2 Small skipped: {da_note}", file=sys.stderr)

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
    if args.depth_anything is not False and da_note is None:
        sizes = {
            "net_input": patch_hw(model.info.net_hw),  # our network's input, rounded to the patch
            "camera": patch_hw((h, w)),  # the camera frame, rounded to the patch
        }
        load0 = os.getloadavg()
        with tempfile.TemporaryDirectory() as tmp:
            fns, notes = depth_anything_timers(args.threads, sizes, Path(tmp))
            timings, ratios = interleaved(lambda: model.logits(img), fns, args.frames, args.da_frames, args.da_rounds)
        res["depth_anything_v2_small"] = {
            "config": DA_V2_SMALL,
            "weights": "random (seeded); network only: a float tensor in, depth out",
            "sizes_wh": {k: [v[1], v[0]] for k, v in sizes.items()},
            "rounds": args.da_rounds,
            **notes,
            **timings,
            "ratio_over_onnxruntime": ratios,
            "load_average_1min": [load0[0], os.getloadavg()[0]],
        }
    elif da_note:
        res["depth_anything_v2_small"] = {"skipped": da_note}
    base = res["onnxruntime"]["median_ms"]  # type: ignore[index]
    for k in ("pytorch_eager", "depth_net_onnxruntime", "depth_front_end_total"):
        if k in res:
            res[f"ratio_{k}_over_onnxruntime"] = res[k]["median_ms"] / base  # type: ignore[index]
    res["targets"] = targets(res)
    print(json.dumps(res, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
