"""Coverage that means seen (sim_shim/coverage.py): a target cluster is covered once COVERED_SHARE of its bed's top
area has appeared in unoccluded camera pixels within the BEV's range, accumulated over frames.

Each case is one the old rule (covered once the cluster's centre point was in the image, within 6.4 m and
unoccluded, in one frame) gets wrong: the tests check that the centre point is in view and unoccluded in the
frames that must not cover (`centre_seen`), so under the old rule they would have covered."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_shim.config import SimConfig
from sim_shim.coverage import sample_tops
from sim_shim.mujoco_gl import mujoco
from sim_shim.simulator import Simulator
from sim_shim.vehicle_mujoco import ned_to_mj
from sim_shim.worlds.model import Target

ALTITUDE_M = 1.4  # above the seabed under the camera


def top_of(t: Target) -> float:
    return t.parts[0].top_depth()  # the bed's top, where the old rule aimed


def place(sim: Simulator, t: Target, approach: float, dist_m: float, off_rad: float = 0.0,
          altitude_m: float = ALTITUDE_M) -> None:
    """The camera dist_m horizontally from t's centre, along world heading `approach` (camera → target), the
    centre off_rad right of the optical axis, altitude_m above the seabed under the camera."""
    cn = t.position[0] - dist_m * math.cos(approach)
    ce = t.position[1] - dist_m * math.sin(approach)
    yaw = approach - off_rad
    d = float(sim.world.seabed.depth_at(cn, ce)) - altitude_m
    sim.set_pose((cn, ce, d), yaw)
    pos, _r = sim.camera_pose()  # the camera sits ahead of the body origin: move the body so the camera is there
    sim.set_pose((2 * cn - pos[0], 2 * ce - pos[1], d), yaw)
    pos, _r = sim.camera_pose()
    assert math.hypot(pos[0] - cn, pos[1] - ce) < 1e-6


def pixel_of(sim: Simulator, p: np.ndarray) -> tuple[float, float]:
    pos, r = sim.camera_pose()
    fx, fy, cx, cy = sim.config.intrinsics()
    o = r.T @ (p - pos)
    return o[0] / o[2] * fx + cx, o[1] / o[2] * fy + cy


def place_centre_at_pixel(sim: Simulator, t: Target, approach: float, u: float, v: float) -> None:
    """Place the camera (level, ALTITUDE_M above the seabed) so t's centre, at its bed top, images at (u, v)."""
    fx, fy, cx, cy = sim.config.intrinsics()
    off = math.atan((u - cx) / fx)
    dist = 4.0
    for _ in range(6):  # the camera's depth follows the seabed under it, which moves with the distance
        place(sim, t, approach, dist, off)
        pos, _r = sim.camera_pose()
        fwd = fy * (top_of(t) - pos[2]) / (v - cy)  # forward distance that puts the centre on row v
        dist = fwd / math.cos(off)
    place(sim, t, approach, dist, off)
    pu, pv = pixel_of(sim, np.array([*t.position, top_of(t)]))
    assert abs(pu - u) < 0.5 and abs(pv - v) < 0.5


def centre_seen(sim: Simulator, t: Target) -> bool:
    """The old rule's test for this frame: centre in the image, within 6.4 m, its one ray unoccluded."""
    p = np.array([*t.position, top_of(t)])
    pos, _r = sim.camera_pose()
    u, v = pixel_of(sim, p)
    w, h = sim.config.camera_width, sim.config.camera_height
    if not (0 <= u < w and 0 <= v < h) or math.hypot(*(p - pos)[:2]) > 6.4:
        return False
    rel = p - pos
    dist = float(np.linalg.norm(rel))
    gid = np.zeros(1, np.int32)
    hit = mujoco.mj_ray(sim.model, sim.data, ned_to_mj(pos), ned_to_mj(rel / dist), None, 1, sim.vehicle.body, gid)
    return bool(hit < 0 or hit >= dist - 0.05)


def share(sim: Simulator, t: Target) -> float:
    return sim.coverage_share[t.id]


@pytest.fixture(scope="module")
def l1() -> Simulator:
    return Simulator(SimConfig(world="L-1"), render=False)


def fresh(sim: Simulator) -> Simulator:
    """The same simulator with coverage from scratch (as constructed)."""
    sim.reset_coverage()
    assert not sim.covered and not sim.ever_in_view and not any(sim.coverage_share.values())
    return sim


