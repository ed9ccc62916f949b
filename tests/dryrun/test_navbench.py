"""`aquabev bench nav --report-only`: the table from an earlier run's results, which runs count, bad input."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import run_cli


def row(world: str, frontend: str, state: str, cov: float, **kw: object) -> dict[str, object]:
    return {"world": world, "frontend": frontend, "state": state, "coverage_pct": cov, "targets_covered": 1,
            "targets_total": 4, "time_s": 180.0, "collisions": 0, "vlm_calls": 10, "deviations": 1,
            "explored_area_m2": 100.0, "real_time_factor": 0.9, **kw}


def test_report_only_rewrites_the_table_counting_runs_cut_on_their_way_home(tmp_path: Path) -> None:
    runs, out = tmp_path / "runs", tmp_path / "out"
    runs.mkdir()
    rows = [row("L-1", "aquabev-nav", "DONE", 50.0), row("L-2", "aquabev-nav", "RETURNING", 25.0),
            {"world": "L-1", "frontend": "oracle", "state": "FAILED", "error": "the launcher exited early"}]
    (runs / "results.json").write_text(json.dumps(rows))
    (runs / "command.json").write_text(json.dumps({"command": "aquabev bench nav --jobs 2", "time_limit_s": 180}))
    r = run_cli("bench", "nav", "--report-only", "--runs", str(runs), "--out", str(out))
    assert r.returncode == 1, r.stderr  # a FAILED run makes the exit status non-zero
    md = (out / "navigation.md").read_text()
    assert "`aquabev bench nav --jobs 2`" in md and "180 s simulated" in md
    assert "| aquabev-nav | 2/2 | 37.5 ± 17.7 |" in md  # the RETURNING run counts: exploring ended at the limit
    assert "| oracle | 0/1 | nan ± 0.0 |" in md and "the launcher exited early" in md


def test_report_only_without_results_is_a_clear_error(tmp_path: Path) -> None:
    r = run_cli("bench", "nav", "--report-only", "--runs", str(tmp_path / "none"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "no results.json" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "results.json").write_text("{not json")
    r = run_cli("bench", "nav", "--report-only", "--runs", str(tmp_path / "bad"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "not valid JSON" in r.stderr and "Traceback" not in r.stderr
