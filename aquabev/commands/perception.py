"""`aquabev train | eval | export`: the perception model's training, evaluation and ONNX export.

torch is imported inside the commands only (the `train` extra); without it they say so and exit 2.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bus.errors import CliError, UsageError


def register(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser(
        "train",
        help="train AquaBEV-Nav (base stage, then the nav stage) from a dataset",
        description="Train one ablation arm: the base AquaBEV stage on occupancy, the depth-fed "
        "teacher when distillation is on, then the AquaBEV-Nav stage with the anchor "
        "and the arm's objectives. Re-running resumes from OUT's checkpoints. "
        "`train --ablation RUNS --data DIR`: the paper's ablation, every arm x every seed, "
        "base stage shared per seed, --jobs runs side by side, finished runs skipped "
        "(perception/training/ablation.py).",
    )
    t.add_argument("config", type=Path, nargs="?", help="training config (perception/training/configs/ARM.toml)")
    t.add_argument("--data", type=Path, required=True, help="dataset folder (with manifest.json)")
    t.add_argument("--out", type=Path, help="run folder: checkpoints, metrics.jsonl, model.pt")
    t.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    t.add_argument(
        "--base-from",
        type=Path,
        help="start the nav stage from these weights instead of training the base stage: a finished "
        "RUN/base.pt, or a model.pt such as perception/models/aquabev_nav.pt to fine-tune it",
    )
    t.add_argument("--teacher-from", type=Path, help="reuse a finished teacher checkpoint (e.g. RUN/teacher.pt)")
    t.add_argument(
        "--replay",
        type=Path,
        metavar="DATA",
        help="fine-tuning: a set with every field labelled (e.g. the one the --base-from weights were trained on) "
        "whose train frames are replayed beside --data's in the nav stage, a batch of each per step",
    )
    t.add_argument(
        "--cache",
        type=Path,
        help="folder of the decoded-frame cache (default $AQUABEV_TRAIN_CACHE or ~/.cache/aquabev/train)",
    )
    t.add_argument("--no-cache", action="store_true", help="decode the dataset in memory, write no cache")
    t.add_argument("--ablation", type=Path, metavar="RUNS", help="run the ablation into RUNS/seed<N>/<arm>/")
    t.add_argument("--seeds", default="0,1,2", help="--ablation: comma-separated seeds (default 0,1,2)")
    t.add_argument("--arms", default="base,rad,sfp,tgt,nav", help="--ablation: arms, config names (default all five)")
    t.add_argument("--jobs", type=int, default=2, help="--ablation: runs side by side (default 2)")
    t.add_argument(
        "--configs", type=Path, default=Path("perception/training/configs"), help="--ablation: config folder"
    )
    t.add_argument("--dry-run", action="store_true", help="--ablation: list the runs to do, train nothing")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser(
        "eval",
        help="evaluate a model or a depth front end with the paper's protocol",
        description="Per-frame IoU/precision/recall/mass for occupancy, structure and target; "
        "accumulated world maps (max and mean fusion); false positives by cause; a "
        "bootstrap noise floor. MODEL: FILE.onnx, FILE.pt, depth:oracle or "
        "depth:FILE.onnx. With --ablation RUNS: every arm in RUNS/<arm>/ plus the "
        "--baseline front ends, as ablation.md and PNG figures in --report. "
        "`eval sonar RECORDING.mcap [--out DIR]`: the predicted BEV structure against the synchronized "
        "sonar of a recording (perception/sonar_eval.py).",
    )
    e.add_argument("model", nargs="?", help="FILE.onnx | FILE.pt | depth:oracle | depth:FILE.onnx | sonar")
    e.add_argument("recording", nargs="?", type=Path, help="eval sonar: the recording (MCAP)")
    e.add_argument("--data", type=Path, help="dataset folder (with manifest.json); not for eval sonar")
    e.add_argument("--split", default="test", help="split to evaluate (default test)")
    e.add_argument("--json", action="store_true", help="print the results as JSON")
    e.add_argument("--report", "--out", type=Path, help="folder for eval.json/eval.md (or ablation.md and figures)")
    e.add_argument("--onnx", type=Path, help="eval sonar: run this model on camera/image (default: perception/bev)")
    e.add_argument("--figures", type=int, default=6, help="eval sonar: frames to draw (default 6)")
    e.add_argument(
        "--sonar-delay-ms", type=float, default=0.0, help="eval sonar: pings are this much older than their stamps"
    )
    e.add_argument(
        "--against",
        metavar="MODEL",
        help="compare MODEL with this one on the same frames: the per-frame IoU difference and its paired noise floor "
        "(is a fine-tune better than what it started from?)",
    )
    e.add_argument("--ablation", type=Path, metavar="RUNS", help="evaluate every arm folder in RUNS")
    e.add_argument("--baseline", action="append", default=[], help="extra MODEL specs for the ablation table")
    e.add_argument("--bootstrap", type=int, default=2000, help="frame resamples for the noise floor (default 2000)")
    e.add_argument("--threads", type=int, default=2, help="inference threads (default 2)")
    e.add_argument(
        "--last-k",
        type=int,
        default=5,
        help="--ablation on RUNS/seedN/: average the nav stage's last K epochs' validation IoU (default 5)",
    )
    e.set_defaults(func=cmd_eval)

    x = sub.add_parser(
        "export",
        help="export a trained checkpoint to the ONNX runtime contract",
        description="uint8 RGB HxWx3 in (resize and normalisation in the graph), logits per "
        "field out, metadata: grid, fields, input size, version, data/config "
        "digests. Checks PyTorch against onnxruntime after writing.",
    )
    x.add_argument("checkpoint", type=Path, help="model.pt from `aquabev train` (or a depth-net checkpoint)")
    x.add_argument("out", type=Path, help="OUT.onnx")
    x.set_defaults(func=cmd_export)


def _need_torch() -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        raise UsageError("PyTorch is not installed: install the train extra (pip install '.[train]')") from None


def _cache_dir(args: argparse.Namespace) -> Path | None:
    import os

    if args.no_cache:
        return None
    if args.cache is not None:
        return args.cache
    env = os.environ.get("AQUABEV_TRAIN_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "aquabev" / "train"


def cmd_train(args: argparse.Namespace) -> int:
    if args.ablation is not None:
        return _train_ablation(args)
    _need_torch()
    from perception.training import dataset, settings, train

    if args.config is None or args.out is None:
        raise UsageError("train: give CONFIG and --out DIR (or --ablation RUNS)")
    for p, what in ((args.config, "config"), (args.data, "data folder"), (args.replay, "replay data folder")):
        if p is None:
            continue
        if not p.exists():
            raise UsageError(f"{p}: no such {what}")
    for p in (args.base_from, args.teacher_from):
        if p is not None and not p.is_file():
            raise UsageError(f"{p}: no such checkpoint")
    try:
        cfg, _ = settings.load(args.config)
        if cfg.kind == "depth":
            from perception.training import depth_net

            out = depth_net.train(args.config, args.data, args.out, args.seed)
        else:
            out = train.train(
                args.config, args.data, args.out, args.seed, args.base_from, args.teacher_from, _cache_dir(args),
                args.replay,
            )
    except (settings.ConfigError, dataset.DatasetError) as e:
        raise UsageError(str(e)) from None
    print(f"trained: {out}")
    return 0


def _train_ablation(args: argparse.Namespace) -> int:
    from perception.training import ablation

    if args.config is not None or args.out is not None:
        raise UsageError("train --ablation RUNS: no CONFIG or --out (the arms' configs come from --configs)")
    if not args.data.is_dir():
        raise UsageError(f"{args.data}: no such data folder")
    try:
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--seeds {args.seeds!r}: comma-separated integers, e.g. 0,1,2") from None
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    if not args.dry_run:
        _need_torch()
    try:
        status = ablation.run_all(
            args.ablation, args.data, args.configs, seeds, arms, args.jobs, _cache_dir(args), args.dry_run
        )
    except ablation.AblationError as e:
        raise UsageError(str(e)) from None
    failed = [n for n, v in status.items() if v.startswith("failed")]
    print(
        f"ablation: {len(status) - len(failed)} of {len(status)} runs finished or planned"
        + (f"; failed: {', '.join(failed)}" if failed else "")
    )
    return 1 if failed else 0


def cmd_eval(args: argparse.Namespace) -> int:
    if args.model == "sonar":
        return _eval_sonar(args)
    if args.recording is not None:
        raise UsageError(f"eval: unexpected argument {args.recording} (only `eval sonar` takes a recording)")
    if args.ablation is not None and args.model is None:
        from perception.training import ablation

        if args.ablation.is_dir() and ablation.is_seeded(args.ablation):
            if args.report is None:
                raise UsageError("eval --ablation needs --report DIR")
            try:
                print(ablation.report(args.ablation, args.report, args.last_k, args.bootstrap))
            except ablation.AblationError as e:
                raise UsageError(str(e)) from None
            return 0
    if args.data is None:
        raise UsageError("eval: --data DIR is required")
    from perception.training import dataset, evaluate, metrics

    if args.model is None and args.ablation is None:
        raise UsageError("eval: give a MODEL or --ablation RUNS")
    if args.model and args.model.endswith(".pt") or (args.against or "").endswith(".pt"):
        _need_torch()
    if args.against is not None:
        if args.model is None or args.ablation is not None:
            raise UsageError("eval --against: give one MODEL (not --ablation)")
        try:
            r = evaluate.paired(evaluate.load_predictor(args.model, args.threads),
                                evaluate.load_predictor(args.against, args.threads), args.data, args.split,
                                args.bootstrap)
        except (dataset.DatasetError, evaluate.EvalError, FileNotFoundError, ValueError) as e:
            raise UsageError(str(e)) from None
        r = {"model": args.model, "against": args.against, **r}
        if args.json:
            print(json.dumps(metrics.json_safe(r), indent=1))
        else:
            print(evaluate.paired_table(args.model, args.against, r))
        return 0
    try:
        if args.ablation is not None:
            if args.report is None:
                raise UsageError("eval --ablation needs --report DIR")
            if not args.ablation.is_dir():
                raise UsageError(f"{args.ablation}: no such runs folder")
            print(
                evaluate.ablation(
                    args.ablation,
                    args.data,
                    args.report,
                    args.baseline,
                    args.split,
                    args.bootstrap,
                    args.threads,
                )
            )
            return 0
        r = evaluate.evaluate(evaluate.load_predictor(args.model, args.threads), args.data, args.split, args.bootstrap)
    except (dataset.DatasetError, evaluate.EvalError, FileNotFoundError, ValueError) as e:
        raise UsageError(str(e)) from None
    r = {"model": args.model, **r}
    if args.report:
        args.report.mkdir(parents=True, exist_ok=True)
        (args.report / "eval.json").write_text(json.dumps(metrics.json_safe(r), indent=1))
        (args.report / "eval.md").write_text(evaluate.table([(args.model, r)]))
    if args.json:
        print(json.dumps(metrics.json_safe(r), indent=1))
    else:
        print(evaluate.table([(args.model, r)]))
    return 0


def _eval_sonar(args: argparse.Namespace) -> int:
    from perception import sonar_eval

    if args.recording is None:
        raise UsageError("eval sonar: give the RECORDING.mcap")
    if args.figures < 0:
        raise UsageError(f"eval sonar: --figures {args.figures}: must be 0 or more")
    try:
        sonar_eval.run(
            args.recording, args.report, args.onnx, args.figures, args.threads, args.json, args.sonar_delay_ms
        )
    except sonar_eval.SonarEvalError as e:
        raise UsageError(str(e)) from None
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    _need_torch()
    import torch

    if not args.checkpoint.is_file():
        raise UsageError(f"{args.checkpoint}: no such checkpoint")
    if args.out.suffix != ".onnx":
        raise UsageError(f"{args.out}: the output must be a .onnx file")
    try:
        kind = torch.load(args.checkpoint, map_location="cpu", weights_only=False).get("kind", "bev")
    except Exception as e:
        raise UsageError(f"{args.checkpoint}: not a readable checkpoint ({type(e).__name__})") from None
    if kind == "depth":
        from perception.training import depth_net

        res = depth_net.export(args.checkpoint, args.out)
    else:
        from perception.training import export

        try:
            res = export.export(args.checkpoint, args.out)
        except export.ExportError as e:
            raise CliError(str(e), 1) from None
    print(
        f"wrote {res['path']} ({res['bytes'] / 1e6:.2f} MB); PyTorch vs onnxruntime max |Δlogit| "
        f"{res['max_abs_diff']:.2e}"
    )
    return 0
