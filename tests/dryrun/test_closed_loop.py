"""The synchronous closed loop in one process (aquabev/closed_loop.py): a CI-sized mission with the truth front
end covers every cluster and ends DONE; the same run twice is the same run; the bench runs it and reports a run
that cannot start as a FAILED row."""

from __future__ import annotations

import json
from pathlib import Path

from aquabev.closed_loop import ClosedLoop, run_case
from aquabev.navbench import markdown, run_all


def test_truth_front_end_covers_every_cluster_of_a_small_reef_and_ends_done(tmp_path: Path) -> None:
    # L-2, 11 clusters: every cluster by ~49 s, exploration complete and home by ~105 s (docs/results/navigation.md;
    # O-4's 6 took ~140 s). 200 s is a cap: the run ends when the mission does
    row = run_case("L-2", "truth", 200.0, str(tmp_path / "run"))
    assert row["state"] == "DONE", row
    assert row["targets_total"] == 11 and row["targets_covered"] == 11 and row["coverage_pct"] == 100.0
    assert row["collisions"] == 0 and row["explored_area_m2"] > 100
    log = (tmp_path / "run" / "mission.log").read_text()
    assert "EXPLORING → RETURNING: exploration complete" in log and "SURFACING → DONE" in log
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["covered"] == 11


def test_the_same_run_twice_gives_the_same_trajectory_and_metrics() -> None:
    a = ClosedLoop("O-1", "aquabev-nav").run(12.0)
    b = ClosedLoop("O-1", "aquabev-nav").run(12.0)
    assert a.trajectory and len(a.trajectory) > 8 and a.path_m > 1.0  # it moved
    assert a.trajectory == b.trajectory
    ma, mb = a.metrics(), b.metrics()
    ma.pop("wall_s"), mb.pop("wall_s")
    assert ma == mb and a.log == b.log


def test_bench_nav_in_process_writes_the_table_and_a_failed_row(tmp_path: Path) -> None:
    # 5 s of exploring: the row is the point, not the mission (10 s took 38 s of simulated time, 24 of it home)
    rows = run_all(["L-2"], ["truth", "no-such-front-end"], 5.0, 0.0, tmp_path, jobs=2, loop="in-process")
    assert [r["frontend"] for r in rows] == ["truth", "no-such-front-end"]
    assert rows[0]["state"] in ("DONE", "RETURNING", "SURFACING") and rows[0]["trajectory"]
    assert rows[1]["state"] == "FAILED" and "no-such-front-end" in rows[1]["error"]
    table = markdown(rows, "aquabev bench nav --loop in-process", 5.0)
    assert "| L-2 | truth |" in table and "| L-2 | no-such-front-end | FAILED |" in table
    assert json.loads((tmp_path / "results.json").read_text())[1]["state"] == "FAILED"
