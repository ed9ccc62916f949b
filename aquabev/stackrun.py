"""Running a whole stack from a command: the launcher as a child process, waiting for its services, and
stopping it through `launcher/cmd/stop`. Shared by `aquabev dry-run` and `aquabev mission pool --dry-run`."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from aquabev.stack import ENV_ROUTER, Profile
from bus.errors import CliError
from bus.session import Bus, BusError, QueryTimeout


def start_launcher(profile_path: Path, logs: Path) -> subprocess.Popen[bytes]:
    """`aquabev up PROFILE --logs LOGS` as a child; its own output goes to LOGS/../launcher.log."""
    logs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.pop(ENV_ROUTER, None)  # the derived profile says where the router is
    return subprocess.Popen(
        [sys.executable, "-m", "aquabev", "up", str(profile_path), "--logs", str(logs)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(logs.parent / "launcher.log", "wb"),  # noqa: SIM115
    )


def wait_services(bus: Bus, prof: Profile, timeout_s: float, logs: Path) -> None:
    """Wait until every enabled process of the profile holds its liveliness token."""
    want = {p.name for p in prof.processes if p.enabled}
    end = time.monotonic() + timeout_s
    alive: set[str] = set()
    while time.monotonic() < end:
        alive = bus.alive_services(0.5)
        if want <= alive:
            return
        time.sleep(0.5)
    raise CliError(
        f"services did not come up within {timeout_s:.0f} s: missing {', '.join(sorted(want - alive))}"
        f" (logs in {logs})",
        1,
    )


def stop_stack(bus: Bus | None, launcher: subprocess.Popen[bytes], wait_s: float = 60.0) -> None:
    """Ask the launcher to stop (SIGTERM if it does not answer), close the bus, reap the launcher."""
    try:
        if bus is None:
            raise BusError("no bus")
        bus.query("launcher/cmd/stop", {}, timeout_s=5)
    except (QueryTimeout, BusError):
        launcher.terminate()
    if bus is not None:
        bus.close()
    try:
        launcher.wait(wait_s)
    except subprocess.TimeoutExpired:
        launcher.kill()
        launcher.wait()


def mission_metrics(st: Any) -> dict[str, Any]:
    """CORAL's metrics from a MissionStatus (empty without one)."""
    if st is None:
        return {}
    return {
        "state": st.state,
        "mission_id": st.mission_id,
        "coverage_pct": st.coverage_pct,
        "targets_covered": st.targets_covered,
        "targets_total": st.targets_total,
        "time_s": st.elapsed_s,
        "collisions": st.collisions,
        "vlm_calls": st.vlm_calls,
        "deviations": st.deviations,
        "explored_area_m2": st.explored_area_m2,
        "coverage_time_s": st.coverage_time_s,
        "path_m": st.path_m,
        "turn_jerk_rad_s2": st.turn_jerk_rad_s2,
        "explored_per_m": st.explored_per_m,
    }
