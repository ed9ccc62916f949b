"""Appearance randomization (sim_shim/appearance.py): the same pose under other water looks different and has
the same labels; every frame's parameters are in the manifest; the fixed look is the simulator camera's, byte for
byte; a held-out water type is never drawn."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim_shim import appearance as look
from sim_shim import dataset
from sim_shim.camera import form_image, lamp_falloff
from sim_shim.config import SimConfig
from sim_shim.simulator import Simulator
from tests.conftest import run_cli


def test_the_water_is_jerlovs_from_clear_ocean_to_turbid_coastal() -> None:
    # type I: the band means of Jerlov's K_d (600-650, 525-575, 450-500 nm)
    assert look.BETA_D["I"] == pytest.approx(((0.235 + 0.305 + 0.36) / 3, (0.043 + 0.063 + 0.089) / 3,
                                              (0.019 + 0.018 + 0.027) / 3), abs=1e-6)
    assert look.water_at(0.0)[0] == pytest.approx(look.BETA_D["I"])
    assert look.water_at(1.0)[0] == pytest.approx(look.BETA_D["7C"])
    assert look.water_type_of(0.0) == "I" and look.water_type_of(1.0) == "7C" and look.water_type_of(0.5) == "III"
    seq = [look.water_at(k / 8)[0] for k in range(9)]
    for c in range(3):  # each channel attenuates more from one type to the next
        assert all(a[c] <= b[c] for a, b in zip(seq, seq[1:], strict=False))
    assert look.BETA_D["I"][0] == max(look.BETA_D["I"])  # clear ocean: red fades first (blue water)
    assert look.BETA_D["7C"][1] == min(look.BETA_D["7C"])  # turbid coastal: green carries furthest
    b_inf_i, b_inf_7 = look.water_at(0.0)[2], look.water_at(1.0)[2]
    assert max(b_inf_i) == b_inf_i[2] and max(b_inf_7) == b_inf_7[1]  # blue veil offshore, green inshore


def test_a_held_out_type_is_never_drawn_and_each_type_can_be_drawn_alone() -> None:
    rng = np.random.default_rng(0)
    drawn = {look.sample(rng, exclude=["5C"]).water_type for _ in range(400)}
    assert drawn == set(look.JERLOV_TYPES) - {"5C"}
    for name in ("I", "III", "7C"):
        apps = [look.sample(rng, only=[name]) for _ in range(50)]
        assert {a.water_type for a in apps} == {name}
        assert all(look.water_type_of(a.turbidity) == name for a in apps)
    assert look.allowed_types((0.0, 0.1)) == ["I", "IA"]
    with pytest.raises(ValueError, match="turbidity range"):
        look.sample(np.random.default_rng(0), turbidity_range=(0.8, 0.2))
    with pytest.raises(ValueError, match="no Jerlov water type"):
        look.sample(np.random.default_rng(0), only=["7C"], exclude=["7C"])


def test_two_waters_of_one_scene_differ_and_one_appearance_repeats() -> None:
    rng0 = np.random.default_rng(3)
    air = rng0.integers(0, 255, (36, 64, 3), dtype=np.uint8)
    rng_m = np.full((36, 64), 3.0, np.float32)
    rng_m[:10] = np.inf  # open water above
    seg = np.ones((36, 64), np.uint8)
    seg[:10] = 0
    cos = np.ones((36, 64), np.float32)
    a = look.sample(np.random.default_rng(1), only=["I"])
    b = look.sample(np.random.default_rng(1), only=["7C"])
    ia = look.apply(air, rng_m, seg, cos, a, np.random.default_rng(5))
    ib = look.apply(air, rng_m, seg, cos, b, np.random.default_rng(5))
    assert np.abs(ia.astype(int) - ib.astype(int)).mean() > 5
    assert np.array_equal(ia, look.apply(air, rng_m, seg, cos, a, np.random.default_rng(5)))


def _labels_equal(root_a: Path, fa: dict, root_b: Path, fb: dict) -> bool:
    la, lb = np.load(root_a / fa["labels"]), np.load(root_b / fb["labels"])
    return la.files == lb.files and all(np.array_equal(la[k], lb[k]) for k in la.files)


def test_same_poses_under_two_waters_differ_in_the_image_only_and_fixed_is_the_live_camera(tmp_path: Path) -> None:
    clear = dataset.generate(tmp_path / "i", ["L-1"], 2, seed=0, progress=False, appearance="random", water=["I"])
    turbid = dataset.generate(tmp_path / "c", ["L-1"], 2, seed=0, progress=False, appearance="random", water=["7C"])
    fixed = dataset.generate(tmp_path / "f", ["L-1"], 2, seed=0, progress=False, appearance="fixed")
    assert clear["appearance"]["water_types"] == ["I"] and turbid["appearance"]["water_types"] == ["7C"]
    assert [f["pose"] for f in clear["frames"]] == [f["pose"] for f in turbid["frames"]] \
        == [f["pose"] for f in fixed["frames"]]
    for fc, ft, ff in zip(clear["frames"], turbid["frames"], fixed["frames"], strict=True):
        assert fc["appearance"]["water_type"] == "I" and ft["appearance"]["water_type"] == "7C"
        keys = {"beta_d", "b_inf", "lamps", "particle_size_mm", "jpeg_quality", "seabed_gain", "caustics"}
        assert keys <= fc["appearance"].keys()
        assert fc["appearance"]["beta_d"] != ft["appearance"]["beta_d"]
        ic = cv2.imread(str(tmp_path / "i" / fc["rgb"])).astype(int)
        it = cv2.imread(str(tmp_path / "c" / ft["rgb"])).astype(int)
        assert np.abs(ic - it).mean() > 5  # the images differ ...
        assert _labels_equal(tmp_path / "i", fc, tmp_path / "c", ft)  # ... the labels do not
        assert _labels_equal(tmp_path / "i", fc, tmp_path / "f", ff)
        assert np.allclose(np.load(tmp_path / "i" / fc["depth"]), np.load(tmp_path / "f" / ff["depth"]), atol=1e-4)
        assert "appearance" not in ff
    # --appearance fixed: exactly the live simulator camera's image (aquabev-v1's look), JPEG bytes and all
    cfg = SimConfig(world="L-1", seed=0)
    sim = Simulator(cfg)
    f0 = fixed["frames"][0]
    sim.set_pose(tuple(f0["pose"]["position"]), f0["pose"]["yaw"])
    rgb, _ = sim.render_rgb()
    sim.close()
    ok, jpg = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
    assert ok and jpg.tobytes() == (tmp_path / "f" / f0["rgb"]).read_bytes()
    assert (tmp_path / "f" / f0["rgb"]).read_bytes() != (tmp_path / "i" / clear["frames"][0]["rgb"]).read_bytes()


def test_a_held_out_water_type_never_appears_in_the_training_split(tmp_path: Path) -> None:
    # I and IA are the types of turbidity 0 .. 0.1; without the hold-out about half the frames would be IA
    m = dataset.generate(tmp_path / "h", ["L-1", "pool"], 4, seed=0, progress=False, appearance="random",
                         turbidity=(0.0, 0.1), held_out_water="IA")
    assert m["appearance"]["held_out_water"] == "IA" and m["appearance"]["water_types"] == ["I"]
    train = [f for f in m["frames"] if f["world"] in m["splits"]["train"]]
    assert train and all(f["appearance"]["water_type"] == "I" for f in train)
    assert all(f["appearance"]["water_type"] != "IA" for f in m["frames"])
    saved = json.loads((tmp_path / "h" / "manifest.json").read_text())
    assert [f["appearance"] for f in saved["frames"]] == [f["appearance"] for f in m["frames"]]


@pytest.mark.parametrize(("args", "where"), [(("--turbidity", "0.5", "1.5"), "--turbidity"),
                                              (("--water", "8C"), "--water"),
                                              (("--held-out-water", "5C,7C"), "--held-out-water"),
                                              (("--water", "7C", "--held-out-water", "7C"), "no Jerlov water type"),
                                              (("--appearance", "fixed", "--water", "I"), "--appearance random")])
def test_bad_appearance_options_are_exit_2(tmp_path: Path, args: tuple[str, ...], where: str) -> None:
    r = run_cli("sim", "dataset", "--out", str(tmp_path / "d"), "--worlds", "L-1", "--frames-per-world", "1",
                "--quiet", *args)
    assert r.returncode == 2 and where in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "d").exists()


def _whole_image_apply(rgb: np.ndarray, range_m: np.ndarray, seg: np.ndarray, ray_cos: np.ndarray,
                       app: look.Appearance, rng: np.random.Generator, fx: float) -> np.ndarray:
    """The model as written down (whole-image float32 broadcasting; `math` scalars, which NumPy 2 keeps float32):
    what `apply`'s plane-at-a-time form must equal byte for byte, the marine snow's glow and the blur included."""
    h, w = rgb.shape[:2]
    j = rgb.astype(np.float32)
    for cls, gain in ((look.SEABED, app.seabed_gain), (look.STRUCTURE, app.structure_gain)):
        j[seg == cls] *= np.asarray(gain, np.float32)
    rows = np.linspace(1.0, 0.0, h, dtype=np.float32)[:, None, None]
    sun = app.sun_gain * (0.75 + 0.25 * rows * math.sin(math.radians(app.sun_elevation_deg)))
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    acc = np.zeros((h, w), np.float32)
    for _ in range(3):
        ang, freq, ph = rng.uniform(0, math.pi), rng.uniform(0.08, 0.2), rng.uniform(0, 2 * math.pi)
        acc += np.cos(freq * (xx * math.cos(ang) + yy * math.sin(ang)) + ph).astype(np.float32)
    caustic = ((acc / 3.0 + 1.0) / 2.0) ** 4
    sun = sun * np.where((seg == look.SEABED)[..., None], 1.0 + app.caustics * (2.0 * caustic[..., None] - 0.5), 1.0)
    light = np.clip(sun + lamp_falloff(range_m, ray_cos)[..., None], 0.0, 2.0)
    j = np.clip(j * light, 0, 255).astype(np.uint8)
    img = form_image(j, range_m, app.water, None, app.noise_std, rng).astype(np.float32)
    n = rng.poisson(app.particles_per_mpx * h * w / 1e6)
    flakes = (rng.integers(0, h, n), rng.integers(0, w, n), rng.uniform(0.3, 4.0, n))
    glow = look._marine_snow(range_m, app, flakes, fx)  # (not rewritten: drawn as it always was)
    assert n and glow is not None
    img = img + 255.0 * glow[..., None] * np.asarray([0.9, 1.0, 1.0], np.float32)
    return np.clip(cv2.GaussianBlur(img, (0, 0), app.blur_px) + 0.5, 0, 255).astype(np.uint8)


def test_the_image_is_the_models_byte_for_byte_with_lamps_caustics_snow_and_blur() -> None:
    sim = Simulator(SimConfig(world="L-1"), start_ns=0)
    try:
        air, rng_m, cos = sim.render_in_air()
        seg = sim.render_segmentation(reuse_scene=True)
    finally:
        sim.close()
    assert {1, 2} <= set(np.unique(seg).tolist())  # seabed and structure in view: both gains act
    base = look.sample(np.random.default_rng(2), only=["3C"])
    # lamps on, caustics and snow strong, flakes large enough near the camera to be drawn as discs
    app = dataclasses.replace(base, lamps=True, caustics=0.5, particles_per_mpx=30000.0, particle_size_mm=20.0,
                              blur_px=1.2, noise_std=0.02)
    fx = sim.camera.fx  # type: ignore[union-attr]
    got = look.apply(air, rng_m, seg, cos, app, np.random.default_rng(11), fx=fx)
    want = _whole_image_apply(air, rng_m, seg, cos, app, np.random.default_rng(11), fx=fx)
    assert np.array_equal(got, want)
    shifted = dataclasses.replace(app, seabed_gain=(app.seabed_gain[0] * 1.01, *app.seabed_gain[1:]))
    assert not np.array_equal(got, look.apply(air, rng_m, seg, cos, shifted, np.random.default_rng(11), fx=fx))
