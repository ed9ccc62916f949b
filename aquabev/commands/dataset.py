"""`aquabev dataset from-recording REC.mcap --out DIR`: a training dataset labelled by the recorded sonar
(perception/sonar_labels.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bus.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="datasets from recordings (labels from the sonar)")
    s = p.add_subparsers(dest="dataset_cmd", required=True, metavar="SUBCOMMAND")
    r = s.add_parser(
        "from-recording",
        help="label every camera frame of a recording with the sonar returns accumulated along its poses",
        description="Accumulates sonar/points along nav/pose into structure and observability labels for each "
        "camera/image frame, in the format `aquabev sim dataset` writes and `aquabev train` reads "
        "(perception/sonar_labels.py). Target labels are zeros; depth is zeros.",
    )
    r.add_argument("recording", type=Path, help="the recording (MCAP) with camera/image, sonar/points, nav/pose")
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


def cmd_from_recording(args: argparse.Namespace) -> int:
    from perception import sonar_labels

    try:
        man = sonar_labels.build(args.recording, args.out, args.window, args.stride, args.val_fraction)
    except sonar_labels.SonarLabelError as e:
        raise UsageError(str(e)) from None
    print(f"{len(man['frames'])} frames labelled from the sonar in {args.out}")
    return 0
