"""One entry point for every process on the bus: `python -m X` is `raise SystemExit(run(XService))`.

`run(NodeClass, argv=None, bus=None, clock=None, config=None)` parses the command line (`--profile` and
the class's own flags), loads the profile's tables the class reads (bus/profile.py), picks the clock, builds
the node, stops it on SIGINT/SIGTERM and maps failures to exit statuses, each as one line on stderr:

- 2: bad input (the command line, the profile, or an error the class names in `input_errors`);
- 3: the bus (the router cannot be reached, a port is taken);
- 130: interrupted before the node was up.

Tests inject the bus, the clock and the profile the same way for every service (openpilot's `main(sm, pm)`):
`run(VehicleService, argv=[], bus=b, clock=ManualClock(), config=prof, started=box.append)`. With `argv=None`
the command line is `sys.argv[1:]` when nothing is injected, else empty.

A node class is a `bus.service.Service` (or `bus.router.RouterNode`): the hooks below have defaults there,
and each component overrides only what it needs. It also declares its bus I/O (`subscribes`,
`subscribes_optional`, `publishes`, `queryables`): the service refuses anything else, and the launcher
checks a profile's process graph with them before it spawns anything (aquabev/graph.py).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from bus import profile as profile_mod
from bus.clock import Clock, FollowedClock, WallClock
from bus.errors import CliError, ProfileError
from bus.session import Bus, BusError


@dataclass
class Invocation:
    """What `run` was given: the parsed command line and the profile as read (None when injected)."""

    args: argparse.Namespace
    data: dict[str, Any] | None = None
    path: Path | None = None


class UndeclaredTopic(RuntimeError):
    """A service used a topic or queryable its class does not declare (a programming error, not input)."""


class Node:
    """The hooks `run` calls, with their defaults; and the declared bus I/O of the process."""

    # `python -m COMMAND`; None: the class's module without a trailing `.service` (vehicle.service → vehicle)
    command: ClassVar[str | None] = None
    description: ClassVar[str] = ""  # --help; empty: the first paragraph of the module's docstring
    profile_tables: ClassVar[dict[str, type]] = {}  # {key: struct} of the profile tables it reads
    input_errors: ClassVar[tuple[type[Exception], ...]] = ()  # more exceptions that mean bad input (exit 2)

    # Declared I/O (catalog names, bus/topics.py). Its own `<name>/log` and `<name>/health`, and `sim/clock`
    # under a followed clock, come with the Service base and are not declared.
    subscribes: ClassVar[tuple[str, ...]] = ()  # inputs: the profile must have a producer of each
    subscribes_optional: ClassVar[tuple[str, ...]] = ()  # inputs only some profiles have (sim/truth, sim/sync)
    publishes: ClassVar[tuple[str, ...]] = ()
    queryables: ClassVar[tuple[str, ...]] = ()  # served

    @classmethod
    def command_name(cls) -> str:
        if cls.command:
            return cls.command
        mod = cls.__module__
        return mod[: -len(".service")] if mod.endswith(".service") else mod

    @classmethod
    def add_arguments(cls, ap: argparse.ArgumentParser) -> None:
        """Hook: the class's own flags (--profile is added by `run`)."""

    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        """Hook: refuse a bad flag before the profile is read (raise UsageError or an `input_errors` one)."""

    @classmethod
    def load_profile(cls, name: str | None) -> tuple[Any, dict[str, Any], Path]:
        return profile_mod.load_with_data(name, cls.profile_tables)

    @classmethod
    def configure(cls, config: Any, inv: Invocation) -> Any:
        """Hook: apply the flags to the profile and check it; returns the profile the node gets."""
        return config

    @classmethod
    def default_clock(cls, config: Any) -> Clock:
        return FollowedClock("sim") if getattr(config, "clock", "wall") == "sim" else WallClock()

    @classmethod
    def create(cls, inv: Invocation, bus: Bus | None, clock: Clock, config: Any) -> Any:
        """Hook: build the node (default `cls(bus=, clock=, config=)`)."""
        return cls(bus=bus, clock=clock, config=config)  # type: ignore[call-arg]

    @classmethod
    def inputs(cls) -> tuple[str, ...]:
        return cls.subscribes + cls.subscribes_optional

    def run(self) -> int:  # pragma: no cover - the subclasses'
        raise NotImplementedError

    def stop(self) -> None:  # pragma: no cover
        raise NotImplementedError


def stop_on_signals(stop: Callable[[], None]) -> None:
    """SIGINT and SIGTERM call stop() (main thread only: elsewhere Python cannot set handlers).

    From a thread of its own, not from the handler: a handler runs on the main thread between two bytecodes of
    whatever it interrupted, and stop() takes locks (a service's inbox queue, its stop event) that the
    interrupted code may be holding at that moment; called from the handler it would then wait for itself
    forever (a simulator stopped by SIGINT hung that way until it was killed)."""
    if threading.current_thread() is not threading.main_thread():
        return

    def handler(_signum: int, _frame: Any) -> None:
        threading.Thread(target=stop, name="stop-on-signal", daemon=True).start()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def parser(cls: type[Node]) -> argparse.ArgumentParser:
    doc = sys.modules[cls.__module__].__doc__ or ""
    ap = argparse.ArgumentParser(
        prog=f"python -m {cls.command_name()}", description=cls.description or doc.strip().split("\n\n")[0]
    )
    ap.add_argument("--profile", default=None, help="profile name or path (default: $AQUABEV_PROFILE, else sim)")
    cls.add_arguments(ap)
    return ap


def build(
    cls: type[Node], argv: list[str] | None = None, bus: Bus | None = None, clock: Clock | None = None,
    config: Any = None,
) -> Any:
    """The node, built as `run` builds it; errors are raised, not mapped (see `run`)."""
    if argv is None:
        argv = sys.argv[1:] if bus is None and clock is None and config is None else []
    args = parser(cls).parse_args(argv)
    inv = Invocation(args)
    cls.check_arguments(args)
    if config is None:
        config, inv.data, inv.path = cls.load_profile(args.profile)
    config = cls.configure(config, inv)
    clk = clock if clock is not None else cls.default_clock(config)
    return cls.create(inv, bus, clk, config)


def run(
    cls: type[Node], argv: list[str] | None = None, bus: Bus | None = None, clock: Clock | None = None,
    config: Any = None, started: Callable[[Any], None] | None = None,
) -> int:
    """Build the node and run it until stopped; the exit status (see the module docstring).

    `started(node)` is called once it is built, before it runs (tests keep it to stop it)."""
    cmd = cls.command_name()
    try:
        node = build(cls, argv, bus, clock, config)
    except ProfileError as e:
        return _fail(f"{cmd}: profile error: {e}", 2)
    except CliError as e:
        return _fail(f"{cmd}: {e}", e.code)
    except BusError as e:
        return _fail(f"{cmd}: bus error: {e}", 3)
    except KeyboardInterrupt:
        return _fail(f"{cmd}: interrupted", 130)
    except cls.input_errors as e:
        return _fail(f"{cmd}: {e}", 2)
    stop_on_signals(node.stop)
    if started is not None:
        started(node)
    return int(node.run())


def _fail(line: str, code: int) -> int:
    print(line.replace("\n", " "), file=sys.stderr, flush=True)
    return code
