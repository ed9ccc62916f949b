"""The depth front end's ground model: undulating seabed stays floor, what stands on it is structure.

Scenes are ray cast here through the front end's own pinhole model (the intrinsics dict, pixel centres,
camera z depth) and attitude (`level_rotation`): a seabed z = h + A sin(k·(x cos θ + y sin θ) + φ) + s·x
in the level frame (z down), optionally with an axis-aligned box standing on it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bus import frames
from bus.bev_grid import DEFAULT_GRID
from perception.depth_frontend import DepthFrontEnd, level_rotation

CAM = {"width": 320, "height": 180, "fx": 190.68, "fy": 190.68, "cx": 160.0, "cy": 90.0}  # the simulator's


def seabed_z(x: np.ndarray, y: np.ndarray, sea: dict[str, float]) -> np.ndarray:
    k = 2 * math.pi / sea["wavelength"]
    along = x * math.cos(sea["heading"]) + y * math.sin(sea["heading"])
    return sea["h"] + sea["amp"] * np.sin(k * along + sea["phase"]) + sea["slope"] * x


def box_on(sea: dict[str, float], x0: float, x1: float, y0: float, y1: float, height: float) -> tuple[float, ...]:
    """(x0, x1, y0, y1, z_top, z_bottom): a box whose top stands `height` above the highest seabed under it."""
    xs, ys = np.meshgrid(np.linspace(x0, x1, 40), np.linspace(y0, y1, 40))
    under = seabed_z(xs, ys, sea)
    return x0, x1, y0, y1, float(under.min()) - height, float(under.max()) + 1.0


def render(
    sea: dict[str, float], pitch_deg: float, roll_deg: float = 0.0, size: tuple[int, int] = (160, 90), box=None
) -> tuple[np.ndarray, tuple[float, ...]]:  # type: ignore[no-untyped-def]
    """(depth (h, w): metres along the optical axis, 0 = nothing hit; orientation xyzw) of the scene."""
    q = frames.quat_from_euler(math.radians(roll_deg), math.radians(-pitch_deg), 0.3)  # nose down; any heading
    w, h = size
    v, u = np.mgrid[0:h, 0:w]
    xc = ((u + 0.5) * CAM["width"] / w - CAM["cx"]) / CAM["fx"]
    yc = ((v + 0.5) * CAM["height"] / h - CAM["cy"]) / CAM["fy"]
    ray = level_rotation(q) @ np.stack([xc.ravel(), yc.ravel(), np.ones(xc.size)])  # per metre of camera z

    def below(t: np.ndarray) -> np.ndarray:
        return t * ray[2] > seabed_z(t * ray[0], t * ray[1], sea)

    t_hit = np.full(ray.shape[1], np.inf)
    prev = np.zeros(ray.shape[1])
    for t in np.arange(0.04, 12.0, 0.04):  # march (the front end keeps depth <= 10 m), bisect the first crossing
        now = below(np.full(ray.shape[1], t)) & ~np.isfinite(t_hit)
        if now.any():
            lo, hi = prev[now], np.full(int(now.sum()), t)
            sub = ray[:, now]
            for _ in range(25):
                mid = 0.5 * (lo + hi)
                inside = mid * sub[2] > seabed_z(mid * sub[0], mid * sub[1], sea)
                lo, hi = np.where(inside, lo, mid), np.where(inside, mid, hi)
            t_hit[now] = 0.5 * (lo + hi)
        prev = np.full(ray.shape[1], t)
    if box is not None:  # slab test against the box
        x0, x1, y0, y1, z0, z1 = box
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = np.stack([x0 / ray[0], y0 / ray[1], z0 / ray[2]])
            tb = np.stack([x1 / ray[0], y1 / ray[1], z1 / ray[2]])
        near, far = np.nanmax(np.minimum(ta, tb), axis=0), np.nanmin(np.maximum(ta, tb), axis=0)
        hit = (far >= near) & (near > 0) & (near < t_hit)
        t_hit[hit] = near[hit]
    depth = np.where(np.isfinite(t_hit), t_hit, 0.0).reshape(h, w).astype(np.float32)
    return depth, q


def cells_of_box(box: tuple[float, ...], margin_m: float) -> np.ndarray:
    x, y = DEFAULT_GRID.cell_xy
    x0, x1, y0, y1 = box[:4]
    return (x >= x0 - margin_m) & (x <= x1 + margin_m) & (y >= y0 - margin_m) & (y <= y1 + margin_m)


# camera 2–4 m above the mean seabed, pitched down 15–35° (one rolled), waves ±0.4–0.6 m over 3–6 m, sloping:
# (camera height h, amplitude, wavelength, wave heading, phase, slope along x, pitch down °, roll °)
SCENES = [
    (3.0, 0.5, 4.0, 0.5, 0.7, 0.1, 30.0, 0.0),
    (2.0, 0.5, 3.0, 0.0, 0.0, 0.0, 20.0, 0.0),
    (4.0, 0.6, 6.0, 1.2, 2.0, 0.1, 35.0, 0.0),
    (3.0, 0.4, 3.0, -0.7, 1.0, -0.1, 25.0, 8.0),
    (2.5, 0.5, 5.0, 2.5, 4.0, 0.05, 15.0, 0.0),
]
KEYS = ("h", "amp", "wavelength", "heading", "phase", "slope")
SEAS = [
    pytest.param(dict(zip(KEYS, sc[:6], strict=True)), sc[6], sc[7], id=f"h{sc[0]}-A{sc[1]}-L{sc[2]}-p{sc[6]:g}")
    for sc in SCENES
]


@pytest.mark.parametrize(("sea", "pitch", "roll"), SEAS)
def test_undulating_seabed_is_not_structure(sea: dict[str, float], pitch: float, roll: float) -> None:
    depth, q = render(sea, pitch, roll)
    out = DepthFrontEnd().fields(depth, None, CAM, q)
    observed = int(out["observability"].sum())
    assert observed > 500  # the seabed fills the view
    structure = int(out["structure"].sum())
    assert structure < 0.01 * observed, f"{structure} structure cells of {observed} observed"


@pytest.mark.parametrize(("sea", "pitch", "roll"), SEAS)
def test_a_box_on_undulating_seabed_is_structure_and_only_it(sea: dict[str, float], pitch: float, roll: float) -> None:
    box = box_on(sea, 3.0, 3.6, -0.3, 0.3, 0.5)  # 0.6 m square, 0.5 m tall, 3 m ahead
    depth, q = render(sea, pitch, roll, box=box)
    out = DepthFrontEnd().fields(depth, None, CAM, q)
    st = out["structure"] > 0
    at_box = int((st & cells_of_box(box, 0.1)).sum())
    elsewhere = int((st & ~cells_of_box(box, 0.3)).sum())
    assert at_box >= 12, at_box  # the face and top the camera sees (of 36 footprint cells)
    assert elsewhere < 0.01 * out["observability"].sum(), elsewhere


def test_a_near_block_with_no_seabed_beside_it_is_found_by_the_fit() -> None:
    """A block filling the bottom of a level camera's view: its top is seen, the seabed next to it is not
    (under the image or behind it). The slope rule alone keeps it as floor; the fit of the seabed marks it."""
    sea = dict(h=1.5, amp=0.1, wavelength=8.0, heading=0.4, phase=0.3, slope=0.03)
    box = box_on(sea, 2.0, 3.2, -1.0, 1.0, 0.5)
    depth, q = render(sea, 0.0, box=box)
    foot = cells_of_box(box, 0.0)
    for fit, lo, hi in ((True, 0.8, 1.0), (False, 0.0, 0.3)):
        out = DepthFrontEnd(ground_fit=fit).fields(depth, None, CAM, q)
        seen = foot & (out["observability"] > 0)
        assert seen.sum() > 100
        st = out["structure"] > 0
        assert lo <= st[seen].mean() <= hi, (fit, st[seen].mean())
        assert st[~cells_of_box(box, 0.3)].sum() < 0.01 * out["observability"].sum()


def test_ring_rule_is_kept_and_the_ground_model_is_checked() -> None:
    rng = np.random.default_rng(3)
    pts = np.stack([rng.uniform(0, 8, 4000), rng.uniform(-4, 4, 4000), rng.uniform(1, 3, 4000)])
    ring = DepthFrontEnd(ground="ring", floor_percentile=90.0).floor_height(pts)
    r = np.floor(np.hypot(pts[0], pts[1]) / 0.4).astype(int)
    for i in (3, 10, 17):  # the former rule: per 0.4 m ring of range, the percentile of the heights
        assert np.allclose(ring[r == i], np.percentile(pts[2][r == i], 90.0))
    flat = np.stack([pts[0], pts[1], np.full(4000, 2.0)])
    assert np.allclose(DepthFrontEnd().floor_height(flat), 2.0)  # a flat seabed is its own floor
    with pytest.raises(ValueError, match="ground"):
        DepthFrontEnd(ground="plane")
