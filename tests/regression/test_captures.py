"""The real captures through our decoders, compared with tests/data/refs/.

- ../shared/data/sonar3d15/ship_short.sonar: Water Linked Sonar 3D-15 capture from waterlinked/wlsonar
  (tests/data/ship_short.sonar at 250a186835277bc17ab80171080402359946e334), MIT licence,
  Copyright (c) 2026 Water Linked.
- ../shared/data/ardusub/small.tlog: ArduSub telemetry log from clydemcqueen/ardusub_log_tools
  (testing/small.tlog at 2b7c8b137e265b2fc3d75659390628ede9b5b6aa), MIT licence,
  Copyright (c) 2023-2025 Clyde McQueen.
"""

from __future__ import annotations

import json
from typing import Any

import pytest

from tests.regression import captures
from tests.regression.compare import REFS, Tolerance, check_against_ref, compare_streams

pytestmark = pytest.mark.skipif(not (captures.SONAR.exists() and captures.TLOG.exists()),
                                reason="the real captures under ../shared/data are not present")
TOL = Tolerance(abs=1e-9, rel=1e-9, ignore=set())  # pure float64 decoding: only rounding noise allowed


@pytest.fixture(scope="module")
def sonar() -> dict[str, list[Any]]:
    return captures.sonar_stream()


@pytest.fixture(scope="module")
def tlog() -> dict[str, list[Any]]:
    return captures.tlog_stream()


def test_sonar_capture_matches_reference(sonar: dict[str, list[Any]], update_refs: bool) -> None:
    assert len(sonar["sonar/range_image"]) == 6 and len(sonar["sonar/points"]) == 6
    assert check_against_ref("sonar_ship_short", sonar, TOL, update_refs) == []


def test_tlog_matches_reference(tlog: dict[str, list[Any]], update_refs: bool) -> None:
    assert len(tlog["vehicle/state"]) == 263  # one per autopilot heartbeat (README: 263)
    assert check_against_ref("tlog_small", tlog, TOL, update_refs) == []


def test_perturbed_reference_of_a_real_stream_fails(sonar: dict[str, list[Any]], tlog: dict[str, list[Any]]) -> None:
    ref = json.loads((REFS / "sonar_ship_short.json").read_text())
    ref["sonar/points"][3]["mean"][0] += 0.01  # a 1 cm shift of one cloud's centroid
    ref["sonar/range_image"][2]["pixels"]["sha256"] = "0" * 64  # one image's pixels differ
    plain = json.loads(json.dumps(sonar))
    errs = compare_streams(ref, plain, TOL)
    assert len(errs) == 2, errs
    assert errs[0].startswith("sonar/points[3].mean[0]: ") and "sonar/range_image[2].pixels.sha256" in errs[1]
    tref = json.loads((REFS / "tlog_small.json").read_text())
    del tref["vehicle/state"][100]  # a missing state: the count fails first
    tref["vehicle/events"][1]["event"] = "armed"
    errs = compare_streams(tref, json.loads(json.dumps(tlog)), TOL)
    assert errs[0] == "vehicle/events[1].event: 'text e2b5e5db604543deab373d50adc66fa2' != reference 'armed'"
    assert errs[1] == "vehicle/state: 263 messages != reference 262"
