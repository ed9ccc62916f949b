"""`aquabev bench nav`: the paper's closed-loop navigation table on our reefs.

Runs one dry run per (world, front end), then writes `docs/results/navigation.md` (the command, date,
machine, one row per run and the mean per front end, as the paper's table) and one trajectory figure
per topology with every front end's path over the true world."""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from aquabev.dryrun import DryRun, DryRunOptions
from aquabev.frontends import TABLE_ORDER
from bus.errors import CliError
from sim_shim.worlds import STANDARD_WORLDS

DEFAULT_WORLDS = list(STANDARD_WORLDS)
DEFAULT_FRONTENDS = list(TABLE_ORDER)  # "truth" first: the upper bound the others are read against
COLORS = {
    "aquabev-nav": "tab:blue",
    "aquabev": "tab:green",
    "depth": "tab:orange",
    "oracle": "tab:purple",
    "truth": "black",
}


def failed_row(world: str, frontend: str, error: str) -> dict[str, Any]:
    """A run that did not report metrics, with the reason: a row of the table, never a silent gap."""
    return {"world": world, "frontend": frontend, "state": "FAILED", "error": error}


def dry_run_case(world: str, frontend: str, time_limit_s: float, speed: float, out_dir: str | Path) -> dict[str, Any]:
    """One isolated dry run of the real stack (its own free ports) as a bench row; a run whose stack did not come
    up or whose mission did not report is a FAILED row with the reason; so is one that raised (a bus error in one
    run must not end the other runs of the table), as the in-process loop reports a crashed worker."""
    try:
        return DryRun(
            DryRunOptions(
                world=world,
                frontend=frontend,
                time_limit_s=time_limit_s,
                speed=speed,
                out_dir=Path(out_dir),
                quiet=True,
                isolated=True,
            )
        ).run()
    except CliError as e:
        return failed_row(world, frontend, str(e))
    except Exception as e:
        return failed_row(world, frontend, f"{type(e).__name__}: {e}")


def run_all(
    worlds: list[str],
    frontends: list[str],
    time_limit_s: float,
    speed: float,
    runs_dir: Path,
    progress: Any = None,
    jobs: int = 1,
    loop: str = "processes",
    executor: str = "local",
    address: str | None = None,
    num_cpus: float | None = None,
) -> list[dict[str, Any]]:
    """One run per (world, front end), `jobs` at a time; rows in (world, front end) order whatever order they
    finish in. results.json is rewritten after every run. loop "processes": an isolated dry run of the real
    stack (each on its own free ports); "in-process": the synchronous closed loop (aquabev/closed_loop.py),
    each in a process of its own. executor "ray": each run a Ray task of `num_cpus` CPUs on the cluster at
    `address` (or a local Ray instance), its files brought back into the same runs folder
    (aquabev/ray_executor.py); `jobs` is then Ray's to decide."""
    cases = [(w, f) for w in worlds for f in frontends]
    done: dict[tuple[str, str], dict[str, Any]] = {}
    lock = threading.Lock()
    if loop not in ("processes", "in-process"):
        raise CliError(f"--loop: expected processes or in-process, found {loop!r}", 2)
    if executor not in ("local", "ray"):
        raise CliError(f"--executor: expected local or ray, found {executor!r}", 2)

    def record(case: tuple[str, str], res: dict[str, Any]) -> None:
        with lock:
            done[case] = res
            rows = [done[c] for c in cases if c in done]
            (runs_dir / "results.json").write_text(json.dumps(rows, indent=1))
            if progress:
                progress(res)

    if executor == "ray":
        from aquabev import closed_loop, ray_executor

        run: Any  # looked up at call time: the run function the local executor would call
        if loop == "in-process":
            run, kwargs = closed_loop.run_case, {"time_limit_s": time_limit_s}
        else:
            run, kwargs = dry_run_case, {"time_limit_s": time_limit_s, "speed": speed}
        cpus = ray_executor.default_cpus(loop) if num_cpus is None else num_cpus
        ray_executor.run_bench(cases, run, kwargs, runs_dir, record, address=address, num_cpus=cpus)
        return [done[c] for c in cases]

    pool_procs = None
    if loop == "in-process":
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        pool_procs = ProcessPoolExecutor(
            max(1, jobs), mp_context=multiprocessing.get_context("spawn"),
            initializer=die_with_parent, initargs=(os.getpid(),),
        )

    def one(case: tuple[str, str]) -> None:
        w, f = case
        out = runs_dir / f"{w}-{f}"
        t0 = time.monotonic()
        if pool_procs is not None:
            from aquabev.closed_loop import run_case

            try:
                res = pool_procs.submit(run_case, w, f, time_limit_s, str(out)).result()
            except Exception as e:  # a crashed worker is a failed row, not a silent gap
                res = failed_row(w, f, f"{type(e).__name__}: {e}")
        else:
            res = dry_run_case(w, f, time_limit_s, speed, out)
        res["run_dir"] = str(out)
        res["wall_s"] = round(time.monotonic() - t0, 1)
        record(case, res)

    try:
        with ThreadPoolExecutor(max(1, jobs)) as pool:
            list(pool.map(one, cases))
    finally:
        if pool_procs is not None:
            pool_procs.shutdown()
    return [done[c] for c in cases]


