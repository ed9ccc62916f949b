"""The status view's core: which services are alive, topic rates against the catalog, last errors.

`collect()` observes the bus for a short window; `render()` draws it with rich.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from aquabev.stack import Profile
from bus import codec, topics
from bus.session import Bus


def collect(bus: Bus, prof: Profile, window_s: float = 1.0) -> dict[str, Any]:
    counts: dict[str, int] = {}
    health: dict[str, dict[str, Any]] = {}
    launcher: dict[str, Any] = {}
    lock = threading.Lock()

    def on_sample(name: str, raw: tuple[bytes, str], _recv: int) -> None:
        data, enc = raw
        with lock:
            counts[name] = counts.get(name, 0) + 1
        schema = codec.schema_from_encoding(enc)
        try:
            if schema == topics.HEALTH_SCHEMA:
                h = codec.decode_schema(schema, data)
                health[h.service] = {"state": h.state, "last_error": h.last_error, "decode_errors": h.decode_errors}
            elif name == "launcher/state":
                ls = codec.decode_schema("aquabev.LauncherState", data)
                launcher.update(
                    state=ls.state,
                    processes={p.name: p.state for p in ls.processes},
                    restarts={p.name: p.restarts for p in ls.processes},
                )
        except codec.DecodeError:
            pass

    bus.subscribe("**", on_sample, raw=True)
    t0 = time.monotonic()
    alive = bus.alive_services(timeout_s=min(1.0, window_s))
    rest = window_s - (time.monotonic() - t0)
    if rest > 0:
        time.sleep(rest)
    alive |= bus.alive_services(timeout_s=0.5)
    expected = [p.name for p in prof.processes if p.enabled]
    services: dict[str, Any] = {}
    for name in sorted(set(expected) | alive):
        h = health.get(name, {})
        if name == "launcher" and launcher:
            h = {"state": launcher.get("state", "unknown")}
        services[name] = {
            "alive": name in alive,
            "expected": name in expected,
            "state": h.get("state", "unknown") if name in alive else "dead",
            "last_error": h.get("last_error", ""),
        }
    topic_rows: dict[str, Any] = {}
    for name, t in topics.CATALOG.items():
        n = counts.get(name, 0)
        rate = n / window_s
        row: dict[str, Any] = {"rate_hz": round(rate, 2), "expected_hz": t.rate_hz, "messages": n}
        if t.rate_hz:
            row["ok"] = rate >= 0.5 * t.rate_hz
        topic_rows[name] = row
    return {
        "vehicle": prof.bus.vehicle,
        "router": prof.bus.router,
        "window_s": window_s,
        "services": services,
        "topics": topic_rows,
        "launcher": launcher,
    }


def render(st: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    t = Table(title=f"services on {st['router']} (vehicle {st['vehicle']})")
    for col in ("service", "alive", "state", "last error"):
        t.add_column(col)
    for name, s in st["services"].items():
        alive = "[green]alive[/]" if s["alive"] else "[red]dead[/]"
        t.add_row(name, alive, s["state"], s["last_error"][:80])
    con.print(t)
    tt = Table(title=f"topics (observed for {st['window_s']:g} s)")
    for col in ("topic", "rate Hz", "expected Hz", ""):
        tt.add_column(col)
    for name, r in st["topics"].items():
        mark = (
            ""
            if "ok" not in r
            else ("[green]ok[/]" if r["ok"] else "[yellow]slow[/]" if r["messages"] else "[red]silent[/]")
        )
        exp = f"{r['expected_hz']:g}" if r["expected_hz"] else "-"
        if r["messages"] or r["expected_hz"]:
            tt.add_row(name, f"{r['rate_hz']:.1f}", exp, mark)
    con.print(tt)
