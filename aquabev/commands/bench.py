"""`aquabev bench nav`: the paper's closed-loop navigation table on our ten reefs."""

from __future__ import annotations

import argparse
from pathlib import Path

from bus.errors import CliError


def register(sub: argparse._SubParsersAction) -> None:
    from aquabev.frontends import TABLE_ORDER
    from sim_shim.worlds import STANDARD_WORLDS

    DEFAULT_FRONTENDS, DEFAULT_WORLDS = list(TABLE_ORDER), list(STANDARD_WORLDS)  # as aquabev.navbench's

    p = sub.add_parser("bench", help="closed-loop benchmarks")
    s = p.add_subparsers(dest="bench_cmd", required=True, metavar="SUBCOMMAND")
    n = s.add_parser("nav", help="dry runs over worlds × front ends → docs/results/navigation.md and figures")
    n.add_argument("--worlds", nargs="+", default=DEFAULT_WORLDS, metavar="ID",
                   help="world ids (default: the ten reefs, L S O K E × seeds 1 2)")
    n.add_argument("--frontends", nargs="+", default=DEFAULT_FRONTENDS, metavar="NAME",
                   choices=DEFAULT_FRONTENDS, help="front ends (default: all five)")
    n.add_argument("--loop", choices=["processes", "in-process"], default="processes",
                   help="processes (default): dry runs of the real stack; in-process: the synchronous closed loop"
                        " in one process per run (aquabev sim loop), the same at any machine speed")
    n.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="dry runs at a time, each on its own ports (default 1; 2 on this 2-core machine with"
                        " --speed 1); --executor local only")
    n.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local (default): runs on this machine, --jobs at a time; ray: each run a Ray task on a local"
                        " Ray instance or the cluster at --address, placed by Ray's CPU accounting (needs the"
                        " cluster extra; docs/benchmarks.md)")
    n.add_argument("--address", default=None, metavar="ADDR",
                   help="--executor ray: the Ray head's HOST:PORT (`ray start --head` prints it); default: start a"
                        " local Ray instance")
    n.add_argument("--cpus-per-run", type=float, default=None, metavar="N",
                   help="--executor ray: CPUs each run asks Ray for (default 2 for processes, 1 for in-process)")
    n.add_argument("--time-limit", type=float, default=600.0, metavar="S",
                   help="mission time limit, simulated s (default 600, the paper's)")
    n.add_argument("--speed", type=float, default=0.0, help="simulation speed cap (default 0: as fast as it can)")
    n.add_argument("--runs", default="runs/bench-nav", metavar="DIR", help="where each run's folder goes")
    n.add_argument("--out", default="docs/results", metavar="DIR", help="where the table and figures go")
    n.add_argument("--report-only", action="store_true",
                   help="run nothing: rewrite the table and figures from the runs folder's results.json")
    n.set_defaults(func=nav)


def nav(args: argparse.Namespace) -> int:
    from rich.console import Console

    from aquabev import navbench

    con = Console(stderr=True)
    if args.executor == "ray":
        if args.jobs is not None:
            raise CliError("--jobs is for --executor local; with ray, --cpus-per-run sets how many runs fit", 2)
        if args.cpus_per_run is not None and args.cpus_per_run <= 0:
            raise CliError(f"--cpus-per-run must be positive, found {args.cpus_per_run:g}", 2)
        if not args.report_only:
            from aquabev.ray_executor import require_ray

            require_ray()  # before anything is written: the install hint, not a half-made runs folder
    elif args.address is not None or args.cpus_per_run is not None:
        raise CliError("--address and --cpus-per-run are for --executor ray", 2)
    jobs = 1 if args.jobs is None else args.jobs
    if jobs < 1:
        raise CliError(f"--jobs must be at least 1, found {jobs}", 2)
    runs, out = Path(args.runs), Path(args.out)
    if not args.report_only:
        runs.mkdir(parents=True, exist_ok=True)
    total = len(args.worlds) * len(args.frontends)
    done = [0]

    def progress(res: dict) -> None:
        done[0] += 1
        cov = f"{res['coverage_pct']:.1f} %" if "coverage_pct" in res else res.get("error", "")
        con.print(f"[{done[0]}/{total}] {res['world']} {res['frontend']}: {res['state']} {cov} ({res['wall_s']} s)")

    if args.report_only:
        rows, command, time_limit = navbench.load_results(runs)
    else:
        command, time_limit = navbench.command_line(), args.time_limit
        navbench.save_command(runs, command, time_limit)
        rows = navbench.run_all(args.worlds, args.frontends, args.time_limit, args.speed, runs, progress, jobs,
                                args.loop, args.executor, args.address, args.cpus_per_run)
    out.mkdir(parents=True, exist_ok=True)
    (out / "navigation.md").write_text(navbench.markdown(rows, command, time_limit))
    figs = navbench.figures(rows, out)
    con.print(f"wrote {out / 'navigation.md'} and {len(figs)} figures")
    return 0 if all(r.get("state") != "FAILED" for r in rows) else 1
