"""`aquabev up PROFILE`: runs the router and the profile's process table, restarts children that die
(backoff and budget from the table, see supervisor.py), requests a mission abort when a budget is
spent, publishes `launcher/state`, and stops everything on SIGINT/SIGTERM or `launcher/cmd/stop`
(SIGINT, then SIGTERM, then SIGKILL, each bounded). Children run in their own process groups and get
SIGTERM from the kernel if the launcher itself dies, so nothing is left behind."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aquabev import stack as profile_mod
from aquabev.stack import ProcessEntry, Profile
from aquabev.supervisor import after_exit
from bus import messages
from bus.router import Router
from bus.session import Bus, QueryTimeout

REPO = Path(__file__).resolve().parents[1]
_PR_SET_PDEATHSIG = 1


def _child_preexec() -> None:
    os.setsid()
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


@dataclass
class Child:
    entry: ProcessEntry
    proc: subprocess.Popen[bytes] | None = None
    state: str = "starting"
    restarts: int = 0
    exit_code: int | None = None
    restart_at: float | None = None
    message: str = ""
    log: Any = field(default=None, repr=False)

    def as_msg(self) -> messages.ProcessState:
        return messages.ProcessState(
            name=self.entry.name,
            module=self.entry.module,
            state=self.state,
            pid=self.proc.pid if self.proc and self.proc.poll() is None else None,
            restarts=self.restarts,
            exit_code=self.exit_code,
            message=self.message,
        )


def pidfile(prof: Profile) -> Path:
    port = prof.bus.router.rsplit(":", 1)[-1]
    return Path(os.environ.get("XDG_RUNTIME_DIR", "/tmp")) / f"aquabev-{prof.bus.vehicle}-{port}.pid"


class Launcher:
    def __init__(self, prof: Profile, profile_path: str, log_dir: Path | None = None, only: list[str] | None = None):
        self.prof = prof
        self.profile_path = profile_path
        self.log_dir = log_dir
        entries = [p for p in prof.processes if p.enabled and (not only or p.name in only)]
        self.children = [Child(e) for e in entries]
        self.stopping = threading.Event()
        self.router: Router | None = None
        self.bus: Bus | None = None
        self.state = "starting"

    def say(self, text: str) -> None:
        print(f"[launcher] {text}", file=sys.stderr, flush=True)

    # --- children -----------------------------------------------------------------------------
    def _env(self, e: ProcessEntry) -> dict[str, str]:
        env = dict(os.environ)
        env[profile_mod.ENV_PROFILE] = self.profile_path
        env[profile_mod.ENV_ROUTER] = self.prof.bus.router
        env["AQUABEV_SERVICE"] = e.name
        if self.prof.bus.auth is not None:
            env["AQUABEV_BUS_USER"] = e.user or e.name
            env.pop(self.prof.bus.auth.password_env, None)  # each child reads its own password
        env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env["PYTHONUNBUFFERED"] = "1"
        env.update(e.env)
        return env

    def spawn(self, c: Child) -> None:
        out: Any = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            c.log = open(self.log_dir / f"{c.entry.name}.log", "ab")  # noqa: SIM115 - closed at stop
            out = c.log
        c.proc = subprocess.Popen(
            [sys.executable, "-m", c.entry.module, *c.entry.args],
            env=self._env(c.entry),
            stdout=out,
            stderr=subprocess.STDOUT if out else None,
            preexec_fn=_child_preexec,
        )
        c.state, c.restart_at, c.exit_code = "running", None, None
        self.say(f"started {c.entry.name} (pid {c.proc.pid}): python -m {c.entry.module} {' '.join(c.entry.args)}")

    def poll(self, now: float) -> None:
        for c in self.children:
            if c.state == "running" and c.proc is not None and (code := c.proc.poll()) is not None:
                c.exit_code = code
                plan = after_exit(c.entry, code, c.restarts, self.stopping.is_set())
                c.message = plan.reason
                if plan.restart:
                    c.state, c.restart_at = "backoff", now + plan.delay_s
                    self.say(f"{c.entry.name} {plan.reason}")
                elif plan.exhausted:
                    c.state = "failed"
                    self.say(f"{c.entry.name} FAILED: {plan.reason}")
                    if self.prof.launcher.abort_on_budget:
                        threading.Thread(target=self.request_abort, args=(c.entry.name,), daemon=True).start()
                else:
                    c.state = "exited" if code == 0 else "failed"
                    self.say(f"{c.entry.name} {plan.reason}")
            elif c.state == "backoff" and c.restart_at is not None and now >= c.restart_at:
                c.restarts += 1
                self.spawn(c)

    def request_abort(self, who: str) -> None:
        if self.bus is None:
            return
        body = {"reason": f"launcher: {who} exhausted its restart budget"}
        for q in ("mission/cmd/abort", "vehicle/cmd/hold"):
            try:
                reply = self.bus.query(q, body, timeout_s=2.0)
                self.say(f"abort requested on {q}: {reply}")
            except QueryTimeout:
                self.say(f"abort requested on {q}: no answer")

    def stop_children(self) -> None:
        running = [c for c in reversed(self.children) if c.proc is not None and c.proc.poll() is None]
        for sig, wait_s in (
            (signal.SIGINT, self.prof.launcher.sigint_timeout_s),
            (signal.SIGTERM, self.prof.launcher.sigterm_timeout_s),
            (signal.SIGKILL, 5.0),
        ):
            if not running:
                break
            for c in running:
                try:
                    os.killpg(c.proc.pid, sig)  # type: ignore[union-attr]
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait_s
            while running and time.monotonic() < end:
                running = [c for c in running if c.proc.poll() is None]  # type: ignore[union-attr]
                time.sleep(0.05)
            if running and sig != signal.SIGKILL:
                self.say(f"{', '.join(c.entry.name for c in running)} still running after {sig.name}")
        for c in self.children:
            if c.proc is not None:
                try:  # the group may hold grandchildren that outlived their parent
                    os.killpg(c.proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                c.state = "stopped"
            if c.log:
                c.log.close()

    # --- bus ----------------------------------------------------------------------------------
    def state_msg(self) -> messages.LauncherState:
        return messages.LauncherState(
            stamp_ns=time.time_ns(),
            profile=self.prof.name,
            state=self.state,
            processes=[c.as_msg() for c in self.children],
        )

    def _on_stop(self, body: dict[str, Any]) -> dict[str, Any]:
        self.stopping.set()
        return {"ok": True, "stopping": [c.entry.name for c in self.children]}

    def run(self) -> int:
        def on_signal(signum: int, _f: Any) -> None:
            self.stopping.set()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        if self.prof.bus.run_router:
            self.router = Router(self.prof.bus)
            self.say(f"router listening on {self.prof.bus.router}")
        self.bus = Bus.open(self.prof.bus, retry_s=10.0)
        self.bus.declare_alive("launcher")
        self.bus.queryable("launcher/cmd/stop", self._on_stop)
        pf = pidfile(self.prof)
        pf.write_text(str(os.getpid()))
        try:
            for c in self.children:
                self.spawn(c)
            self.state = "running"
            next_state = 0.0
            while not self.stopping.is_set():
                now = time.monotonic()
                self.poll(now)
                if now >= next_state:
                    self.bus.publish("launcher/state", self.state_msg())
                    next_state = now + self.prof.launcher.state_period_s
                self.stopping.wait(0.1)
            self.state = "stopping"
            self.say("stopping")
            self.bus.publish("launcher/state", self.state_msg())
            self.stop_children()
            self.state = "stopped"
            self.bus.publish("launcher/state", self.state_msg())
        finally:
            self.stop_children()
            pf.unlink(missing_ok=True)
            time.sleep(0.5)  # let the reply to `launcher/cmd/stop` and the last state leave before the router goes
            self.bus.close()
            if self.router:
                self.router.close()
        self.say("stopped")
        return 0
