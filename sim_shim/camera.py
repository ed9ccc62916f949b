"""The simulated camera: MuJoCo offscreen render (colour and depth from one pass, segmentation from a second)
and the underwater image formation applied from the rendered range.

Image formation (Akkaynak & Treibitz's revised model, per channel c, range R along the ray):
    I_c = J_c · L(R) · exp(−β_D,c · R) + B∞_c · (1 − exp(−β_B,c · R))
J is the rendered (in-air) colour, L an optional lamp falloff, β_D attenuation, β_B backscatter, B∞ the veiling
light. Red has the largest β in every water type, so it fades first. No clock, no bus: a pure renderer.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from sim_shim.mujoco_gl import mujoco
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
               noise_std: float = 0.0, rng: np.random.Generator | None = None,
               normals: np.ndarray | None = None) -> np.ndarray:
    """In-air render (uint8 H×W×3) and range along each ray (m, inf for open water) → underwater image uint8.

    float32 throughout, one colour channel at a time on contiguous H×W planes into preallocated buffers: the same
    operations in the same order on the same values as the whole-image form (J/255 · exp(−β_D·R) [· L] +
    B∞ · (1 − exp(−β_B·R)), plus float32 noise, clipped, ·255 + 0.5, truncated), so the same bytes, at a third of
    its cost: broadcasting a 3-vector over H×W×1 runs numpy's inner loops 3 elements at a time. The noise is
    drawn as before (float64 normals, one per pixel and channel, from `rng`), so the random stream is unchanged;
    `normals`: those draws made already (H×W×3 standard normals, as `rng.standard_normal` gives them), used
    instead of drawing."""
    h, w = range_m.shape
    r = np.where(np.isfinite(range_m), range_m, 1e4).astype(np.float32)
    out = np.empty((h, w, 3), np.float32)
    e = np.empty((h, w), np.float32)
    jc = np.empty((h, w), np.float32)
    for c in range(3):
        np.divide(rgb[..., c], np.float32(255.0), out=jc, dtype=np.float32)  # J
        np.multiply(r, -np.float32(water.beta_d[c]), out=e)
        np.exp(e, out=e)
        jc *= e  # direct
        if lamp is not None:
            jc *= lamp
        np.multiply(r, -np.float32(water.beta_b[c]), out=e)
        np.exp(e, out=e)
        np.subtract(np.float32(1.0), e, out=e)
        e *= np.float32(water.b_inf[c])  # backscatter
        np.add(jc, e, out=out[..., c])
    if noise_std > 0 and (rng is not None or normals is not None):
        # = rng.normal(0, noise_std): 0 + noise_std · z, the same draws
        z = rng.standard_normal(out.shape) if normals is None else normals * 1.0  # (a copy: not scaled in place)
        z *= noise_std
        out += z.astype(np.float32)
    np.clip(out, 0.0, 1.0, out=out)
    out *= np.float32(255.0)
    out += np.float32(0.5)
    return out.astype(np.uint8)


def lamp_falloff(range_m: np.ndarray, ray_cos: np.ndarray, ambient: float = 0.35, ref_m: float = 2.0) -> np.ndarray:
    """Vehicle lamps beside the camera: inverse-square beyond ref_m, cos³ off-axis, over an ambient floor."""
    r = np.where(np.isfinite(range_m), range_m, 1e4)
    return ambient + (1 - ambient) * ray_cos**3 / (1.0 + (r / ref_m) ** 2)


class JerlovLook:
    """The live camera in a Jerlov water type (`[sim] jerlov`): one appearance of sim_shim/appearance.py, drawn
    once from (seed, type) with the type fixed (its water, sun, lamps, particles, noise, blur, colour gains), and
    that model's image formation applied to every frame (`form`), so a dry run records frames in the water the
    datasets' held-out sets use. The per-frame randomness (sensor noise, marine snow, caustics) comes from the
    caller's seeded generator. The JPEG quality stays the profile's `[sim] jpeg_quality`."""

    def __init__(self, water_type: str, seed: int = 0, camera_depth_m: float = 3.0):
        import zlib

        from sim_shim import appearance as look  # appearance imports this module

        self.look = look
        rng = np.random.default_rng([seed, zlib.crc32(f"jerlov:{water_type}".encode())])
        self.appearance = look.sample(rng, camera_depth_m=camera_depth_m, only=[water_type])

    def draws(self, shape: tuple[int, int], rng: np.random.Generator) -> object:
        """Every random number `form` takes for one frame of this size, drawn now from rng, in form's order
        (appearance.frame_draws): the simulator draws them on its segmentation thread while the colour renders."""
        return self.look.frame_draws(self.appearance, shape, rng)

    def form(self, rgb: np.ndarray, range_m: np.ndarray, seg: np.ndarray, ray_cos: np.ndarray,
             rng: np.random.Generator, fx: float, draws: object = None) -> np.ndarray:
        """In-air render, range along each ray (m, inf open water), segmentation, each ray's cosine to the optical
        axis → the underwater image (uint8), as `aquabev sim dataset --appearance random` forms one. draws: the
        frame's random numbers drawn already (`draws`); None: drawn from rng here, the same numbers."""
        out: np.ndarray = self.look.apply(rgb, range_m, seg, ray_cos, self.appearance, rng, fx=fx,
                                          draws=draws)  # type: ignore[arg-type]
        return out


