"""`aquabev train CONFIG --data DIR --out DIR [--seed N]`: the two-stage AquaBEV-Nav training.

Stage `base`: AquaBEV on occupancy (+ the range-classification head). Stage `teacher` (only when the
distillation weight is set): the same architecture fed RGB + true depth, on all fields. Stage `nav`: from
the base weights, all fields' task losses + λa·L_anchor against a frozen copy of the base model + the
configured objectives. Each stage checkpoints every epoch (`OUT/<stage>.pt`) and resumes from it;
`OUT/metrics.jsonl` logs every step and every epoch's validation metrics (with the per-frame IoUs, for the
ablation's bootstrap floor); `OUT/model.pt` is the result.

Speed (docs/perception.md "Training cost"): the decoded, resized frames and every label tensor come from a
memory-mapped cache (dataset.load_split(cache=...)); batches are assembled on a prefetch thread; in the nav
stage the outputs of the frozen base model (L_anchor) and of the teacher (L_distill), which never change,
are computed once per frame and flip, the first time a batch needs them, instead of at every step.
"""

from __future__ import annotations

import copy
import json
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from bus.bev_grid import DEFAULT_GRID, BevGrid
from perception.training import dataset as ds
from perception.training import losses as L
from perception.training import metrics, settings
from perception.training.model import FIELDS, AquaBevNet, ModelConfig

Batch = dict[str, torch.Tensor]


def model_config(cfg: settings.TrainConfig, in_channels: int = 3) -> ModelConfig:
    m = cfg.model
    return ModelConfig(
        input_w=m.input_w,
        input_h=m.input_h,
        in_channels=in_channels,
        width=m.width,
        encoder=list(m.encoder),
        heads=m.heads,
        causal_layers=m.causal_layers,
        causal_kernel=m.causal_kernel,
    )


class StaticTargets:
    """Per frame, unflipped and flipped: the frozen base model's occupancy logits (L_anchor) and the teacher's
    structure polar logits (L_distill). Both networks are frozen and in eval mode, so these never change: each
    (frame, flip) is computed the first time a batch needs it (on the prefetch thread, in one batch for the
    batch's new ones) and then reused, instead of being recomputed at every step of every epoch."""

    def __init__(self, fr: ds.Frames, frozen: AquaBevNet | None, teacher: AquaBevNet | None,
                 anchor_all: bool = False):
        self.fr, self.frozen, self.teacher = fr, frozen, teacher
        self.anchor_all = anchor_all  # keep every BEV channel of the frozen model (anchor_heads "unlabelled")
        n = len(fr)
        self.done = {f: np.zeros(n, bool) for f in (False, True)}
        self.anchor: dict[bool, torch.Tensor] = {}
        self.distill: dict[bool, torch.Tensor] = {}
        self.computed = 0

    def _fill(self, f: bool, idx: np.ndarray) -> None:
        rgb, depth = self.fr.rgb[idx], self.fr.depth[idx]
        if f:
            rgb, depth = rgb.flip(-1), depth.flip(-1)
        with torch.no_grad():
            outs = []
            if self.frozen is not None:
                bev = self.frozen(ds.student_input(rgb))["bev"]
                outs.append((self.anchor, bev if self.anchor_all else bev[:, 0]))
            if self.teacher is not None:
                outs.append((self.distill, self.teacher(ds.teacher_input(rgb, depth))["polar"][:, 1]))
        for table, v in outs:
            if f not in table:
                table[f] = torch.zeros((len(self.fr), *v.shape[1:]), dtype=v.dtype)
            table[f][torch.from_numpy(idx)] = v
        self.done[f][idx] = True
        self.computed += len(idx)

    def add_to(self, b: Batch, idx: np.ndarray, flip: np.ndarray | None) -> None:
        if self.frozen is None and self.teacher is None:
            return
        fl = np.zeros(len(idx), bool) if flip is None else np.asarray(flip, bool)
        for f in (False, True):
            need = np.unique(idx[(fl == f) & ~self.done[f][idx]])
            if need.size:
                self._fill(f, need)
        sel = torch.from_numpy(fl)
        for key, table in (("static_anchor", self.anchor), ("static_distill", self.distill)):
            if not table:
                continue
            v = table[False][idx] if False in table else None
            if True in table:
                vt = table[True][idx]
                v = vt if v is None else torch.where(sel.view(-1, *([1] * (vt.dim() - 1))), vt, v)
            b[key] = v


