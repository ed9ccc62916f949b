"""The paper's objective ablation: five arms x paired seeds under one schedule, and its summary.

`aquabev train --ablation RUNS --data DIR [--seeds 0,1,2] [--jobs 2]` runs, for every seed N,

    RUNS/seedN/base   base.toml: the base stage (shared), then the AquaBEV nav stage (task + L_anchor)
    RUNS/seedN/rad    rad.toml  --base-from RUNS/seedN/base/base.pt      (+ L_rad)
    RUNS/seedN/sfp    sfp.toml  --base-from ...                          (+ L_sfp)
    RUNS/seedN/tgt    tgt.toml  --base-from ...                          (+ L_tgt)
    RUNS/seedN/nav    nav.toml  --base-from ...  (trains the teacher)    (+ L_distill: AquaBEV-Nav)

each as its own `aquabev train` process with one torch thread, `--jobs` of them side by side; an arm waits
for its seed's base stage. A run whose model.pt exists is skipped; an interrupted one resumes from its
checkpoints. Every epoch of every run prints one progress line; each run's whole output is in its
train.log.

`aquabev eval --ablation RUNS` (when RUNS holds seedN/ folders) summarises from the runs' metrics.jsonl:
per arm and field, the validation IoU averaged over the last K epochs of the nav stage (the paper: epochs
20-24 of 25), mean and sample standard deviation over the seeds; the noise floor, as the paper's: the
standard deviation of the mean IoU over 2,000 resamples of the validation frames of a fixed checkpoint
(each run's last epoch; the largest over the runs); and per pair of arms the seed-paired difference, beyond
the floor when its magnitude exceeds the floor. Markdown (ablation_seeds.md) and JSON (ablation_seeds.json).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from perception.training import metrics as M

ARMS = ("base", "rad", "sfp", "tgt", "nav")
ARM_LABEL = {
    "base": "AquaBEV (base)",
    "rad": "+ L_rad",
    "sfp": "+ L_sfp",
    "tgt": "+ L_tgt",
    "nav": "+ L_distill (AquaBEV-Nav)",
}
FIELDS = ("structure", "target", "occupancy")


class AblationError(Exception):
    """Bad ablation input; str() says what."""


@dataclass
class Run:
    seed: int
    arm: str
    config: Path
    out: Path
    needs: Path | None = None  # the base stage checkpoint this run starts from
    deps: list[Run] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"seed{self.seed}/{self.arm}"

    @property
    def done(self) -> bool:
        return (self.out / "model.pt").exists()


def plan(runs: Path, configs: Path, seeds: list[int], arms: list[str]) -> list[Run]:
    """Every run of the ablation, base arms first; the others depend on their seed's base run."""
    bad = [a for a in arms if a not in ARMS]
    if bad:
        raise AblationError(f"unknown arm {bad[0]!r}; arms: {', '.join(ARMS)}")
    if not seeds:
        raise AblationError("no seeds")
    for a in arms:
        if not (configs / f"{a}.toml").is_file():
            raise AblationError(f"{configs / a}.toml: no such config")
    if any(a != "base" for a in arms) and not (configs / "base.toml").is_file():
        raise AblationError(f"{configs}/base.toml: no such config (the shared base stage)")
    out: list[Run] = []
    for s in seeds:
        base = Run(s, "base", configs / "base.toml", runs / f"seed{s}" / "base")
        if "base" in arms or any(a != "base" for a in arms):
            out.append(base)
        for a in arms:
            if a != "base":
                out.append(Run(s, a, configs / f"{a}.toml", runs / f"seed{s}" / a, base.out / "base.pt", [base]))
    return out


def _base_ready(r: Run) -> bool:
    if r.needs is None:
        return True
    if not r.needs.exists():
        return False
    import torch

    return bool(torch.load(r.needs, map_location="cpu", weights_only=False).get("done"))


def command(r: Run, data: Path, cache: Path | None) -> list[str]:
    cmd = [sys.executable, "-m", "aquabev", "train", str(r.config), "--data", str(data), "--out", str(r.out)]
    cmd += ["--seed", str(r.seed)]
    if r.needs is not None:
        cmd += ["--base-from", str(r.needs)]
    cmd += ["--cache", str(cache)] if cache is not None else ["--no-cache"]
    return cmd


