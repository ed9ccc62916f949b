"""`aquabev dataset from-recording REC.mcap [REC.mcap ...] --out DIR`: a training dataset labelled by the recorded sonar
(perception/sonar_labels.py). `aquabev dataset rectify SRC DST`: a tilted camera's dataset resampled onto the
level virtual camera (perception/camera_fit.py, the model's contract: docs/perception.md "aquabev-v2")."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

from bus.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="datasets from recordings (labels from the sonar)")
    s = p.add_subparsers(dest="dataset_cmd", required=True, metavar="SUBCOMMAND")
    r = s.add_parser(
        "from-recording",
        help="label every camera frame of a recording with the sonar returns accumulated along its poses",
        description="Accumulates sonar/points along nav/pose into structure and observability labels for each "
        "camera/image frame, in the format `aquabev sim dataset` writes and `aquabev train` reads "
        "(perception/sonar_labels.py). Target labels are zeros; depth is zeros. Several recordings (of one "
        "camera) make one dataset, a world per recording.",
    )
    r.add_argument("recording", type=Path, nargs="+",
                   help="the recording(s) (MCAP) with camera/image, sonar/points, nav/pose")
    r.add_argument("--out", type=Path, required=True, help="output folder (created; must be empty if it exists)")
    r.add_argument(
        "--window",
        type=float,
        default=2.0,
        metavar="S",
        help="accumulate sonar frames within S seconds of each camera frame (default 2)",
    )
    r.add_argument("--stride", type=int, default=1, help="keep every Nth camera frame (default 1)")
    r.add_argument(
        "--val-fraction",
        type=float,
        default=0.2,
        help="the last part of the recording that forms the val split (default 0.2)",
    )
    r.set_defaults(func=cmd_from_recording)
    q = s.add_parser(
        "rectify",
        help="resample a tilted camera's dataset onto the level virtual camera (the level-camera contract)",
        description="Every frame's image resampled onto a level virtual camera of the same size and focal "
        "length, its principal point raised by f·tan(tilt) (perception/camera_fit.py: the very resample the "
        "perception service applies to a tilted camera's frames for a level-contract model). Labels, depth and "
        "segmentation are copied unchanged; the manifest's camera becomes the virtual one (tilt_deg 0, "
        "rectified_from_tilt_deg).",
    )
    q.add_argument("src", type=Path, help="a dataset folder (docs/interfaces.md) of a tilted camera")
    q.add_argument("dst", type=Path, help="the new dataset folder (must not exist)")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.set_defaults(func=cmd_rectify)


def cmd_from_recording(args: argparse.Namespace) -> int:
    from perception import sonar_labels

    try:
        man = sonar_labels.build(args.recording, args.out, args.window, args.stride, args.val_fraction)
    except sonar_labels.SonarLabelError as e:
        raise UsageError(str(e)) from None
    n = len(args.recording)
    print(f"{len(man['frames'])} frames labelled from the sonar in {args.out}"
          + (f" ({n} recordings)" if n > 1 else ""))
    return 0


def cmd_rectify(args: argparse.Namespace) -> int:
    m = rectify(args.src, args.dst, progress=not args.quiet)
    print(f"{len(m['frames'])} frames -> {args.dst} (virtual cy {m['camera']['cy']:.2f} px, level)")
    return 0


def rectify(src: Path, dst: Path, progress: bool = True) -> dict[str, Any]:
    """SRC's frames onto the level virtual camera, written under DST (created); the new manifest. UsageError
    (one line) on a dataset that cannot be rectified; a DST left half-written is removed."""
    import cv2
    from rich.progress import Progress

    from perception import camera_fit
    from perception.camera_fit import CameraFit, CameraFitError

    try:
        m = json.loads((src / "manifest.json").read_text())
        cam = m["camera"]
        tilt = float(cam.get("tilt_deg", 0.0))
        real = camera_fit.from_mapping(cam)
        if real is None:
            raise KeyError("fx, fy, cx, cy")
        frames = list(m["frames"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError, CameraFitError) as e:
        raise UsageError(f"{src / 'manifest.json'}: cannot read the camera and frames: {e}") from None
    if tilt == 0.0:
        raise UsageError(f"{src}: the camera is level already (tilt_deg 0)")
    if dst.exists():
        raise UsageError(f"{dst}: exists; give a new folder")
    virtual = camera_fit.level_camera(real, tilt)
    try:
        fit = CameraFit(real, virtual, tilt, 0.0)
    except CameraFitError as e:
        raise UsageError(f"{src}: {e}") from None
    share = camera_fit.outside_share(real, virtual, tilt, 0.0)
    print(f"virtual cy {virtual.cy:.2f} px; virtual pixels outside the real frame: {share * 100:.2f} %")
    dst.mkdir(parents=True)
    try:
        with Progress(disable=not progress, transient=False) as bar:
            task = bar.add_task("frames", total=len(frames))
            for fr in frames:
                out = dst / fr["rgb"]
                out.parent.mkdir(parents=True, exist_ok=True)
                img = cv2.imread(str(src / fr["rgb"]))
                if img is None:
                    raise UsageError(f"{src / fr['rgb']}: not a readable image")
                if (img.shape[1], img.shape[0]) != (real.width, real.height):
                    raise UsageError(
                        f"{src / fr['rgb']}: {img.shape[1]}x{img.shape[0]}, the manifest's camera "
                        f"is {real.width}x{real.height}"
                    )
                cv2.imwrite(str(out), fit.apply(img), [cv2.IMWRITE_JPEG_QUALITY, 95])
                for k in ("depth", "seg", "labels"):
                    if k in fr:
                        (dst / fr[k]).parent.mkdir(parents=True, exist_ok=True)
                        shutil.copy2(src / fr[k], dst / fr[k])
                bar.advance(task)
    except (UsageError, OSError, KeyError, TypeError) as e:
        shutil.rmtree(dst, ignore_errors=True)
        if isinstance(e, UsageError):
            raise
        raise UsageError(f"{src}: frame not copied: {e}") from None
    m["camera"] = {**cam, "cy": virtual.cy, "tilt_deg": 0.0, "rectified_from_tilt_deg": cam["tilt_deg"]}
    (dst / "manifest.json").write_text(json.dumps(m))
    return m
