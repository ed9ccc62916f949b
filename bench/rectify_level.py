"""A dataset of a tilted camera, resampled onto a level virtual camera (the experiment in docs/perception.md,
"aquabev-v2").

    PYTHONPATH=. python bench/rectify_level.py SRC DST

The virtual camera has the real one's size and focal length and its principal point raised by f·tan(tilt),
so that every image column is a vertical plane again (the network ties image columns to azimuth bins, which
holds only for a level camera). Each virtual pixel's ray is turned into the tilted camera and sampled there
(bilinear; the 0.7 % of rays outside the frame at 30° repeat the edge). Labels are in the level BEV frame
already and are copied unchanged, as are depth and segmentation (still the tilted camera's: the depth teacher
of the distillation arm cannot use them). The manifest's camera becomes the virtual one, tilt 0.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np


def remap_tables(cam: dict) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(map_u, map_v, virtual cy, share of virtual pixels outside the real frame) for the manifest's camera."""
    th = math.radians(float(cam.get("tilt_deg", 0.0)))
    f, cx, cy, w, h = float(cam["fx"]), float(cam["cx"]), float(cam["cy"]), int(cam["width"]), int(cam["height"])
    cyv = cy - f * math.tan(th)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x, y = (u - cx) / f, (v - cyv) / f  # the level virtual camera's ray (x right, y down, z = 1 forward)
    yc, zc = y * math.cos(th) - math.sin(th), y * math.sin(th) + math.cos(th)  # in the pitched camera
    mu = (cx + f * x / zc - 0.5).astype(np.float32)
    mv = (cy + f * yc / zc - 0.5).astype(np.float32)
    outside = (mu < -0.5) | (mu > w - 0.5) | (mv < -0.5) | (mv > h - 0.5)
    return mu, mv, cyv, float(outside.mean())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path, help="a dataset folder (docs/interfaces.md) of a tilted camera")
    ap.add_argument("dst", type=Path, help="the new dataset folder (must not exist)")
    a = ap.parse_args(argv)
    try:
        m = json.loads((a.src / "manifest.json").read_text())
        cam = m["camera"]
        mu, mv, cyv, out_share = remap_tables(cam)
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"rectify_level: {a.src / 'manifest.json'}: cannot read the camera: {e}", file=sys.stderr)
        return 2
    if float(cam.get("tilt_deg", 0.0)) == 0.0:
        print(f"rectify_level: {a.src}: the camera is level already (tilt_deg 0)", file=sys.stderr)
        return 2
    if a.dst.exists():
        print(f"rectify_level: {a.dst}: exists; give a new folder", file=sys.stderr)
        return 2
    print(f"virtual cy {cyv:.2f} px; virtual pixels outside the real frame: {out_share * 100:.2f} %")
    a.dst.mkdir(parents=True)
    for fr in m["frames"]:
        (a.dst / fr["world"]).mkdir(exist_ok=True)
        img = cv2.imread(str(a.src / fr["rgb"]))
        if img is None:
            print(f"rectify_level: {a.src / fr['rgb']}: not a readable image", file=sys.stderr)
            return 2
        out = cv2.remap(img, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        cv2.imwrite(str(a.dst / fr["rgb"]), out, [cv2.IMWRITE_JPEG_QUALITY, 95])
        for k in ("depth", "seg", "labels"):
            if k in fr:
                shutil.copy2(a.src / fr[k], a.dst / fr[k])
    m["camera"] = {**cam, "cy": cyv, "tilt_deg": 0.0, "rectified_from_tilt_deg": cam["tilt_deg"]}
    (a.dst / "manifest.json").write_text(json.dumps(m))
    print(f"{len(m['frames'])} frames → {a.dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
