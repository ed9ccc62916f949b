"""`aquabev auth init` (issue #14 item 7): the credentials file for every identity of the pool profile, mode
0600, that a real router with the pool's roles accepts; a missing or unreadable credentials file is bad input
(exit 2, the path in the message), never a bus error."""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

import pytest
import tomli_w

from aquabev import stack as profile_mod
from bus import access
from bus.access import CredentialsError
from tests.conftest import free_port, run_cli

POOL = tomllib.loads((profile_mod.REPO_CONFIG / "pool.toml").read_text())


def _pool_with(tmp_path: Path, creds: Path, router: str | None = None) -> Path:
    over = {"bus": {"auth": {"credentials_file": str(creds)}}}
    if router:
        over["bus"]["router"] = router
    p = tmp_path / "pool.toml"
    p.write_text(tomli_w.dumps(profile_mod.merge(POOL, over)))
    return p


def test_init_writes_every_identity_with_mode_600(tmp_path: Path) -> None:
    creds = tmp_path / "cfg" / "aquabev" / "bus-credentials"
    prof = _pool_with(tmp_path, creds)
    r = run_cli("auth", "init", "--profile", str(prof))
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(creds.stat().st_mode) == 0o600
    assert stat.S_IMODE(creds.parent.stat().st_mode) == 0o700
    users = access.read_credentials(str(creds))
    pool = profile_mod.load(prof)
    want = {"operator"} | {p.name for p in pool.processes} | {"mission"}
    assert set(users) == want and "recorder" in users
    assert len(set(users.values())) == len(users) and all(len(pw) >= 24 for pw in users.values())
    assert not any(pw in r.stdout for pw in users.values())  # never printed
    # again: nothing changes; a new identity keeps the others' passwords
    assert run_cli("auth", "init", "--profile", str(prof)).returncode == 0
    assert access.read_credentials(str(creds)) == users
    os.chmod(creds, 0o644)
    data = profile_mod.merge(tomllib.loads(prof.read_text()), {"bus": {"roles": {"operators": ["operator", "pilot"]}}})
    prof.write_text(tomli_w.dumps(data))
    r = run_cli("auth", "init", "--profile", str(prof))
    assert r.returncode == 0 and "1 new" in r.stdout, r.stdout + r.stderr
    after = access.read_credentials(str(creds))
    assert {k: v for k, v in after.items() if k != "pilot"} == users and "pilot" in after
    assert stat.S_IMODE(creds.stat().st_mode) == 0o600
    r = run_cli("auth", "init", "--profile", str(prof), "--rotate")
    assert r.returncode == 0 and not set(access.read_credentials(str(creds)).values()) & set(after.values())
    assert not list(creds.parent.glob(".*.tmp"))


def test_router_and_clients_accept_the_written_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from bus.router import Router
    from bus.session import Bus

    creds = tmp_path / "creds"
    monkeypatch.delenv("AQUABEV_ROUTER", raising=False)
    monkeypatch.delenv("AQUABEV_BUS_PASSWORD", raising=False)
    prof_path = _pool_with(tmp_path, creds, f"tcp/127.0.0.1:{free_port()}")
    assert run_cli("auth", "init", "--profile", str(prof_path)).returncode == 0
    prof = profile_mod.load(prof_path)
    router = Router(prof.bus)
    try:
        monkeypatch.setenv("AQUABEV_BUS_USER", "vehicle")
        vehicle = Bus.open(prof.bus)
        vehicle.queryable("vehicle/cmd/hold", lambda body: {"ok": True})
        monkeypatch.setenv("AQUABEV_BUS_USER", "operator")
        with Bus.open(prof.bus) as operator:
            import time

            time.sleep(0.5)
            assert operator.query("vehicle/cmd/hold", {}, timeout_s=5) == {"ok": True}
        vehicle.close()
    finally:
        router.close()


def test_missing_or_unreadable_credentials_are_bad_input(tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "creds"
    prof = _pool_with(tmp_path, missing, f"tcp/127.0.0.1:{free_port()}")
    for args in (("status", "--profile", str(prof)), ("up", str(prof))):
        r = run_cli(*args, timeout=60)
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        assert str(missing) in r.stderr and "aquabev auth init" in r.stderr and "bus error" not in r.stderr
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    unreadable = tmp_path / "dir-not-file"
    unreadable.mkdir()
    r = run_cli("status", "--profile", str(_pool_with(tmp_path, unreadable)), timeout=60)
    assert r.returncode == 2 and str(unreadable) in r.stderr, r.stderr
    binary = tmp_path / "binary"
    binary.write_bytes(b"\xff\xfe\x00junk")
    with pytest.raises(CredentialsError, match="not UTF-8"):
        access.read_credentials(str(binary))
    r = run_cli("auth", "init", "--profile", str(_pool_with(tmp_path, binary)))
    assert r.returncode == 2 and str(binary) in r.stderr and "--rotate" in r.stderr, r.stderr
    r = run_cli("auth", "init", "--profile", "sim")
    assert r.returncode == 2 and "no [bus.auth]" in r.stderr


def test_up_refuses_before_starting_when_an_identity_has_no_line(tmp_path: Path) -> None:
    creds = tmp_path / "creds"
    prof = _pool_with(tmp_path, creds, f"tcp/127.0.0.1:{free_port()}")
    assert run_cli("auth", "init", "--profile", str(prof)).returncode == 0
    lines = [ln for ln in creds.read_text().splitlines() if not ln.startswith("recorder:")]
    creds.write_text("\n".join(lines) + "\n")
    r = run_cli("up", str(prof), timeout=60)
    assert r.returncode == 2, r.stderr
    assert "no entry for recorder" in r.stderr and "aquabev auth init" in r.stderr
    assert "[launcher]" not in r.stderr  # nothing was started