def die_with_parent(parent_pid: int, period_s: float = 1.0) -> None:
    """A bench worker's initializer: exit when the bench process is gone. A bench stopped by SIGTERM or SIGKILL
    (not Ctrl-C, which reaches the whole process group) left its spawn workers running their 600 s missions,
    two cores busy for nobody, and the next bench beside them."""

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(period_s)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def measured(r: dict[str, Any]) -> bool:
    """A run whose mission reported its metrics: ended (DONE, ABORTED) or cut at the dry run's own limit while
    it was still on its way home (RETURNING, SURFACING: exploring had ended at the time limit, so its coverage
    is final). FAILED runs (the stack did not come up) have no metrics."""
    return r.get("state") not in (None, "FAILED") and "coverage_pct" in r


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    vals = [r[key] for r in rows if measured(r) and key in r]
    return sum(vals) / len(vals) if vals else float("nan")


def _sd(rows: list[dict[str, Any]], key: str) -> float:
    vals = [r[key] for r in rows if measured(r) and key in r]
    if len(vals) < 2:
        return 0.0
    m = sum(vals) / len(vals)
    return (sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) ** 0.5


def in_view(r: dict[str, Any]) -> str:
    """Clusters the camera ever saw some of the bed of: from the row, else the run's metrics.json (rows written
    before the in-process loop reported it); "" where neither says."""
    n = r.get("ever_in_view")
    if n is None and r.get("run_dir") and (Path(r["run_dir"]) / "metrics.json").is_file():
        m = _read_json(Path(r["run_dir"]) / "metrics.json")
        n = m.get("ever_in_view") if isinstance(m, dict) else None
    return "" if n is None else str(n)


def loop_of(rows: list[dict[str, Any]]) -> str:
    """Which closed loop made the rows, in words (the table means something else for each)."""
    loops = {r.get("loop", "processes") for r in rows if measured(r)}
    if loops == {"in-process"}:
        return ("the synchronous in-process loop (aquabev/closed_loop.py: simulator, front end and mission core in"
                " one process, stepped together; the mission sees the true pose: no Zenoh, MAVLink or EKF)")
    if loops == {"processes"}:
        return "dry runs of the real stack (every component its own process, over Zenoh and MAVLink)"
    return "mixed: " + ", ".join(sorted(loops))


