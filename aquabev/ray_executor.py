"""`--executor ray`: the navigation bench's runs and the dataset's worlds as Ray tasks, on one machine or a cluster.

Ray places each task on a machine with the CPUs it asks for, retries it when its worker process dies and does the
resource accounting; this module only says what a task is and brings its results back. A task works in a scratch
folder of the machine it lands on and returns its row (or frame list) together with the bytes of every file it
wrote; the driver writes those files where the local executor would have. Nothing assumes a disk shared between
machines, and the runs folder (or dataset folder) has the same layout whichever executor made it.

Every machine needs the same checkout, `bash scripts/bootstrap.sh` and the `cluster` extra
(docs/benchmarks.md, "The navigation bench on Ray").
"""

from __future__ import annotations

import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bus.errors import CliError, UsageError

INSTALL_HINT = "pip install -e '.[cluster]'"
Case = tuple[str, str]


def require_ray() -> Any:
    """The ray module, or the one-line error that says how to install it."""
    try:
        import ray
    except ImportError:
        raise UsageError(f"--executor ray needs Ray, which is not installed here: {INSTALL_HINT}") from None
    return ray


def _reachable(address: str, timeout_s: float = 5.0) -> bool:
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            return True
    except (OSError, ValueError):
        return False


def connect(address: str | None) -> bool:
    """Join the cluster at `address` (the head's HOST:PORT, or "auto"), or start a local Ray instance with this
    machine's CPUs; nothing when this process is already connected (a test's own ray.init). True when this call
    connected, so the caller shuts it down again."""
    ray = require_ray()
    if address and address != "auto" and "://" not in address and not _reachable(address):
        # ray.init retries an unreachable head for minutes before it gives up
        raise UsageError(f"--address {address}: no Ray head answers there (start one with `ray start --head`)")
    if ray.is_initialized():
        return False
    try:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(include_dashboard=False, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise CliError(f"Ray: {_first_line(e)}", 2) from None
    return True


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _reason(e: BaseException) -> str:
    """Why Ray gave up on a task, in one line: the task's own exception if it raised one, else Ray's error."""
    cause = getattr(e, "cause", None)
    if isinstance(cause, BaseException):
        return f"{type(cause).__name__}: {_first_line(cause)}"
    return f"{type(e).__name__}: {_first_line(e)}"


def _check_fits(ray: Any, num_cpus: float, what: str) -> None:
    """A task asking for more CPUs than any machine has would wait forever: say so instead."""
    most = max((n["Resources"].get("CPU", 0.0) for n in ray.nodes() if n.get("Alive")), default=0.0)
    if num_cpus > most:
        raise UsageError(f"{what} {num_cpus:g}: no machine of the Ray cluster has that many CPUs (most: {most:g})")


def collect(folder: Path) -> dict[str, bytes]:
    """Every file under `folder`, by its path relative to it."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def write_files(folder: Path, files: dict[str, bytes]) -> None:
    root = folder.resolve()
    for rel, data in files.items():
        dest = (root / rel).resolve()
        if not dest.is_relative_to(root):
            raise CliError(f"a task returned a file outside its folder: {rel!r}", 1)
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(data)


def _relocate(row: dict[str, Any], scratch: str, dest: Path) -> dict[str, Any]:
    """The row as if the run had been made in `dest`: paths into the task's scratch folder point there instead."""
    return {k: str(dest) + v[len(scratch):] if isinstance(v, str) and v.startswith(scratch) else v
            for k, v in row.items()}


def bench_task(run: Callable[..., dict[str, Any]], world: str, frontend: str,
               kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, bytes], str, float]:
    """One bench run on whichever machine Ray chose: (row, files, scratch folder, wall s). A run that raises is a
    FAILED row with the error, as the local executor reports a crashed run."""
    from aquabev.navbench import failed_row

    scratch = tempfile.mkdtemp(prefix=f"aquabev-{world}-{frontend}-")
    t0 = time.monotonic()
    try:
        try:
            row = run(world, frontend, out_dir=scratch, **kwargs)
        except Exception as e:
            row = failed_row(world, frontend, f"{type(e).__name__}: {e}")
        return row, collect(Path(scratch)), scratch, time.monotonic() - t0
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def run_bench(cases: list[Case], run: Callable[..., dict[str, Any]], kwargs: dict[str, Any], runs_dir: Path,
              record: Callable[[Case, dict[str, Any]], None], address: str | None = None, num_cpus: float = 1.0,
              max_retries: int = 3) -> None:
    """Each case `run(world, frontend, out_dir=..., **kwargs)` as a Ray task of `num_cpus` CPUs; as each ends its
    files go to runs_dir/WORLD-FRONTEND and `record(case, row)` gets its row (run_dir and wall_s set, as the local
    executor sets them). A task Ray gives up on (its worker died `max_retries` + 1 times, its machine was lost) is
    a FAILED row with Ray's reason."""
    from aquabev.navbench import failed_row

    ray = require_ray()
    started = connect(address)
    try:
        _check_fits(ray, num_cpus, "--cpus-per-run")
        task = ray.remote(bench_task)
        pending: dict[Any, tuple[Case, float]] = {}
        for w, f in cases:
            ref = task.options(num_cpus=num_cpus, max_retries=max_retries, name=f"bench {w} {f}").remote(
                run, w, f, kwargs)
            pending[ref] = ((w, f), time.monotonic())
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                (w, f), t_submit = pending.pop(ref)
                out = runs_dir / f"{w}-{f}"
                try:
                    row, files, scratch, wall_s = ray.get(ref)
                except ray.exceptions.RayError as e:
                    row = failed_row(w, f, _reason(e))
                    files, scratch, wall_s = {}, "", time.monotonic() - t_submit
                write_files(out, files)
                row = _relocate(row, scratch, out) if scratch else row
                row["run_dir"] = str(out)
                row["wall_s"] = round(wall_s, 1)
                record((w, f), row)
    finally:
        if started:
            ray.shutdown()


