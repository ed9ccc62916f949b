"""`aquabev auth init`: the bus credentials file ([bus.auth]) for every identity of a profile, mode 0600."""

from __future__ import annotations

import argparse
import os
import stat
from pathlib import Path

from bus.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("auth", help="bus authentication: the credentials file")
    s = a.add_subparsers(dest="auth_cmd", required=True, metavar="SUBCOMMAND")
    i = s.add_parser(
        "init",
        help="write the credentials file for every identity of the profile (mode 0600)",
        description="Write [bus.auth].credentials_file with one `user:password` line per identity the profile "
        "uses: its [bus.auth].user, every process of its table and everyone [bus.roles] names. Passwords are "
        "random; an existing file keeps its passwords and gains the missing identities (--rotate: all new). "
        "No password is printed.",
    )
    i.add_argument("--profile", default="pool", help="profile with [bus.auth] (default: pool)")
    i.add_argument("--file", help="write here instead of [bus.auth].credentials_file")
    i.add_argument("--rotate", action="store_true", help="new passwords for everyone (restart the stack after)")
    i.set_defaults(func=init)


def init(args: argparse.Namespace) -> int:
    from aquabev import stack as profile_mod
    from bus import access

    prof = profile_mod.load(args.profile)
    auth = prof.bus.auth
    if auth is None:
        raise UsageError(f"{profile_mod.resolve(args.profile)}: no [bus.auth] table: this profile needs no credentials")
    target = args.file or auth.credentials_file
    path = Path(os.path.expanduser(target))
    users = access.identities(auth, prof.bus.roles, prof.processes)
    keep: dict[str, str] = {}
    if path.exists() and not args.rotate:
        try:
            keep = access.read_credentials(str(path))
        except access.CredentialsError as e:
            raise UsageError(f"{e}; fix or remove it, or pass --rotate to replace it") from None
    extra = sorted(set(keep) - set(users))  # identities someone added by hand stay
    new = [u for u in users if u not in keep]
    mode = stat.S_IMODE(path.stat().st_mode) if path.exists() else None
    if not new and mode == 0o600:
        print(f"{path}: already holds all {len(users)} identities ({', '.join(users)}), mode 600")
        return 0
    try:
        access.write_credentials(str(path), users + extra, keep)
    except access.CredentialsError as e:
        raise UsageError(str(e)) from None
    except OSError as e:
        raise UsageError(f"{path}: cannot write: {e.strerror}") from None
    what = f"{len(new)} new" if keep else "all new"
    print(f"wrote {path} (mode 600): {len(users + extra)} identities ({', '.join(users + extra)}; {what})")
    return 0
