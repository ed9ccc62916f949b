"""`aquabev dry-run --frontend truth` (and `bench nav --frontends truth`): the derived profile has the simulator
publish perception/bev ([sim].truth_bev) and no perception process that would publish it too; the other front
ends keep theirs. Unit tests on the derived profile: nothing is launched."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import run_cli


def derived(tmp_path: Path, frontend: str):  # type: ignore[no-untyped-def]
    from aquabev import stack as profile_mod
    from aquabev.dryrun import DryRunOptions, overrides

    opts = DryRunOptions(world="K-2", frontend=frontend, out_dir=tmp_path / frontend)
    return profile_mod.derive("sim", overrides(opts, profile_mod.load("sim")), tmp_path / f"{frontend}.toml")


def bev_publishers(prof) -> list[str]:  # type: ignore[no-untyped-def]
    """Enabled processes that publish perception/bev: the perception service, or the simulator with truth_bev."""
    out = [p.name for p in prof.processes if p.enabled and p.module == "perception"]
    if prof.sim.truth_bev:
        out += [p.name for p in prof.processes if p.enabled and p.module == "sim_shim"]
    return out


def test_truth_enables_the_simulator_bev_and_drops_perception(tmp_path: Path) -> None:
    prof = derived(tmp_path, "truth")
    assert prof.sim.truth_bev is True and prof.sim.truth_images is False and prof.sim.world == "K-2"
    assert bev_publishers(prof) == ["sim_shim"]
    perception = [p for p in prof.processes if p.module == "perception"]
    assert len(perception) == 1 and perception[0].enabled is False
    # every other process of the sim profile still runs (the launcher and `aquabev status` expect exactly these)
    others = {p.name for p in prof.processes if p.enabled}
    assert {"sim_shim", "vehicle", "mission", "sonar_driver", "recorder"} <= others
    assert prof.clock == "sim"


@pytest.mark.parametrize("frontend", ["aquabev-nav", "aquabev", "depth", "oracle"])
def test_other_frontends_keep_perception_and_no_truth_bev(tmp_path: Path, frontend: str) -> None:
    prof = derived(tmp_path, frontend)
    assert prof.sim.truth_bev is False and prof.perception.frontend == frontend
    assert bev_publishers(prof) == ["perception"]
    assert prof.sim.truth_images is (frontend in ("depth", "oracle"))


def test_truth_is_a_frontend_of_dry_run_and_bench(tmp_path: Path) -> None:
    from aquabev.dryrun import FRONTENDS, DryRun, DryRunOptions
    from aquabev.navbench import COLORS, DEFAULT_FRONTENDS

    assert "truth" in FRONTENDS and "truth" in DEFAULT_FRONTENDS and "truth" in COLORS
    run = DryRun(DryRunOptions(world="L-1", frontend="truth", out_dir=tmp_path / "run"))  # builds the profile only
    assert run.prof.sim.truth_bev and bev_publishers(run.prof) == ["sim_shim"]
    assert (tmp_path / "run" / "profile.toml").is_file()

    runs, out = tmp_path / "runs", tmp_path / "out"
    runs.mkdir()
    row = {"world": "L-1", "frontend": "truth", "state": "DONE", "coverage_pct": 80.0, "targets_covered": 4,
           "targets_total": 5, "time_s": 100.0, "collisions": 0, "vlm_calls": 5, "deviations": 0,
           "explored_area_m2": 120.0, "real_time_factor": 1.0}
    (runs / "results.json").write_text(json.dumps([row]))
    r = run_cli("bench", "nav", "--report-only", "--frontends", "truth", "oracle", "--runs", str(runs),
                "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "| truth | 1/1 | 80.0 ± 0.0 |" in (out / "navigation.md").read_text()