def test_top_samples_stand_for_the_bed_area(l1: Simulator) -> None:
    for t in l1.world.targets:
        pts, w = sample_tops(l1.world, t)
        assert abs(w.sum() - math.pi * t.radius_m**2) < 0.06 * math.pi * t.radius_m**2
        assert np.all(pts[:, 2] <= top_of(t) + 1e-9)  # the highest top: the bed, or a shell on it
        assert np.all(np.hypot(pts[:, 0] - t.position[0], pts[:, 1] - t.position[1]) <= t.radius_m + 0.1)


def test_a_bed_at_the_image_corner_is_not_covered_a_full_view_covers_it(l1: Simulator) -> None:
    """(1) The centre just inside the image's bottom-left corner: ≈40 % of the bed in view; not covered although the
    centre was seen. Then a frame from 4 m, 1.4 m above the seabed, sees the whole bed and covers it."""
    sim = fresh(l1)
    t = sim.world.targets[4]  # clear of structures all round
    place_centre_at_pixel(sim, t, 0.3, 1.5, sim.config.camera_height - 1.5)
    assert centre_seen(sim, t)
    sim.update_coverage()
    assert t.id in sim.ever_in_view
    assert 0.2 < share(sim, t) < 0.45 and t.id not in sim.covered
    place(sim, t, 0.3, 4.0)
    sim.update_coverage()
    assert share(sim, t) > 0.95 and t.id in sim.covered
    assert sim.truth().targets[t.id].covered and sim.truth().targets[t.id].seen_share > 0.95


def test_a_bed_beyond_the_bev_range_is_not_covered(l1: Simulator) -> None:
    """(1) The centre in the image, 6.1 m away (inside the old rule's 6.4 m), but 3.45 m to the left: the BEV
    reaches 3.2 m to each side, so only a sliver of the bed lies in its range."""
    sim = fresh(l1)
    t = sim.world.targets[4]
    fwd, left = 5.0, 3.45  # hypot 6.07 m
    place(sim, t, 0.3 - math.atan2(left, fwd), math.hypot(fwd, left), -math.atan2(left, fwd))
    assert centre_seen(sim, t)
    sim.update_coverage()
    assert 0.0 < share(sim, t) < 0.3 and t.id not in sim.covered and t.id in sim.ever_in_view


def test_a_bed_behind_coral_is_not_covered() -> None:
    """(2) S-1's cluster 0 seen from the south-west past a coral head (struct 2): its whole bed lies in the image
    and the BEV, its centre ray passes between the branches, but most of the bed is hidden. Seen from the far
    side at the same distance, it is covered."""
    sim = Simulator(SimConfig(world="S-1"), render=False)
    t = sim.world.targets[0]
    coral = sim.world.structures[2]
    a = math.pi / 3
    place(sim, t, a, 4.0)
    pos, _r = sim.camera_pose()
    # the coral lies between the camera and the bed
    for p in coral.parts:
        along = (p.center[0] - pos[0]) * math.cos(a) + (p.center[1] - pos[1]) * math.sin(a)
        across = -(p.center[0] - pos[0]) * math.sin(a) + (p.center[1] - pos[1]) * math.cos(a)
        assert 1.0 < along < 3.0 and abs(across) < 0.6
    assert centre_seen(sim, t)
    sim.update_coverage()
    assert 0.0 < share(sim, t) < 0.4 and t.id not in sim.covered and t.id in sim.ever_in_view
    place(sim, t, a + math.pi, 4.0)
    sim.update_coverage()
    assert share(sim, t) > 0.95 and t.id in sim.covered


def test_two_partial_views_add_up(l1: Simulator) -> None:
    """(3) Two frames with the centre at the bottom-left image corner, from opposite sides: each sees ≈40 % of the
    bed (not covered after the first), different thirds; together more than half (covered)."""
    sim = fresh(l1)
    t = sim.world.targets[4]
    h = sim.config.camera_height
    place_centre_at_pixel(sim, t, 0.3, 1.5, h - 1.5)
    assert centre_seen(sim, t)
    sim.update_coverage()
    first = share(sim, t)
    assert 0.3 <= first <= 0.45 and t.id not in sim.covered
    sim.update_coverage()  # the same view again adds nothing
    assert share(sim, t) == first
    alone = fresh(Simulator(SimConfig(world="L-1"), render=False))
    place_centre_at_pixel(alone, t, 0.3 + math.pi, 1.5, h - 1.5)
    alone.update_coverage()
    second = share(alone, t)
    assert 0.3 <= second <= 0.45 and t.id not in alone.covered
    place_centre_at_pixel(sim, t, 0.3 + math.pi, 1.5, h - 1.5)
    sim.update_coverage()
    assert share(sim, t) == pytest.approx(first + second, abs=0.03)  # hardly any overlap: the union adds up
    assert t.id in sim.covered
