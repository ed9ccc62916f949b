"""Test helpers: a derived `sim` profile without the embedded emulators, a bus collector, and the simulator
service (`python -m sim_shim`) run as its own process until a condition holds."""

from __future__ import annotations

import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tests.conftest import REPO, child_env, wait_for


def sim_profile(tmp: Path, **sim: object) -> Path:
    from aquabev import stack as profile_mod

    out = tmp / "sim_truth.toml"
    profile_mod.derive("sim", {"sim": {"sonar_emulator": "", "autopilot": "none", "speed": 0.0, **sim}}, out)
    return out


class Collector:
    """Every message of `topics` on `bus`, per topic, behind a lock."""

    def __init__(self, bus: Any, topics: tuple[str, ...] | list[str]):
        self.got: dict[str, list[Any]] = {t: [] for t in topics}
        self.lock = threading.Lock()
        for t in topics:
            bus.subscribe(t, self._on)

    def _on(self, topic: str, msg: Any, _recv: int) -> None:
        with self.lock:
            self.got[topic].append(msg)

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.got[topic])


def run_sim_until(
    router: str, prof: Path, done: Callable[[], Any], timeout_s: float, *args: str
) -> tuple[Any, int, str]:
    """Start the simulator service, wait until `done()` is truthy (at most timeout_s), stop it with SIGTERM;
    (what done() last returned, the exit status, the output)."""
    proc = subprocess.Popen([sys.executable, "-m", "sim_shim", "--profile", str(prof), *args], cwd=REPO,
                            env=child_env(router), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ok = wait_for(done, timeout_s=timeout_s)
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=30)
    return ok, proc.returncode, out
