"""World description → MJCF (MuJoCo's XML): seabed height field with a sand texture, structures, targets,
lights and the vehicle. Geom names carry the class: `seabed`, `struct<id>_<k>`, `target<id>_<k>`, `rov_*`."""

from __future__ import annotations

import math

import numpy as np

from sim_shim.vehicle_mujoco import ned_to_mj, vehicle_mjcf
from sim_shim.worlds.model import Part, World

SEG_WATER, SEG_SEABED, SEG_STRUCTURE, SEG_TARGET = 0, 1, 2, 3
EXTENT_M = 10.0  # MuJoCo's znear/zfar are fractions of the model extent: near 0.05 m, far 60 m
ZNEAR_M, ZFAR_M = 0.05, 60.0
TILE_CELLS = 8


def seg_class_of_name(name: str) -> int:
    if name.startswith("seabed"):
        return SEG_SEABED
    if name.startswith("struct"):
        return SEG_STRUCTURE
    if name.startswith("target"):
        return SEG_TARGET
    return SEG_WATER


def _fmt(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(f"{float(x):.5g}" for x in v)


def _geom(name: str, p: Part, material: str) -> str:
    pos = ned_to_mj(p.center)
    half = -p.yaw / 2  # NED yaw about down = MuJoCo rotation about up by -yaw
    quat = (math.cos(half), 0.0, 0.0, math.sin(half))
    return (f'<geom name="{name}" type="{p.shape}" pos="{_fmt(pos)}" size="{_fmt(p.size)}" quat="{_fmt(quat)}" '
            f'material="{material}"/>')


def _seabed_xml(world: World) -> tuple[str, str]:
    sb = world.seabed
    cn, ce = (sb.n0 + sb.n1) / 2, (sb.e0 + sb.e1) / 2
    rn, re_ = (sb.n1 - sb.n0) / 2, (sb.e1 - sb.e0) / 2
    if sb.flat:
        d = float(sb.depth.max())
        return "", (f'<geom name="seabed" type="box" pos="{cn:g} {-ce:g} {-d - 0.05:g}" size="{rn:g} {re_:g} 0.05" '
                    f'material="mat_seabed"/>')
    # Tiles of TILE_CELLS × TILE_CELLS cells sharing their edge samples: a ray through a height field tests
    # the cells under its bounding box, so small tiles keep long rays (sonar) cheap. Rows of our grid (east
    # ascending) go in as MuJoCo hfield rows unchanged, columns along x (north): the orientation is checked
    # against mj_ray in tests/sim/test_worlds.py.
    h_all = -sb.depth
    rows, cols = h_all.shape
    assets, geoms = [], []
    for i0 in range(0, rows - 1, TILE_CELLS):
        for j0 in range(0, cols - 1, TILE_CELLS):
            h = h_all[i0:i0 + TILE_CELLS + 1, j0:j0 + TILE_CELLS + 1]
            lo, hi = float(h.min()), float(h.max())
            elev = max(hi - lo, 1e-3)
            data = (h - lo) / elev
            name = f"seabed_{i0 // TILE_CELLS}_{j0 // TILE_CELLS}"
            tn0, te0 = sb.n0 + j0 * sb.cell_m, sb.e0 + i0 * sb.cell_m
            rx, ry = (h.shape[1] - 1) * sb.cell_m / 2, (h.shape[0] - 1) * sb.cell_m / 2
            values = " ".join(f"{v:.5f}" for v in data.ravel())
            assets.append(f'<hfield name="{name}" nrow="{h.shape[0]}" ncol="{h.shape[1]}" '
                          f'size="{rx:g} {ry:g} {elev:.5g} 0.5" elevation="{values}"/>')
            geoms.append(f'<geom name="{name}" type="hfield" hfield="{name}" '
                         f'pos="{tn0 + rx:g} {-(te0 + ry):g} {lo:.5g}" material="mat_seabed"/>')
    asset, geom = "".join(assets), "".join(geoms)
    return asset, geom


def world_mjcf(world: World, fovy_deg: float = 50.0, offscreen: tuple[int, int] = (640, 480),
               camera_tilt_deg: float = 0.0) -> str:
    materials: dict[tuple[str, tuple[float, ...]], str] = {}

    def material(p: Part) -> str:
        key = (p.material, tuple(round(c, 3) for c in p.rgba))
        if key not in materials:
            materials[key] = f"mat_{p.material or 'part'}{len(materials)}"
        return materials[key]

    geoms = []
    for s in world.structures:
        geoms += [_geom(f"struct{s.id}_{k}", p, material(p)) for k, p in enumerate(s.parts)]
    for t in world.targets:
        geoms += [_geom(f"target{t.id}_{k}", p, material(p)) for k, p in enumerate(t.parts)]
    hf_asset, seabed_geom = _seabed_xml(world)
    sb = world.seabed
    tex = {"rock": "tex_rock", "coral": "tex_coral", "bed": "tex_bed", "wall": "tex_tile"}
    mats = []
    for (kind, rgba), name in materials.items():
        tx = tex.get(kind)
        mats.append(f'<material name="{name}" rgba="{_fmt(rgba)}" specular="0.1" shininess="0.1"'
                    + (f' texture="{tx}" texrepeat="2 2"' if tx else "") + "/>")
    n, e, d, yaw = world.start
    rov_body, rov_act = vehicle_mjcf((n, e, d), yaw, fovy_deg, camera_tilt_deg)
    size_n, size_e = sb.n1 - sb.n0, sb.e1 - sb.e0
    sun_z = -world.surface_depth + 5
    return f"""<mujoco model="{world.id}">
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 -9.81" density="0" viscosity="0" integrator="implicitfast"/>
  <statistic extent="{EXTENT_M}" center="0 0 0"/>
  <visual>
    <global offwidth="{offscreen[0]}" offheight="{offscreen[1]}"/>
    <quality shadowsize="0" offsamples="0"/>
    <map znear="{ZNEAR_M / EXTENT_M:g}" zfar="{ZFAR_M / EXTENT_M:g}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
    <rgba haze="0 0 0 1"/>
  </visual>
  <asset>
    <texture name="tex_sand" type="2d" builtin="flat" mark="random" random="0.35" width="512" height="512"
             rgb1="{_fmt(sb.rgb1)}" rgb2="{_fmt(sb.rgb2)}" markrgb="{_fmt(sb.rgb2)}"/>
    <texture name="tex_rock" type="2d" builtin="flat" mark="random" random="0.5" width="128" height="128"
             rgb1="1 1 1" markrgb="0.6 0.6 0.6"/>
    <texture name="tex_coral" type="2d" builtin="checker" mark="random" random="0.3" width="64" height="64"
             rgb1="1 1 1" rgb2="0.8 0.8 0.8" markrgb="0.5 0.5 0.5"/>
    <texture name="tex_bed" type="2d" builtin="flat" mark="random" random="0.6" width="128" height="128"
             rgb1="1 1 1" markrgb="0.3 0.3 0.3"/>
    <texture name="tex_tile" type="2d" builtin="checker" width="64" height="64" rgb1="1 1 1" rgb2="0.85 0.9 0.95"/>
    <material name="mat_seabed" texture="tex_sand" texrepeat="{size_n / 2:.3g} {size_e / 2:.3g}" specular="0"
              shininess="0"/>
    {hf_asset}
    {"".join(mats)}
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 {sun_z:g}" dir="0.2 0.1 -1" diffuse="0.55 0.55 0.55"
           specular="0 0 0" castshadow="false"/>
    {seabed_geom}
    {"".join(geoms)}
    {rov_body}
  </worldbody>
  <actuator>{rov_act}</actuator>
</mujoco>
"""
