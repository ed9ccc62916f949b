"""Appearance randomization for the perception datasets: water, light, particles, camera, colours.

One frame's look is an `Appearance`: the water (a point on Jerlov's range of water types, from clear open ocean,
type I, to turbid coastal water, type 7C; its per-channel attenuation β_D from Jerlov's published diffuse
attenuation coefficients, its backscatter β_B and veiling light B∞ derived from them), the downwelling sunlight
(the sun's elevation and the camera's depth, with caustics in shallow clear water), the vehicle's lamps on or
off, suspended particles (marine snow), sensor noise, blur, JPEG quality, and colour gains of the seabed and the
structures. `apply` forms the underwater image from the in-air render, the range along each ray and the
segmentation with the simulator camera's image-formation model (sim_shim/camera.py `form_image`,
I = J·e^{−β_D·R} + B∞·(1 − e^{−β_B·R})); the geometry, and so every label, is untouched: two appearances of
one pose differ in the image only.

`sample(rng)` draws one appearance; `--appearance fixed` in `aquabev sim dataset` keeps the single look of the
simulator's camera (`[sim] water_type`, no lamps, noise 0.01, the profile's JPEG quality) instead. Pure:
parameters and a seeded numpy Generator in, image out; no clock, no bus, no MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from sim_shim.camera import Water, form_image, lamp_falloff
from sim_shim.jerlov import JERLOV_KD, JERLOV_TYPES

SEABED, STRUCTURE = 1, 2  # segmentation classes (sim_shim/camera.py Camera.render_segmentation)

BACKSCATTER_RATIO = 0.85  # β_B / β_D (the revised model's two coefficients differ; Akkaynak & Treibitz 2018)
VEIL_PATH_M = 5.0  # the veiling light's colour: daylight after this much water of the type
VEIL_BRIGHTNESS = (0.40, 0.45)  # the veiling light's brightest channel, clear .. turbid


def _band_mean(kd: tuple[float, ...]) -> tuple[float, float, float]:
    """(R, G, B) β_D of a type: the mean K_d over 600-650, 525-575 and 450-500 nm."""
    return (round(sum(kd[6:9]) / 3, 6), round(sum(kd[3:6]) / 3, 6), round(sum(kd[0:3]) / 3, 6))


BETA_D: dict[str, tuple[float, float, float]] = {k: _band_mean(v) for k, v in JERLOV_KD.items()}
N_TYPES = len(JERLOV_TYPES)


@dataclass(frozen=True)
class Appearance:
    water_type: str  # the Jerlov type nearest to `jerlov_index`
    jerlov_index: float  # 0 (type I) .. 8 (7C), log-linear between neighbouring types
    turbidity: float  # jerlov_index / 8: 0 clear ocean .. 1 turbid coastal
    beta_d: tuple[float, float, float]  # attenuation 1/m (R, G, B)
    beta_b: tuple[float, float, float]  # backscatter 1/m
    b_inf: tuple[float, float, float]  # veiling light 0..1
    sun_elevation_deg: float  # 90: overhead
    sun_gain: float  # downwelling light at the camera's depth relative to the surface's, 0..1
    caustics: float  # contrast of the sunlight's caustic pattern on the seabed, 0..1
    lamps: bool
    particles_per_mpx: float  # suspended particles in view per megapixel
    particle_size_mm: float  # a marine-snow flake's diameter (its image size falls with its range)
    noise_std: float  # Gaussian sensor noise, of full scale
    blur_px: float  # Gaussian blur sigma, pixels (0: none)
    jpeg_quality: int
    seabed_gain: tuple[float, float, float]  # colour gains on the in-air render, per class
    structure_gain: tuple[float, float, float]

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @property
    def water(self) -> Water:
        return Water(self.beta_d, self.beta_b, self.b_inf)


def water_at(turbidity: float) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """(β_D, β_B, B∞) at a point of the Jerlov range (0 type I .. 1 type 7C): β_D log-linear between the
    neighbouring types' values; β_B = 0.85 β_D; B∞ the colour of daylight after 5 m of that water, its brightest
    channel 0.40 (clear) .. 0.45 (turbid)."""
    x = float(np.clip(turbidity, 0.0, 1.0)) * (N_TYPES - 1)
    k = min(int(x), N_TYPES - 2)
    f = x - k
    a, b = BETA_D[JERLOV_TYPES[k]], BETA_D[JERLOV_TYPES[k + 1]]
    beta_d = tuple(round(math.exp((1 - f) * math.log(p) + f * math.log(q)), 6) for p, q in zip(a, b, strict=True))
    beta_b = tuple(round(BACKSCATTER_RATIO * v, 6) for v in beta_d)
    light = [math.exp(-v * VEIL_PATH_M) for v in beta_d]
    top = VEIL_BRIGHTNESS[0] + (VEIL_BRIGHTNESS[1] - VEIL_BRIGHTNESS[0]) * x / (N_TYPES - 1)
    b_inf = tuple(round(top * v / max(light), 6) for v in light)
    return beta_d, beta_b, b_inf


def water_type_of(turbidity: float) -> str:
    """The Jerlov type nearest to a point of the range."""
    return JERLOV_TYPES[math.floor(float(np.clip(turbidity, 0.0, 1.0)) * (N_TYPES - 1) + 0.5)]


def parse_water_types(text: str) -> list[str]:
    """'I,3C' → ['I', '3C']; ValueError naming the known types for an unknown one."""
    names = [t.strip().upper() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in JERLOV_KD]
    if bad or not names:
        raise ValueError(f"unknown Jerlov water type {bad[0] if bad else repr(text)}; known: {', '.join(JERLOV_TYPES)}")
    return names


def allowed_types(turbidity_range: tuple[float, float] = (0.0, 1.0), only: Sequence[str] | None = None,
                  exclude: Sequence[str] = ()) -> list[str]:
    """The Jerlov types a frame may be drawn in: those whose part of the range ([k − ½, k + ½]/8) meets
    turbidity_range, in `only` (None: all), not in `exclude`. ValueError when none is left."""
    lo, hi = turbidity_range
    if not (0.0 <= lo <= hi <= 1.0):
        raise ValueError(f"turbidity range must satisfy 0 <= lo <= hi <= 1, found {turbidity_range}")
    out = []
    for k, name in enumerate(JERLOV_TYPES):
        a, b = max((k - 0.5) / (N_TYPES - 1), 0.0), min((k + 0.5) / (N_TYPES - 1), 1.0)
        if b >= lo and a <= hi and (only is None or name in only) and name not in exclude:
            out.append(name)
    if not out:
        raise ValueError("no Jerlov water type is left to draw from (turbidity range, water types, held-out type)")
    return out


def sample(rng: np.random.Generator, camera_depth_m: float = 3.0,
           turbidity_range: tuple[float, float] = (0.0, 1.0), only: Sequence[str] | None = None,
           exclude: Sequence[str] = ()) -> Appearance:
    """One random appearance. The water: a type drawn uniformly from `allowed_types(...)`, then a point within
    that type's part of the range (and turbidity_range), so a held-out type's water is never drawn."""
    types = allowed_types(turbidity_range, only, exclude)
    name = types[int(rng.integers(len(types)))]
    k = JERLOV_TYPES.index(name)
    lo = max((k - 0.5) / (N_TYPES - 1), turbidity_range[0], 0.0)
    hi = min((k + 0.5) / (N_TYPES - 1), turbidity_range[1], 1.0)
    t = float(rng.uniform(lo, hi))
    if water_type_of(t) != name:  # a cell's upper edge (k + ½) belongs to the next type: stay inside this one
        t = math.nextafter(hi, lo)
    beta_d, beta_b, b_inf = water_at(t)
    elev = float(rng.uniform(20.0, 90.0))
    # downwelling light fades with depth at about the green attenuation; a low sun enters the water weaker
    depth = max(camera_depth_m, 0.0)
    sun = math.sin(math.radians(elev)) * math.exp(-beta_d[1] * depth)
    # caustics: strong under a high sun in shallow clear water, gone within a few metres or in turbid water
    caustics = float(rng.uniform(0.0, 0.6)) * math.sin(math.radians(elev)) * math.exp(-depth / 3.0) * (1 - t) ** 2

    def gains(spread: float) -> tuple[float, float, float]:
        g = rng.uniform(1 - spread, 1 + spread, 3) * rng.uniform(0.8, 1.2)
        return tuple(round(float(x), 4) for x in g)  # type: ignore[return-value]

    return Appearance(
        water_type=name,
        jerlov_index=round(t * (N_TYPES - 1), 4),
        turbidity=round(t, 4),
        beta_d=beta_d,  # type: ignore[arg-type]
        beta_b=beta_b,  # type: ignore[arg-type]
        b_inf=b_inf,  # type: ignore[arg-type]
        sun_elevation_deg=round(elev, 2),
        sun_gain=round(float(np.clip(sun, 0.0, 1.0)), 4),
        caustics=round(caustics, 4),
        lamps=bool(rng.random() < 0.5),
        particles_per_mpx=round(float(rng.uniform(0.0, 4000.0) * (0.3 + t)), 1),
        # flakes grow with depth (aggregation below the mixed layer): 0.5-2 mm near the surface, up to 4 mm
        particle_size_mm=round(float(rng.uniform(0.5, 2.0)) * (1.0 + min(depth, 20.0) / 20.0), 3),
        noise_std=round(float(rng.uniform(0.003, 0.03)), 4),
        blur_px=round(float(rng.choice([0.0, rng.uniform(0.3, 1.5)])), 3),
        jpeg_quality=int(rng.integers(55, 96)),
        seabed_gain=gains(0.15),
        structure_gain=gains(0.2),
    )


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}  # (h, w) → float32 (yy, xx) of that size


def _pixel_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """float32 (row, column) index of every pixel, made once per image size (read-only: shared between calls)."""
    grid = _GRIDS.get(shape)
    if grid is None:
        yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
        yy.flags.writeable = xx.flags.writeable = False
        grid = _GRIDS[shape] = (yy, xx)
    return grid


def _caustic_waves(rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """The caustic net's three wavefronts: (direction, spatial frequency, phase) each."""
    return [(rng.uniform(0, math.pi), rng.uniform(0.08, 0.2), rng.uniform(0, 2 * math.pi)) for _ in range(3)]


