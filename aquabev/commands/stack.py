"""`aquabev up PROFILE` and `aquabev down`: start and stop a whole stack."""

from __future__ import annotations

import argparse
import os
import signal
import time
from pathlib import Path
from typing import Any

from bus.errors import CliError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="start the router and the profile's process table (foreground)")
    p.add_argument("profile", nargs="?", default="sim", help="profile name or path (default: sim)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="start only these processes of the table")
    p.add_argument("--logs", metavar="DIR", help="write each child's output to DIR/NAME.log")
    p.set_defaults(func=up)
    d = sub.add_parser("down", help="stop a running stack (asks its launcher over the bus)")
    d.add_argument("--profile", default=None, help="profile of the running stack (default: sim)")
    d.set_defaults(func=down)


def up(args: argparse.Namespace) -> int:
    from aquabev import graph
    from aquabev import stack as profile_mod
    from aquabev.launcher import Launcher

    prof = profile_mod.load(args.profile)
    path = str(profile_mod.resolve(args.profile).resolve())
    names = {p.name for p in prof.processes}
    bad = [n for n in args.only or [] if n not in names]
    if bad:
        raise CliError(f"--only: {', '.join(bad)} not in the process table of {path}", 2)
    if prof.bus.auth is not None:
        _check_credentials(prof, args.profile)
    graph.check(prof, path)  # every required input of every enabled process has a producer (exit 2 if not)
    return Launcher(prof, path, Path(args.logs) if args.logs else None, args.only).run()


def _check_credentials(prof: Any, name: str | None) -> None:
    """Every identity the launcher will hand out has a line in the credentials file, before anything starts
    (a child without one would fail, be restarted and end in a mission abort)."""
    from bus import access

    assert prof.bus.auth is not None
    try:
        creds = access.read_credentials(prof.bus.auth.credentials_file)
    except access.CredentialsError as e:
        raise CliError(str(e), 2) from None
    enabled = [p for p in prof.processes if p.enabled]
    missing = [u for u in access.identities(prof.bus.auth, None, enabled) if u not in creds]
    if missing:
        fix = f"`aquabev auth init --profile {name}`" if name else "`aquabev auth init`"
        raise CliError(f"{prof.bus.auth.credentials_file}: no entry for {', '.join(missing)} ({fix} adds them)", 2)


def down(args: argparse.Namespace) -> int:
    from aquabev import stack as profile_mod
    from aquabev.launcher import pidfile
    from bus.session import Bus, BusError, QueryTimeout

    prof = profile_mod.load(args.profile)
    why = ""
    try:
        with Bus.open(prof.bus) as bus:
            reply = bus.query("launcher/cmd/stop", {}, timeout_s=prof.bus.query_timeout_s)
            if "error" not in reply:
                print(f"stopping: {', '.join(reply.get('stopping', []))}")
                return 0
            why = f"launcher/cmd/stop: {reply['error']}"
    except (BusError, QueryTimeout) as e:
        why = str(e)
    pf = pidfile(prof)
    if pf.exists():  # the launcher's bus is gone but its process may not be
        pid = int(pf.read_text())
        try:
            os.kill(pid, signal.SIGTERM)
            print(f"sent SIGTERM to launcher pid {pid}")
            for _ in range(100):
                time.sleep(0.1)
                os.kill(pid, 0)
        except ProcessLookupError:
            return 0
        return 0
    raise CliError(f"no stack is running on {prof.bus.router} ({why}; no pidfile {pf})", 1)