def make_batch(
    fr: ds.Frames, idx: np.ndarray, flip: np.ndarray | None = None, static: StaticTargets | None = None
) -> Batch:
    b: Batch = {
        "rgb": fr.rgb[idx],
        "depth": fr.depth[idx],
        "first_hit": fr.first_hit[idx],
        "ray_valid": fr.ray_valid[idx],
        "target_dist": fr.target_dist[idx],
        **{f"bev_{k}": v[idx] for k, v in fr.labels.items()},
        **{f"pol_{k}": v[idx] for k, v in fr.polar.items()},
    }
    if flip is not None and flip.any():
        f = torch.from_numpy(flip)
        n_r = fr.polar["structure"].shape[1]
        for k, v in b.items():
            if k == "first_hit":
                continue
            b[k] = torch.where(f.view(-1, *([1] * (v.dim() - 1))), v.flip(-1), v)
        # a flipped ray keeps its hit bin; only the ray order changes
        b["first_hit"] = torch.where(f.view(-1, 1), b["first_hit"].flip(-1), b["first_hit"])
        assert int(b["first_hit"].max()) <= n_r
    if static is not None:
        static.add_to(b, idx, flip)
    return b


class Prefetcher:
    """Assembles an epoch's batches on a background thread, a few steps ahead of the training loop."""

    def __init__(self, make: Callable[[int], Batch], n: int, depth: int = 3):
        self._q: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._n = n
        self._t = threading.Thread(target=self._run, args=(make,), daemon=True)
        self._t.start()

    def _run(self, make: Callable[[int], Batch]) -> None:
        try:
            for s in range(self._n):
                item: Any = make(s)
                while not self._stop.is_set():
                    try:
                        self._q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if self._stop.is_set():
                    return
        except BaseException as e:  # handed to the training thread
            self._q.put(e)

    def get(self) -> Batch:
        item = self._q.get()
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self) -> None:
        self._stop.set()
        self._t.join()


def task_loss(
    out: dict[str, torch.Tensor], b: Batch, weights: dict[str, float], pos: dict[str, float]
) -> dict[str, torch.Tensor]:
    fan = torch.ones_like(b["bev_observability"])  # observability is supervised everywhere (0 outside the fan)
    parts = {}
    for i, k in enumerate(FIELDS):
        if weights.get(k, 0.0) <= 0:
            continue
        mask = fan if k == "observability" else b["bev_observability"]
        parts[f"task_{k}"] = weights[k] * L.masked_bce(out["bev"][:, i], b[f"bev_{k}"], mask, pos.get(k, 1.0))
    return parts


