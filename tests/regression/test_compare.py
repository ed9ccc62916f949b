"""The comparison itself: a perturbed reference must fail, ignored fields and tolerances must not."""

from tests.regression.compare import Tolerance, compare_streams


def stream():
    return {"nav/pose": [{"stamp_ns": 1, "position": [1.0, 2.0, 3.0], "valid": True}] * 3,
            "vehicle/state": [{"mode": "GUIDED", "depth_m": 1.5}]}


def test_identical_streams_pass():
    assert compare_streams(stream(), stream(), Tolerance()) == []


def test_perturbed_reference_fails():
    ref = stream()
    ref["nav/pose"] = [dict(p) for p in ref["nav/pose"]]
    ref["nav/pose"][1] = {**ref["nav/pose"][1], "position": [1.0, 2.001, 3.0]}
    errs = compare_streams(ref, stream(), Tolerance(abs=1e-4, rel=0))
    assert errs == ["nav/pose[1].position[1]: 2.0 != reference 2.001 (abs 0.0001, rel 0)"]


def test_counts_first_then_fields():
    out = stream()
    out["nav/pose"] = out["nav/pose"][:2]
    out["vehicle/state"] = [{"mode": "MANUAL", "depth_m": 1.5}]
    errs = compare_streams(stream(), out, Tolerance())
    assert errs[0] == "nav/pose: 2 messages != reference 3"
    assert "vehicle/state[0].mode: 'MANUAL' != reference 'GUIDED'" in errs


def test_ignore_list_and_tolerance():
    out = stream()
    out["nav/pose"] = [{**p, "stamp_ns": 99, "position": [1.0 + 1e-9, 2.0, 3.0]} for p in out["nav/pose"]]
    assert compare_streams(stream(), out, Tolerance(abs=1e-6)) == []
    assert compare_streams(stream(), out, Tolerance(abs=0, rel=0, ignore=set()))
