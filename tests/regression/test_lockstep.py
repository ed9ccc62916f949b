"""The simulator recording (tests/data/regression/sim_l1.mcap, made by make_recordings.py through the real
stack) replayed in lockstep through the perception core (the shipped aquabev_nav.onnx) and the mission's
map fusion and target tracker, compared with tests/data/refs/sim_l1_lockstep.json."""

from __future__ import annotations

from typing import Any

import pytest

from tests.regression import lockstep
from tests.regression.compare import LOCKSTEP, Tolerance, check_against_ref, compare_streams

RECORDING = lockstep.REPO / "tests" / "data" / "regression" / "sim_l1.mcap"
REF = "sim_l1_lockstep"
# Per-field rules (compare.LOCKSTEP_RULES): stamps, frame counts, track ids and decisions exact; float
# summaries within 1e-4; counts of thresholded cells within a few cells. test_other_machine.py shows they
# hold under the onnxruntime settings that move the floats the way another CPU does.
TOL = LOCKSTEP


@pytest.fixture(scope="module")
def out() -> dict[str, list[Any]]:
    return lockstep.run(RECORDING, lockstep.sim_mission_config())


def test_recording_has_the_stacks_inputs() -> None:
    from bus.mcap_read import recorded_profile
    from sim_shim.replay import known_topics

    counts = known_topics(str(RECORDING))
    assert counts["camera/image"] >= 150 and counts["nav/pose"] >= 200 and counts["sonar/points"] >= 10
    assert counts["vehicle/state"] >= 100 and counts["sim/truth"] >= 150
    prof = recorded_profile(RECORDING)
    assert prof is not None and prof["sim"]["world"] == "L-1"  # the recorder attached how it was made


def test_lockstep_matches_reference(out: dict[str, list[Any]], update_refs: bool) -> None:
    assert check_against_ref(REF, out, TOL, update_refs) == []


def test_stamps_follow_input_time(out: dict[str, list[Any]]) -> None:
    from bus import codec
    from perception.bev import stamp_of

    cams = [str(stamp_of(codec.decode(m.topic, m.data))) for m in lockstep.read(RECORDING) if m.topic == "camera/image"]
    assert [b["stamp"] for b in out["perception/bev"]] == cams
    last = out["mission/maps"][-1]
    assert last["fused"] > 100 and last["explored_m2"] > 20  # the vehicle moved and saw the world
    assert out["mission/targets"][-1]["chain"]  # targets were found


def test_lockstep_is_deterministic(out: dict[str, list[Any]]) -> None:
    again = lockstep.run(RECORDING, lockstep.sim_mission_config())
    assert compare_streams(out, again, Tolerance(abs=0, rel=0, ignore=set())) == []
