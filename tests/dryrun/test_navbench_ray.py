"""`--executor ray` (aquabev/ray_executor.py) on a real local Ray instance: the bench writes the same runs folder,
table and figures as the local executor for the same runs, a run that fails is a FAILED row with its reason (the
same row either way), a worker that dies is one too, the dataset comes out the same, and without Ray the command
says how to install it."""

from __future__ import annotations

import json
import os
import sys
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aquabev import closed_loop, navbench, ray_executor
from tests.conftest import free_port

PATH_KEYS = ("run_dir", "wall_s", "recording")  # where a run was written and how long it took


def cheap_run(world: str, frontend: str, time_limit_s: float, out_dir: str | None = None) -> dict[str, Any]:
    """Stands in for closed_loop.run_case (a real run takes minutes): a row and files as a run writes them, a
    function of its inputs only, and an exception for the front end "broken"."""
    if frontend == "broken":
        raise KeyError(f"{world}: the front end fell over")
    k = zlib.crc32(f"{world}/{frontend}".encode())
    d = Path(out_dir or ".")
    (d / "report").mkdir(parents=True, exist_ok=True)
    (d / "metrics.json").write_text(json.dumps({"world": world, "k": k}))
    (d / "report" / "summary.txt").write_text(f"{world} {frontend} {time_limit_s}\n")
    (d / "recording.mcap").write_bytes(bytes(range(256)) * 64)
    return {"world": world, "frontend": frontend, "state": "DONE", "coverage_pct": float(k % 100),
            "targets_covered": k % 5, "targets_total": 5, "time_s": time_limit_s, "collisions": 0,
            "vlm_calls": k % 7, "deviations": 1, "explored_area_m2": float(k % 300), "real_time_factor": 2.0,
            "path_m": 10.0 + k % 20, "coverage_time_s": 3.0, "trajectory": [[0.0, 0.0], [1.0, float(k % 3)]],
            "recording": str(d / "recording.mcap")}


def crashing_run(world: str, frontend: str, time_limit_s: float, out_dir: str | None = None) -> dict[str, Any]:
    os._exit(3)  # the worker process dies under the task, as a segfault in MuJoCo would


@pytest.fixture(scope="module")
def local_ray() -> Iterator[Any]:
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=150 * 2**20)
    yield ray
    ray.shutdown()


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "results.json"}


def _strip(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in PATH_KEYS} for r in rows]


def _table(md: str) -> str:
    return "\n".join(line for line in md.splitlines() if not line.startswith("Date:"))


