"""Profiles: TOML files in `config/` read into typed structs that reject unknown keys and wrong types.

The generic machinery every process shares: a name resolves to `config/NAME.toml` (in the working
directory, else beside this package); a path is read as is. Errors name the file, the key, what was
expected and what was found (one-line ProfileError). The environment overrides: $AQUABEV_PROFILE (the
profile when none is named) and $AQUABEV_ROUTER ([bus].router).

Each component reads ITS OWN tables through here and needs nothing else: `load(name, {"vehicle":
VehicleConfig})` gives a struct with the tables every process has ([bus], `clock`, [recorder], `name`)
and the named ones, each checked; another component's tables are not read. The whole-stack profile (the
process table, the launcher, checks across tables, `aquabev config check`) is aquabev/stack.py's, on the
same machinery.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

import msgspec

from bus.config import BusConfig, CameraMountConfig, RecorderConfig, check_endpoint
from bus.errors import ProfileError

__all__ = [
    "ENV_PROFILE", "ENV_ROUTER", "REPO_CONFIG", "NodeProfile", "ProfileError", "convert", "decode_text",
    "derive", "load", "load_with_data", "merge", "read", "read_bytes", "resolve", "to_dict", "write_derived",
]

REPO_CONFIG = Path(__file__).resolve().parents[1] / "config"
ENV_PROFILE = "AQUABEV_PROFILE"
ENV_ROUTER = "AQUABEV_ROUTER"  # overrides [bus].router: lets several stacks share one machine

T = TypeVar("T")


class NodeProfile(msgspec.Struct, kw_only=True):
    """What every process reads of a profile. Tables it does not know are left to their owners."""

    name: str = ""
    description: str = ""
    clock: Literal["wall", "sim"] = "wall"  # sim: services follow `sim/clock` (simulation and replay)
    bus: BusConfig = msgspec.field(default_factory=BusConfig)
    recorder: RecorderConfig = msgspec.field(default_factory=RecorderConfig)
    camera: CameraMountConfig = msgspec.field(default_factory=CameraMountConfig)  # the camera's mount ([camera])


def resolve(name_or_path: str | os.PathLike[str]) -> Path:
    s = str(name_or_path)
    if s.endswith(".toml") or "/" in s or os.sep in s:
        return Path(s)
    for base in (Path.cwd() / "config", REPO_CONFIG):
        p = base / f"{s}.toml"
        if p.exists():
            return p
    return REPO_CONFIG / f"{s}.toml"


_PATH_RE = re.compile(r"^(?P<msg>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)


def _key_of(path: str) -> str:
    # msgspec paths look like `.bus.lease_ms` or `.processes[2].restart`
    return path.lstrip(".") or "(top level)"


# msgspec's messages → the profile's wording (the first pattern that matches; groups fill the template)
_FRIENDLY = (
    (r"Expected `(.+?)`, got `(.+?)`", "expected {0}, found {1}"),
    (r"Object contains unknown field `(.+?)`", "unknown key {0!r}"),
    (r"Object missing required field `(.+?)`", "missing required key {0!r}"),
    (r"Invalid enum value (.+)", "expected one of the allowed values, found {0}"),
)


def _friendly(msg: str) -> str:
    for pattern, template in _FRIENDLY:
        m = re.match(pattern, msg)
        if m:
            return template.format(*m.groups())
    return msg


def decode_text(raw: bytes, source: str) -> str:
    """A profile's bytes as text: TOML is UTF-8; anything else is a ProfileError naming line and column."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        before = raw[: e.start]
        line = before.count(b"\n") + 1
        col = e.start - (before.rfind(b"\n") + 1) + 1
        raise ProfileError(
            f"{source}: not UTF-8: byte 0x{raw[e.start]:02X} at line {line}, column {col} (TOML files are UTF-8)"
        ) from None


