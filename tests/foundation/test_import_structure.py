"""The import layering (issue 16, docs/architecture.md "Import layering"), read from the source with `ast`.

- `bus/` is the only door: no module under a component folder imports `aquabev` (the shell).
- No component imports another component's service module (a module that defines a `Service` subclass, or
  the component's `__main__`); cores (config structs, grid geometry, protocol tables) may be shared.
- `perception/` at run time does not import `perception/training/`.
- The project's own modules are imported at the top of a module, where a linter sees them; an import inside a
  function is allowed only where FUNCTION_LEVEL_ALLOWED below lists it, with the reason.

Every import counts, module level and inside functions. The checks run on the tree and, to show that they can
fail, on synthetic sources.
"""

from __future__ import annotations

import ast
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
COMPONENTS = ("bus", "vehicle", "sonar_driver", "perception", "mission", "sim_shim")
PROJECT = (*COMPONENTS, "aquabev")

# (importing module, imported module): project imports kept inside a function, each for a reason.
_CLI = (
    "an `aquabev sim` subcommand: `aquabev --help` imports every register(); what the command runs (the"
    " simulator, an emulator: MuJoCo, pymavlink) loads when it runs"
)
_TORCH = "torch: perception/training/model.py imports it; only the paths that need a network load it"
_CYCLE = "a cycle: the module it imports imports this one at its top"
FUNCTION_LEVEL_ALLOWED: dict[tuple[str, str], str] = {
    ("sim_shim.worlds", "sim_shim.worlds.pool"): "a cycle: pool imports sim_shim.worlds.model",
    ("sim_shim.camera", "sim_shim.appearance"): "a cycle: appearance imports sim_shim.camera (JerlovLook)",
    ("sim_shim.worlds", "sim_shim.worlds.reef"): "a cycle: as sim_shim.worlds.pool",
    ("perception.training.dataset", "perception.training.model"): _TORCH,
    ("perception.training.evaluate", "perception.training.export"): _TORCH,
    ("perception.training.evaluate", "perception.training.model"): _TORCH,
    ("perception.training.capacity", "perception.training.export"): _TORCH,
    ("perception.training.capacity", "perception.training.train"): _TORCH,
    ("perception.training.capacity", "perception.training.model"): _TORCH,
    ("sim_shim.ardusub.cli", "sim_shim.ardusub.autopilot"): _CLI,
    ("sim_shim.ardusub.cli", "sim_shim.ardusub.faults"): _CLI,
    ("sim_shim.ardusub.cli", "vehicle.signing"): _CLI,
    ("sim_shim.ardusub.cli", "vehicle.connection"): _CLI,
    ("sim_shim.ardusub.cli", "sim_shim.ardusub.runner"): _CLI,
    ("sim_shim.sonar3d15.cli", "sim_shim.sonar3d15.emulator"): _CLI,
    ("sim_shim.sonar3d15.cli", "sim_shim.sonar3d15.faults"): _CLI,
    ("sim_shim.sonar3d15.cli", "sim_shim.sonar3d15.provider"): _CLI,
    ("sim_shim.sonar3d15.cli", "sim_shim.sonar3d15.shots"): _CLI,
    ("sim_shim.worlds.cli", "sim_shim.truth"): _CLI,
    ("sim_shim.worlds.cli", "sim_shim.worlds"): _CLI,
    ("sim_shim.worlds.cli", "sim_shim.worlds.mjcf"): _CLI,
    ("sim_shim.labels_check", "bus.bev_grid"): _CLI,
    ("sim_shim.labels_check", "sim_shim.truth"): _CLI,
}


