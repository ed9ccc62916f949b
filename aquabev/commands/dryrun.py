"""`aquabev dry-run`: the whole stack closed-loop against the simulator, with CORAL's metrics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from aquabev.frontends import FRONTENDS

    p = sub.add_parser(
        "dry-run",
        help="run the complete stack against the simulator, start the exploration, report the metrics",
        description="Starts the sim profile (simulator with the ArduSub and Sonar 3D-15 emulators inside, vehicle,"
        " sonar_driver, perception, mission, recorder) through the launcher, starts the exploration through the"
        " operator path, waits until the mission ends or the time limit passes, then prints the metrics and writes"
        " the recording and a report folder.",
    )
    p.add_argument("--world", default="L-1", help="world id: L, S, O, K or E with a seed (e.g. K-2), or pool")
    p.add_argument("--frontend", default="aquabev-nav", choices=FRONTENDS, help="what produces the BEV fields")
    p.add_argument("--time-limit", type=float, default=240.0, metavar="S", help="mission time limit, simulated s")
    p.add_argument(
        "--speed",
        type=float,
        default=0.0,
        help="simulation speed cap (default 0: as fast as the stack answers; 1 = real time, for watching it live)",
    )
    p.add_argument(
        "--no-sync",
        dest="sync",
        action="store_false",
        help="free-running: the simulator does not wait for perception and mission (frames may be dropped)",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="run folder (default runs/dry-run-WORLD-FRONTEND)")
    p.add_argument("--profile", default="sim", help="base profile (default sim)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    p.add_argument(
        "--isolated",
        action="store_true",
        help="put every socket of the stack on free loopback ports (several runs on one machine)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aquabev.dryrun import DryRun, DryRunOptions

    out = Path(args.out or f"runs/dry-run-{args.world}-{args.frontend}")
    opts = DryRunOptions(
        world=args.world,
        frontend=args.frontend,
        time_limit_s=args.time_limit,
        speed=args.speed,
        out_dir=out,
        profile=args.profile,
        quiet=args.json,
        isolated=args.isolated,
        sync=args.sync,
    )
    res = DryRun(opts).run()
    if args.json:
        print(json.dumps(res))
    else:
        print_table(res)
    return 0 if res.get("state") == "DONE" else 1


def print_table(res: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"dry run: world {res['world']}, front end {res['frontend']} — mission {res['state']}")
    t.add_column("metric")
    t.add_column("value", justify="right")
    rows = [
        ("coverage", f"{res['coverage_pct']:.1f} % ({res['targets_covered']}/{res['targets_total']} clusters)"),
        ("coverage time", f"{res['time_s']:.1f} s"),
        ("collisions", str(res["collisions"])),
        ("VLM calls (planner decisions)", str(res["vlm_calls"])),
        ("verifier deviations", str(res["deviations"])),
        ("explored area", f"{res['explored_area_m2']:.1f} m²"),
        ("real-time factor", f"{res['real_time_factor']}×"),
        ("recording", res["recording"]),
        ("report", res["report"]),
    ]
    for k, v in rows:
        t.add_row(k, v)
    Console().print(t)