def dataset_task(render: Callable[..., tuple[list[dict[str, Any]], list[str]]], world: str,
                 kwargs: dict[str, Any]) -> tuple[list[dict[str, Any]], list[str], dict[str, bytes]]:
    """One world of a dataset, rendered into a scratch folder: (frames, files, the files' bytes)."""
    scratch = Path(tempfile.mkdtemp(prefix=f"aquabev-dataset-{world}-"))
    try:
        frames, names = render(scratch, world, **kwargs)
        return frames, names, collect(scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def render_worlds(worlds: list[str], render: Callable[..., tuple[list[dict[str, Any]], list[str]]],
                  kwargs: dict[str, Any], out: Path, address: str | None = None, num_cpus: float = 1.0,
                  on_world: Callable[[str], None] | None = None, max_retries: int = 3,
                  ) -> list[tuple[list[dict[str, Any]], list[str]]]:
    """Each world `render(folder, world, **kwargs) -> (frames, files)` as a Ray task; its files are written under
    `out` as they come back. Results in `worlds` order, so the manifest is the local executor's. A world that
    fails fails the command (a dataset with a world missing is not the dataset asked for)."""
    ray = require_ray()
    started = connect(address)
    try:
        _check_fits(ray, num_cpus, "CPUs per world")
        task = ray.remote(dataset_task)
        refs = {task.options(num_cpus=num_cpus, max_retries=max_retries, name=f"dataset {w}").remote(
            render, w, kwargs): w for w in worlds}
        results: dict[str, tuple[list[dict[str, Any]], list[str]]] = {}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                w = refs[ref]
                try:
                    frames, names, files = ray.get(ref)
                except ray.exceptions.RayError as e:
                    for r in pending:
                        ray.cancel(r, force=True)
                    raise CliError(f"dataset world {w}: {_reason(e)}", 1) from None
                write_files(out, files)
                results[w] = (frames, names)
                if on_world:
                    on_world(w)
        return [results[w] for w in worlds]
    finally:
        if started:
            ray.shutdown()


def default_cpus(loop: str) -> float:
    """CPUs one bench run needs: the in-process loop is one busy thread; a dry run of the real stack keeps about
    1.3 cores busy (docs/benchmarks.md), so two."""
    return 1.0 if loop == "in-process" else 2.0

