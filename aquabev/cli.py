"""`aquabev`: the operator CLI. Each command group lives in `aquabev/commands/<group>.py` and registers
itself; heavy imports happen inside the command, so `aquabev --help` stays fast."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from aquabev.commands import COMMAND_MODULES
from bus.errors import CliError


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="aquabev",
        description="AquaBEV-Nav stack: run, inspect, record and command a BlueROV2 Heavy or its simulator.",
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod in COMMAND_MODULES:
        importlib.import_module(f"aquabev.commands.{mod}").register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            return _main(argv)
        finally:
            sys.stdout.flush()  # inside the try: argparse's --help and buffered output fail here, not at exit
    except BrokenPipeError:
        # the reader went away (`aquabev … | head`): not an error of ours; send the rest of stdout to nowhere so
        # the interpreter's final flush does not raise again, and exit as a process killed by SIGPIPE would
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def _main(argv: list[str] | None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)  # --help and bad arguments end here, before the stack and Zenoh are imported
    from aquabev.stack import ProfileError
    from bus.session import BusError, CredentialsFileError

    try:
        rc = args.func(args)
    except ProfileError as e:
        print(f"aquabev: profile error: {e}", file=sys.stderr)
        return 2
    except CliError as e:
        print(f"aquabev: {e}", file=sys.stderr)
        return e.code
    except CredentialsFileError as e:  # bad input: the path is in the message
        print(f"aquabev: {e}", file=sys.stderr)
        return 2
    except BusError as e:
        print(f"aquabev: bus error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("aquabev: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)