class Objective:
    """Computes one stage's loss terms for a batch."""

    def __init__(
        self,
        stage: str,
        cfg: settings.TrainConfig,
        grid: Any,
        frozen: AquaBevNet | None = None,
        teacher: AquaBevNet | None = None,
    ):
        self.stage, self.cfg, self.grid, self.frozen, self.teacher = stage, cfg, grid, frozen, teacher
        t = cfg.task
        self.pos = {
            "structure": t.pos_weight_structure,
            "target": t.pos_weight_target,
            "occupancy": t.pos_weight_occupancy,
        }
        if stage == "base":
            self.task_w = {"occupancy": 1.0}
        elif stage == "teacher":
            self.task_w = {
                "occupancy": 1.0,
                "structure": t.structure,
                "target": t.target,
                "observability": t.observability,
            }
        else:
            self.task_w = {
                "occupancy": t.occupancy,
                "structure": t.structure,
                "target": t.target,
                "observability": t.observability,
            }
        self.r_centres = torch.from_numpy(grid.range_centers_m.astype(np.float32))
        self.dtheta = math.radians(grid.hfov_deg) / grid.n_azimuth

    def inputs(self, b: Batch) -> torch.Tensor:
        return ds.teacher_input(b["rgb"], b["depth"]) if self.stage == "teacher" else ds.student_input(b["rgb"])

    def __call__(self, net: AquaBevNet, b: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        w = self.cfg.weights
        out = net(self.inputs(b))
        parts = task_loss(out, b, self.task_w, self.pos)
        if w.range_ce > 0:
            parts["range_ce"] = w.range_ce * L.range_ce(out["range_logits"], b["first_hit"], b["ray_valid"])
        if self.stage == "nav":
            x = ds.student_input(b["rgb"])
            if w.anchor > 0 and ("static_anchor" in b or self.frozen is not None):
                if "static_anchor" in b:
                    z_frozen = b["static_anchor"]
                else:
                    with torch.no_grad():
                        z_frozen = self.frozen(x)["bev"]  # type: ignore[misc]
                if w.anchor_heads == "unlabelled":
                    parts["anchor"] = w.anchor * L.anchor_unlabelled(out["bev"], z_frozen, b["bev_observability"])
                else:
                    occ = z_frozen if z_frozen.dim() == 3 else z_frozen[:, 0]
                    parts["anchor"] = w.anchor * L.anchor(out["bev"][:, 0], occ)
            pol = torch.sigmoid(out["polar"])
            obs_p = b["pol_observability"]
            if w.rad > 0:
                parts["rad"] = w.rad * L.radial(
                    pol[:, 1] * obs_p, b["pol_structure"] * obs_p, self.grid.dr_m, b["ray_valid"]
                )
            if w.sfp > 0:
                p_t = torch.sigmoid(out["bev"][:, 2])
                parts["sfp"] = w.sfp * L.spatial_fp(
                    p_t,
                    b["bev_target"],
                    b["target_dist"],
                    w.sfp_d_max_m / self.grid.cell_m,
                    self.grid.cell_m,
                    b["bev_observability"],
                )
            if w.tgt > 0:
                parts["tgt"] = w.tgt * L.target_transport(
                    pol[:, 2], b["pol_target"], self.grid.dr_m, self.dtheta, w.tgt_ref_range_m, obs_p
                )
            if w.distill > 0 and (self.teacher is not None or "static_distill" in b):
                if "static_distill" in b:
                    z_t = b["static_distill"]
                else:
                    with torch.no_grad():
                        z_t = self.teacher(ds.teacher_input(b["rgb"], b["depth"]))["polar"][:, 1]
                parts["distill"] = w.distill * L.distill(out["polar"][:, 1], z_t, self.r_centres)
        total = torch.stack(list(parts.values())).sum()
        return total, {k: float(v.detach()) for k, v in parts.items()}


@torch.no_grad()
def predict(net: AquaBevNet, fr: ds.Frames, teacher_inputs: bool = False, bs: int = 32) -> dict[str, np.ndarray]:
    """Probabilities per BEV field for every frame of a split: field → (N, rows, cols)."""
    net.eval()
    outs: list[torch.Tensor] = []
    for s in range(0, len(fr), bs):
        rgb, depth = fr.rgb[s : s + bs], fr.depth[s : s + bs]
        x = ds.teacher_input(rgb, depth) if teacher_inputs else ds.student_input(rgb)
        outs.append(torch.sigmoid(net(x)["bev"]))
    p = torch.cat(outs).numpy()
    return {k: p[:, i] for i, k in enumerate(FIELDS)}


def quick_val(net: AquaBevNet, fr: ds.Frames | None, teacher_inputs: bool) -> dict[str, Any]:
    """The split's mean IoU per field (`val_<field>_iou`, as metrics.split_iou) and the per-frame IoUs
    (`val_frame_iou`: field → list, NaN as None) that the ablation's bootstrap floor resamples."""
    if fr is None:
        return {}
    probs = predict(net, fr, teacher_inputs)
    labels = {k: v.numpy() for k, v in fr.labels.items()}
    out: dict[str, Any] = {f"val_{k}_iou": v for k, v in metrics.split_iou(probs, labels).items()}
    per = {
        k: [metrics.field_metrics(probs[k][i], labels[k][i], labels["observability"][i])["iou"] for i in range(len(fr))]
        for k in metrics.EVAL_FIELDS
        if k in probs
    }
    out["val_frame_iou"] = {k: [None if math.isnan(v) else round(float(v), 6) for v in vs] for k, vs in per.items()}
    return out


@dataclass
class Replay:
    """A labelled set replayed beside the one being trained on (fine-tuning on sonar labels: the original
    set's frames, every field labelled, hold what the sonar cannot teach): its frames, its objective, its
    frozen-model targets."""

    frames: ds.Frames
    objective: Objective
    static: Callable[[], StaticTargets]


def run_stage(
    name: str,
    net: AquaBevNet,
    objective: Callable[[AquaBevNet, Batch], tuple[torch.Tensor, dict[str, float]]],
    fr: ds.Frames,
    val: ds.Frames | None,
    cfg: settings.TrainConfig,
    epochs: int,
    out: Path,
    log: Callable[[dict[str, Any]], None],
    seed: int,
    static: Callable[[], StaticTargets] | None = None,
    replay: Replay | None = None,
) -> AquaBevNet:
    """One stage's epochs (resumed from OUT/NAME.pt). replay: a second set whose batches join the first's, one
    each per step, with their own objective (the loss is the sum)."""
    ckpt_path = out / f"{name}.pt"
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay)
    bs = cfg.train.batch_size
    steps_per_epoch = max(1, math.ceil(len(fr) / bs))
    max_steps = cfg.train.max_steps or epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.train.lr, total_steps=max_steps, pct_start=0.15)
    start_epoch, step = 0, 0
    if ckpt_path.exists():
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        net.load_state_dict(ck["model"])
        if ck.get("done"):
            print(f"[{name}] already trained: {ckpt_path}", flush=True)
            return net
        opt.load_state_dict(ck["opt"])
        sched.load_state_dict(ck["sched"])
        start_epoch, step = ck["epoch"], ck["step"]
        print(f"[{name}] resuming at epoch {start_epoch}, step {step}", flush=True)
    rng = np.random.default_rng(seed + 1000 * start_epoch)
    cols = [
        TextColumn(f"{name} epoch {{task.fields[epoch]}}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]:.4f}"),
        TimeRemainingColumn(),
    ]
    epoch = start_epoch
    targets = static() if static is not None else None
    replay_targets = replay.static() if replay is not None else None
    with Progress(*cols, transient=False) as bar:
        for epoch in range(start_epoch, epochs):
            if step >= max_steps:
                break
            net.train()
            if cfg.train.freeze_norm_stats:
                for m in net.modules():
                    if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                        m.eval()  # normalise by the running statistics, and leave them as they are
            order = rng.permutation(len(fr))
            task = bar.add_task("train", total=steps_per_epoch, epoch=epoch, loss=float("nan"))
            t0, losses = time.time(), []
            n_steps = min(steps_per_epoch, max_steps - step)
            # the random draws in the order the step loop made them before the prefetch thread: same seed, same run
            idxs = [order[s * bs : (s + 1) * bs] for s in range(n_steps)]
            flips = [rng.random(len(i)) < 0.5 if cfg.train.flip else None for i in idxs]
            pre = Prefetcher(lambda s, i=idxs, f=flips: make_batch(fr, i[s], f[s], targets), n_steps)
            pre_r = None
            if replay is not None:  # drawn after the first set's, so a run without replay draws what it did
                r_idx = [rng.integers(0, len(replay.frames), bs) for _ in range(n_steps)]
                r_flip = [rng.random(bs) < 0.5 if cfg.train.flip else None for _ in range(n_steps)]
                pre_r = Prefetcher(
                    lambda s, i=r_idx, f=r_flip: make_batch(replay.frames, i[s], f[s], replay_targets), n_steps
                )
            try:
                for _ in range(n_steps):
                    loss, parts = objective(net, pre.get())
                    if replay is not None and pre_r is not None:
                        loss_r, parts_r = replay.objective(net, pre_r.get())
                        loss = loss + loss_r
                        parts = {**parts, **{f"replay_{k}": v for k, v in parts_r.items()}}
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
                    opt.step()
                    sched.step()
                    step += 1
                    losses.append(float(loss.detach()))
                    log({"stage": name, "epoch": epoch, "step": step, "loss": losses[-1], **parts})
                    bar.update(task, advance=1, loss=losses[-1])
            finally:
                pre.close()
                if pre_r is not None:
                    pre_r.close()
            metrics = quick_val(net, val, name == "teacher")
            log(
                {
                    "stage": name,
                    "epoch": epoch,
                    "step": step,
                    "epoch_loss": float(np.mean(losses)),
                    "epoch_s": time.time() - t0,
                    **metrics,
                }
            )
            shown = {k: round(v, 4) for k, v in metrics.items() if k != "val_frame_iou"}
            print(
                f"[{name}] epoch {epoch + 1}/{epochs} loss {np.mean(losses):.4f} {time.time() - t0:.0f} s "
                f"{json.dumps(shown)}",
                flush=True,
            )
            torch.save(
                {
                    "model": net.state_dict(),
                    "opt": opt.state_dict(),
                    "sched": sched.state_dict(),
                    "epoch": epoch + 1,
                    "step": step,
                    "done": False,
                    "model_cfg": net.cfg.to_dict(),
                    "stage": name,
                    "grid": grid_dict(net.grid),
                },
                ckpt_path,
            )
    ck = torch.load(ckpt_path, map_location="cpu", weights_only=False) if ckpt_path.exists() else {}
    torch.save(
        {**ck, "model": net.state_dict(), "done": True, "model_cfg": net.cfg.to_dict(), "stage": name},
        ckpt_path,
    )
    return net


