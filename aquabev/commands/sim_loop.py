"""`aquabev sim loop`: the CLI of aquabev/closed_loop.py, registered without importing it (the simulator, the
mission core and the front ends load when the command runs, not on every `aquabev` call)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from aquabev.frontends import TABLE_ORDER


def register(sub: Any) -> None:
    """`aquabev sim loop`: one closed-loop mission in one process."""
    p = sub.add_parser(
        "loop",
        help="one mission in the synchronous closed loop (simulator + front end + mission core, one process)",
        description="One mission in the closed loop in one process, synchronous: the simulator, a BEV front end"
        " and the mission's own core stepped together on simulated time, with no bus and no wall clock, so a run"
        " is the same on any machine, at any load (aquabev/closed_loop.py says what is real and what is not)."
        " `aquabev dry-run` and `aquabev bench nav` run the real processes.",
    )
    p.add_argument("--world", default="L-1", help="world id (default L-1)")
    p.add_argument("--frontend", default="aquabev-nav", choices=TABLE_ORDER, help="front end (default aquabev-nav)")
    p.add_argument("--time-limit", type=float, default=600.0, metavar="S", help="mission time limit, simulated s")
    p.add_argument("--out", metavar="DIR", help="write metrics.json, mission.log and the trajectory figure here")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=_cli)


def _cli(args: Any) -> int:
    import json

    from rich.console import Console
    from rich.progress import Progress

    from bus.errors import UsageError
    from sim_shim.worlds import WorldIdError, parse_world_id

    try:
        parse_world_id(args.world)
    except WorldIdError as e:
        raise UsageError(f"--world: {e}") from None
    if not args.time_limit > 0:
        raise UsageError(f"--time-limit: expected a positive number of seconds, found {args.time_limit}")
    from aquabev.closed_loop import ClosedLoop

    con = Console(stderr=True)
    loop = ClosedLoop(args.world, args.frontend)
    with Progress(console=con, transient=True, disable=args.json) as bar:
        task = bar.add_task(f"{args.world} {args.frontend}", total=1.0)
        res = loop.run(args.time_limit, progress=lambda t, total: bar.update(task, completed=t / total))
    if args.out:
        from aquabev.navbench import figures

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(res.metrics(), indent=1))
        (out / "mission.log").write_text("\n".join(res.transitions + [""] + res.log) + "\n")
        figures([{**res.row(), "run_dir": str(out)}], out)
    if args.json:
        print(json.dumps(res.metrics(), indent=1))
        return 0
    rows = [
        ("state", res.state),
        ("coverage", f"{res.coverage_pct:.1f} % ({res.covered}/{res.targets} clusters)"),
        ("coverage reached at", f"{res.coverage_time_s:.1f} s"),
        ("collisions", str(res.collisions)),
        ("explored", f"{res.explored_m2:.1f} m²"),
        ("path", f"{res.path_m:.1f} m"),
        ("planner calls", str(res.planner_calls)),
        ("mission time", f"{res.mission_s:.1f} s"),
        ("simulated / wall", f"{res.sim_s:.1f} s / {res.wall_s:.1f} s ({res.sim_s / max(res.wall_s, 1e-9):.1f}×)"),
    ]
    print(f" closed loop: world {res.world}, front end {res.frontend}")
    for k, v in rows:
        print(f" {k:<24}│ {v:>28}")
    return 0