# The culling below hides geoms by rewriting the model's geom groups for the length of one scene update: cameras of
# one model on several threads (the simulator's segmentation camera) take this lock for it, so no update sees
# another's hidden groups and every camera restores the groups it found. A new camera takes it too while it sets
# the model's offscreen size for its GL context.
_SCENE_UPDATE_LOCK = threading.Lock()


class Camera:
    """Renders a named MuJoCo camera offscreen on the CPU (EGL or OSMesa). One instance per thread: its GL context
    is made current in the thread that renders."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int):
        self.model, self.width, self.height = model, width, height
        self.cam_id = model.camera(camera).id
        self.gl = mujoco.GLContext(width, height)
        self.gl.make_current()
        self._closed = False
        self.scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        # the offscreen buffer is made at the model's offwidth × offheight when the context is: at exactly this
        # camera's size it holds only the pixels the viewport renders (the same image; the world's default 640×480
        # buffer cost the 320×180 colour pass ~2 ms of CPU a frame, docs/benchmarks.md)
        with _SCENE_UPDATE_LOCK:
            vis = model.vis.global_
            saved = vis.offwidth, vis.offheight
            vis.offwidth, vis.offheight = width, height
            try:
                self.ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
            finally:
                vis.offwidth, vis.offheight = saved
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
        # View-frustum culling (speed only, the same pixels): a geom whose bounding sphere lies wholly outside the
        # camera's frustum draws no fragment, but llvmpipe still pays for its vertices and draw call, which is most
        # of a frame's cost. Such geoms are moved, for the scene update only, into a geom group nothing else uses
        # and this camera's option hides; the scene then holds only geoms that can reach a pixel, in their order.
        used = set(int(g) for g in model.geom_group)
        free = [g for g in range(len(self.opt.geomgroup)) if g not in used]
        self._hide_group = free[-1] if free else None  # None: no free group, no culling
        if self._hide_group is not None:
            self.opt.geomgroup[self._hide_group] = 0
        rb = np.asarray(model.geom_rbound, float)
        self._rbound = np.where(rb > 0, rb * 1.01 + 0.01, np.inf)  # 0: a plane, infinite (never culled)
        half_v = math.atan(math.tan(fovy / 2) * 1.02)
        half_h = math.atan(math.tan(fovy / 2) * width / height * 1.02)  # MuJoCo: fovy and the viewport's aspect
        self._frustum = (math.cos(half_h), math.sin(half_h), math.cos(half_v), math.sin(half_v))
        self.culled = 0  # geoms left out of the last scene update (for cost measurements)

    def _render(self, data: mujoco.MjData | None, segment: bool) -> None:
        """One pass; data None re-renders the scene of the previous pass (same state, no scene update)."""
        self.gl.make_current()
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = int(segment)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = int(segment)
        if data is not None:
            out = self.outside_frustum(data) if self._hide_group is not None else None
            self.culled = int(out.sum()) if out is not None else 0
            with _SCENE_UPDATE_LOCK:
                if self.culled:
                    groups = self.model.geom_group
                    saved = groups.copy()
                    groups[out] = self._hide_group
                    try:
                        mujoco.mjv_updateScene(self.model, data, self.opt, self.pert, self.mjcam,
                                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
                    finally:
                        groups[:] = saved
                else:
                    mujoco.mjv_updateScene(self.model, data, self.opt, self.pert, self.mjcam,
                                           mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        mujoco.mjr_render(self.viewport, self.scene, self.ctx)
        mujoco.mjr_readPixels(self._rgb, None if segment else self._depth, self.viewport, self.ctx)

    def outside_frustum(self, data: mujoco.MjData) -> np.ndarray:
        """Per model geom: its bounding sphere (MuJoCo's geom_rbound, 1 % + 1 cm larger) lies wholly outside this
        camera's view frustum (side planes 2 % wider, near and far clip planes), so it cannot reach a pixel."""
        rel = (data.geom_xpos - data.cam_xpos[self.cam_id]) @ data.cam_xmat[self.cam_id].reshape(3, 3)
        x, y, fwd = rel[:, 0], rel[:, 1], -rel[:, 2]  # camera frame: x right, y up, looking along -z
        ch, sh, cv, sv = self._frustum
        r = self._rbound
        return ((fwd + r < self.near) | (fwd - r > self.far)
                | (np.abs(x) * ch - fwd * sh > r) | (np.abs(y) * cv - fwd * sv > r))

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
        img = np.flipud(self._rgb)
        # the id colour is the scene geom's index + 1, 24 bits of RGB (a scene holds at most maxgeom < 2^24 geoms)
        seg = img[..., 0].astype(np.int32)
        seg |= img[..., 1].astype(np.int32) << 8
        seg |= img[..., 2].astype(np.int32) << 16
        seg -= 1  # index into scene.geoms, -1 none
        ngeom = self.scene.ngeom
        # class of each scene geom: a model geom's class, 0 (water) for decor and anything not a model geom
        table = np.zeros(ngeom + 1, np.uint8)  # the last entry: no geom
        geoms = self.scene.geoms
        for i in range(ngeom):
            g = geoms[i]
            if g.objtype == int(mujoco.mjtObj.mjOBJ_GEOM):
                table[i] = self.geom_class[g.objid]
        seg[(seg < 0) | (seg >= ngeom)] = ngeom
        return np.take(table, seg)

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
