#!/usr/bin/env bash
# The switch of the whole stack to the tilted camera and the aquabev-v2 models, in one go.
#
#   RUNS=/work/data/runs-v2/seed0 ARM=tgt scripts/switch_camera_tilt.sh
#
# RUNS    the training run of one seed (RUNS/ARM/model.{onnx,pt}, RUNS/base/model.{onnx,pt}); read only
# ARM     the arm that ships as aquabev_nav (tgt today: perception/models/MODEL_CARD.md)
# TILT    the camera tilt the models were trained at (default 30); checked against the models' metadata
# DEPTH   the depth net's run (default RUNS/depth, else RUNS/../depth: depth.onnx or model.pt)
# DATA    the data set the models were trained on (default /work/data/aquabev-v2): its test frame
#         E-2/000154 replaces tests/data/perception/E-2_000154.{jpg,_labels.npz} when the set's camera tilt
#         is TILT (the perception tests' reference frame must be a frame of the model's camera)
# REPO    the working tree (default /work/main); PY its python (default REPO/.venv/bin/python)
# FROM    first step to run (default 1): rerun from a step after fixing what stopped it
#
# Steps (each timed, stopping at the first failure): 1 check the models, 2 copy them, 3 set the tilt in
# config/sim.toml and config/pool.toml, 4 the perception test frame, 5 its reference grid, 6 re-record
# tests/data/regression/sim_l1.mcap, 7 regenerate the lockstep refs, 8.. the affected tests.
# Nothing is written under RUNS, DEPTH or DATA (exports go to a temporary folder). Nothing is committed.
set -euo pipefail

: "${RUNS:?RUNS: the training run, e.g. /work/data/runs-v2/seed0}"
: "${ARM:?ARM: the arm to ship, e.g. tgt}"
TILT="${TILT:-30}"
DATA="${DATA:-/work/data/aquabev-v2}"
REPO="${REPO:-$(cd "$(dirname "$0")/.." && pwd)}"
PY="${PY:-$REPO/.venv/bin/python}"
FROM="${FROM:-1}"
if [[ -z "${DEPTH:-}" ]]; then
  if [[ -d "$RUNS/depth" ]]; then DEPTH="$RUNS/depth"; else DEPTH="$(dirname "$RUNS")/depth"; fi
fi
NICE=(nice -n 10)
LOG="${LOG:-/tmp/switch-$(date +%Y%m%d-%H%M%S).log}"
WORK="$(mktemp -d /tmp/switch-export.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
cd "$REPO"
export PYTHONPATH="$REPO"

die() { echo "switch: $*" | tee -a "$LOG" >&2; exit 2; }
step_no=0
step() {  # step NAME CMD...: run, time, log; stop at the first failure
  local name="$1"; shift
  step_no=$((step_no + 1))
  if (( step_no < FROM )); then echo "step $step_no $name: skipped (FROM=$FROM)" | tee -a "$LOG"; return; fi
  local t0=$SECONDS
  echo "=== step $step_no $name: $*" | tee -a "$LOG"
  if "$@" >>"$LOG" 2>&1; then
    echo "step $step_no $name: ok, $((SECONDS - t0)) s" | tee -a "$LOG"
  else
    local rc=$?
    echo "step $step_no $name: FAILED (exit $rc) after $((SECONDS - t0)) s; the log: $LOG" | tee -a "$LOG" >&2
    tail -n 30 "$LOG" >&2
    echo "fix it, then rerun from here: FROM=$step_no RUNS=$RUNS ARM=$ARM TILT=$TILT DEPTH=$DEPTH DATA=$DATA" \
      "REPO=$REPO $0" >&2
    exit "$rc"
  fi
}

onnx_of() {  # onnx_of DIR NAME.onnx: DIR/NAME.onnx, else export DIR/model.pt into the temporary folder
  local dir="$1" name="$2"
  if [[ -f "$dir/$name" ]]; then echo "$dir/$name"; return; fi
  [[ -f "$dir/model.pt" ]] || die "$dir: neither $name nor model.pt"
  local out="$WORK/$(basename "$dir")-$name"
  "${NICE[@]}" "$PY" -m aquabev export "$dir/model.pt" "$out" >>"$LOG" 2>&1 || die "export of $dir/model.pt failed ($LOG)"
  echo "$out"
}

[[ -d "$RUNS/$ARM" ]] || die "$RUNS/$ARM: no such run"
[[ -d "$RUNS/base" ]] || die "$RUNS/base: no such run"
[[ -f "$RUNS/$ARM/model.pt" ]] || die "$RUNS/$ARM/model.pt: missing (aquabev_nav.pt ships beside the ONNX)"
NAV_ONNX="$(onnx_of "$RUNS/$ARM" model.onnx)"
BASE_ONNX="$(onnx_of "$RUNS/base" model.onnx)"
DEPTH_ONNX="$(onnx_of "$DEPTH" depth.onnx)"
echo "switch: nav $NAV_ONNX, base $BASE_ONNX, depth $DEPTH_ONNX, tilt $TILT, log $LOG" | tee -a "$LOG"

