"""Camera: the underwater image formation on a rendered frame (image statistics, not a golden image)."""

from __future__ import annotations

import numpy as np

from sim_shim.camera import WATER_TYPES, form_image
from sim_shim.config import SimConfig
from sim_shim.simulator import Simulator


def test_attenuation_grows_with_distance_and_red_fades_first() -> None:
    sim = Simulator(SimConfig(world="L-1", water_type="coastal"))
    try:
        sim.set_pose((1.0, -2.0, float(sim.world.seabed.depth_at(1.0, -2.0)) - 1.3), 0.0)
        rgb, depth = sim.camera.render(sim.data)  # type: ignore[union-attr]
        rng_m = sim.camera.range_of(depth)  # type: ignore[union-attr]
        seg = sim.render_segmentation()
        out = form_image(rgb, rng_m, WATER_TYPES["coastal"]).astype(float)
        raw = rgb.astype(float)
        floor = (seg == 1) & np.isfinite(rng_m)
        near = floor & (rng_m < np.percentile(rng_m[floor], 25))
        far = floor & (rng_m > np.percentile(rng_m[floor], 75))
        assert near.sum() > 200 and far.sum() > 200
        assert rng_m[far].mean() > rng_m[near].mean() + 0.5

        def ratio(mask: np.ndarray, c: int) -> float:
            return float(out[mask, c].mean() / raw[mask, c].mean())

        # transmitted fraction per channel falls with distance, red the most
        assert ratio(far, 0) < ratio(near, 0) * 0.9
        assert ratio(far, 0) / ratio(near, 0) < ratio(far, 2) / ratio(near, 2)
        # in the formed image the scene turns blue-green with distance: red/blue falls
        assert (out[far, 0].mean() / out[far, 2].mean()) < (out[near, 0].mean() / out[near, 2].mean())
        # open water is the veiling light
        water = seg == 0
        if water.any():
            assert out[water, 2].mean() > out[water, 0].mean()
    finally:
        sim.close()


def test_visibility_scales_attenuation() -> None:
    w = WATER_TYPES["coastal"]
    clear, murky = w.at_visibility(20.0), w.at_visibility(3.0)
    assert murky.beta_d[1] > clear.beta_d[1]
    assert np.isclose(np.exp(-murky.beta_d[1] * 3.0), 0.02)
    assert all(b[0] == max(b) for b in (clear.beta_d, murky.beta_d))  # red fades first in both


def test_render_fov_matches_bev_grid() -> None:
    from bus.bev_grid import DEFAULT_GRID

    cfg = SimConfig()
    assert abs(cfg.hfov_deg() - DEFAULT_GRID.hfov_deg) < 0.01
    sim = Simulator(cfg)
    try:
        assert abs(sim.camera.fx - cfg.intrinsics()[0]) < 1e-3  # type: ignore[union-attr]
    finally:
        sim.close()


def test_two_simulators_in_one_process_render_independently() -> None:
    """Freeing one camera's GL context must not break another's (contexts are made current before freeing)."""
    a = Simulator(SimConfig(world="L-1"))
    seg_a = a.render_segmentation()
    b = Simulator(SimConfig(world="L-1"))
    del a  # garbage-collected while b's context is current
    try:
        seg_b = b.render_segmentation()
        assert np.array_equal(seg_a, seg_b) and (seg_b == 1).any()
    finally:
        b.close()
