"""The lockstep reference holds on another machine, shown without one: the replay runs under onnxruntime
settings that move the float results the way another CPU model, thread count or library build does, and
under an emulated CPU whose every logit differs by up to 1e-4 relative (about 100× what the settings move;
docs/regression.md). The reference comparison passes for all of them, and a deliberately perturbed
reference still fails, with exactly the perturbed fields reported."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from typing import Any

import numpy as np
import onnxruntime as ort
import pytest

from perception.bev import BevCore, BevModel
from tests.regression import lockstep
from tests.regression.compare import BEV_COUNT_CELLS, LOCKSTEP, REFS, Tolerance, compare_streams

RECORDING = lockstep.REPO / "tests" / "data" / "regression" / "sim_l1.mcap"
REF = REFS / "sim_l1_lockstep.json"
NOISE_REL = 1e-4


def _opts(level: Any = None, denormal_as_zero: bool = False, mode: Any = None) -> Callable[[Any], None]:
    def configure(o: Any) -> None:
        if level is not None:
            o.graph_optimization_level = level
        if denormal_as_zero:
            o.add_session_config_entry("session.set_denormal_as_zero", "1")
        if mode is not None:
            o.execution_mode = mode

    return configure


class NoisyModel(BevModel):
    """An emulated other CPU: every logit scaled by (1 + u), u uniform in ±NOISE_REL, seeded."""

    def __init__(self, *a: Any, **k: Any):
        super().__init__(*a, **k)
        self.rng = np.random.default_rng(20261215)

    def logits(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        out = super().logits(rgb)
        return {f: (v * (1 + NOISE_REL * self.rng.uniform(-1, 1, v.shape))).astype(v.dtype) for f, v in out.items()}


VARIANTS: dict[str, tuple[type[BevModel], int, Callable[[Any], None] | None]] = {
    "threads-2": (BevModel, 2, None),
    "optimisation-disabled": (BevModel, 1, _opts(ort.GraphOptimizationLevel.ORT_DISABLE_ALL)),
    "basic-denormal-zero-parallel": (
        BevModel, 2, _opts(ort.GraphOptimizationLevel.ORT_ENABLE_BASIC, True, ort.ExecutionMode.ORT_PARALLEL)),
    "emulated-cpu-noise-1e-4": (NoisyModel, 1, None),
}


def _run(cls: type[BevModel], threads: int, configure: Callable[[Any], None] | None) -> dict[str, list[Any]]:
    p = lockstep.Perception(threads=threads)
    p.core = BevCore(cls(lockstep.MODEL, threads=threads, configure=configure),
                     camera_tilt_deg=lockstep.camera_tilt(RECORDING))
    return json.loads(json.dumps(lockstep.run(RECORDING, lockstep.sim_mission_config(), p)))


@pytest.fixture(scope="module")
def outputs() -> dict[str, dict[str, list[Any]]]:
    runs = {name: _run(*v) for name, v in VARIANTS.items()}
    runs["default"] = _run(BevModel, 1, None)
    return runs


@pytest.fixture(scope="module")
def ref() -> dict[str, list[Any]]:
    return json.loads(REF.read_text())


@pytest.mark.parametrize("variant", [*VARIANTS, "default"])
def test_reference_holds_under(variant: str, outputs: dict[str, Any], ref: dict[str, list[Any]]) -> None:
    assert compare_streams(ref, outputs[variant], LOCKSTEP) == []


def test_the_variants_really_move_the_floats(outputs: dict[str, Any]) -> None:
    exact = Tolerance(abs=0, rel=0, ignore=set())
    moved = {n: len(compare_streams(outputs["default"], outputs[n], exact)) for n in VARIANTS}
    # the emulated CPU always moves them; whether onnxruntime's own settings change the last bits depends on
    # the CPU's kernels (on the machine that wrote this, optimisation off moved 892 values), so not asserted
    assert moved["emulated-cpu-noise-1e-4"] > 100, moved


def test_perturbed_reference_fails_with_exactly_the_perturbed_fields(
    outputs: dict[str, Any], ref: dict[str, list[Any]]
) -> None:
    bad = copy.deepcopy(ref)
    bad["perception/bev"][10]["stamp"] = str(int(bad["perception/bev"][10]["stamp"]) + 1)
    bad["perception/bev"][20]["structure"]["above_half"] += BEV_COUNT_CELLS + 1
    bad["perception/bev"][30]["target"]["blocks"][4][4] += 3e-4
    bad["mission/maps"][-1]["fused"] += 1
    bad["mission/maps"][-1]["obstacle_cells"] += 10
    bad["mission/targets"][-1]["chain"][0]["id"] += 7
    errs = compare_streams(bad, outputs["emulated-cpu-noise-1e-4"], LOCKSTEP)
    last_map, last_tgt = len(bad["mission/maps"]) - 1, len(bad["mission/targets"]) - 1  # a re-recording's length
    assert [e.split(":")[0] for e in errs] == [
        f"mission/maps[{last_map}].fused",
        f"mission/maps[{last_map}].obstacle_cells",
        f"mission/targets[{last_tgt}].chain[0].id",
        "perception/bev[10].stamp",
        "perception/bev[20].structure.above_half",
        "perception/bev[30].target.blocks[4][4]",
    ], errs