def _caustic_pattern(shape: tuple[int, int], waves: list[tuple[float, float, float]]) -> np.ndarray:
    """A caustic net in image space (0..1): the product of two sets of crossed wavefronts, sharpened."""
    yy, xx = _pixel_grid(shape)
    acc = np.zeros(shape, np.float32)
    phase = np.empty(shape, np.float32)
    for ang, freq, ph in waves:
        # cos(freq · (x cos a + y sin a) + ph), float32, the same operations in the same order, into one buffer
        np.multiply(xx, math.cos(ang), out=phase)
        phase += yy * math.sin(ang)
        phase *= freq
        phase += ph
        acc += np.cos(phase, out=phase)
    return ((acc / 3.0 + 1.0) / 2.0) ** 4


@dataclass(frozen=True)
class FrameDraws:
    """Every random number `apply` takes for one frame, in the order it takes them: the caustic net's waves (with
    caustics), the sensor noise's standard normals (H×W×3, with noise), the marine snow's flakes (row, column,
    range each; None when none was drawn). Drawn by `frame_draws` ahead of the frame, or by `apply` itself.
    `caustic_light`: the seabed's light factor that the waves make (H×W float32, None without caustics), no draw
    of its own: it depends on the waves and the appearance alone, so it is made with them, off the frame's
    critical path when drawn ahead (1.7 ms a 320×180 frame)."""
    waves: list[tuple[float, float, float]] | None
    normals: np.ndarray | None
    flakes: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    caustic_light: np.ndarray | None


