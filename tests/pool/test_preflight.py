"""The preflight core: a checklist from observations; the shipped pool profile's limits pass it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import msgspec
import pytest

from aquabev import stack as profile_mod
from aquabev.commands.mission import written_limits
from aquabev.preflight import Observations, PreflightConfig, evaluate, inside_polygon
from bus import topics

CFG = PreflightConfig()
OCTAGON = [(1.4, 0.0), (0.99, 0.99), (0.0, 1.4), (-0.99, 0.99), (-1.4, 0.0), (-0.99, -0.99), (0.0, -1.4), (0.99, -0.99)]


def good() -> Observations:
    cat = {t: topics.CATALOG[t].rate_hz for t in CFG.topics}
    rates = {t: (hz or 5.0) for t, hz in cat.items()}
    return Observations(
        window_s=3.0,
        rates_hz=rates,
        catalog_hz=cat,
        link_up=True,
        heartbeat_age_s=0.4,
        pose_valid=True,
        pose_position=(0.1, -0.2),
        geofence=list(OCTAGON),
        depth_band=(0.2, 1.1),
        mission_depth_m=0.6,
        mission_area=(-0.95, -0.95, 0.95, 0.95),
        vehicle_alive=True,
        hold_declared=True,
        mission_status={"state": "IDLE"},
    )


def test_everything_present_passes() -> None:
    cl = evaluate(good(), CFG)
    assert cl.ok, cl.to_dict()
    assert cl.failed == []
    names = [c.name for c in cl.checks]
    for t in CFG.topics:
        assert t in names
    assert {"vehicle link", "pose valid", "geofence", "depth band", "abort: vehicle hold", "abort: mission"} <= set(
        names
    )


def test_silent_sonar_refuses() -> None:
    obs = good()
    obs.rates_hz["sonar/points"] = 0.0
    cl = evaluate(obs, CFG)
    assert not cl.ok
    assert cl.failed == ["sonar/points"]
    c = next(c for c in cl.checks if c.name == "sonar/points")
    assert "silent" in c.measured and "2.5" in c.expected  # half the catalog's 5 Hz


def test_slow_camera_refuses_but_half_rate_passes() -> None:
    obs = good()
    obs.rates_hz["camera/image"] = 4.0  # catalog 10 Hz, half is 5
    assert evaluate(obs, CFG).failed == ["camera/image"]
    obs.rates_hz["camera/image"] = 5.0
    assert evaluate(obs, CFG).ok


def test_event_topic_needs_the_event_minimum() -> None:
    obs = good()
    obs.rates_hz["perception/bev"] = 0.5
    assert evaluate(obs, CFG).failed == ["perception/bev"]


def test_missing_geofence_refuses() -> None:
    cl = evaluate(replace(good(), geofence=None), CFG)
    assert not cl.ok
    assert "geofence" in cl.failed
    assert next(c for c in cl.checks if c.name == "geofence").measured == "not set in the profile"


def test_missing_depth_band_refuses() -> None:
    assert "depth band" in evaluate(replace(good(), depth_band=None), CFG).failed


def test_geofence_past_the_wall_refuses() -> None:
    big = [(2.0 * n / 1.4, 2.0 * e / 1.4) for n, e in OCTAGON]  # 2 m out: past the 1.83 m wall
    assert evaluate(replace(good(), geofence=big), CFG).failed == ["geofence"]


def test_geofence_not_around_the_origin_refuses() -> None:
    off = [(0.3, 0.3), (0.3, 0.9), (0.9, 0.9), (0.9, 0.3)]
    cl = evaluate(replace(good(), geofence=off, mission_area=(0.4, 0.4, 0.8, 0.8), pose_position=(0.5, 0.5)), CFG)
    assert cl.failed == ["geofence"]


def test_depth_band_below_the_floor_refuses() -> None:
    assert evaluate(replace(good(), depth_band=(0.2, 2.5)), CFG).failed == ["depth band"]


def test_mission_depth_outside_the_band_refuses() -> None:
    assert evaluate(replace(good(), mission_depth_m=1.3), CFG).failed == ["mission depth"]


def test_mission_area_outside_the_fence_refuses() -> None:
    assert evaluate(replace(good(), mission_area=(-1.6, -1.6, 1.6, 1.6)), CFG).failed == ["mission area"]


def test_link_pose_and_start_position() -> None:
    assert evaluate(replace(good(), link_up=False), CFG).failed == ["vehicle link"]
    assert evaluate(replace(good(), link_up=None), CFG).failed == ["vehicle link"]
    # without a DVL, an invalid pose is no position source either (tests/pool/test_position_source.py)
    no_fix = ["position source", "pose valid"]
    assert evaluate(replace(good(), pose_valid=False, pose_reason="no depth"), CFG).failed == no_fix
    assert evaluate(replace(good(), pose_valid=None), CFG).failed == no_fix
    assert evaluate(replace(good(), pose_position=(1.5, 0.0)), CFG).failed == ["start inside geofence"]


def test_abort_path() -> None:
    assert evaluate(replace(good(), hold_declared=False), CFG).failed == ["abort: vehicle hold"]
    assert evaluate(replace(good(), vehicle_alive=False), CFG).failed == ["abort: vehicle hold"]
    assert evaluate(replace(good(), mission_status=None), CFG).failed == ["abort: mission"]
    assert evaluate(replace(good(), mission_status={"error": "x"}), CFG).failed == ["abort: mission"]
    assert evaluate(replace(good(), mission_status={"state": "EXPLORING"}), CFG).failed == ["abort: mission"]
    assert evaluate(replace(good(), mission_status={"state": "DONE"}), CFG).ok


def test_inside_polygon() -> None:
    assert inside_polygon((0.0, 0.0), OCTAGON)
    assert inside_polygon((1.4, 0.0), OCTAGON)  # a vertex
    assert not inside_polygon((1.3, 1.0), OCTAGON)


def test_shipped_pool_profile_limits_pass() -> None:
    path = profile_mod.resolve("pool")
    prof = profile_mod.load(path)
    limits = written_limits(path)
    assert prof.preflight is not None and prof.mission is not None
    obs = replace(
        good(),
        geofence=limits["geofence"],
        depth_band=limits["depth_band"],
        mission_depth_m=prof.mission.depth_m,
        mission_area=tuple(prof.mission.verifier.geofence),
    )
    cl = evaluate(obs, prof.preflight)
    assert cl.ok, cl.to_dict()


def test_written_limits_ignore_defaults(tmp_path: Path) -> None:
    p = tmp_path / "p.toml"
    p.write_text("[vehicle]\nconnection = 'udpin:0.0.0.0:14550'\n[vehicle.safety]\nmax_speed_h_m_s = 0.2\n")
    assert written_limits(p) == {"geofence": None, "depth_band": None}
    p.write_text("[vehicle.safety]\ngeofence_box = [-1.0, 1.0, -1.0, 1.0]\ndepth_min_m = 0.1\ndepth_max_m = 1.0\n")
    lim = written_limits(p)
    assert lim["depth_band"] == (0.1, 1.0) and len(lim["geofence"]) == 4


def test_bad_preflight_table_names_the_key() -> None:
    with pytest.raises(profile_mod.ProfileError, match=r"preflight.min_rate_fraction"):
        profile_mod.parse({"preflight": {"min_rate_fraction": 2.0}}, "x.toml")
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"pool_diameter_m": -1.0}, PreflightConfig)
