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


def test_the_cameras_buffer_is_its_own_size_and_renders_what_the_worlds_larger_buffer_did() -> None:
    """The offscreen buffer is made at the camera's size (a 640×480 one cost the 320×180 pass ~2 ms of CPU a
    frame): the model's own offscreen size is left as it was, and colour, depth and segmentation are the pixels a
    context with the world's larger buffer renders."""
    from sim_shim.mujoco_gl import mujoco

    sim = Simulator(SimConfig(world="L-1"))
    try:
        cam = sim.camera
        assert cam is not None
        vis = sim.model.vis.global_
        assert (cam.ctx.offWidth, cam.ctx.offHeight) == (cam.width, cam.height)
        assert (vis.offwidth, vis.offheight) == (640, 480) != (cam.width, cam.height)
        sim.set_pose((1.0, -2.0, float(sim.world.seabed.depth_at(1.0, -2.0)) - 1.3), 0.0)
        rgb, depth = cam.render(sim.data)
        seg = cam.render_segmentation(None)
        cam.gl.make_current()
        big = mujoco.MjrContext(sim.model, mujoco.mjtFontScale.mjFONTSCALE_150)  # at the model's 640×480
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, big)
        own, cam.ctx = cam.ctx, big
        try:
            assert (big.offWidth, big.offHeight) == (640, 480)
            rgb_big, depth_big = cam.render(sim.data)
            seg_big = cam.render_segmentation(None)
        finally:
            cam.ctx = own
            big.free()
        assert np.array_equal(rgb, rgb_big) and np.array_equal(depth, depth_big) and np.array_equal(seg, seg_big)
        assert (seg == 1).any() and np.isfinite(depth).any()
    finally:
        sim.close()