def frame_draws(app: Appearance, shape: tuple[int, int], rng: np.random.Generator) -> FrameDraws:
    """apply's draws for a frame of `shape` (H, W) in this appearance, from rng, in apply's order: what depends on
    the appearance alone (caustics on, noise on, the flake count's mean), never on the image, so they can be drawn
    before the frame is rendered."""
    h, w = shape
    waves = _caustic_waves(rng) if app.caustics > 0 else None
    normals = rng.standard_normal((h, w, 3)) if app.noise_std > 0 else None  # form_image's draw
    n = rng.poisson(app.particles_per_mpx * h * w / 1e6)
    flakes = (rng.integers(0, h, n), rng.integers(0, w, n), rng.uniform(0.3, 4.0, n)) if n else None
    light = None if waves is None else 1.0 + app.caustics * (2.0 * _caustic_pattern(shape, waves) - 0.5)
    return FrameDraws(waves, normals, flakes, light)


def _marine_snow(range_m: np.ndarray, app: Appearance, flakes: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                 fx: float) -> np.ndarray | None:
    """The glow (0..1, float32 H×W) of the marine snow in front of the scene, None when no flake was drawn: each
    flake at a random range in front of the scene, lit like the water it floats in, its image diameter
    fx·size/range (sub-pixel flakes are points, softened by a 3×3 blur)."""
    if flakes is None:
        return None
    h, w = range_m.shape
    ys, xs, r = flakes
    vis = r < np.where(np.isfinite(range_m[ys, xs]), range_m[ys, xs], np.inf)
    glow: np.ndarray = np.zeros((h, w), np.float32)
    bright = 0.35 + 0.65 * np.exp(-np.asarray(app.beta_d[1]) * r) * (1.0 if app.lamps else app.sun_gain)
    radius = fx * app.particle_size_mm * 1e-3 / 2 / r
    small = vis & (radius < 1.0)
    np.maximum.at(glow, (ys[small], xs[small]), bright[small])
    for y, x, rad, b in zip(ys[vis & ~small], xs[vis & ~small], radius[vis & ~small], bright[vis & ~small],
                            strict=True):
        cv2.circle(glow, (int(x), int(y)), int(round(rad)), float(b), -1, cv2.LINE_AA)
    out: np.ndarray = cv2.GaussianBlur(glow, (3, 3), 0.6)
    return out