def markdown(rows: list[dict[str, Any]], command: str, time_limit_s: float) -> str:
    lines = [
        "# Closed-loop navigation on our reefs",
        "",
        f"Command: `{command}`  ",
        f"Date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}  ",
        f"Mission time limit: {time_limit_s:g} s simulated; offline (non-VLM) planner; metrics as CORAL's "
        "(see ../shared/docs/coral-and-aquabev.md for our readings).  ",
        f"Models: {model_digests()}  ",
        f"Loop: {loop_of(rows)}",
        "",
        "## Mean per front end",
        "",
        "| front end | runs | coverage % (± sd over worlds) | coverage time s | mission time s | collisions |"
        " planner calls | deviations | explored m² | path m | m² per m | mean abs Δω per s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for f in dict.fromkeys(r["frontend"] for r in rows):
        fr = [r for r in rows if r["frontend"] == f]
        ok = [r for r in fr if measured(r)]
        lines.append(
            f"| {f} | {len(ok)}/{len(fr)} | {_mean(fr, 'coverage_pct'):.1f} ± {_sd(fr, 'coverage_pct'):.1f} |"
            f" {_mean(fr, 'coverage_time_s'):.0f} | {_mean(fr, 'time_s'):.0f} |"
            f" {sum(r.get('collisions', 0) for r in ok)} | {_mean(fr, 'vlm_calls'):.0f} |"
            f" {_mean(fr, 'deviations'):.1f} | {_mean(fr, 'explored_area_m2'):.1f} | {_mean(fr, 'path_m'):.0f} |"
            f" {_mean(fr, 'explored_per_m'):.2f} | {_mean(fr, 'turn_jerk_rad_s2'):.3f} |"
        )
    lines += [
        "",
        "## Every run",
        "",
        "Coverage time: when the final coverage was first reached (CORAL's); mission time: the mission's elapsed"
        " time when it ended (with the way home), or the limit. A row whose state is RETURNING or SURFACING was cut"
        " on its way home; its exploring had ended. In view: clusters the camera ever saw some of the bed of"
        " (counted: at least half of it, docs/mission.md), so that a rule problem and a policy problem can be told"
        " apart.",
        "",
        "| world | front end | state | coverage % | clusters | in view | coverage time s | mission time s |"
        " collisions | planner calls | deviations | explored m² | path m | real-time factor |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        if measured(r):
            lines.append(
                f"| {r['world']} | {r['frontend']} | {r['state']} | {r['coverage_pct']:.1f} |"
                f" {r['targets_covered']}/{r['targets_total']} | {in_view(r)} |"
                f" {r.get('coverage_time_s', float('nan')):.0f} |"
                f" {r['time_s']:.0f} | {r['collisions']} | {r['vlm_calls']} | {r['deviations']} |"
                f" {r['explored_area_m2']:.1f} | {r.get('path_m', float('nan')):.0f} | {r.get('real_time_factor')} |"
            )
        else:
            lines.append(f"| {r['world']} | {r['frontend']} | {r['state']} | {r.get('error', '')} |" + " |" * 10)
    return "\n".join(lines) + "\n"


def figures(rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aquabev.report import summarize
    from sim_shim.worlds import make_world

    written = []
    for topo in dict.fromkeys(r["world"].split("-")[0] for r in rows):
        world_rows = [r for r in rows if r["world"].startswith(topo + "-")]
        wid = world_rows[0]["world"]
        fig, ax = plt.subplots(figsize=(6.5, 6.5))
        world = make_world(wid)
        for st in world.structures:
            for part in st.parts:
                ax.add_patch(
                    plt.Circle((part.center[1], part.center[0]), part.footprint_radius(), color="0.4", alpha=0.6)
                )
        for tg in world.targets:
            ax.add_patch(plt.Circle((tg.position[1], tg.position[0]), tg.radius_m, color="tab:red", alpha=0.3))
        for r in world_rows:
            rec = Path(r.get("run_dir", "")) / "recording.mcap"
            if r["world"] != wid or not measured(r):
                continue
            if r.get("trajectory"):  # the in-process loop keeps its track in the row
                traj = r["trajectory"]
            elif rec.is_file():
                traj = summarize(rec)["trajectory"]
            else:
                continue
            if traj:
                n = [p[0] for p in traj]
                e = [p[1] for p in traj]
                ax.plot(
                    e,
                    n,
                    color=COLORS.get(r["frontend"], "k"),
                    lw=1.4,
                    label=f"{r['frontend']} ({r['coverage_pct']:.0f} %)",
                )
        ax.set_aspect("equal")
        ax.set_title(f"{wid}: trajectories (red: target clusters, grey: structures)")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.legend(fontsize=8, loc="upper right")
        p = out_dir / f"navigation_{topo}.png"
        fig.savefig(p, dpi=100, bbox_inches="tight")
        plt.close(fig)
        written.append(p)
    return written


def model_digests() -> str:
    import hashlib

    from perception.config import PerceptionConfig

    cfg = PerceptionConfig()
    out = []
    for name in (cfg.model, cfg.base_model, cfg.depth_model):
        p = Path(name) if Path(name).is_absolute() else Path(__file__).resolve().parents[1] / name
        digest = hashlib.sha256(p.read_bytes()).hexdigest()[:12] if p.exists() else "missing"
        out.append(f"`{Path(name).name}` sha256 {digest}")
    return ", ".join(out)


def save_command(runs_dir: Path, command: str, time_limit_s: float) -> None:
    (runs_dir / "command.json").write_text(json.dumps({"command": command, "time_limit_s": time_limit_s}))


def load_results(runs_dir: Path) -> tuple[list[dict[str, Any]], str, float]:
    """(rows, command, time limit) of an earlier run, from its runs folder."""
    res, cmd = runs_dir / "results.json", runs_dir / "command.json"
    if not res.is_file():
        raise CliError(f"{res}: no results.json there (run `aquabev bench nav --runs {runs_dir}` first)", 2)
    rows = _read_json(res)
    meta = _read_json(cmd) if cmd.is_file() else {}
    if not isinstance(rows, list) or not all(isinstance(r, dict) and "world" in r and "frontend" in r for r in rows):
        raise CliError(f"{res}: expected a list of runs with world and frontend", 2)
    return rows, meta.get("command", f"aquabev bench nav --runs {runs_dir}"), float(meta.get("time_limit_s", 0.0))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CliError(f"{path}: not valid JSON ({e})", 2) from None


def command_line() -> str:
    return "aquabev " + " ".join(shlex.quote(a) for a in sys.argv[1:])
