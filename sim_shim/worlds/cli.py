"""`aquabev sim world ID --out DIR`: write a world's description (JSON), its MJCF and a top view (PNG) with
structures and target clusters marked."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from bus.errors import UsageError

if TYPE_CHECKING:  # numpy loads when the command runs, not with `aquabev --help`
    import numpy as np

PX_PER_M = 40


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("world", help="describe a simulated world: JSON, MJCF and a top-view picture",
                       description=__doc__)
    p.add_argument("world", metavar="ID", help="world id: TOPOLOGY-SEED (L, S, O, K, E; e.g. L-3) or pool")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.set_defaults(func=run)


def top_view(world) -> np.ndarray:  # type: ignore[no-untyped-def]
    """BGR picture, north up, east right: seabed shaded by depth, structures grey/red, targets green circles."""
    import cv2
    import numpy as np

    from sim_shim.truth import world_maps

    sb = world.seabed
    maps = world_maps(world, 1.0 / PX_PER_M)
    n = sb.n0 + (np.arange(maps["structure"].shape[0]) + 0.5) / PX_PER_M
    e = sb.e0 + (np.arange(maps["structure"].shape[1]) + 0.5) / PX_PER_M
    nn, ee = np.meshgrid(n, e, indexing="ij")
    depth = sb.depth_at(nn, ee)
    shade = (150 + 200 * (depth.mean() - depth)).clip(60, 255).astype(np.uint8)
    img = np.stack([shade * 0.55, shade * 0.75, shade * 0.85], axis=-1).astype(np.uint8)
    img[maps["structure"] > 0] = (60, 60, 200)
    img[maps["target"] > 0] = (40, 200, 40)
    img = np.ascontiguousarray(img[::-1])  # north up

    def px(pn: float, pe: float) -> tuple[int, int]:
        return int((pe - sb.e0) * PX_PER_M), int((sb.n1 - pn) * PX_PER_M)

    for t in world.targets:
        cv2.circle(img, px(*t.position), int(t.radius_m * PX_PER_M) + 4, (0, 255, 0), 2)
        cv2.putText(img, f"T{t.id}", px(t.position[0] + t.radius_m + 0.2, t.position[1]), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (0, 90, 0), 1)
    for line in world.paths:
        pts = np.array([px(p[0], p[1]) for p in line], np.int32)
        cv2.polylines(img, [pts], False, (200, 200, 200), 1)
    sn, se, _sd, yaw = world.start
    a = px(sn, se)
    b = px(sn + 0.8 * np.cos(yaw), se + 0.8 * np.sin(yaw))
    cv2.arrowedLine(img, a, b, (0, 200, 255), 2)
    return img


def run(args: argparse.Namespace) -> int:
    import cv2

    # here, not at the top: `aquabev --help` imports register(); the worlds load when the command runs
    from sim_shim.worlds import WorldIdError, make_world
    from sim_shim.worlds.mjcf import world_mjcf

    try:
        world = make_world(args.world)
    except WorldIdError as e:
        raise UsageError(str(e)) from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{world.id}.json").write_text(json.dumps(world.describe(), indent=1, default=float))
    (out / f"{world.id}.xml").write_text(world_mjcf(world))
    cv2.imwrite(str(out / f"{world.id}_top.png"), top_view(world))
    print(f"{world.id}: {len(world.structures)} structures, {len(world.targets)} target clusters → "
          f"{out}/{world.id}.json, .xml, _top.png")
    return 0