def for_labels(cfg: settings.TrainConfig, man: dict[str, Any]) -> tuple[settings.TrainConfig, list[str]]:
    """The config with every loss term the set has no labels for turned off, and the names of those turned
    off. A set whose manifest names its labelled fields (`labels.fields`; the sonar labels of `aquabev dataset
    from-recording`: structure and observability) holds zeros for the others: with no `target` the target
    task loss, L_sfp and L_tgt (all supervised by the target labels) would teach "no target anywhere", and
    L_distill is off too (its teacher learns every field from the true depth, which such a set lacks). The
    occupancy (structure ∪ target) is structure alone there, so the nav stage's occupancy task loss is off as
    well (a base stage, when one runs, still learns it); L_anchor, which holds the occupancy head to the
    starting weights, stays. A set without `labels.fields` has every field."""
    fields = (man.get("labels") or {}).get("fields")
    if not fields or "target" in fields:
        return cfg, []
    task, w = cfg.task, cfg.weights
    changes_t = {k: 0.0 for k in ("target", "occupancy") if getattr(task, k) > 0}
    changes_w = {k: 0.0 for k in ("sfp", "tgt", "distill") if getattr(w, k) > 0}
    off = [f"task_{k}" for k in changes_t] + list(changes_w)
    d = settings.to_dict(cfg)
    d["task"].update(changes_t)
    d["weights"].update(changes_w)
    return settings.from_dict(d), off


