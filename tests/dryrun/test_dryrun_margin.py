"""The dry run's wait for the way home follows the distance home (a fixed 60 s cut long ways home short), and
its search area is the world's extent inside the mission's fence."""

from __future__ import annotations

from pathlib import Path

from aquabev.dryrun import DryRun, DryRunOptions, world_area


def test_the_way_home_margin_follows_the_distance(tmp_path: Path) -> None:
    run = DryRun(DryRunOptions(world="L-1", frontend="truth", out_dir=tmp_path / "run", quiet=True, isolated=True))
    run.position = (1.0, 0.0, 2.0)
    near = run.home_margin_s([0.0, 0.0])
    run.position = (12.0, 0.0, 2.0)
    far = run.home_margin_s([0.0, 0.0])
    assert far > 60 + near - 10 and far > 120  # 12 m home needs more than the old fixed 60 s
    run.position = (300.0, 0.0, 2.0)
    ex = run.prof.mission.executor  # type: ignore[attr-defined]
    assert run.home_margin_s([0.0, 0.0]) == ex.returning_timeout_s + ex.surfacing_timeout_s + 10.0  # capped


def test_the_search_area_is_the_worlds_extent_inside_the_fence() -> None:
    area = world_area("L-1", (-19.5, -19.5, 19.5, 19.5))
    assert area is not None and area[0] == -2.0 and 16 < area[2] < 17.5 and area[1] < -8 and area[3] > 8
    clipped = world_area("L-1", (-15.0, -15.0, 15.0, 15.0))
    assert clipped is not None and clipped[2] == 15.0
    assert world_area("L-1", (100.0, 100.0, 110.0, 110.0)) is None
