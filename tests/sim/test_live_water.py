"""`[sim] jerlov`: the live simulator's camera in a Jerlov water type (sim_shim/appearance.py's model, one seeded
look), against the simulator's own water (`water_type`) when it is unset; a bad type is a one-line profile error."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from aquabev import stack as profile_mod
from sim_shim import appearance as look
from sim_shim.camera import WATER_TYPES, form_image
from sim_shim.config import SimConfig
from sim_shim.simulator import Simulator
from tests.conftest import run_cli


def _frame(cfg: SimConfig) -> tuple[np.ndarray, Simulator]:
    sim = Simulator(cfg, camera_tilt_deg=30.0)
    n, e = 1.0, -2.0
    sim.set_pose((n, e, float(sim.world.seabed.depth_at(n, e)) - 1.5), 0.4)
    rgb, _depth = sim.render_rgb()
    return rgb, sim


def test_unset_is_todays_render_and_5c_differs() -> None:
    plain, sim = _frame(SimConfig(world="L-1"))
    try:
        assert sim.jerlov is None
        # today's render: the in-air image through water_type's water, noise 0.01 from the seeded generator
        air, depth = sim.camera.render(sim.data)  # type: ignore[union-attr]
        today = form_image(air, sim.camera.range_of(depth), WATER_TYPES["coastal"], None, 0.01,  # type: ignore[union-attr]
                           np.random.default_rng(0))
        assert np.array_equal(plain, today)
    finally:
        sim.close()
    jer, sim5 = _frame(SimConfig(world="L-1", jerlov="5C"))
    try:
        app = sim5.jerlov.appearance  # type: ignore[union-attr]
        assert app.water_type == "5C" == look.water_type_of(app.turbidity)
        assert jer.shape == plain.shape and jer.dtype == np.uint8
        diff = np.abs(jer.astype(float) - plain.astype(float)).mean()
        assert diff > 5.0, diff
        # the appearance model's image of this look: its in-air render, range, segmentation, ray cosines
        air, rng_m, ray_cos = sim5.render_in_air()
        seg = sim5.render_segmentation(reuse_scene=True)
        want = look.apply(air, rng_m, seg, ray_cos, app, np.random.default_rng(0), fx=sim5.camera.fx)  # type: ignore[union-attr]
        assert np.array_equal(jer, want)
    finally:
        sim5.close()


def test_the_segmentation_rendered_beside_the_colour_pass_is_the_colour_cameras() -> None:
    # [sim] jerlov: a second camera on a thread of its own renders the segmentation while the colour pass renders;
    # along a flown arc (roll and pitch from the thrusters, culling at every frame) it equals a segmentation pass of
    # the colour camera's own scene, and the model's geom groups (the culling's) are as they were
    def seg_threads() -> set[threading.Thread]:  # (other tests' simulators may have theirs)
        return {t for t in threading.enumerate() if t.name.startswith("sim-segmentation")}

    before = seg_threads()
    sim = Simulator(SimConfig(world="O-2", jerlov="1C"), camera_tilt_deg=30.0)
    try:
        groups = sim.model.geom_group.copy()
        sim.command = np.array([0.5, 0.2, 0.1, 0.0, 0.0, 0.3])
        classes: set[int] = set()
        for _ in range(15):
            for _ in range(10):
                sim.step(0.01)
            sim.render_rgb()
            beside = sim.render_segmentation(reuse_scene=True)
            own = sim.camera.render_segmentation(None)  # type: ignore[union-attr]
            assert np.array_equal(beside, own)
            classes |= set(np.unique(own).tolist())
        assert {0, 1, 2} <= classes
        assert np.array_equal(sim.model.geom_group, groups)
        ours = seg_threads() - before
        assert len(ours) == 1
    finally:
        sim.close()
    assert not ours & seg_threads()  # its thread ended with it


def test_frames_drawn_ahead_are_the_frames_drawn_in_turn() -> None:
    # the same simulator twice, the same steps; one draws each next frame's random numbers ahead after every frame
    # (as the service does), one never. Sonar casts come after every other frame (before the prefetch, as in the
    # service's tick) and once after a prefetch, which must then go unused: every image and range image is the same
    def run(ahead: bool) -> tuple[list[np.ndarray], int]:
        sim = Simulator(SimConfig(world="L-1", jerlov="3C"), camera_tilt_deg=30.0)
        out: list[np.ndarray] = []
        try:
            sim.command = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.2])
            for k in range(12):
                for _ in range(10):
                    sim.step(0.01)
                out.append(sim.render_rgb()[0])
                if k % 2 == 0:
                    out.append(sim.cast_sonar().ranges)
                if ahead:
                    sim.prefetch_frame_draws()
                if k == 5:
                    out.append(sim.cast_sonar().ranges)  # between the prefetch and its frame
            return out, sim.prefetch_used
        finally:
            sim.close()

    ahead, used = run(True)
    in_turn, unused = run(False)
    assert used == 10 and unused == 0  # frames 1..11 but frame 6, whose prefetch the cast overtook
    assert len(ahead) == len(in_turn) and all(np.array_equal(a, b) for a, b in zip(ahead, in_turn, strict=True))


@pytest.mark.parametrize("jerlov", ["3C", None])
def test_a_skipped_frame_draws_what_a_rendered_one_does(jerlov: str | None) -> None:
    """`Simulator.skip_frame` (the in-process loop's truth front end: no image needed) leaves the generator where
    `render_rgb` does, drawn ahead or not, so every later sonar image is the rendering simulator's."""
    def run(render: bool) -> tuple[list[np.ndarray], list[object]]:
        sim = Simulator(SimConfig(world="L-1", jerlov=jerlov), camera_tilt_deg=30.0)
        ranges: list[np.ndarray] = []
        states: list[object] = []
        try:
            sim.command = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.2])
            for k in range(8):
                for _ in range(10):
                    sim.step(0.01)
                if render:
                    sim.render_rgb()
                else:
                    sim.skip_frame()
                states.append(sim.rng.bit_generator.state)
                if k % 2 == 0:
                    ranges.append(sim.cast_sonar().ranges)
                if k >= 3:  # drawn ahead from here on, as the loop does
                    sim.prefetch_frame_draws()
            return ranges, states
        finally:
            sim.close()

    rendered, skipped = run(True), run(False)
    assert skipped[1] == rendered[1]  # the generator after each frame
    assert all(np.array_equal(a, b) for a, b in zip(skipped[0], rendered[0], strict=True))
    assert len(rendered[0]) == 4 and any((r > 0).any() for r in rendered[0])