def test_ray_writes_the_runs_folder_table_and_figures_of_the_local_executor(
        local_ray: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(closed_loop, "run_case", cheap_run)
    worlds, frontends = ["L-2"], ["truth", "aquabev-nav", "broken"]
    local = navbench.run_all(worlds, frontends, 30.0, 0.0, tmp_path / "local", jobs=2, loop="in-process")
    seen: list[str] = []
    on_ray = navbench.run_all(worlds, frontends, 30.0, 0.0, tmp_path / "ray", progress=lambda r: seen.append(
        r["frontend"]), loop="in-process", executor="ray")
    assert sorted(seen) == sorted(frontends)  # every run reported as it ended
    assert [r["frontend"] for r in on_ray] == frontends and _strip(on_ray) == _strip(local)
    assert on_ray[2] == {**navbench.failed_row("L-2", "broken", "KeyError: 'L-2: the front end fell over'"),
                         "run_dir": str(tmp_path / "ray" / "L-2-broken"), "wall_s": on_ray[2]["wall_s"]}
    # the files came back from the worker's scratch folder into the runs folder, and the row points there
    assert _files(tmp_path / "ray") == _files(tmp_path / "local")
    assert (tmp_path / "ray" / "L-2-truth" / "report" / "summary.txt").read_text() == "L-2 truth 30.0\n"
    assert on_ray[0]["recording"] == str(tmp_path / "ray" / "L-2-truth" / "recording.mcap")
    assert json.loads((tmp_path / "ray" / "results.json").read_text()) == on_ray
    md = {k: navbench.markdown(rows, "aquabev bench nav", 30.0) for k, rows in (("l", local), ("r", on_ray))}
    assert _table(md["r"]) == _table(md["l"]) and "| L-2 | broken | FAILED | KeyError" in md["r"]
    figs = [navbench.figures(rows, tmp_path / k) for k, rows in (("local", local), ("ray", on_ray))]
    assert [p.name for p in figs[1]] == [p.name for p in figs[0]] == ["navigation_L.png"]


def test_a_run_that_fails_is_the_same_failed_row_on_either_executor(local_ray: Any, tmp_path: Path) -> None:
    # the real run functions: the in-process loop and the dry run refuse an unknown front end
    for loop in ("in-process", "processes"):
        kw: dict[str, Any] = {"time_limit_s": 30.0, "speed": 0.0, "loop": loop}
        (tmp_path / f"l{loop}").mkdir()
        (tmp_path / f"r{loop}").mkdir()
        local = navbench.run_all(["L-2"], ["no-such-front-end"], runs_dir=tmp_path / f"l{loop}", **kw)
        on_ray = navbench.run_all(["L-2"], ["no-such-front-end"], runs_dir=tmp_path / f"r{loop}", executor="ray",
                                  **kw)
        assert on_ray[0]["state"] == "FAILED" and "no-such-front-end" in on_ray[0]["error"], on_ray
        assert _strip(on_ray) == _strip(local)
        assert sorted(p.name for p in (tmp_path / f"r{loop}").iterdir()) == ["results.json"]  # no run folder: as local
        assert "| L-2 | no-such-front-end | FAILED |" in navbench.markdown(on_ray, "aquabev bench nav", 30.0)


def test_a_worker_that_dies_is_a_failed_row_with_rays_reason_after_its_retries(local_ray: Any, tmp_path: Path) -> None:
    rows: list[dict[str, Any]] = []
    ray_executor.run_bench([("L-2", "truth")], crashing_run, {"time_limit_s": 30.0}, tmp_path,
                           lambda _case, row: rows.append(row), max_retries=1)
    assert len(rows) == 1 and rows[0]["state"] == "FAILED", rows
    assert rows[0]["error"].startswith("WorkerCrashedError:") and "\n" not in rows[0]["error"]
    assert rows[0]["run_dir"] == str(tmp_path / "L-2-truth")


def test_a_run_asking_for_more_cpus_than_any_machine_has_is_refused(local_ray: Any, tmp_path: Path) -> None:
    with pytest.raises(navbench.CliError, match="no machine of the Ray cluster has that many CPUs"):
        navbench.run_all(["L-2"], ["truth"], 30.0, 0.0, tmp_path, loop="in-process", executor="ray", num_cpus=3)


def test_ray_dataset_is_the_local_dataset(local_ray: Any, tmp_path: Path) -> None:
    from aquabev import ray_executor
    from sim_shim import dataset

    worlds = ["L-1", "S-2"]
    a = dataset.generate(tmp_path / "local", worlds, 2, seed=0, progress=False)
    b = dataset.generate(tmp_path / "ray", worlds, 2, seed=0, progress=False, executor=ray_executor.render_worlds)
    assert b == a and len(a["frames"]) == 4
    assert {str(p.relative_to(tmp_path / "ray")) for p in (tmp_path / "ray").rglob("*") if p.is_file()} == set(
        a["files"])
    for f in a["frames"]:
        for key in ("rgb", "depth", "seg"):
            assert (tmp_path / "ray" / f[key]).read_bytes() == (tmp_path / "local" / f[key]).read_bytes()
        la, lb = np.load(tmp_path / "local" / f["labels"]), np.load(tmp_path / "ray" / f["labels"])
        assert all(np.array_equal(la[k], lb[k]) for k in la.files)


def test_without_ray_the_commands_name_the_install_and_write_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from aquabev.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    runs = tmp_path / "runs"
    rc = main(["bench", "nav", "--executor", "ray", "--worlds", "L-2", "--frontends", "truth", "--runs", str(runs),
               "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip().count("\n") == 0 and "pip install -e '.[cluster]'" in err, err
    assert "Traceback" not in err and not runs.exists()
    rc = main(["sim", "dataset", "--executor", "ray", "--worlds", "L-1", "--frames-per-world", "1", "--quiet",
               "--out", str(tmp_path / "ds")])
    err = capsys.readouterr().err
    assert rc == 2 and "pip install -e '.[cluster]'" in err and not (tmp_path / "ds").exists(), err


def test_bad_executor_options_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from aquabev.cli import main

    base = ["bench", "nav", "--worlds", "L-2", "--frontends", "truth", "--runs", str(tmp_path / "r"), "--out",
            str(tmp_path / "o")]
    for extra, msg in ((["--executor", "ray", "--jobs", "2"], "--jobs is for --executor local"),
                       (["--address", "127.0.0.1:6379"], "are for --executor ray"),
                       (["--executor", "ray", "--address", f"127.0.0.1:{free_port()}"], "no Ray head answers")):
        rc = main(base + extra)
        err = capsys.readouterr().err
        assert rc == 2 and msg in err and "Traceback" not in err, (extra, err)