def run_all(
    runs: Path,
    data: Path,
    configs: Path,
    seeds: list[int],
    arms: list[str],
    jobs: int = 2,
    cache: Path | None = None,
    dry_run: bool = False,
    say: Callable[[str], None] = print,
) -> dict[str, str]:
    """Runs what is not finished, `jobs` at a time; returns run name → "skipped" | "done" | "failed (rc N)"."""
    if jobs < 1:
        raise AblationError(f"--jobs {jobs}: must be 1 or more")
    todo = plan(runs, configs, seeds, arms)
    status: dict[str, str] = {}
    pending = []
    for r in todo:
        if r.done:
            status[r.name] = "skipped"
            say(f"{r.name}: finished before ({r.out / 'model.pt'}), skipped")
        else:
            pending.append(r)
    if dry_run:
        for r in pending:
            say(f"{r.name}: to run: {' '.join(command(r, data, cache))}")
        return status | {r.name: "planned" for r in pending}
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).resolve().parents[2]), env.get("PYTHONPATH")]))
    lock = threading.Lock()
    running: dict[str, threading.Thread] = {}

    def work(r: Run) -> None:
        r.out.mkdir(parents=True, exist_ok=True)
        t0 = time.time()
        cmd = command(r, data, cache)
        with (r.out / "train.log").open("a") as logf:
            logf.write(f"$ {' '.join(cmd)}\n")
            p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            assert p.stdout is not None
            for line in p.stdout:
                logf.write(line)
                logf.flush()
                if line.startswith("[") and "] epoch " in line:
                    say(f"{r.name} {line.rstrip()}")
            rc = p.wait()
        with lock:
            status[r.name] = "done" if rc == 0 and r.done else f"failed (rc {rc}, see {r.out / 'train.log'})"
            say(f"{r.name}: {status[r.name]} after {time.time() - t0:.0f} s")

    while pending or running:
        with lock:
            for name in [n for n, t in running.items() if not t.is_alive()]:
                running.pop(name)
        failed_deps = [r for r in pending if any(status.get(d.name, "").startswith("failed") for d in r.deps)]
        for r in failed_deps:
            pending.remove(r)
            status[r.name] = "failed (its base run failed)"
            say(f"{r.name}: not run, its base run failed")
        ready = [r for r in pending if all(status.get(d.name) in ("done", "skipped") for d in r.deps)]
        while ready and len(running) < jobs:
            r = ready.pop(0)
            if not _base_ready(r):
                status[r.name] = f"failed ({r.needs} is not a finished base stage)"
                pending.remove(r)
                continue
            pending.remove(r)
            t = threading.Thread(target=work, args=(r,), daemon=True)
            running[r.name] = t
            say(f"{r.name}: started")
            t.start()
        if not running and pending and not ready:
            for r in pending:
                status[r.name] = "failed (dependency not run)"
            break
        time.sleep(0.2)
    return status


# ---- summary (pure: metrics records in, table out) ----


def read_runs(runs: Path) -> dict[tuple[str, int], list[dict[str, Any]]]:
    """(arm, seed) → the nav stage's epoch records (in epoch order, the last of any repeats) of RUNS/seedN/arm."""
    out: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for sd in sorted(runs.glob("seed*")):
        try:
            seed = int(sd.name.removeprefix("seed"))
        except ValueError:
            continue
        for ad in sorted(p for p in sd.iterdir() if p.is_dir()):
            f = ad / "metrics.jsonl"
            if not f.exists():
                continue
            by_epoch: dict[int, dict[str, Any]] = {}
            for line in f.read_text().splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if rec.get("stage") == "nav" and "epoch_loss" in rec:
                    by_epoch[int(rec["epoch"])] = rec
            if by_epoch:
                out[(ad.name, seed)] = [by_epoch[e] for e in sorted(by_epoch)]
    return out


def _nan(v: Any) -> float:
    return math.nan if v is None else float(v)


