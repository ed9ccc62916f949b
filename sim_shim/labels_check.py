"""`aquabev sim labels-check DIR`: agreement (IoU per field) of a dataset's two label sets, from the renders
and from the world geometry, over all its frames."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bus.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("labels-check", help="IoU agreement of a dataset's render-based and geometry-based labels",
                       description=__doc__)
    p.add_argument("dir", help="dataset folder (with manifest.json)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def check(folder: Path) -> dict[str, float]:
    # here, not at the top: `aquabev --help` imports register(); the labeller loads when the command runs
    import numpy as np

    from bus.bev_grid import FIELDS
    from sim_shim.truth import agreement

    mpath = folder / "manifest.json"
    try:
        manifest = json.loads(mpath.read_text())
        frames = manifest["frames"]
    except FileNotFoundError:
        raise UsageError(f"{mpath}: no such file (is {folder} a dataset folder?)") from None
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise UsageError(f"{mpath}: not a dataset manifest ({type(e).__name__}: {e})") from None
    pairs = []
    for f in frames:
        path = folder / f["labels"]
        try:
            z = np.load(path)
            pairs.append(({k: z[k] for k in FIELDS}, {k: z[f"geom_{k}"] for k in FIELDS}))
        except (OSError, KeyError, ValueError) as e:
            raise UsageError(f"{path}: unreadable labels ({e})") from None
    if not pairs:
        raise UsageError(f"{mpath}: the dataset has no frames")
    return agreement(pairs)


def run(args: argparse.Namespace) -> int:
    res = check(Path(args.dir))
    if args.json:
        print(json.dumps({"iou": res}))
    else:
        for k, v in res.items():
            print(f"{k:14s} IoU {100 * v:6.2f}")
    return 0
