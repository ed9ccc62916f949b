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


def test_per_field_rules_exact_and_thresholded_counts():
    from tests.regression.compare import LOCKSTEP

    def bev(stamp: str, above: int, mean: float) -> dict:
        return {"perception/bev": [{"stamp": stamp, "structure": {"above_half": above, "mean": mean}}]}

    def maps(fused: int, cells: int) -> dict:
        return {"mission/maps": [{"t": "5", "fused": fused, "obstacle_cells": cells}]}

    ref = bev("100", 1591, 0.25)
    assert compare_streams(ref, bev("100", 1594, 0.25005), LOCKSTEP) == []  # 3 cells, float noise: pass
    assert compare_streams(ref, bev("100", 1588, 0.25), LOCKSTEP) == []
    assert compare_streams(ref, bev("100", 1595, 0.25), LOCKSTEP) == [
        "perception/bev[0].structure.above_half: 1595 != reference 1591 (abs 3, rel 0)"]
    assert compare_streams(ref, bev("101", 1591, 0.25), LOCKSTEP) == [
        "perception/bev[0].stamp: '101' != reference '100'"]
    assert compare_streams(ref, bev("100", 1591, 0.2502), LOCKSTEP)  # beyond the float tolerance
    # fused is exact: off by one fails; obstacle cells: 3 cells or 0.2 % (of 5000: 10 cells)
    assert compare_streams(maps(191, 5000), maps(192, 5000), LOCKSTEP) == [
        "mission/maps[0].fused: 192 != reference 191 (exact)"]
    assert compare_streams(maps(191, 5000), maps(191, 5013), LOCKSTEP) == []
    assert compare_streams(maps(191, 5000), maps(191, 5014), LOCKSTEP)
    assert compare_streams(maps(191, 50), maps(191, 53), LOCKSTEP) == []
    assert compare_streams(maps(191, 50), maps(191, 54), LOCKSTEP)


def test_update_report_says_what_moved():
    from tests.regression.compare import update_report

    old = stream()
    new = {**stream(), "nav/pose": [{**p, "position": [1.0, 2.5, 3.0]} for p in stream()["nav/pose"]]}
    assert update_report("r", old, old) == ["r: unchanged"]
    lines = update_report("r", old, new)
    assert lines[0] == "r: 3 value(s) moved" and "  nav/pose.position: 3 moved, largest 0.5" in lines
    new["vehicle/state"] = []
    assert "  vehicle/state: 0 messages != reference 1" in update_report("r", old, new)
    assert update_report("r", None, new)[0].startswith("r: new reference")
