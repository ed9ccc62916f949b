"""Shared fixtures: a real Zenoh router on a free loopback port, clients on it, child-process env."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
sys.path.insert(0, str(REPO))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def child_env(endpoint: str | None = None, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    if endpoint:
        env["AQUABEV_ROUTER"] = endpoint
    env.update(extra)
    return env


def wait_for(pred, timeout_s: float = 10.0, period_s: float = 0.05):  # type: ignore[no-untyped-def]
    """Poll pred() until truthy or the (generous) timeout passes; returns the last value."""
    end = time.monotonic() + timeout_s
    val = pred()
    while not val and time.monotonic() < end:
        time.sleep(period_s)
        val = pred()
    return val


def run_cli(*args: str, endpoint: str | None = None, timeout: float = 60, **kw) -> subprocess.CompletedProcess:  # type: ignore[no-untyped-def]
    return subprocess.run(
        [sys.executable, "-m", "aquabev", *args],
        cwd=kw.pop("cwd", REPO),
        env=child_env(endpoint, **kw.pop("env", {})),
        capture_output=True,
        text=True,
        timeout=timeout,
        **kw,
    )


@pytest.fixture
def endpoint(monkeypatch: pytest.MonkeyPatch) -> str:
    ep = f"tcp/127.0.0.1:{free_port()}"
    monkeypatch.setenv("AQUABEV_ROUTER", ep)
    return ep


@pytest.fixture
def router(endpoint: str) -> Iterator[str]:
    """A real router process (`python -m bus.router`) on a free port; yields its endpoint."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "bus.router"],
        cwd=REPO,
        env=child_env(endpoint),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert "listening" in line, line
    yield endpoint
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture
def profile(router: str):  # type: ignore[no-untyped-def]
    from aquabev import stack as profile_mod

    return profile_mod.load("sim")


@pytest.fixture
def bus_client(profile):  # type: ignore[no-untyped-def]
    from bus.session import Bus

    buses: list[Bus] = []

    def make() -> Bus:
        b = Bus.open(profile.bus)
        buses.append(b)
        return b

    yield make
    for b in buses:
        b.close()


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout_s: float = 30.0) -> tuple[int, str]:
    """Send `sig`, wait up to timeout_s (then kill); (exit status, output)."""
    proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out
