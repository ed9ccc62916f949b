"""A profile's process graph from the nodes' declared I/O (bus/node.py): process → topics → process.

`aquabev up` checks it before it spawns anything (`check`): every required input (`subscribes`) of every
enabled process must have a producer among the enabled processes, or be listed in `[launcher].external_inputs`
(a topic that comes from outside the table: a camera or a peer the profile does not run). A profile with the
clock `sim` needs a producer of `sim/clock` for the same reason. `aquabev status --graph` prints it (`render`).

The declarations are read from the service classes' source (class-level literals, with `ast`), not by
importing them: the launcher would otherwise load MuJoCo, ONNX Runtime and every component for the length of
the run. tests/foundation/test_nodes.py holds the reading equal to the imported class attributes.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bus import topics
from bus.errors import ProfileError

REPO = Path(__file__).resolve().parents[1]

# `python -m MODULE` → the node class it runs (MODULE's `run(Class)`); modules not here have no declared I/O
NODES: dict[str, tuple[str, str]] = {
    "bus.router": ("bus.router", "RouterNode"),
    "bus.record_service": ("bus.record_service", "RecorderService"),
    "vehicle": ("vehicle.service", "VehicleService"),
    "mission": ("mission.service", "MissionService"),
    "perception": ("perception.service", "PerceptionService"),
    "perception.camera": ("perception.camera", "CameraService"),
    "sim_shim": ("sim_shim.service", "SimService"),
    "sonar_driver": ("sonar_driver.service", "SonarDriver"),
}
DECLARATIONS = ("subscribes", "subscribes_optional", "publishes", "queryables")


@dataclass(frozen=True)
class Declared:
    """A node class's declared I/O, as `bus.node.Node` has it."""

    cls: str
    subscribes: tuple[str, ...] = ()
    subscribes_optional: tuple[str, ...] = ()
    publishes: tuple[str, ...] = ()
    queryables: tuple[str, ...] = ()


def _literal(node: ast.expr, where: str) -> tuple[str, ...]:
    try:
        value = ast.literal_eval(node)
    except ValueError:
        raise ValueError(f"{where}: the declaration must be a literal tuple of topic names") from None
    if not (isinstance(value, tuple) and all(isinstance(v, str) for v in value)):
        raise ValueError(f"{where}: the declaration must be a literal tuple of topic names")
    return value


def read_declared(module: str, cls: str) -> Declared:
    """The declarations of class `cls` in `module`'s source (a class-level `NAME = (...)` each)."""
    path = REPO / (module.replace(".", "/") + ".py")
    tree = ast.parse(path.read_text(), str(path))
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name == cls:
            found: dict[str, tuple[str, ...]] = {}
            for stmt in node.body:
                targets = stmt.targets if isinstance(stmt, ast.Assign) else (
                    [stmt.target] if isinstance(stmt, ast.AnnAssign) and stmt.value is not None else [])
                for t in targets:
                    if isinstance(t, ast.Name) and t.id in DECLARATIONS:
                        found[t.id] = _literal(stmt.value, f"{path}:{stmt.lineno} {cls}.{t.id}")  # type: ignore[attr-defined,arg-type]
            return Declared(cls, **found)
    raise ValueError(f"{path}: no class {cls}")


def declared(module: str) -> Declared | None:
    """The declared I/O of what `python -m module` runs (None: not a node of bus/node.py)."""
    if module not in NODES:
        return None
    return read_declared(*NODES[module])


@dataclass
class Graph:
    nodes: dict[str, Declared | None]  # enabled process name → its declarations (None: not declared)
    modules: dict[str, str]
    external: list[str]
    clock_sim: bool
    producers: dict[str, list[str]] = field(default_factory=dict)  # topic → processes (or "external")

    def required(self, name: str) -> tuple[str, ...]:
        d = self.nodes[name]
        if d is None:
            return ()
        need = d.subscribes
        if self.clock_sim and d.cls != "RouterNode" and "sim/clock" not in d.publishes:
            need += ("sim/clock",)  # a followed clock: the Service base subscribes it
        return need

    def missing(self) -> list[tuple[str, str]]:
        """(process, topic) of each required input nobody produces."""
        return [(n, t) for n in self.nodes for t in self.required(n) if not self.producers.get(t)]


def build(prof: Any) -> Graph:
    """The graph of the profile's enabled processes (a ProfileError for an unknown external input)."""
    enabled = [p for p in prof.processes if p.enabled]
    external = list(prof.launcher.external_inputs)
    unknown = [t for t in external if t not in topics.CATALOG]
    if unknown:
        raise ProfileError(
            f"key launcher.external_inputs: {', '.join(map(repr, unknown))} not in the topic catalog (bus/topics.py)"
        )
    g = Graph({p.name: declared(p.module) for p in enabled}, {p.name: p.module for p in enabled}, external,
              prof.clock == "sim")
    for name, d in g.nodes.items():
        for t in d.publishes if d else ():
            g.producers.setdefault(t, []).append(name)
    for t in external:
        g.producers.setdefault(t, []).append("(external)")
    return g


def check(prof: Any, source: str) -> Graph:
    """Refuse (ProfileError, exit 2) a profile whose process needs a topic no enabled process produces."""
    g = build(prof)
    missing = g.missing()
    if missing:
        lines = [
            f"process {n!r} (python -m {g.modules[n]}) subscribes to {t!r}, which no enabled process publishes"
            for n, t in missing
        ]
        raise ProfileError(
            f"{source}: {'; '.join(lines)} (enable its producer, or list it in [launcher].external_inputs"
            " if it comes from outside the process table)"
        )
    return g


def as_dict(g: Graph) -> dict[str, Any]:
    """The graph for JSON: each process's declarations (None: not declared), and `missing` ([process, topic])."""
    nodes = {n: None if d is None else {k: list(getattr(d, k)) for k in DECLARATIONS} for n, d in g.nodes.items()}
    return nodes | {"missing": g.missing()}


def render(g: Graph) -> str:
    """The graph as text: each process, what it takes from whom, what it gives to whom."""
    consumers: dict[str, list[str]] = {}
    for n, d in g.nodes.items():
        for t in (d.subscribes + d.subscribes_optional) if d else ():
            consumers.setdefault(t, []).append(n)
    out = []
    for n, d in g.nodes.items():
        out.append(f"{n} (python -m {g.modules[n]})")
        if d is None:
            out.append("  I/O not declared (not a bus/node.py node)")
            continue
        if not any(getattr(d, k) for k in DECLARATIONS):
            out.append("  no declared topics")
        for t in g.required(n) + d.subscribes_optional:
            src = [p for p in g.producers.get(t, []) if p != n]
            opt = " (optional)" if t in d.subscribes_optional else ""
            out.append(f"  <- {t}{opt}: {', '.join(src) if src else 'NO PRODUCER'}")
        for t in d.publishes:
            dst = [c for c in consumers.get(t, []) if c != n]
            out.append(f"  -> {t}: {', '.join(dst) if dst else '-'}")
        for q in d.queryables:
            out.append(f"  serves {q}")
    if g.external:
        out.append(f"external inputs ([launcher].external_inputs): {', '.join(g.external)}")
    return "\n".join(out)
