"""Operator commands: `aquabev status`, `start`, `abort`, `pause`, `resume` (queries over the bus).

When nothing answers within the timeout: one line and a non-zero exit, never a hang.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from bus.errors import CliError

EXIT_NO_ANSWER = 3


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default=None, help="profile of the running stack (default: $AQUABEV_PROFILE or sim)")
    p.add_argument("--json", action="store_true", help="print one JSON object (for scripts)")
    p.add_argument("--timeout", type=float, default=None, help="seconds to wait for an answer")


def register(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("status", help="services alive or dead, topic rates against the catalog, last errors")
    _common(s)
    s.add_argument("--window", type=float, default=1.0, help="seconds to observe topic rates (default 1)")
    s.add_argument("--graph", action="store_true",
                   help="print the profile's process graph (process → topics → process) and exit; no bus needed")
    s.set_defaults(func=status)
    st = sub.add_parser("start", help="start the exploration mission")
    _common(st)
    st.add_argument("--time-limit", type=float, help="mission time limit, s")
    st.add_argument("--depth", type=float, help="mission depth, m")
    st.add_argument(
        "--area",
        type=float,
        nargs=4,
        metavar=("N_MIN", "E_MIN", "N_MAX", "E_MAX"),
        help="exploration box in the world frame, m",
    )
    st.set_defaults(func=start)
    for name, help_ in (
        ("abort", "abort the mission and hold the vehicle (works with the mission dead)"),
        ("pause", "pause the mission (the vehicle holds)"),
        ("resume", "resume a paused mission"),
    ):
        p = sub.add_parser(name, help=help_)
        _common(p)
        p.set_defaults(func=lambda a, n=name: command(a, n))


def _bus(args: argparse.Namespace) -> Any:
    from aquabev import stack as profile_mod
    from bus.session import Bus

    prof = profile_mod.load(args.profile)
    return prof, Bus.open(prof.bus)


def _print(args: argparse.Namespace, obj: dict[str, Any], text: str) -> None:
    print(json.dumps(obj) if args.json else text)


def status(args: argparse.Namespace) -> int:
    from aquabev.status import collect, render

    if args.graph:
        from aquabev import graph
        from aquabev import stack as profile_mod

        g = graph.build(profile_mod.load(args.profile))
        _print(args, graph.as_dict(g), graph.render(g))
        return 0
    prof, bus = _bus(args)
    with bus:
        st = collect(bus, prof, window_s=args.window)
    if args.json:
        print(json.dumps(st))
    else:
        render(st)
    return 0


def _ask(args: argparse.Namespace, bus: Any, prof: Any, q: str, body: dict[str, Any]) -> dict[str, Any] | None:
    from bus.session import QueryTimeout

    try:
        return dict(bus.query(q, body, timeout_s=args.timeout or prof.bus.query_timeout_s))
    except QueryTimeout:
        return None


def start(args: argparse.Namespace) -> int:
    body: dict[str, Any] = {}
    if args.time_limit is not None:
        body["time_limit_s"] = args.time_limit
    if args.depth is not None:
        body["depth_m"] = args.depth
    if args.area is not None:
        body["area"] = args.area
    return command(args, "start", body)


def command(args: argparse.Namespace, name: str, body: dict[str, Any] | None = None) -> int:
    prof, bus = _bus(args)
    body = body or {}
    with bus:
        replies = {"mission": _ask(args, bus, prof, f"mission/cmd/{name}", body)}
        if name == "abort":  # abort must work with the mission process dead: the vehicle holds itself
            replies["vehicle"] = _ask(args, bus, prof, "vehicle/cmd/hold", {"reason": "operator abort"})
    answered = {k: v for k, v in replies.items() if v is not None}
    if not answered:
        targets = " or ".join(f"{k}/cmd" for k in replies)
        raise CliError(
            f"{name}: no answer from {targets} within the timeout (is the stack up? try `aquabev status`)",
            EXIT_NO_ANSWER,
        )
    errors = {k: v for k, v in answered.items() if "error" in v}
    lines = [
        f"{k}: {'no answer' if v is None else v.get('error') or v.get('message') or 'ok'}" for k, v in replies.items()
    ]
    _print(args, {"command": name, "replies": replies}, "\n".join(lines))
    if name == "abort":
        return 0 if len(errors) < len(answered) else 1
    return 1 if errors else 0