check_models() {
  "$PY" - "$NAV_ONNX" "$BASE_ONNX" "$ARM" "$TILT" <<'EOF'
import sys
import onnx
from perception import camera_fit
from perception.bev import BevModel
nav, base, arm, tilt = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
for path, want in ((nav, arm), (base, "base")):
    got = BevModel(path, threads=1).info.arm
    assert got == want, f"{path}: arm {got!r}, expected {want!r}"
    t = camera_fit.model_tilt_deg({p.key: p.value for p in onnx.load(path).metadata_props})
    camera_fit.check_tilt(tilt, t, f"model {path}")
    print(f"{path}: arm {got}, trained at {t:g}°")
EOF
}

copy_models() {
  local m="$REPO/perception/models"
  cp "$NAV_ONNX" "$m/aquabev_nav.onnx"
  cp "$RUNS/$ARM/model.pt" "$m/aquabev_nav.pt"
  cp "$BASE_ONNX" "$m/aquabev_base.onnx"
  cp "$DEPTH_ONNX" "$m/depth_net.onnx"
  sha256sum "$m"/aquabev_nav.onnx "$m"/aquabev_nav.pt "$m"/aquabev_base.onnx "$m"/depth_net.onnx
}

set_tilt() {  # the one `tilt_deg =` line of the [camera] table in each profile
  "$PY" - "$TILT" config/sim.toml config/pool.toml <<'EOF'
import re, sys, tomllib
tilt = float(sys.argv[1])
for name in sys.argv[2:]:
    text = open(name).read()
    m = re.search(r"(?ms)^\[camera\]\n(?:[^\[\n][^\n]*\n|\n)*?(tilt_deg = [^\n#]*)", text)
    assert m, f"{name}: no tilt_deg line in [camera]"
    value = m.group(1).rstrip()  # keep whatever comment followed the value
    new = text[: m.start(1)] + f"tilt_deg = {tilt:.1f}" + m.group(1)[len(value):] + text[m.end(1):]
    assert tomllib.loads(new)["camera"]["tilt_deg"] == tilt, name
    open(name, "w").write(new)
    print(f"{name}: [camera] {m.group(1).strip()} -> tilt_deg = {tilt:.1f}")
EOF
  "$PY" -m aquabev config check sim >/dev/null
  "$PY" -m aquabev config check pool >/dev/null
}

test_frame() {  # the perception tests' frame, from the data set the models were trained on, if at TILT
  local set_tilt
  set_tilt="$("$PY" -c 'import json,sys; print(json.load(open(sys.argv[1]))["camera"].get("tilt_deg", 0.0))' \
    "$DATA/manifest.json")"
  if ! "$PY" -c 'import sys; sys.exit(abs(float(sys.argv[1]) - float(sys.argv[2])) > 2)' "$set_tilt" "$TILT"; then
    echo "$DATA is at tilt $set_tilt, not $TILT: tests/data/perception/E-2_000154 kept"
    return 0
  fi
  cp "$DATA/E-2/000154.jpg" tests/data/perception/E-2_000154.jpg
  cp "$DATA/E-2/000154_labels.npz" tests/data/perception/E-2_000154_labels.npz
  echo "tests/data/perception/E-2_000154.{jpg,_labels.npz} from $DATA (tilt $set_tilt)"
}

PT=("${NICE[@]}" "$PY" -m pytest -x -q -p no:cacheprovider)
step "check the models (arm, tilt)" check_models
step "copy the models" copy_models
step "set [camera].tilt_deg = $TILT (sim, pool)" set_tilt
step "the perception test frame" test_frame
step "its reference grid" env AQUABEV_UPDATE_REFS=1 "${PT[@]}" \
  "tests/perception/test_service.py::test_service_turns_a_recorded_frame_into_the_reference_grid"
step "re-record sim_l1.mcap" "${NICE[@]}" "$PY" -m tests.regression.make_recordings
# no -x here: every reference is regenerated even when a test after it fails (the step still fails)
step "regenerate the refs" "${NICE[@]}" "$PY" -m pytest -q -p no:cacheprovider tests/regression --update-refs
# the affected tests, cheapest first
step "tf mount, tilt contract" "${PT[@]}" tests/foundation/test_foxglove.py tests/perception/test_camera_tilt_contract.py
step "perception" "${PT[@]}" tests/perception/test_bev.py tests/perception/test_depth_frontend.py \
  tests/perception/test_camera_fit.py tests/perception/test_service.py
step "fuzz seeds (perception)" "${PT[@]}" tests/fuzz/test_perception_fuzz.py
step "regression suite" "${PT[@]}" tests/regression
step "camera tilt in the simulator" "${PT[@]}" tests/sim/test_camera_tilt.py tests/sim/test_camera_geometry.py
step "dry-run front ends, closed loop" "${PT[@]}" tests/dryrun/test_truth_frontend.py \
  "tests/dryrun/test_closed_loop.py::test_the_same_run_twice_gives_the_same_trajectory_and_metrics"
step "pool rehearsal" "${PT[@]}" tests/pool/test_pool_rehearsal.py
echo "switch: done. Review git diff (config/, perception/models/, tests/data/), update MODEL_CARD.md and" \
  "docs/mission.md's 'Camera tilt: the contract', then commit. The log: $LOG" | tee -a "$LOG"
