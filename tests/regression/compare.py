"""Output comparison for recorded-stream regression tests (openpilot's process-replay rules):
message counts per topic first, then fields with absolute-and-relative tolerances and an explicit
ignore list. References are JSON files under tests/data/refs/ and change only with --update-refs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

REFS = Path(__file__).resolve().parents[1] / "data" / "refs"


@dataclass
class Tolerance:
    abs: float = 1e-6
    rel: float = 1e-6
    ignore: set[str] = field(default_factory=lambda: {"stamp_ns", "wall_ns", "latency_ms"})


def to_plain(msg: Any) -> Any:
    """A decoded message (msgspec struct or protobuf) as plain JSON-able data."""
    if isinstance(msg, msgspec.Struct):
        return msgspec.to_builtins(msg)
    if hasattr(msg, "DESCRIPTOR"):
        from google.protobuf.json_format import MessageToDict

        return MessageToDict(msg, preserving_proto_field_name=True)
    return msg


def diff(ref: Any, out: Any, tol: Tolerance, path: str = "") -> list[str]:
    leaf = path.rsplit(".", 1)[-1].split("[", 1)[0]
    if leaf in tol.ignore:
        return []
    if isinstance(ref, dict) and isinstance(out, dict):
        errs: list[str] = []
        for k in sorted(set(ref) | set(out)):
            if k in tol.ignore:
                continue
            if k not in out or k not in ref:
                errs.append(f"{path}.{k}: {'missing in output' if k not in out else 'not in reference'}")
            else:
                errs += diff(ref[k], out[k], tol, f"{path}.{k}")
        return errs
    if isinstance(ref, list) and isinstance(out, list):
        if len(ref) != len(out):
            return [f"{path}: length {len(out)} != reference {len(ref)}"]
        return [e for i, (a, b) in enumerate(zip(ref, out, strict=True)) for e in diff(a, b, tol, f"{path}[{i}]")]
    if isinstance(ref, bool) or isinstance(out, bool) or not isinstance(ref, int | float):
        return [] if ref == out else [f"{path}: {out!r} != reference {ref!r}"]
    if not isinstance(out, int | float):
        return [f"{path}: {out!r} != reference {ref!r}"]
    if math.isnan(ref) and math.isnan(out):
        return []
    if abs(out - ref) <= tol.abs + tol.rel * abs(ref):
        return []
    return [f"{path}: {out!r} != reference {ref!r} (abs {tol.abs:g}, rel {tol.rel:g})"]


def compare_streams(ref: dict[str, list[Any]], out: dict[str, list[Any]], tol: Tolerance) -> list[str]:
    """Counts per topic first (a count mismatch stops the field comparison of that topic), then fields."""
    errs: list[str] = []
    for topic in sorted(set(ref) | set(out)):
        r, o = ref.get(topic, []), out.get(topic, [])
        if len(r) != len(o):
            errs.append(f"{topic}: {len(o)} messages != reference {len(r)}")
            continue
        for i, (a, b) in enumerate(zip(r, o, strict=True)):
            errs += [f"{topic}[{i}]{e}" for e in diff(a, b, tol)]
    return errs


def check_against_ref(name: str, out: dict[str, list[Any]], tol: Tolerance, update: bool) -> list[str]:
    path = REFS / f"{name}.json"
    plain = {t: [to_plain(m) for m in msgs] for t, msgs in out.items()}
    if update:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(plain, indent=1, sort_keys=True) + "\n")
        return []
    if not path.exists():
        return [f"no reference {path}: run pytest tests/regression --update-refs and review the diff"]
    return compare_streams(json.loads(path.read_text()), plain, tol)