@dataclass(frozen=True)
class Import:
    module: str  # the importing module, e.g. "sim_shim.dataset"
    target: str  # the imported module, e.g. "bus.profile" (`from bus import codec` gives "bus.codec")
    line: int
    in_function: bool


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(source: str, module: str, is_package: bool = False) -> list[Import]:
    """Every import in `source` (module level and inside functions), with relative ones made absolute."""
    tree = ast.parse(source)
    out: list[Import] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                out.extend(Import(module, a.name, child.lineno, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    pkg = module.split(".") if is_package else module.split(".")[:-1]
                    pkg = pkg[: len(pkg) - (child.level - 1)]
                    base = ".".join([*pkg, base] if base else pkg)
                for a in child.names:
                    # `from bus import codec` imports bus.codec when that is a module; bus otherwise
                    sub = f"{base}.{a.name}"
                    target = sub if _is_module(sub) else base
                    out.append(Import(module, target, child.lineno, in_function))
            visit(child, inner)

    visit(tree, False)
    return list(dict.fromkeys(out))  # `from m import a, b` of one module: one import


def _is_module(name: str) -> bool:
    p = ROOT.joinpath(*name.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def top(name: str) -> str:
    return name.split(".")[0]


def is_service_module(source: str) -> bool:
    """A module that defines a Service subclass (a bus node's process)."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ClassDef):
            for b in node.bases:
                if (isinstance(b, ast.Name) and b.id == "Service") or (
                    isinstance(b, ast.Attribute) and b.attr == "Service"
                ):
                    return True
    return False


def tree_sources(root: Path = ROOT, folders: tuple[str, ...] = COMPONENTS) -> dict[str, tuple[str, bool]]:
    """{module: (source, is_package)} for every .py under the folders."""
    out = {}
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            out[module_name(path, root)] = (path.read_text(), path.name == "__init__.py")
    return out


def service_modules(sources: dict[str, tuple[str, bool]]) -> set[str]:
    return {m for m, (src, _) in sources.items() if is_service_module(src) or m.endswith(".__main__")}


def violations(sources: dict[str, tuple[str, bool]], services: set[str] | None = None) -> list[str]:
    """What breaks the layering, one line each (empty: none)."""
    services = service_modules(sources) if services is None else services
    found = []
    for module, (src, is_pkg) in sources.items():
        home = top(module)
        if home not in COMPONENTS:
            continue
        for imp in imports_of(src, module, is_pkg):
            where = f"{module}:{imp.line} imports {imp.target}"
            t = top(imp.target)
            if t == "aquabev":
                found.append(f"{where}: a component imports the shell (aquabev); bus/ is the door")
            elif t in COMPONENTS and t != home and imp.target in services:
                found.append(f"{where}: another component's service module")
            elif (
                home == "perception"
                and not module.startswith("perception.training")
                and imp.target.startswith("perception.training")
                and (module, imp.target) not in FUNCTION_LEVEL_ALLOWED
            ):
                found.append(f"{where}: perception at run time imports perception.training")
            if imp.in_function and t in PROJECT and (module, imp.target) not in FUNCTION_LEVEL_ALLOWED:
                found.append(f"{where} inside a function: move it to the top or allow it with a reason")
    return found


def folder_graph(sources: dict[str, tuple[str, bool]]) -> tuple[Counter[tuple[str, str]], int]:
    """(imports between top-level folders, counted per imported name; project imports inside functions)."""
    edges: Counter[tuple[str, str]] = Counter()
    inner = 0
    for module, (src, is_pkg) in sources.items():
        for imp in imports_of(src, module, is_pkg):
            if top(imp.target) in PROJECT:
                inner += imp.in_function
                if top(imp.target) != top(module):
                    edges[(top(module), top(imp.target))] += 1
    return edges, inner


# --- the tree ---------------------------------------------------------------------------------------------


def test_the_tree_keeps_the_layering() -> None:
    found = violations(tree_sources())
    assert not found, "\n".join(found)


def test_the_allowlist_names_real_function_level_imports() -> None:
    """A stale allowlist entry (the import moved or went) is an error too: the list says what is true."""
    sources = tree_sources()
    seen = {
        (imp.module, imp.target)
        for m, (src, pkg) in sources.items()
        for imp in imports_of(src, m, pkg)
        if imp.in_function
    }
    stale = [k for k in FUNCTION_LEVEL_ALLOWED if k not in seen]
    assert not stale, stale


def test_service_modules_are_found() -> None:
    services = service_modules(tree_sources())
    for m in ("vehicle.service", "mission.service", "sonar_driver.service", "perception.service",
              "perception.camera", "sim_shim.service", "bus.record_service", "vehicle.__main__"):
        assert m in services, m


# --- the checker can fail ---------------------------------------------------------------------------------


def _one(module: str, source: str, services: set[str] | None = None) -> list[str]:
    return violations({module: (source, False)}, services or {"vehicle.service", "perception.camera"})


@pytest.mark.parametrize(
    ("module", "source", "why"),
    [
        ("sim_shim.x", "from aquabev.errors import UsageError\n", "imports the shell"),
        ("bus.x", "import aquabev.stack\n", "imports the shell"),
        ("mission.x", "def f():\n    from aquabev import stack\n", "imports the shell"),
        ("sim_shim.x", "from vehicle.service import VehicleService\n", "another component's service"),
        ("sim_shim.x", "from perception import camera\n", "another component's service"),
        ("perception.bev", "from perception.training import train\n", "perception.training"),
        ("mission.x", "def f():\n    from bus import codec\n", "inside a function"),
        ("vehicle.x", "class A:\n    def m(self):\n        import sim_shim.config\n", "inside a function"),
    ],
)
def test_the_checker_finds_a_breach(module: str, source: str, why: str) -> None:
    found = _one(module, source)
    assert found and why in found[0], found


@pytest.mark.parametrize(
    ("module", "source"),
    [
        ("sim_shim.x", "from vehicle.config import VehicleConfig\nfrom mission.grid import Grid\n"),
        ("vehicle.x", "from vehicle.service import VehicleService\n"),  # its own service
        ("perception.training.train", "from perception.training import dataset\n"),
        ("mission.x", "def f():\n    import torch\n    import numpy\n"),  # not the project's
        ("bus.x", "from bus import profile\n"),
    ],
)
def test_the_checker_lets_layered_imports_pass(module: str, source: str) -> None:
    assert _one(module, source) == []


def test_a_breach_in_a_file_on_disk_is_found(tmp_path: Path) -> None:
    (tmp_path / "mission").mkdir()
    (tmp_path / "mission" / "bad.py").write_text("import math\n\n\ndef f():\n    from aquabev import cli\n")
    found = violations(tree_sources(tmp_path, ("mission",)), set())
    assert len(found) == 2 and all(f.startswith("mission.bad:5 imports aquabev") for f in found), found