def test_the_look_is_seeded() -> None:
    a, sa = _frame(SimConfig(world="L-1", jerlov="5C", seed=3))
    b, sb = _frame(SimConfig(world="L-1", jerlov="5C", seed=3))
    c, sc = _frame(SimConfig(world="L-1", jerlov="7C", seed=3))
    try:
        assert sa.jerlov.appearance == sb.jerlov.appearance  # type: ignore[union-attr]
        assert np.array_equal(a, b)
        assert sc.jerlov.appearance.water_type == "7C"  # type: ignore[union-attr]
        assert not np.array_equal(a, c)
    finally:
        for s in (sa, sb, sc):
            s.close()


def test_a_bad_type_is_a_one_line_profile_error(tmp_path: Path) -> None:
    with pytest.raises(profile_mod.ProfileError) as e:
        profile_mod.derive("sim", {"sim": {"jerlov": "9Z"}}, tmp_path / "bad.toml")
    msg = str(e.value)
    assert "key sim.jerlov" in msg and "9Z" in msg and "\n" not in msg, msg
    assert ", ".join(look.JERLOV_TYPES) in msg
    with pytest.raises(profile_mod.ProfileError, match="visibility_m"):
        profile_mod.derive("sim", {"sim": {"jerlov": "5C", "visibility_m": 4.0}}, tmp_path / "bad2.toml")
    r = run_cli("config", "check", str(tmp_path / "bad.toml"))
    assert r.returncode == 2 and "sim.jerlov" in r.stderr and "Traceback" not in r.stderr, r.stderr
