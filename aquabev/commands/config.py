"""`aquabev config check PROFILE|PATH`: validate a profile and print it resolved."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="check profiles")
    s = p.add_subparsers(dest="config_cmd", required=True, metavar="SUBCOMMAND")
    c = s.add_parser("check", help="validate a profile and print it resolved (exit 2 if invalid)")
    c.add_argument("profile", help="profile name (config/NAME.toml) or path to a .toml file")
    c.add_argument("--json", action="store_true", help="print the resolved profile as JSON")
    c.set_defaults(func=check)


def check(args: argparse.Namespace) -> int:
    import tomli_w

    from aquabev import stack as profile_mod

    prof = profile_mod.load(args.profile)
    _check_cameras(prof, profile_mod.resolve(args.profile))
    data = profile_mod.to_dict(prof)
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(f"# {profile_mod.resolve(args.profile)}: valid")
        print(tomli_w.dumps(_drop_none(data)))  # type: ignore[arg-type]
    return 0


def _check_cameras(prof: object, path: object) -> None:
    """The profile's cameras against its model's metadata (aquabev/model_camera.py): exit 2 naming the key."""
    from aquabev import model_camera
    from aquabev.stack import ProfileError

    found, _ = model_camera.problems(prof)
    if found:
        raise ProfileError(f"{path}: key {found[0].key}: {found[0].message}")


def _drop_none(d: object) -> object:
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_drop_none(v) for v in d]
    return d
