"""Reproducibility benchmark (issue 13's targets): the same synchronous dry run twice in a row, and once beside a
CPU hog, gives the same result.

    PYTHONPATH=. .venv/bin/python bench/reproducibility.py [--time-limit 60] [--world L-1] [--frontend aquabev-nav]
                                                            [--hogs 2] [--out DIR]

Runs `aquabev dry-run` (synchronous, uncapped, isolated ports, the sonar on) three times: A and B one after the
other on the machine as it is, C with `--hogs` busy-loop processes (`python -c 'while 1: pass'`, normal
priority) running beside it. Prints, for A vs B, every metric that is not a wall time (target: all identical),
and for A vs C the coverage, collisions, planner calls and explored area (target: identical) and the largest
distance between the two nav/pose trajectories at the stamps both have (target: under 1 cm), with each run's
real-time factor and the machine's load average at its start. Exit status 1 when a target is missed. Results go
in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from aquabev.dryrun import DryRun, DryRunOptions  # noqa: E402
from bus import codec  # noqa: E402
from bus.mcap_read import iter_messages  # noqa: E402

# Not compared: wall times, the real-time factor, the mission id, the message count of the recording (the stack
# runs on after the mission's end until it is stopped), and time_s (read from the last 1 Hz mission/status).
NOT_COMPARED = {"wall_s", "sim_s", "real_time_factor", "mission_id", "recording", "report", "recording_messages",
                "time_s"}
UNDER_LOAD = ("coverage_pct", "collisions", "vlm_calls", "explored_area_m2", "targets_covered")
TRAJECTORY_TOL_M = 0.01


def run(out: Path, args: argparse.Namespace) -> tuple[dict[str, Any], dict[int, tuple[float, float, float]]]:
    res = DryRun(DryRunOptions(world=args.world, frontend=args.frontend, time_limit_s=args.time_limit,
                               out_dir=out, quiet=True, isolated=True, sync=True)).run()
    boot, poses = 0, {}
    for m in iter_messages(out / "recording.mcap"):
        if m.topic == "sim/sync" and not boot:
            boot = codec.decode(m.topic, m.data).boot_ns
        elif m.topic == "nav/pose":
            d = codec.decode(m.topic, m.data)
            poses[d.stamp_ns] = tuple(float(v) for v in d.position)
    return res, {t - boot: p for t, p in poses.items()}  # the simulator starts at a wall time: stamps from its boot


def gap_m(a: dict[int, tuple[float, float, float]], b: dict[int, tuple[float, float, float]]) -> tuple[float, int]:
    common = set(a) & set(b)
    if not common:
        return math.inf, 0
    return max(math.dist(a[t], b[t]) for t in common), len(common)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--world", default="L-1")
    ap.add_argument("--frontend", default="aquabev-nav")
    ap.add_argument("--hogs", type=int, default=2, help="busy-loop processes beside run C")
    ap.add_argument("--out", type=Path, help="where the three runs go (default: a temporary folder)")
    args = ap.parse_args()
    if args.time_limit <= 0 or args.hogs < 0:
        print("reproducibility: --time-limit must be positive and --hogs 0 or more", file=sys.stderr)
        return 2
    base = args.out or Path(tempfile.mkdtemp(prefix="repro-"))
    runs: dict[str, tuple[dict[str, Any], dict[int, tuple[float, float, float]]]] = {}
    loads: dict[str, float] = {}
    for name in ("A", "B", "C"):
        hogs = []
        if name == "C":
            hogs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(args.hogs)]
            time.sleep(1.0)
        try:
            loads[name] = os.getloadavg()[0]
            runs[name] = run(base / name, args)
        finally:
            for h in hogs:
                h.kill()
                h.wait()
        r = runs[name][0]
        beside = f" (beside {args.hogs} busy loops)" if hogs else ""
        print(f"run {name}{beside}: {r.get('state')}, "
              f"sim {r.get('sim_s')} s in {r.get('wall_s')} s wall (real-time factor {r.get('real_time_factor')}),"
              f" load average at its start {loads[name]:.2f}", flush=True)
    (a, pa), (b, pb), (c, pc) = runs["A"], runs["B"], runs["C"]
    ok = True
    print("\nA vs B (twice in a row): every metric")
    for k in sorted(set(a) | set(b)):
        if k in NOT_COMPARED:
            continue
        same = a.get(k) == b.get(k)
        ok &= same
        print(f"  {k:20} {a.get(k)!s:>12} {b.get(k)!s:>12}  {'same' if same else 'DIFFERENT'}")
    g, n = gap_m(pa, pb)
    print(f"  nav/pose: largest gap {g * 100:.3f} cm over {n} common stamps")
    print(f"\nA vs C (beside {args.hogs} busy loops)")
    for k in UNDER_LOAD:
        same = a.get(k) == c.get(k)
        ok &= same
        print(f"  {k:20} {a.get(k)!s:>12} {c.get(k)!s:>12}  {'same' if same else 'DIFFERENT'}")
    g, n = gap_m(pa, pc)
    within = g < TRAJECTORY_TOL_M and n > 100
    ok &= within
    print(f"  nav/pose: largest gap {g * 100:.3f} cm over {n} common stamps "
          f"({'within' if within else 'NOT within'} {TRAJECTORY_TOL_M * 100:g} cm)")
    summary = {"runs": {k: {m: v for m, v in r.items() if m not in ("recording", "report")} for k, (r, _) in
                        runs.items()}, "load_avg_at_start": loads, "all_targets_met": ok, "out": str(base)}
    (base / "reproducibility.json").write_text(json.dumps(summary, indent=2))
    print(f"\n{'all targets met' if ok else 'TARGETS MISSED'}; runs in {base}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