def apply(rgb: np.ndarray, range_m: np.ndarray, seg: np.ndarray, ray_cos: np.ndarray, app: Appearance,
          rng: np.random.Generator, fx: float | None = None, draws: FrameDraws | None = None) -> np.ndarray:
    """In-air render (uint8 H×W×3), range along each ray (m, inf open water), segmentation (class ids) and the
    cosine of each ray to the optical axis → the underwater image (uint8) of this appearance, before JPEG.
    fx: the focal length in pixels, for the marine snow's image size (None: the image's width / 1.68, the
    simulator's 80° horizontal field of view). draws: this frame's random numbers drawn already (frame_draws);
    None: drawn from rng now, the same numbers in the same order."""
    h, w = rgb.shape[:2]
    fx = w / 1.678 if fx is None else fx
    if draws is None:
        draws = frame_draws(app, (h, w), rng)
    # One colour channel at a time on contiguous H×W planes: the same float32 operations in the same order as the
    # whole-image form (J = rgb · class gain; · light, clipped, truncated to uint8), so the same bytes, without
    # numpy's 3-element inner loops over a broadcast H×W×1 light or a boolean gather per class.
    gain = np.ones((256, 3), np.float32)  # per class id; 1.0 (exact) for the classes without a gain
    gain[SEABED], gain[STRUCTURE] = app.seabed_gain, app.structure_gain
    # daylight from above: rays looking down at the bed get less of it than the upper image, more with a high sun
    rows = np.linspace(1.0, 0.0, h, dtype=np.float32)[:, None]
    sun = app.sun_gain * (0.75 + 0.25 * rows * math.sin(math.radians(app.sun_elevation_deg)))  # H×1
    if draws.caustic_light is not None:  # with caustics
        sun = sun * np.where(seg == SEABED, draws.caustic_light, np.float32(1.0))  # H×W
    lamp = lamp_falloff(range_m, ray_cos) if app.lamps else None
    light = sun if lamp is None else np.clip(sun + lamp, 0.0, 2.0)
    lit_rgb = np.empty((h, w, 3), np.uint8)
    jc = np.empty((h, w), np.float32)
    for c in range(3):
        np.multiply(rgb[..., c], np.take(gain[:, c], seg), out=jc, dtype=np.float32)
        jc *= light
        np.clip(jc, 0, 255, out=jc)
        lit_rgb[..., c] = jc
    img: np.ndarray = form_image(lit_rgb, range_m, app.water, None, app.noise_std, None,
                                 normals=draws.normals).astype(np.float32)
    glow = _marine_snow(range_m, app, draws.flakes, fx)
    if glow is not None:
        glow *= np.float32(255.0)
        for c, k in enumerate((0.9, 1.0, 1.0)):  # = img + 255 · glow · (0.9, 1, 1), a plane at a time
            img[..., c] += glow * np.float32(k)
    if app.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), app.blur_px)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)
