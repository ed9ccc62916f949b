"""The long fuzz run: ≥ 10^5 mutated real inputs per target (tests/fuzz/targets.py), over worker processes.

Usage: PYTHONPATH=. python bench/fuzz.py [--per-target N] [--targets NAME ...] [--workers 2] [--max-minutes M]

Each target's inputs are its real seeds mutated by tests/fuzz/mutate.py (bit flips, truncations, inserted
and deleted bytes, declared sizes set to edge values, NaN/inf floats), drawn from a `random.Random` seeded
per chunk, so a run is reproducible and a finding can be replayed from its (target, chunk, index). The
results table gives per target: inputs, counted rejections, escaped exceptions (with the first examples),
hangs (inputs over 2 s; a 30 s alarm ends a runaway one), the slowest input, and the peak memory: the
largest tracemalloc peak of one input (every `--trace-every`-th input is traced: tracing costs up to 7× on
the Python-heavy targets) and the largest resident size of a worker. `--max-minutes` ends the run early
and reports what it reached, marked partial. The replay target publishes on a real Zenoh router started here.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import random
import resource
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.fuzz import mutate  # noqa: E402
from tests.fuzz import targets as T  # noqa: E402

CHUNK = 250  # inputs per task: small enough for a smooth progress bar and an even stop at --max-minutes


@dataclass
class Stats:
    inputs: int = 0
    rejected: int = 0
    escaped: int = 0
    hangs: int = 0
    slowest_s: float = 0.0
    peak_traced_bytes: int = 0
    max_rss_bytes: int = 0
    examples: list[str] = field(default_factory=list)  # the first escapes: "chunk/index: Type: message"

    def add(self, o: Stats) -> None:
        self.inputs += o.inputs
        self.rejected += o.rejected
        self.escaped += o.escaped
        self.hangs += o.hangs
        self.slowest_s = max(self.slowest_s, o.slowest_s)
        self.peak_traced_bytes = max(self.peak_traced_bytes, o.peak_traced_bytes)
        self.max_rss_bytes = max(self.max_rss_bytes, o.max_rss_bytes)
        self.examples.extend(o.examples[: max(0, 5 - len(self.examples))])


def _init_worker() -> None:
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    import warnings

    warnings.simplefilter("ignore")  # numpy's overflow warnings on hostile floats are expected, not findings


def _replay_bus() -> None:
    if not T._bus:
        from aquabev import stack as profile_mod
        from bus.session import Bus

        T.replay_bus(Bus.open(profile_mod.load("sim").bus, retry_s=10))


def run_chunk(task: tuple[str, int, int, int, int]) -> tuple[str, int, Stats]:
    """Inputs [start, start + count) of one target; mutations from Random((seed, name, start))."""
    name, start, count, seed, trace_every = task
    target = T.TARGETS[name]
    if name == "mcap_replay":
        _replay_bus()
    T.warm_up(target)
    rng = random.Random(f"{seed}/{name}/{start}")
    st = Stats()
    devnull = os.open(os.devnull, os.O_WRONLY)
    saved = os.dup(2)
    os.dup2(devnull, 2)  # libjpeg's "Corrupt JPEG data" warnings go to fd 2 from C, once per input
    try:
        for i in range(start, start + count):
            data = target.mutated(rng.randrange(1 << 16), mutate.random_edits(rng))
            out = T.guarded(target, data, trace=(i - start) % trace_every == 0)
            st.inputs += 1
            st.rejected += out.rejected
            st.slowest_s = max(st.slowest_s, out.elapsed_s)
            st.peak_traced_bytes = max(st.peak_traced_bytes, out.peak_bytes)
            if out.elapsed_s > T.HANG_S or isinstance(out.error, T.Hang):
                st.hangs += 1
            if out.error is not None and not isinstance(out.error, T.Hang):
                st.escaped += 1
                if len(st.examples) < 5:
                    st.examples.append(f"{start}/{i - start}: {type(out.error).__name__}: {str(out.error)[:200]}")
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    st.max_rss_bytes = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return name, start, st


def tasks(names: list[str], per_target: int, seed: int, trace_every: int) -> Iterator[tuple[str, int, int, int, int]]:
    """Chunks round-robin over the targets, so a run stopped early has reached every target alike."""
    for start in range(0, per_target, CHUNK):
        for name in names:
            yield name, start, min(CHUNK, per_target - start), seed, trace_every


def _router() -> subprocess.Popen[str]:
    from tests.conftest import child_env, free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    os.environ["AQUABEV_ROUTER"] = ep
    proc = subprocess.Popen(
        [sys.executable, "-m", "bus.router"], cwd=REPO, env=child_env(ep), stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and "listening" in proc.stdout.readline()
    return proc


def markdown(results: dict[str, Stats], per_target: int) -> str:
    rows = [
        "| target | code path | inputs | rejections | escaped exceptions | hangs > 2 s | slowest input | "
        "peak traced / input | worker max RSS |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, s in results.items():
        rows.append(
            f"| {name} | {T.TARGETS[name].what} | {s.inputs:,}{'' if s.inputs >= per_target else ' (partial)'} | "
            f"{s.rejected:,} | {s.escaped} | {s.hangs} | {s.slowest_s:.2f} s | "
            f"{s.peak_traced_bytes / T.MB:.1f} MB (bound {T.TARGETS[name].mem_bound // T.MB} MB) | "
            f"{s.max_rss_bytes / T.MB:.0f} MB |"
        )
    return "\n".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-target", type=int, default=100_000, help="inputs per target (default 100000)")
    ap.add_argument("--targets", nargs="+", choices=sorted(T.TARGETS), default=list(T.TARGETS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=18)
    ap.add_argument("--trace-every", type=int, default=10, help="trace memory of every N-th input (default 10)")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop early and report what was reached")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "fuzz.json"))
    a = ap.parse_args()
    if a.per_target < 1 or a.workers < 1 or a.trace_every < 1:
        print("bench/fuzz.py: --per-target, --workers and --trace-every must be positive", file=sys.stderr)
        return 2

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    router = _router() if "mcap_replay" in a.targets else None
    results = {n: Stats() for n in a.targets}
    t0 = time.monotonic()
    stopped = False
    ctx = mp.get_context("fork")
    pool = ctx.Pool(a.workers, initializer=_init_worker, maxtasksperchild=40)
    try:
        with Progress(
            TextColumn("{task.description:<18}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            console=console,
        ) as prog:
            bars = {n: prog.add_task(n, total=a.per_target) for n in a.targets}
            for name, _, st in pool.imap_unordered(run_chunk, tasks(a.targets, a.per_target, a.seed, a.trace_every)):
                results[name].add(st)
                prog.advance(bars[name], st.inputs)
                if a.max_minutes is not None and time.monotonic() - t0 > a.max_minutes * 60:
                    stopped = True
                    break
    finally:
        pool.terminate()
        pool.join()
        if router is not None:
            router.terminate()
            router.wait(10)
    wall = time.monotonic() - t0
    table = markdown(results, a.per_target)
    print(table)
    for name, s in results.items():
        for ex in s.examples:
            print(f"  {name} escaped at {ex}")
    meta = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
        "command": " ".join(["python", "bench/fuzz.py", *sys.argv[1:]]),
        "wall_s": round(wall, 1),
        "partial": stopped or any(s.inputs < a.per_target for s in results.values()),
        "per_target": a.per_target,
        "trace_every": a.trace_every,
        "results": {n: asdict(s) for n, s in results.items()},
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(meta, indent=2))
    console.print(f"{wall:.0f} s{' (stopped at --max-minutes: partial)' if stopped else ''}; results in {a.out}")
    return 1 if any(s.escaped or s.hangs for s in results.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