def read_bytes(
    path: Path, error: Callable[[str], Exception], missing: str, unreadable: str = "cannot read"
) -> bytes:
    """The bytes of the file a user named, or `error(line)` with one line naming it: `missing` when there is no
    such file, else `unreadable` and the reason (a profile, a signing key file)."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except OSError as e:
        raise error(f"{path}: {unreadable}: {e.strerror or e}") from None


def read(name_or_path: str | os.PathLike[str] | None = None) -> tuple[Path, dict[str, Any]]:
    """(the file, its TOML as a dict with `name` defaulted to the file's stem); None means
    $AQUABEV_PROFILE, else the embedded `sim`."""
    target = name_or_path or os.environ.get(ENV_PROFILE) or "sim"
    path = resolve(target)
    raw = read_bytes(path, ProfileError, "no such profile file (names resolve to config/NAME.toml)")
    text = decode_text(raw, str(path))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ProfileError(f"{path}: not valid TOML: {e}") from None
    data.setdefault("name", path.stem)
    return path, data


def convert(data: Any, type_: type[T], source: str) -> T:
    """`data` as a `type_`, or a ProfileError naming `source` and the key."""
    try:
        return msgspec.convert(data, type_, strict=True)
    except (ArithmeticError, RecursionError) as e:  # a check's arithmetic overflowed: never a traceback
        raise ProfileError(f"{source}: a value out of any usable range ({type(e).__name__}: {e})") from None
    except msgspec.ValidationError as e:
        m = _PATH_RE.match(str(e))
        assert m is not None
        path, msg = m.group("path") or "", m.group("msg")
        if msg.startswith("Object contains unknown field"):
            field = re.search(r"`(.+?)`", msg)
            name = _key_of(path + "." + field.group(1)) if field else _key_of(path)
        else:
            name = _key_of(path)
            field = re.match(r"^([a-z_]+): (.*)$", msg, re.S)
            if field:  # a check in __post_init__ names its own field
                name, msg = _key_of(path + "." + field.group(1)), field.group(2)
        raise ProfileError(f"{source}: key {name}: {_friendly(msg)}") from None


def apply_env(bus: BusConfig) -> None:
    """$AQUABEV_ROUTER, when set, replaces [bus].router (checked like the table's own)."""
    router = os.environ.get(ENV_ROUTER)
    if router:
        try:
            check_endpoint(router)
        except ValueError as e:
            raise ProfileError(f"environment {ENV_ROUTER}: {e}") from None
        bus.router = router


_VIEWS: dict[tuple[tuple[str, type], ...], type[NodeProfile]] = {}


def view_type(tables: Mapping[str, type] | None = None) -> type[NodeProfile]:
    """NodeProfile with the named tables added, each `TYPE | None` (None: the profile has no such table)."""
    key = tuple(sorted((tables or {}).items(), key=lambda kv: kv[0]))
    if key not in _VIEWS:
        fields = [(name, type_ | None, None) for name, type_ in key]
        view = msgspec.defstruct(
            "NodeProfile_" + "_".join(n for n, _ in key), fields, bases=(NodeProfile,), kw_only=True
        )
        _VIEWS[key] = view  # type: ignore[assignment]  # a NodeProfile subclass (bases=)
    return _VIEWS[key]


def load(name_or_path: str | os.PathLike[str] | None = None, tables: Mapping[str, type] | None = None) -> Any:
    """A process's view of a profile: the common tables and `tables` ({key: struct}), each checked."""
    return load_with_data(name_or_path, tables)[0]


def load_with_data(
    name_or_path: str | os.PathLike[str] | None = None, tables: Mapping[str, type] | None = None
) -> tuple[Any, dict[str, Any], Path]:
    """(the view `load` gives, the profile's TOML as read: every table, also those of other components, the file)."""
    path, data = read(name_or_path)
    prof = convert(data, view_type(tables), str(path))
    apply_env(prof.bus)
    return prof, data, path


def to_dict(prof: Any) -> dict[str, Any]:
    return msgspec.to_builtins(prof)


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge `over` into a copy of `base` (tables merge, everything else replaces)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def write_derived(name_or_path: str | os.PathLike[str], overrides: dict[str, Any], out_path: Path) -> Path:
    """Write the profile `name_or_path` with `overrides` merged in to out_path (not checked: load it)."""
    import tomli_w  # here: only a derived profile is written (every process imports this module)

    src = resolve(name_or_path)
    try:
        data = tomllib.loads(decode_text(src.read_bytes(), str(src)))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ProfileError(f"{src}: {e}") from None
    data = merge(data, overrides)
    data["name"] = data.get("name") or src.stem
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(tomli_w.dumps(data))
    return out_path


def derive(
    name_or_path: str | os.PathLike[str], overrides: dict[str, Any], out_path: Path,
    tables: Mapping[str, type] | None = None,
) -> Any:
    """Write a profile derived from another with overrides to out_path and load it (a view with `tables`)."""
    return load(write_derived(name_or_path, overrides, out_path), tables)
