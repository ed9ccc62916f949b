"""The two label sets (renders vs world geometry with visibility ray casting) agree on a short trajectory."""

from __future__ import annotations

import numpy as np

from sim_shim import trajectories, truth
from sim_shim.config import SimConfig
from sim_shim.simulator import Simulator

# The issue asks for > 0.95 on every field: on this trajectory structure 0.955, target 0.972, observability 0.988
# (docs/sim.md "Label agreement").
FLOORS = {"observability": 0.95, "target": 0.95, "structure": 0.95}


def test_label_agreement_on_a_short_trajectory() -> None:
    pairs = []
    for world in ("K-1", "L-2"):
        cfg = SimConfig(world=world)
        sim = Simulator(cfg)
        fx, fy, cx, cy = cfg.intrinsics()
        labeler = truth.GeometryLabeler(sim.world, sim.model)
        try:
            for n, e, d, yaw in trajectories.structure_following(sim.world, 8, np.random.default_rng(3)):
                sim.set_pose((n, e, d), yaw)
                depth, seg, (lfx, lfy, lcx, lcy) = sim.label_renders()  # 2× supersampled, for labels only
                pos, r = sim.camera_pose()
                pairs.append((truth.labels_from_renders(depth, seg, lfx, lfy, lcx, lcy, pos, r),
                              labeler.labels(sim.data, pos, r, fx, fy, cfg.camera_width, cfg.camera_height)))
        finally:
            sim.close()
    assert len(pairs) >= 12
    assert sum(p[0]["structure"].sum() for p in pairs) > 100  # the trajectory does see structures and targets
    assert sum(p[0]["target"].sum() for p in pairs) > 50
    agree = truth.agreement(pairs)
    for field, value in agree.items():
        assert value > FLOORS[field], (field, agree)


def test_area_threshold_is_one_rule_for_both() -> None:
    """A cell is labelled when the visible area of its field exceeds MIN_AREA_M2, whichever method measured it."""
    a = {f: np.zeros((4, 4)) for f in ("structure", "target", "observability")}
    a["target"][1, 1] = truth.MIN_AREA_M2 * 0.99  # a sliver: below the rule
    a["target"][2, 2] = truth.MIN_AREA_M2 * 1.01
    lab = truth.threshold(a)
    assert lab["target"][2, 2] == 1 and lab["target"][1, 1] == 0 and lab["target"].sum() == 1
    assert truth.threshold(a, 0.0)["target"].sum() == 2


def test_render_areas_count_every_pixel_once_up_to_the_image_edge() -> None:
    """A wall 2 m ahead, facing the camera: every pixel's apparent area (z/f)²·cos θ is counted once, the
    samples reach the footprint of the image's edge pixels and no further, and each class keeps its half."""
    from bus.bev_grid import DEFAULT_GRID

    w, h, f = 64, 48, 40.0
    depth = np.full((h, w), 2.0, np.float32)
    seg = np.ones((h, w), np.uint8)
    seg[:, 32:] = 3  # right half a target
    r = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # optical z → north, x → east, y → down
    areas = truth.render_areas(depth, seg, f, f, w / 2, h / 2, np.zeros(3), r, DEFAULT_GRID)
    uu, vv = np.meshgrid(np.arange(w) + 0.5 - w / 2, np.arange(h) + 0.5 - h / 2)
    cos = 1 / np.sqrt(1 + (uu / f) ** 2 + (vv / f) ** 2)
    expect = float((4 / f**2 * cos).sum())
    assert abs(float(areas["observability"].sum()) - expect) < 1e-6 * expect
    assert abs(float(areas["target"].sum()) - float((4 / f**2 * cos)[:, 32:].sum())) < 1e-6 * expect
    assert areas["structure"].sum() == 0
    # the wall is the image's footprint: 1.6 m either side of the axis, i.e. columns 16..47 of a 0.1 m grid
    # whose y starts at -3.2 m, all in the row of x = 2 m
    rows, cols = np.nonzero(areas["observability"])
    assert set(rows) == {20} and cols.min() == 16 and cols.max() == 47


def test_agreement_detects_disagreement() -> None:
    a = {f: np.zeros((64, 64), np.uint8) for f in ("structure", "target", "observability")}
    b = {f: v.copy() for f, v in a.items()}
    a["target"][10:20, 10:20] = 1
    b["target"][15:25, 10:20] = 1
    res = truth.agreement([(a, b)])
    assert abs(res["target"] - 50 / 150) < 1e-9 and res["structure"] == 1.0


def test_surface_samples_stand_for_the_surface_area() -> None:
    """The geometry labels weigh each surface point by the area it stands for: the weights sum to the sampled
    surface's area (a cylinder's and a capsule's top, not their bottom)."""
    import math

    from sim_shim.worlds.model import Part
    from sim_shim.worlds.surface import local_samples

    def ellipsoid_area(a: float, b: float, c: float) -> float:  # numerically, on a fine (θ, φ) grid
        th, ph = np.meshgrid(np.linspace(0, np.pi, 1201)[:-1] + np.pi / 2400,
                             np.linspace(0, 2 * np.pi, 2401)[:-1])
        st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
        n = np.stack([b * c * st**2 * cp, a * c * st**2 * sp, a * b * st * ct])
        return float(np.linalg.norm(n, axis=0).sum() * (np.pi / 1200) * (2 * np.pi / 2400))

    cases = [
        (Part("ellipsoid", (0, 0, 0), (0.5, 0.3, 0.12), 0.0, (1, 1, 1, 1), "rock"), ellipsoid_area(0.5, 0.3, 0.12)),
        (Part("sphere", (0, 0, 0), (0.2,), 0.0, (1, 1, 1, 1), "balloon"), 4 * math.pi * 0.04),
        (Part("cylinder", (0, 0, 0), (0.3, 0.035), 0.0, (1, 1, 1, 1), "bed"),
         2 * math.pi * 0.3 * 0.07 + math.pi * 0.09),
        (Part("capsule", (0, 0, 0), (0.05, 0.4), 0.0, (1, 1, 1, 1), "coral"),
         2 * math.pi * 0.05 * 0.8 + 2 * math.pi * 0.0025),
        # sides and top (the bottom rests on the floor and is not sampled); MuJoCo sizes are half sizes
        (Part("box", (0, 0, 0), (0.05, 0.6, 0.8), 0.0, (1, 1, 1, 1), "wall"),
         8 * (0.05 * 0.8 + 0.6 * 0.8) + 4 * 0.05 * 0.6),
    ]
    for part, area in cases:
        pts, w = local_samples(part, 0.025)
        assert len(pts) == len(w) and (w > 0).all()
        assert abs(w.sum() - area) < 0.03 * area, (part.shape, w.sum(), area)
