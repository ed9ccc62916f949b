#!/usr/bin/env bash
# The switch of the whole stack to the tilted camera and the aquabev-v2 models, in one go.
#
#   RUNS=/work/data/runs-v2/seed0 ARM=tgt scripts/switch_camera_tilt.sh
#
# RUNS    the training run of one seed (RUNS/ARM/model.{onnx,pt}, RUNS/base/model.{onnx,pt}); read only
# ARM     the arm that ships as aquabev_nav (tgt today: perception/models/MODEL_CARD.md)
# TILT    the camera's tilt (default 30): the simulator's camera at TILT must serve nav and base (CameraFit:
#         models trained at TILT, or level-contract models, tilt 0 + the virtual camera, rotated onto)
# DEPTH   the depth net's run (default RUNS/depth, else RUNS/../depth: depth.onnx or model.pt)
# DATA    the data set the models were trained on (default /work/data/aquabev-v2): its test frame
#         E-2/000154 replaces tests/data/perception/E-2_000154.{jpg,_labels.npz} when the set's camera tilt
#         is TILT (the perception tests' reference frame must be a frame of the camera); a rectified set
#         (e.g. /work/data/aquabev-v2-level) counts at its rectified_from_tilt_deg, and the raw frame of its
#         source set (DATA without -level) is copied, checked to rectify into DATA's bit for bit
# REPO    the working tree (default /work/main); PY its python (default REPO/.venv/bin/python)
# FROM    first step to run (default 1): rerun from a step after fixing what stopped it
#
# Steps (each timed, stopping at the first failure): 1 check the models, 2 copy them, 3 set the tilt in
# config/sim.toml, config/pool.toml and config/replay.toml (the recordings' camera), 4 the perception test
# frame, 5 its reference grid, 6 re-record tests/data/regression/sim_l1.mcap, 7 regenerate the lockstep refs,
# 8.. the affected tests.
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

check_models() {  # nav and base: the simulator's camera at TILT must serve them (perception/camera_fit.py)
  "$PY" - "$NAV_ONNX" "$BASE_ONNX" "$ARM" "$TILT" "$DEPTH_ONNX" <<'EOF'
import sys
import onnx
from aquabev import stack
from perception import camera_fit
from perception.bev import BevModel
from perception.camera_fit import CameraFit, Intrinsics
nav, base, arm, tilt, depth = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), sys.argv[5]
sim = stack.load("sim").sim
fx, fy, cx, cy = sim.intrinsics()
cam = Intrinsics(sim.camera_width, sim.camera_height, fx, fy, cx, cy)
for path, want in ((nav, arm), (base, "base")):
    info = BevModel(path, threads=1).info
    # an arm of the capacity sweep is named ARM-<candidate> (perception/training/capacity.py), e.g. tgt-w32_160x90
    assert info.arm == want or info.arm.startswith(want + "-"), f"{path}: arm {info.arm!r}, expected {want!r}"
    assert info.camera is not None, f"{path}: no aquabev.camera (intrinsics) in its metadata"
    CameraFit(cam, info.camera, tilt, info.tilt_deg)  # a level-contract model (tilt 0, virtual camera) passes
    how = "as trained" if info.tilt_deg == tilt else f"rotated onto its {info.camera.describe()}"
    print(f"{path}: arm {info.arm}, trained at {info.tilt_deg:g}°, served from tilt {tilt:g}° {how}")
props = {p.key: p.value for p in onnx.load(depth).metadata_props}
if camera_fit.TILT_KEY in props:  # the depth net reads raw frames: its tilt must be the camera's
    camera_fit.check_tilt(tilt, camera_fit.model_tilt_deg(props), f"depth net {depth}")
    print(f"{depth}: trained at {camera_fit.model_tilt_deg(props):g}°")
else:
    print(f"{depth}: no {camera_fit.TILT_KEY} in its metadata (not checked; it must be trained on DATA's raw frames)")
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

set_tilt() {  # the one `tilt_deg =` line of the [camera] table in each profile (replay: added if absent)
  "$PY" - "$TILT" config/sim.toml config/pool.toml config/replay.toml <<'EOF'
import re, sys, tomllib
tilt = float(sys.argv[1])
for name in sys.argv[2:]:
    text = open(name).read()
    if name.endswith("replay.toml") and "camera" not in tomllib.loads(text):  # before the first table
        first = re.search(r"(?m)^\[", text)
        at = first.start() if first else len(text)
        text = text[:at] + ("# The camera tilt of the recordings replayed (the simulator's): the model front ends rotate\n"
                            "# its frames onto the model's camera by it (scripts/switch_camera_tilt.sh).\n"
                            "[camera]\ntilt_deg = 0.0\n\n") + text[at:]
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
  "$PY" -m aquabev config check replay >/dev/null
}

test_frame() {  # the perception tests' frame, from the data set the models were trained on, if at TILT
  # A rectified set (`aquabev dataset rectify`: tilt_deg 0, rectified_from_tilt_deg) counts at the tilt it was
  # rectified from; the frame copied is then the raw camera frame of its source set (DATA without -level),
  # checked to rectify into DATA's frame bit for bit (the service rotates it into exactly that input).
  local out verb from labels
  out="$("$PY" - "$DATA" "$TILT" <<'EOF'
import json, sys
from pathlib import Path
import cv2
from perception import camera_fit
from perception.camera_fit import CameraFit
data, tilt = Path(sys.argv[1]), float(sys.argv[2])
cam = json.loads((data / "manifest.json").read_text())["camera"]
src = cam.get("rectified_from_tilt_deg")
set_tilt = float(cam.get("tilt_deg", 0.0) if src is None else src)
if abs(set_tilt - tilt) > 2:
    print(f"KEEP - - {data} is at tilt {set_tilt:g}, not {tilt:g}: tests/data/perception/E-2_000154 kept")
    sys.exit(0)
if src is None:
    print(f"COPY {data} {data} tilt {set_tilt:g}")
    sys.exit(0)
raw = Path(str(data).removesuffix("-level"))
if raw == data or not (raw / "manifest.json").is_file():
    sys.exit(f"{data} is rectified from tilt {src:g}; its raw set {raw} (the camera's frames) is not there")
rcam = camera_fit.from_mapping(json.loads((raw / "manifest.json").read_text())["camera"])
fit = CameraFit(rcam, camera_fit.from_mapping(cam), float(src), 0.0)
ok, buf = cv2.imencode(".jpg", fit.apply(cv2.imread(str(raw / "E-2/000154.jpg"))), [cv2.IMWRITE_JPEG_QUALITY, 95])
if not ok or buf.tobytes() != (data / "E-2/000154.jpg").read_bytes():
    sys.exit(f"{raw}/E-2/000154.jpg does not rectify into {data}/E-2/000154.jpg: not its source set")
print(f"COPY {raw} {data} tilt {src:g}, rectified into {data} bit for bit")
EOF
)" || return 1
  echo "$out"
  read -r verb from labels _ <<<"$out"
  [[ "$verb" == COPY ]] || return 0
  cp "$from/E-2/000154.jpg" tests/data/perception/E-2_000154.jpg
  cp "$labels/E-2/000154_labels.npz" tests/data/perception/E-2_000154_labels.npz
  echo "tests/data/perception/E-2_000154.{jpg,_labels.npz} from $from, $labels"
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
