"""Output comparison for recorded-stream regression tests (openpilot's process-replay rules):
message counts per topic first, then fields, each field by the rule for its path (exact, or absolute
and relative tolerances), with an explicit ignore list. References are JSON files under tests/data/refs/
and change only with --update-refs, which reports what moved (`update_report`).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

import msgspec

REFS = Path(__file__).resolve().parents[1] / "data" / "refs"


@dataclass(frozen=True)
class Rule:
    """The tolerance for the fields whose path matches `pattern` (fnmatch, on the path without list
    indices and with the topic in front: `perception/bev.observability.above_half`). `exact` compares
    with ==; otherwise |out - ref| <= abs + rel * |ref|. `why` says where the number comes from."""

    pattern: str
    abs: float = 0.0
    rel: float = 0.0
    exact: bool = False
    why: str = ""

    def ok(self, ref: float, out: float) -> bool:
        if self.exact:
            return ref == out
        return abs(out - ref) <= self.abs + self.rel * abs(ref)

    def describe(self) -> str:
        return "exact" if self.exact else f"abs {self.abs:g}, rel {self.rel:g}"


@dataclass
class Tolerance:
    """The default for numbers that no rule matches (abs/rel), the rules (first match wins) and the
    ignored keys. Strings, booleans and None are always compared exactly."""

    abs: float = 1e-6
    rel: float = 1e-6
    ignore: set[str] = field(default_factory=lambda: {"stamp_ns", "wall_ns", "latency_ms"})
    rules: tuple[Rule, ...] = ()

    def rule_for(self, key: str) -> Rule:
        for r in self.rules:
            if fnmatchcase(key, r.pattern):
                return r
        return Rule("*", self.abs, self.rel)


EXACT = Rule("", exact=True)

# --- the lockstep summaries (tests/regression/lockstep.py) -----------------------------------------------
# What is exact: stamps and publish times (strings: the input's time, copied), frame counts (fused/skipped
# depend on the pose history only, never on a network output), track ids, `covered` flags and merges.
# What is not: onnxruntime's float results move in the last bits between CPU models (SIMD kernels), thread
# counts, graph optimisation levels and library builds (measured in docs/regression.md: up to 5e-6 on a
# block mean). Float summaries are rounded to 1e-6, so 1e-4 leaves room for that and nothing more. A count
# of cells above a threshold moves by one whenever a cell sits within those last bits of 0.5 (frame 188's
# observability has one), so thresholded counts get a few cells, never a percentage of the grid.
BEV_COUNT_CELLS = 3  # per frame: three of the 64×64 BEV cells may sit at 0.5 within float noise
MAP_COUNT = (3, 0.002)  # world map: per-frame flips accumulate over ~200 fused frames: 3 cells or 0.2 %
MAP_BLOCK = 3 / 1600  # a 40×40 block mean: three world cells fused or not because one BEV cell flipped
CENTROID_M = 0.05  # one cell flipping at a cluster's edge (≥ 3 cells, 0.1 m cells) moves it < half a cell

LOCKSTEP_RULES: tuple[Rule, ...] = (
    Rule("*.stamp", exact=True, why="the camera frame's stamp, copied"),
    Rule("*.t", exact=True, why="the publish period's recorded time"),
    Rule("mission/maps.fused", exact=True, why="depends on the pose history only"),
    Rule("mission/maps.skipped", exact=True, why="depends on the pose history only"),
    Rule("mission/targets.chain.id", exact=True, why="a track split or merge is a decision: never tolerated"),
    Rule("mission/targets.chain.covered", exact=True, why="a decision"),
    Rule("mission/targets.merged", exact=True, why="a decision"),
    Rule("perception/bev.*.above_half", abs=BEV_COUNT_CELLS, why="cells at 0.5 within float noise"),
    Rule("mission/maps.*.above_half", abs=MAP_COUNT[0], rel=MAP_COUNT[1], why="flips accumulate over frames"),
    Rule("mission/maps.obstacle_cells", abs=MAP_COUNT[0], rel=MAP_COUNT[1], why="a thresholded count"),
    Rule("mission/maps.explored_m2", abs=MAP_COUNT[0] * 0.01, rel=MAP_COUNT[1], why="explored cells × 0.01 m²"),
    Rule("mission/maps.*.blocks", abs=MAP_BLOCK, why="cells fused or not by a thresholded observability"),
    Rule("mission/targets.chain.cells", abs=BEV_COUNT_CELLS, why="cells above the target threshold"),
    Rule("mission/targets.chain.[xy]", abs=CENTROID_M, why="a centroid of thresholded cells"),
)
LOCKSTEP = Tolerance(abs=1e-4, rel=1e-4, ignore=set(), rules=LOCKSTEP_RULES)


def to_plain(msg: Any) -> Any:
    """A decoded message (msgspec struct or protobuf) as plain JSON-able data."""
    if isinstance(msg, msgspec.Struct):
        return msgspec.to_builtins(msg)
    if hasattr(msg, "DESCRIPTOR"):
        from google.protobuf.json_format import MessageToDict

        return MessageToDict(msg, preserving_proto_field_name=True)
    return msg


def diff(ref: Any, out: Any, tol: Tolerance, path: str = "", key: str = "") -> list[str]:
    """Differences between ref and out as 'path: out != reference ref (rule)' lines. `key` is the path
    the rules match: `path` without list indices, with the topic in front."""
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
                errs += diff(ref[k], out[k], tol, f"{path}.{k}", f"{key}.{k}" if key else k)
        return errs
    if isinstance(ref, list) and isinstance(out, list):
        if len(ref) != len(out):
            return [f"{path}: length {len(out)} != reference {len(ref)}"]
        return [e for i, (a, b) in enumerate(zip(ref, out, strict=True)) for e in diff(a, b, tol, f"{path}[{i}]", key)]
    if isinstance(ref, bool) or isinstance(out, bool) or not isinstance(ref, int | float):
        return [] if ref == out else [f"{path}: {out!r} != reference {ref!r}"]
    if not isinstance(out, int | float):
        return [f"{path}: {out!r} != reference {ref!r}"]
    if math.isnan(ref) and math.isnan(out):
        return []
    rule = tol.rule_for(key)
    if rule.ok(ref, out):
        return []
    return [f"{path}: {out!r} != reference {ref!r} ({rule.describe()})"]


def compare_streams(ref: dict[str, list[Any]], out: dict[str, list[Any]], tol: Tolerance) -> list[str]:
    """Counts per topic first (a count mismatch stops the field comparison of that topic), then fields."""
    errs: list[str] = []
    for topic in sorted(set(ref) | set(out)):
        r, o = ref.get(topic, []), out.get(topic, [])
        if len(r) != len(o):
            errs.append(f"{topic}: {len(o)} messages != reference {len(r)}")
            continue
        for i, (a, b) in enumerate(zip(r, o, strict=True)):
            errs += [f"{topic}[{i}]{e}" for e in diff(a, b, tol, key=topic)]
    return errs


_DIFF = re.compile(r"^(?P<path>[^:]+): (?P<out>.+?) != reference (?P<ref>.+?)(?: \(.*\))?$")


def update_report(name: str, old: dict[str, list[Any]] | None, new: dict[str, list[Any]]) -> list[str]:
    """What --update-refs changed in one reference, for the reviewer: per field path (indices dropped),
    how many values moved and the largest change; counts and structure changes first."""
    if old is None:
        return [f"{name}: new reference ({', '.join(f'{t}: {len(v)}' for t, v in sorted(new.items()))})"]
    errs = compare_streams(old, new, Tolerance(abs=0, rel=0, ignore=set()))
    if not errs:
        return [f"{name}: unchanged"]
    moved: dict[str, list[float]] = {}
    other: list[str] = []
    for e in errs:
        m = _DIFF.match(e)
        if m is None:
            other.append(e)
            continue
        key = re.sub(r"\[\d+\]", "", m["path"])
        try:
            d = abs(float(m["out"]) - float(m["ref"]))
        except ValueError:
            other.append(e)
            continue
        moved.setdefault(key, []).append(d)
    lines = [f"{name}: {len(errs)} value(s) moved"]
    lines += [f"  {e}" for e in other[:10]] + ([f"  … {len(other) - 10} more"] if len(other) > 10 else [])
    for key, ds in sorted(moved.items(), key=lambda kv: -max(kv[1])):
        lines.append(f"  {key}: {len(ds)} moved, largest {max(ds):.3g}")
    return lines


UPDATES: list[str] = []  # --update-refs reports, printed by conftest at the end of the run


def check_against_ref(name: str, out: dict[str, list[Any]], tol: Tolerance, update: bool) -> list[str]:
    path = REFS / f"{name}.json"
    plain = {t: [to_plain(m) for m in msgs] for t, msgs in out.items()}
    if update:
        plain = json.loads(json.dumps(plain))  # as it will read back (tuples → lists)
        old = json.loads(path.read_text()) if path.exists() else None
        UPDATES.extend(update_report(name, old, plain))
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(plain, indent=1, sort_keys=True) + "\n")
        return []
    if not path.exists():
        return [f"no reference {path}: run pytest tests/regression --update-refs and review the diff"]
    return compare_streams(json.loads(path.read_text()), plain, tol)
