"""Profiles: the shipped ones load; bad ones exit 2 with a message naming the file and the key."""

from __future__ import annotations

import pytest

from aquabev import stack as profile_mod
from tests.conftest import run_cli


@pytest.mark.parametrize("name", ["sim", "pool", "replay"])
def test_shipped_profiles_are_valid(name):
    prof = profile_mod.load(name)
    assert prof.name == name
    r = run_cli("config", "check", name)
    assert r.returncode == 0, r.stderr
    assert "valid" in r.stdout


@pytest.mark.parametrize(
    "body, key, words",
    [
        ("[bus]\nfoo = 1\n", "bus.foo", "unknown key"),
        ('[bus]\nlease_ms = "fast"\n', "bus.lease_ms", "expected int, found str"),
        ('[bus]\nrouter = "tcp:localhost"\n', "bus.router", "Zenoh endpoint"),
        ('[[processes]]\nname = "a"\nmodule = "m"\nrestart = "sometimes"\n', "processes[0].restart", "allowed"),
        ('[[processes]]\nmodule = "m"\n', "processes[0]", "missing required key 'name'"),
        ("surprise = true\n", "surprise", "unknown key"),
    ],
)
def test_bad_profile_exits_2_naming_file_and_key(tmp_path, body, key, words):
    p = tmp_path / "bad.toml"
    p.write_text(body)
    r = run_cli("config", "check", str(p))
    assert r.returncode == 2
    assert str(p) in r.stderr and f"key {key}" in r.stderr and words in r.stderr
    assert "Traceback" not in r.stderr


def test_missing_file_and_bad_toml(tmp_path):
    r = run_cli("config", "check", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and "no such profile file" in r.stderr and "Traceback" not in r.stderr
    p = tmp_path / "broken.toml"
    p.write_text("[bus\n")
    r = run_cli("config", "check", str(p))
    assert r.returncode == 2 and "not valid TOML" in r.stderr


def test_bad_endpoint_in_environment(monkeypatch):
    monkeypatch.setenv("AQUABEV_ROUTER", "nonsense")
    with pytest.raises(profile_mod.ProfileError, match="AQUABEV_ROUTER"):
        profile_mod.load("sim")