def summarise(
    records: dict[tuple[str, int], list[dict[str, Any]]], last_k: int = 5, bootstrap_n: int = 2000
) -> dict[str, Any]:
    """The table's numbers from the nav-stage epoch records of every (arm, seed)."""
    if not records:
        raise AblationError("no nav-stage epoch records (RUNS/seedN/ARM/metrics.jsonl)")
    if last_k < 1:
        raise AblationError(f"--last-k {last_k}: must be 1 or more")
    arms = sorted({a for a, _ in records}, key=lambda a: (ARMS.index(a) if a in ARMS else len(ARMS), a))
    seeds = sorted({s for _, s in records})
    per: dict[str, dict[str, dict[int, float]]] = {a: {k: {} for k in FIELDS} for a in arms}
    floors: dict[str, float] = {}
    epochs_used: dict[str, int] = {}
    for (a, s), recs in records.items():
        tail = recs[-last_k:]
        epochs_used[f"{a}/seed{s}"] = len(tail)
        for k in FIELDS:
            vals = [_nan(r.get(f"val_{k}_iou")) for r in tail]
            per[a][k][s] = M.nanmean(vals)
            frames = recs[-1].get("val_frame_iou", {}).get(k)
            if frames:
                fl = M.bootstrap_std(np.array([_nan(v) for v in frames]), n=bootstrap_n)
                if not math.isnan(fl):
                    floors[k] = max(floors.get(k, 0.0), fl)
    table: dict[str, Any] = {}
    for a in arms:
        table[a] = {}
        for k in FIELDS:
            v = np.array([per[a][k][s] for s in seeds if s in per[a][k]], dtype=float)
            v = v[~np.isnan(v)]
            table[a][k] = {
                "mean": float(v.mean()) if v.size else math.nan,
                "std_over_seeds": float(v.std(ddof=1)) if v.size > 1 else math.nan,
                "seeds": {str(s): per[a][k][s] for s in sorted(per[a][k])},
            }
    pairs = []
    for a, b in combinations(arms, 2):
        row: dict[str, Any] = {"a": a, "b": b}
        for k in FIELDS:
            common = [s for s in seeds if s in per[a][k] and s in per[b][k]]
            d = np.array([per[b][k][s] - per[a][k][s] for s in common], dtype=float)
            d = d[~np.isnan(d)]
            delta = float(d.mean()) if d.size else math.nan
            floor = floors.get(k, math.nan)
            row[k] = {
                "delta": delta,  # b − a, paired by seed
                "std_over_seeds": float(d.std(ddof=1)) if d.size > 1 else math.nan,
                "paired_seeds": len(d),
                "beyond_floor": bool(not math.isnan(delta) and not math.isnan(floor) and abs(delta) > floor),
            }
        pairs.append(row)
    return {
        "protocol": {
            "split": "val",
            "last_k_epochs": last_k,
            "bootstrap_resamples": bootstrap_n,
            "floor": "max over runs of the bootstrap std of the last epoch's mean per-frame IoU",
        },
        "seeds": seeds,
        "epochs_used": epochs_used,
        "noise_floor_iou": {k: floors.get(k, math.nan) for k in FIELDS},
        "arms": table,
        "pairs": pairs,
    }


def _pct(v: float) -> str:
    return "—" if v is None or math.isnan(v) else f"{100 * v:.1f}"


def markdown(s: dict[str, Any], title: str = "Objective ablation") -> str:
    p = s["protocol"]
    lines = [
        f"# {title}",
        "",
        f"Validation split; per run the mean IoU over the nav stage's last {p['last_k_epochs']} epochs; "
        f"mean ± standard deviation over seeds {', '.join(map(str, s['seeds']))}; noise floor: "
        f"{p['floor']} ({p['bootstrap_resamples']} frame resamples). IoU in %.",
        "",
        "| arm | " + " | ".join(f"{k} IoU" for k in FIELDS) + " | seeds |",
        "|---|" + "---|" * (len(FIELDS) + 1),
    ]
    for a, row in s["arms"].items():
        cells = [f"{_pct(row[k]['mean'])} ± {_pct(row[k]['std_over_seeds'])}" for k in FIELDS]
        lines.append(f"| {ARM_LABEL.get(a, a)} | " + " | ".join(cells) + f" | {len(row[FIELDS[0]]['seeds'])} |")
    nf = s["noise_floor_iou"]
    lines.append("| noise floor | " + " | ".join(f"± {_pct(nf[k])}" for k in FIELDS) + " | |")
    lines += [
        "",
        "Paired differences (second − first, mean ± std over seeds); * beyond the noise floor:",
        "",
        "| first | second | " + " | ".join(f"Δ {k}" for k in FIELDS) + " |",
        "|---|---|" + "---|" * len(FIELDS),
    ]
    for r in s["pairs"]:
        cells = [
            f"{_pct(r[k]['delta'])} ± {_pct(r[k]['std_over_seeds'])}{' *' if r[k]['beyond_floor'] else ''}"
            for k in FIELDS
        ]
        lines.append(f"| {r['a']} | {r['b']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def report(runs: Path, out: Path, last_k: int = 5, bootstrap_n: int = 2000) -> str:
    s = summarise(read_runs(runs), last_k, bootstrap_n)
    md = markdown(s, f"Objective ablation in `{runs}`")
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation_seeds.md").write_text(md)
    (out / "ablation_seeds.json").write_text(json.dumps(M.json_safe(s), indent=1))
    return md


def is_seeded(runs: Path) -> bool:
    return any(p.is_dir() and p.name.removeprefix("seed").isdigit() for p in runs.glob("seed*"))
