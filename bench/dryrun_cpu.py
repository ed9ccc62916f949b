"""Dry-run benchmark: the real-time factor of the whole closed loop and the CPU use of each process.

    PYTHONPATH=. .venv/bin/python bench/dryrun_cpu.py [--time-limit 90] [--speed 1] [--world L-1]

Runs `aquabev dry-run --isolated` and samples /proc every second for the dry run itself (the operator side:
start, follow, the end-of-run recording check and report), the launcher (with the router) and the launcher's
children (their cumulative user+system CPU time); prints CPU use per process as a share of one core and in ms
of CPU per simulated second, and the whole command's CPU from the kernel's account of every descendant
(getrusage of the waited children: what the per-process samples miss, e.g. a process's last second, is in it).
Also the CPU time the hypervisor stole over the run (/proc/stat), which slows the loop without showing in any
process's CPU. Results go in docs/benchmarks.md."""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def procs() -> dict[int, tuple[int, str, float]]:
    """pid → (ppid, module name, cpu seconds) for every python process."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        name = ""
        if b"-m" in cmd:
            i = cmd.index(b"-m")
            name = cmd[i + 1].decode() if i + 1 < len(cmd) else ""
        out[int(d)] = (int(stat[1]), name, (int(stat[11]) + int(stat[12])) / TICK)
    return out


def steal_s() -> float:
    """CPU time the hypervisor gave other guests while this machine's vCPUs wanted it (/proc/stat's steal, all
    CPUs, seconds): a virtual machine's share of a busy host, which slows every process without showing in their
    own CPU times."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()
    return int(fields[8]) / TICK if len(fields) > 8 else 0.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--time-limit", type=float, default=90)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--world", default="L-1")
    ap.add_argument("--out", type=Path, help="the dry run's folder (default: a new temporary one); its recording"
                                             " is what bench/frame_timeline.py reads")
    args = ap.parse_args()
    out = args.out if args.out is not None else Path(tempfile.mkdtemp()) / "run"
    cmd = [
        sys.executable,
        "-m",
        "aquabev",
        "dry-run",
        "--world",
        args.world,
        "--time-limit",
        str(args.time_limit),
        "--speed",
        str(args.speed),
        "--isolated",
        "--json",
        "--out",
        str(out),
    ]
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    cpu: dict[str, float] = {}
    named: dict[int, str] = {}  # pid → the module name it was first seen with
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            table = procs()
            launchers = {pid for pid, (pp, name, _c) in table.items() if pp == p.pid and name == "aquabev"}
            for pid, (pp, name, c) in table.items():
                # an exited, not yet reaped child has an empty cmdline: keep the name it had (else it was counted
                # twice, once more as an unnamed child of the launcher)
                name = named.setdefault(pid, name) if name else named.get(pid, name)
                if pp in launchers or pid in launchers or pid == p.pid:
                    key = "dry-run" if pid == p.pid else name if pp in launchers else "launcher (router)"
                    cpu[f"{key}#{pid}"] = c  # every one started after us: its whole CPU time, start-up included
            stop.wait(1.0)

    load0 = os.getloadavg()  # the machine is shared: the CPU per simulated second is the robust number
    t0, st0 = time.monotonic(), steal_s()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    th = threading.Thread(target=sample, daemon=True)
    th.start()
    stdout, _ = p.communicate()
    stop.set()
    wall, stolen = time.monotonic() - t0, steal_s() - st0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    res = json.loads(stdout)
    sim_s = float(res["sim_s"])
    print(
        f"world {args.world}, time limit {args.time_limit:g} s, speed cap {args.speed:g}: mission {res['state']},"
        f" sim {res['sim_s']} s in {res['wall_s']} s of mission wall time: real-time factor {res['real_time_factor']}"
    )
    by_name: dict[str, float] = {}
    for k, v in cpu.items():
        by_name[k.split("#")[0]] = by_name.get(k.split("#")[0], 0.0) + v
    print(f"CPU over the whole command ({wall:.0f} s wall, incl. start and stop), % of one core, ms per sim s:")
    for name, c in sorted(by_name.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<22} {100 * c / wall:5.1f} %  {1000 * c / sim_s:6.0f} ms")
    summed = sum(by_name.values())
    print(f"  {'sum of the above':<22} {100 * summed / wall:5.1f} %  {1000 * summed / sim_s:6.0f} ms")
    print(f"  {'whole command (rusage)':<22} {100 * total / wall:5.1f} %  {1000 * total / sim_s:6.0f} ms")
    print(f"load average at the start: {' '.join(f'{v:.2f}' for v in load0)};"
          f" at the end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"the run: {out}")
    share = 100 * stolen / (wall * (os.cpu_count() or 1))
    print(f"CPU stolen by the hypervisor over the run: {stolen:.1f} s ({share:.1f} % of the machine's CPU time;"
          " above a few % the real-time factor is the host's, not the code's)")


if __name__ == "__main__":
    main()
