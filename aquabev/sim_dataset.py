"""`aquabev sim dataset`: render training data for the perception model, in the format of docs/interfaces.md.

For each world: three trajectories (lawn-mower, random waypoints, structure-following), each frame's RGB
(JPEG), depth (.npy, metres along the optical axis, 0 where open water), segmentation (.png class ids), pose,
and both label sets (.npz); then `manifest.json` with the grid, the camera, the splits by world and every file.
Deterministic: the same command line gives the same dataset.
"""

# The command (its options and their checks) lives in the shell; the rendering is sim_shim/dataset.py's, and
# the Ray executor (aquabev/ray_executor.py) is injected into its generate(): the simulator imports no shell.

from __future__ import annotations

import argparse
import functools
import math
from pathlib import Path

from aquabev import ray_executor
from bus.errors import UsageError
from sim_shim.worlds import STANDARD_WORLDS, WorldIdError, parse_world_id


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="render a BEV training dataset from simulated worlds",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output folder (created; must be empty if it exists)")
    p.add_argument("--worlds", default=",".join(STANDARD_WORLDS),
                   help="comma-separated world ids (default: %(default)s)")
    p.add_argument("--frames-per-world", type=int, default=300, help="frames per world (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="trajectory and noise seed (default: %(default)s)")
    p.add_argument("--appearance", choices=["random", "fixed"], default="random",
                   help="random (default): every frame its own water, light, particles, camera noise, blur, JPEG"
                        " quality and seabed/structure colours (sim_shim/appearance.py), recorded per frame in the"
                        " manifest; fixed: the simulator camera's single look (aquabev-v1's)")
    p.add_argument("--turbidity", type=float, nargs=2, default=(0.0, 1.0), metavar=("LO", "HI"),
                   help="--appearance random: the part of the Jerlov range to draw the water from, 0 clear ocean"
                        " .. 1 turbid coastal (default: 0 1)")
    p.add_argument("--water", default=None, metavar="TYPE,...",
                   help="--appearance random: draw the water only from these Jerlov types (I IA IB II III 1C 3C 5C"
                        " 7C; default: all), e.g. --water 7C renders a held-out type's test set alone")
    p.add_argument("--held-out-water", default=None, metavar="TYPE",
                   help="--appearance random: never draw this Jerlov type (a water type held out of training;"
                        " the manifest records it)")
    p.add_argument("--camera-tilt", type=float, default=None, metavar="DEG",
                   help="the camera's downward tilt to render at, recorded in the manifest's camera block"
                        " (default: the profile's [camera].tilt_deg, 0 when it has none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local (default): one world after another here; ray: each world a Ray task of one CPU, its"
                        " files written here (needs the cluster extra; docs/benchmarks.md)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="--executor ray: the Ray head's HOST:PORT; default: start a local Ray instance")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sim_shim import appearance as look
    from sim_shim import dataset  # here, not at the top: `aquabev --help` stays light (the simulator is MuJoCo)

    worlds = [w.strip() for w in args.worlds.split(",") if w.strip()]
    if not worlds:
        raise UsageError("--worlds: no world ids given")
    for w in worlds:
        try:
            parse_world_id(w)
        except WorldIdError as e:
            raise UsageError(f"--worlds: {e}") from None
    if len(set(worlds)) != len(worlds):
        raise UsageError("--worlds: a world id is listed twice")
    lo, hi = args.turbidity
    if not (0.0 <= lo <= hi <= 1.0):
        raise UsageError(f"--turbidity: expected 0 <= LO <= HI <= 1, found {lo:g} {hi:g}")
    water = held_out = None
    if args.water is not None:
        try:
            water = look.parse_water_types(args.water)
        except ValueError as e:
            raise UsageError(f"--water: {e}") from None
    if args.held_out_water is not None:
        try:
            names = look.parse_water_types(args.held_out_water)
        except ValueError as e:
            raise UsageError(f"--held-out-water: {e}") from None
        if len(names) != 1:
            raise UsageError(f"--held-out-water: one water type, found {args.held_out_water!r}")
        held_out = names[0]
    if args.appearance == "fixed" and (water is not None or held_out is not None):
        raise UsageError("--water and --held-out-water are for --appearance random")
    try:
        look.allowed_types((lo, hi), water, [held_out] if held_out else [])
    except ValueError as e:
        raise UsageError(f"--water/--held-out-water/--turbidity: {e}") from None
    if args.frames_per_world < 1:
        raise UsageError(f"--frames-per-world: must be >= 1, found {args.frames_per_world}")
    tilt = args.camera_tilt
    if tilt is None:
        from bus import profile as profile_mod

        tilt = profile_mod.load(None).camera.tilt_deg  # $AQUABEV_PROFILE, else sim: its [camera], else 0
    elif not (math.isfinite(tilt) and -10.0 <= tilt <= 80.0):
        raise UsageError(f"--camera-tilt: expected -10..80 degrees (downward positive), found {tilt:g}")
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"--out: {out} exists and is not an empty folder")
    executor = None
    if args.executor == "ray":
        ray_executor.require_ray()
        executor = functools.partial(ray_executor.render_worlds, address=args.address)
    elif args.address is not None:
        raise UsageError("--address is for --executor ray")
    manifest = dataset.generate(out, worlds, args.frames_per_world, args.seed, progress=not args.quiet,
                                executor=executor, appearance=args.appearance, turbidity=(lo, hi), water=water,
                                held_out_water=held_out, camera_tilt_deg=tilt)
    print(f"{len(manifest['frames'])} frames from {len(worlds)} worlds in {out}")
    return 0