def grid_dict(grid: BevGrid) -> dict[str, Any]:
    return {k: getattr(grid, k) for k in grid.__dataclass_fields__}


def load_net(path: Path) -> AquaBevNet:
    """A network from a stage checkpoint or a final model.pt."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    net = AquaBevNet(ModelConfig.from_dict(ck["model_cfg"]), BevGrid(**ck.get("grid", grid_dict(DEFAULT_GRID))))
    net.load_state_dict(ck["model"])
    return net.eval()


def train(
    config: Path,
    data: Path,
    out: Path,
    seed: int = 0,
    base_from: Path | None = None,
    teacher_from: Path | None = None,
    cache: Path | None = None,
    replay: Path | None = None,
) -> Path:
    """One arm. base_from: start from these weights (a base.pt, or any model.pt, e.g. the shipped
    model's, for fine-tuning) instead of training the base stage; the nav stage then starts from them and
    L_anchor holds the occupancy to them. cache: the folder of the memory-mapped split cache (None: none).
    replay: a dataset with every field labelled (the one the base weights were trained on) whose train split is
    replayed in the nav stage, a batch of it beside each batch of `data`, under the config as written (every
    term, L_anchor on occupancy): for fine-tuning on a set that labels only some fields."""
    cfg, cfg_digest = settings.load(config)
    full_cfg = cfg
    torch.set_num_threads(max(1, cfg.train.threads))
    torch.manual_seed(seed)
    np.random.seed(seed)
    out.mkdir(parents=True, exist_ok=True)
    hw = (cfg.model.input_h, cfg.model.input_w)
    lim = cfg.train.limit_frames or None
    man = ds.load_manifest(data)
    cfg, off = for_labels(cfg, man)
    if off:
        print(f"labels: {', '.join(man['labels']['fields'])} only; off: {', '.join(off)}", flush=True)
    grid = ds.grid_of(man)
    fr = ds.load_split(data, "train", hw, lim, stride=cfg.train.frame_stride, cache=cache)
    val = (
        ds.load_split(data, "val", hw, lim, stride=max(cfg.train.frame_stride, 4), cache=cache)
        if man["splits"].get("val")
        else None
    )
    print(f"data: {len(fr)} train frames, {len(val) if val else 0} val frames from {data}", flush=True)
    replay_fr = None
    if replay is not None:
        r_man = ds.load_manifest(replay)
        if for_labels(full_cfg, r_man)[1]:
            raise ds.DatasetError(f"{replay}: --replay needs a set with every field labelled")
        if grid_dict(ds.grid_of(r_man)) != grid_dict(grid):
            raise ds.DatasetError(f"{replay}: another BEV grid than {data}'s")
        replay_fr = ds.load_split(replay, "train", hw, lim, stride=cfg.train.frame_stride, cache=cache)
        print(f"replay: {len(replay_fr)} train frames from {replay}", flush=True)
    logf = (out / "metrics.jsonl").open("a")

    def log(rec: dict[str, Any]) -> None:
        logf.write(json.dumps({"arm": cfg.arm, "seed": seed, **rec}) + "\n")
        logf.flush()

    if base_from is not None:
        base = load_net(base_from)
        if (base.cfg.input_h, base.cfg.input_w) != hw:
            raise ds.DatasetError(
                f"{base_from}: input {base.cfg.input_w}x{base.cfg.input_h}, the config's is {hw[1]}x{hw[0]}"
            )
        if grid_dict(base.grid) != grid_dict(grid):
            raise ds.DatasetError(f"{base_from}: trained on another BEV grid than {data}'s")
    else:
        base = AquaBevNet(model_config(cfg), grid)
        base = run_stage(
            "base", base, Objective("base", cfg, grid), fr, val, cfg, cfg.train.base_epochs, out, log, seed
        )
    frozen = copy.deepcopy(base).eval()
    for p in frozen.parameters():
        p.requires_grad_(False)
    teacher = None
    if cfg.weights.distill > 0:
        if teacher_from is not None:
            teacher = load_net(teacher_from)
        else:
            teacher = AquaBevNet(model_config(cfg, in_channels=4), grid)
            teacher = run_stage(
                "teacher",
                teacher,
                Objective("teacher", cfg, grid),
                fr,
                val,
                cfg,
                cfg.train.teacher_epochs,
                out,
                log,
                seed + 1,
            )
        teacher.eval()
        for p in teacher.parameters():
            p.requires_grad_(False)
    nav = copy.deepcopy(base).train()
    for p in nav.parameters():
        p.requires_grad_(True)
    w = cfg.weights

    def static() -> StaticTargets:
        return StaticTargets(fr, frozen if w.anchor > 0 else None, teacher if w.distill > 0 else None,
                             anchor_all=w.anchor_heads == "unlabelled")

    rep = None
    if replay_fr is not None:
        d = settings.to_dict(full_cfg)
        d["weights"]["anchor_heads"] = "occupancy"  # every head is labelled there
        r_cfg = settings.from_dict(d)
        rep = Replay(
            replay_fr,
            Objective("nav", r_cfg, grid, frozen, teacher),
            lambda: StaticTargets(replay_fr, frozen if r_cfg.weights.anchor > 0 else None,
                                  teacher if r_cfg.weights.distill > 0 else None),
        )
    nav = run_stage(
        "nav",
        nav,
        Objective("nav", cfg, grid, frozen, teacher),
        fr,
        val,
        cfg,
        cfg.train.nav_epochs,
        out,
        log,
        seed + 2,
        static,
        rep,
    )
    final = out / "model.pt"
    torch.save(
        {
            "model": nav.state_dict(),
            "model_cfg": nav.cfg.to_dict(),
            "grid": grid_dict(grid),
            "config": settings.to_dict(cfg),
            "config_digest": cfg_digest,
            "data_digest": ds.digest(data),
            "camera": man["camera"],
            "replay": str(replay) if replay is not None else None,
            "seed": seed,
            "arm": cfg.arm,
        },
        final,
    )
    logf.close()
    print(f"wrote {final}", flush=True)
    return final
