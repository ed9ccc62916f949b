#!/usr/bin/env bash
# Reproduces perception/models/aquabev_nav.onnx and the numbers in perception/models/MODEL_CARD.md:
#   perception/training/reproduce.sh DATA RUNS [ARMS...]
# DATA: a dataset folder (docs/interfaces.md); RUNS: the run folder; ARMS: extra ablation arms to train
# (rad sfp tgt distill) after base and nav. Run from the repository root. Re-running resumes.
# The paper's seeded ablation (five arms x seeds 0,1,2, base stage shared per seed, two runs side by side):
#   python -m aquabev train --ablation RUNS_ABL --data DATA --seeds 0,1,2 --jobs 2
#   python -m aquabev eval --ablation RUNS_ABL --report RUNS_ABL/report --last-k 5
# (perception/training/ablation.py; docs/perception.md "Training cost").
set -euo pipefail
DATA=${1:?dataset folder}
RUNS=${2:?runs folder}
shift 2
PY=${PY:-python}
C=perception/training/configs
$PY -m aquabev train $C/base.toml --data "$DATA" --out "$RUNS/base"
$PY -m aquabev train $C/nav.toml --data "$DATA" --out "$RUNS/nav" --base-from "$RUNS/base/base.pt"
$PY -m aquabev train $C/depth.toml --data "$DATA" --out "$RUNS/depth"
for arm in "$@"; do
  extra=()
  [ -f "$RUNS/nav/teacher.pt" ] && extra=(--teacher-from "$RUNS/nav/teacher.pt")
  $PY -m aquabev train "$C/$arm.toml" --data "$DATA" --out "$RUNS/$arm" --base-from "$RUNS/base/base.pt" "${extra[@]}"
done
for arm in base nav "$@"; do
  $PY -m aquabev export "$RUNS/$arm/model.pt" "$RUNS/$arm/model.onnx"
done
$PY -m aquabev export "$RUNS/depth/model.pt" "$RUNS/depth/depth.onnx"
$PY -m aquabev eval --ablation "$RUNS" --data "$DATA" --report "$RUNS/report" \
  --baseline "depth:$RUNS/depth/depth.onnx" --baseline depth:oracle
$PY -m aquabev eval "$RUNS/nav/model.onnx" --data "$DATA" --json > "$RUNS/report/nav_eval.json"
