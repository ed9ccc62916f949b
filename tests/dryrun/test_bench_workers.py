"""`aquabev bench nav --loop in-process` runs each mission in a spawn worker; a bench stopped by SIGKILL (or
SIGTERM) must not leave its workers flying their 600 s missions for nobody (two did, for an hour, beside the
next bench)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.conftest import REPO, wait_for


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; whoever adopted it reaps it


def test_a_killed_bench_takes_its_workers_with_it(tmp_path: Path) -> None:
    bench = subprocess.Popen(
        [sys.executable, "-m", "aquabev", "bench", "nav", "--loop", "in-process", "--worlds", "L-1",
         "--frontends", "truth", "--time-limit", "600", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path)],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    workers: list[int] = []
    try:
        # the worker is up once it has imported the simulator (its children: none; the bench's: tracker + worker)
        assert wait_for(lambda: len(_children(bench.pid)) >= 2, 60), "no worker started"
        time.sleep(3)  # into its mission
        workers = _children(bench.pid)
        assert any(_alive(p) for p in workers)
        os.kill(bench.pid, signal.SIGKILL)
        bench.wait(10)
        assert wait_for(lambda: not any(_alive(p) for p in workers), 20), [p for p in workers if _alive(p)]
    finally:
        if bench.poll() is None:
            bench.kill()
        for p in workers:  # the old code's orphans, were the test to fail
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass
