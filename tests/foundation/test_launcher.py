"""The launcher supervises a real process table: restarts, budgets, clean stop, status and down."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from aquabev.stack import ProcessEntry
from aquabev.supervisor import after_exit
from tests.conftest import REPO, child_env, run_cli, wait_for


def write_profile(tmp_path: Path, endpoint: str, processes: str) -> Path:
    p = tmp_path / "stack.toml"
    p.write_text(
        textwrap.dedent(f"""
        [bus]
        router = "{endpoint}"
        lease_ms = 1000
        [launcher]
        sigint_timeout_s = 3.0
        sigterm_timeout_s = 2.0
        state_period_s = 0.2
    """)
        + textwrap.dedent(processes)
    )
    return p


def status_json(prof: Path, endpoint: str, must: bool = True) -> dict:
    r = run_cli("status", "--profile", str(prof), "--json", "--window", "0.5", endpoint=endpoint)
    if not must and r.returncode != 0:  # the launcher's router may not be up yet
        return {"services": {}}
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def pids_of_group(pgid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                out.append(int(d))
    return out


@pytest.fixture
def stack(tmp_path, endpoint):
    procs: list[subprocess.Popen] = []

    def up(processes: str) -> tuple[subprocess.Popen, Path]:
        prof = write_profile(tmp_path, endpoint, processes)
        p = subprocess.Popen(
            [sys.executable, "-m", "aquabev", "up", str(prof)],
            cwd=REPO,
            env=child_env(endpoint),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        procs.append(p)
        return p, prof

    yield up
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_supervisor_plan():
    e = ProcessEntry(name="a", module="m", restart="on-failure", restart_budget=2, backoff_s=0.5)
    assert after_exit(e, 0, 0, False).restart is False
    assert after_exit(e, 1, 0, False).delay_s == 0.5
    assert after_exit(e, 1, 1, False).delay_s == 1.0
    assert after_exit(e, 1, 2, False).exhausted
    assert not after_exit(e, 1, 0, True).restart
    assert after_exit(ProcessEntry(name="a", module="m", restart="always"), 0, 0, False).restart
    assert not after_exit(ProcessEntry(name="a", module="m", restart="never"), 1, 0, False).restart


def test_crash_restart_budget_and_clean_stop(stack, endpoint):
    launcher, prof = stack("""
        [[processes]]
        name = "idle"
        module = "tests.peers.idle_service"
        [[processes]]
        name = "crasher"
        module = "tests.peers.crasher"
        restart_budget = 2
        backoff_s = 0.1
    """)
    lines: list[str] = []

    def seen(text: str) -> bool:
        return any(text in ln for ln in lines)

    import threading

    threading.Thread(target=lambda: [lines.append(ln) for ln in launcher.stdout], daemon=True).start()
    assert wait_for(lambda: seen("crasher FAILED") and seen("restart budget spent"), 30), lines
    assert sum("started crasher" in ln for ln in lines) == 3  # first start + 2 restarts
    assert wait_for(lambda: seen("abort requested on mission/cmd/abort"), 15), lines

    st = wait_for(lambda: (s := status_json(prof, endpoint, False))["services"].get("idle", {}).get("alive") and s, 20)
    assert st and st["services"]["idle"]["alive"]
    assert st["launcher"]["processes"]["crasher"] == "failed"
    assert st["topics"]["nav/pose"]["messages"] > 0

    # SIGKILL the idle service: status reports it dead, the launcher restarts it.
    idle_pid = next(int(ln.split("pid ")[1].split(")")[0]) for ln in lines if "started idle" in ln)
    os.kill(idle_pid, signal.SIGKILL)
    st = status_json(prof, endpoint)
    restarted = any("idle" in ln and "restart in" in ln for ln in lines)
    assert (not st["services"]["idle"]["alive"]) or restarted
    assert wait_for(lambda: sum("started idle" in ln for ln in lines) == 2, 20), lines

    new_pid = [int(ln.split("pid ")[1].split(")")[0]) for ln in lines if "started idle" in ln][-1]
    launcher.send_signal(signal.SIGTERM)
    assert launcher.wait(30) == 0
    assert not pids_of_group(new_pid), "a child outlived the launcher"


def test_status_reports_killed_service_dead(stack, endpoint):
    launcher, prof = stack("""
        [[processes]]
        name = "idle"
        module = "tests.peers.idle_service"
        restart = "never"
    """)
    assert wait_for(lambda: status_json(prof, endpoint, False)["services"].get("idle", {}).get("alive"), 30)
    pid = None
    for line in launcher.stdout:
        if "started idle" in line:
            pid = int(line.split("pid ")[1].split(")")[0])
            break
    assert pid
    os.kill(pid, signal.SIGKILL)
    st = status_json(prof, endpoint)
    assert st["services"]["idle"] == {"alive": False, "expected": True, "state": "dead", "last_error": ""}
    r = run_cli("down", "--profile", str(prof), endpoint=endpoint)
    assert r.returncode == 0, r.stderr
    assert launcher.wait(30) == 0


def test_operator_commands_without_a_stack(endpoint):
    for cmd in (["status"], ["start"], ["abort"]):
        r = run_cli(*cmd, endpoint=endpoint, timeout=30)
        assert r.returncode != 0
        assert "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_abort_and_start_with_router_but_no_mission(router):
    r = run_cli("abort", "--timeout", "0.5", endpoint=router)
    assert r.returncode == 3 and "no answer" in r.stderr and "Traceback" not in r.stderr
