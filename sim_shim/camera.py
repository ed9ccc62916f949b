"""The simulated camera: MuJoCo offscreen render (colour and depth from one pass, segmentation from a second)
and the underwater image formation applied from the rendered range.

Image formation (Akkaynak & Treibitz's revised model, per channel c, range R along the ray):
    I_c = J_c · L(R) · exp(−β_D,c · R) + B∞_c · (1 − exp(−β_B,c · R))
J is the rendered (in-air) colour, L an optional lamp falloff, β_D attenuation, β_B backscatter, B∞ the veiling
light. Red has the largest β in every water type, so it fades first. No clock, no bus: a pure renderer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_shim.mj import mujoco
from sim_shim.worlds.mjcf import seg_class_of_name


@dataclass(frozen=True)
class Water:
    beta_d: tuple[float, float, float]  # attenuation, 1/m, (R, G, B)
    beta_b: tuple[float, float, float]  # backscatter
    b_inf: tuple[float, float, float]  # veiling light, 0..1

    def at_visibility(self, visibility_m: float | None) -> Water:
        """Scale both β so that green keeps 2 % contrast at visibility_m (None: unchanged)."""
        if visibility_m is None:
            return self
        k = (-math.log(0.02) / visibility_m) / self.beta_d[1]
        return Water(tuple(b * k for b in self.beta_d), tuple(b * k for b in self.beta_b), self.b_inf)  # type: ignore[arg-type]


# Loosely after Jerlov's types: open ocean, coastal, turbid harbour; a chlorinated pool.
WATER_TYPES: dict[str, Water] = {
    "ocean": Water((0.32, 0.07, 0.05), (0.25, 0.06, 0.05), (0.02, 0.25, 0.40)),
    "coastal": Water((0.45, 0.18, 0.20), (0.35, 0.15, 0.17), (0.06, 0.32, 0.34)),
    "turbid": Water((1.00, 0.65, 0.72), (0.90, 0.62, 0.70), (0.12, 0.34, 0.30)),
    "pool": Water((0.30, 0.08, 0.07), (0.12, 0.05, 0.05), (0.18, 0.42, 0.50)),
}


def form_image(rgb: np.ndarray, range_m: np.ndarray, water: Water, lamp: np.ndarray | None = None,
               noise_std: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """In-air render (uint8 H×W×3) and range along each ray (m, inf for open water) → underwater image uint8."""
    j = rgb.astype(np.float32) / 255.0
    r = np.where(np.isfinite(range_m), range_m, 1e4).astype(np.float32)[..., None]
    bd = np.asarray(water.beta_d, np.float32)
    bb = np.asarray(water.beta_b, np.float32)
    binf = np.asarray(water.b_inf, np.float32)
    direct = j * np.exp(-bd * r)
    if lamp is not None:
        direct *= lamp[..., None]
    out = direct + binf * (1.0 - np.exp(-bb * r))
    if noise_std > 0 and rng is not None:
        out += rng.normal(0.0, noise_std, size=out.shape).astype(np.float32)
    return (np.clip(out, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def lamp_falloff(range_m: np.ndarray, ray_cos: np.ndarray, ambient: float = 0.35, ref_m: float = 2.0) -> np.ndarray:
    """Vehicle lamps beside the camera: inverse-square beyond ref_m, cos³ off-axis, over an ambient floor."""
    r = np.where(np.isfinite(range_m), range_m, 1e4)
    return ambient + (1 - ambient) * ray_cos**3 / (1.0 + (r / ref_m) ** 2)


class Camera:
    """Renders a named MuJoCo camera offscreen on the CPU (EGL or OSMesa). One instance per thread."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int):
        self.model, self.width, self.height = model, width, height
        self.cam_id = model.camera(camera).id
        self.gl = mujoco.GLContext(width, height)
        self.gl.make_current()
        self._closed = False
        self.scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        self.ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.ctx)
        self.opt = mujoco.MjvOption()
        self.opt.geomgroup[3] = 0  # the vehicle's own hull is never in its picture
        self.mjcam = mujoco.MjvCamera()
        self.mjcam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.mjcam.fixedcamid = self.cam_id
        self.pert = mujoco.MjvPerturb()
        self.viewport = mujoco.MjrRect(0, 0, width, height)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX,
                     mujoco.mjtRndFlag.mjRND_FOG, mujoco.mjtRndFlag.mjRND_HAZE):
            self.scene.flags[flag] = 0
        ext = model.stat.extent
        self.near, self.far = model.vis.map.znear * ext, model.vis.map.zfar * ext
        self._rgb = np.zeros((height, width, 3), np.uint8)
        self._depth = np.zeros((height, width), np.float32)
        self.geom_class = np.array([seg_class_of_name(model.geom(i).name) for i in range(model.ngeom)], np.uint8)
        fovy = math.radians(float(model.cam_fovy[self.cam_id]))
        self.fy = height / 2 / math.tan(fovy / 2)
        self.fx, self.cx, self.cy = self.fy, width / 2, height / 2
        u = (np.arange(width) + 0.5 - self.cx) / self.fx
        v = (np.arange(height) + 0.5 - self.cy) / self.fy
        uu, vv = np.meshgrid(u, v)
        self.ray_scale = np.sqrt(1 + uu**2 + vv**2).astype(np.float32)  # range = z · ray_scale

    def _render(self, data: mujoco.MjData | None, segment: bool) -> None:
        """One pass; data None re-renders the scene of the previous pass (same state, no scene update)."""
        self.gl.make_current()
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = int(segment)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = int(segment)
        if data is not None:
            mujoco.mjv_updateScene(self.model, data, self.opt, self.pert, self.mjcam, mujoco.mjtCatBit.mjCAT_ALL,
                                   self.scene)
        mujoco.mjr_render(self.viewport, self.scene, self.ctx)
        mujoco.mjr_readPixels(self._rgb, None if segment else self._depth, self.viewport, self.ctx)

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(in-air RGB uint8 H×W×3, depth float32 H×W in metres along the optical axis, inf where open water)."""
        self._render(data, segment=False)
        rgb = np.flipud(self._rgb).copy()
        zbuf = np.flipud(self._depth)
        depth = self.near / (1.0 - zbuf * (1.0 - self.near / self.far))
        depth = np.where(zbuf >= 1.0 - 1e-7, np.inf, depth).astype(np.float32)
        return rgb, depth

    def render_segmentation(self, data: mujoco.MjData | None) -> np.ndarray:
        """Class id per pixel (0 water, 1 seabed, 2 structure, 3 target), uint8 H×W. With data None, of the scene
        the last `render` built (the same instant: its scene update is reused)."""
        self._render(data, segment=True)
        img = np.flipud(self._rgb).astype(np.int64)
        seg = img[..., 0] + img[..., 1] * 256 + img[..., 2] * 65536 - 1  # index into scene.geoms, -1 none
        out = np.zeros(seg.shape, np.uint8)
        ok = seg >= 0
        ngeom = self.scene.ngeom
        objtype = np.array([self.scene.geoms[i].objtype for i in range(ngeom)])
        objid = np.array([self.scene.geoms[i].objid for i in range(ngeom)])
        idx = np.clip(seg, 0, max(ngeom - 1, 0))
        is_geom = ok & (objtype[idx] == int(mujoco.mjtObj.mjOBJ_GEOM))
        out[is_geom] = self.geom_class[objid[idx[is_geom]]]
        return out

    def range_of(self, depth: np.ndarray) -> np.ndarray:
        return depth * self.ray_scale

    def close(self) -> None:
        """Free the GL resources in this camera's own context (another camera's context may be current)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            self.gl.make_current()
            self.ctx.free()
            self.gl.free()
        except Exception:
            pass

    def __del__(self) -> None:
        self.close()
