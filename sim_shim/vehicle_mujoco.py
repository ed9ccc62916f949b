"""The BlueROV2 Heavy in MuJoCo: rigid body, near-neutral buoyancy, linear + quadratic damping per axis, and
eight vectored T200 thrusters in the Heavy layout as MuJoCo actuators behind a 6-axis mixer.

It implements the VehicleModel interface of docs/interfaces.md (`reset`, `step`, `state`). Frames: the world is
NED and the body FRD at this interface; inside MuJoCo the world is NWU (x north, y west, z up) and the body FLU,
a rotation by π about x of both (`ned_to_mj`, `quat_ned_to_mj`). Parameters follow von Benzon et al. (2022),
"An open-source benchmark simulator: control of a BlueROV2 underwater robot".

The water surface is NED depth 0 (MuJoCo z = 0). Near it (`SURFACE_BAND_M`) the hull's buoyancy falls with the
part of the hull out of the water, and each thruster's thrust with its own immersion (a propeller out of the
water pushes nothing), so the vehicle floats at the surface with a sliver of hull above it, and full up thrust
cannot lift it out. Deeper than the band nothing of this runs: the physics there is exactly what it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_shim.mujoco_gl import mujoco

MASS_KG = 13.5
INERTIA = (0.26, 0.23, 0.37)
HULL_HALF = (0.229, 0.288, 0.127)  # 457 × 575 × 254 mm
ADDED_MASS_XY, ADDED_MASS_Z, ADDED_INERTIA = 9.1, 14.6, 0.12  # MuJoCo armature: translation is world-aligned
LIN_DAMP = np.array([4.03, 6.22, 5.18, 0.07, 0.07, 0.07])  # X_u Y_v Z_w K_p M_q N_r
QUAD_DAMP = np.array([18.18, 21.66, 36.99, 1.55, 1.55, 1.55])
BUOYANCY_EXCESS = 0.005  # buoyancy exceeds weight by 0.5 %: near neutral, floats up slowly
COB_ABOVE_COM_M = 0.02  # righting moment in roll and pitch
THRUST_MAX_N = 40.0  # T200 at 16 V, forward/reverse averaged
THRUSTER_TAU_S = 0.05
GRAVITY = 9.81
# The water surface: within this centre depth of it the hull (half height 0.127 m upright, at most 0.39 m tilted)
# or a thruster (at most 0.27 m from the centre, plus its 0.05 m ramp) may be out of the water; deeper, the
# surface is never computed.
SURFACE_BAND_M = 0.5
THRUSTER_IMMERSION_M = 0.1  # a thruster's thrust goes from all to none over this much depth about the surface
# Heave damping while the hull pierces the surface (wave making): about 0.6 of critical for the stiffness of the
# buoyancy lost with height (m·g per hull height) and the heave mass with added mass, so the vehicle settles at
# the surface instead of bobbing.
SURFACE_HEAVE_DAMP = 150.0  # N·s/m
CAMERA_POS_FRD = (0.235, 0.0, 0.0)
SONAR_POS_FRD = (0.235, 0.0, 0.10)

# Thrusters in FRD: position, thrust direction. 1-4 horizontal at 45° (vectored), 5-8 vertical.
_S = 1 / math.sqrt(2)
THRUSTERS_FRD: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = [
    ((0.156, 0.111, 0.0), (_S, -_S, 0.0)),
    ((0.156, -0.111, 0.0), (_S, _S, 0.0)),
    ((-0.156, 0.111, 0.0), (_S, _S, 0.0)),
    ((-0.156, -0.111, 0.0), (_S, -_S, 0.0)),
    ((0.120, 0.218, -0.05), (0.0, 0.0, 1.0)),
    ((0.120, -0.218, -0.05), (0.0, 0.0, 1.0)),
    ((-0.120, 0.218, -0.05), (0.0, 0.0, 1.0)),
    ((-0.120, -0.218, -0.05), (0.0, 0.0, 1.0)),
]


try:  # the contract's own ModelState (sim_shim/vehicle_model.py), once the vehicle branch is merged
    from sim_shim.vehicle_model import ModelState  # type: ignore[import-not-found]
except ImportError:

    @dataclass
    class ModelState:  # type: ignore[no-redef]
        """Field-compatible with sim_shim/vehicle_model.py's ModelState."""

        position_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m
        orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w: body FRD in NED
        velocity_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s
        body_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)  # FRD, rad/s


def _f3(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def ned_to_mj(p: np.ndarray | tuple[float, ...]) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    return a * np.array([1.0, -1.0, -1.0])


mj_to_ned = ned_to_mj  # the same rotation by π about x


def quat_ned_to_mj(q_xyzw: tuple[float, float, float, float]) -> np.ndarray:
    """(x, y, z, w) body FRD in NED → MuJoCo (w, x, y, z) body FLU in NWU."""
    x, y, z, w = q_xyzw
    return np.array([w, x, -y, -z])


def quat_mj_to_ned(q_wxyz: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = (float(v) for v in q_wxyz)
    return (x, -y, -z, w)


def allocation_matrix() -> np.ndarray:
    """6×8: thrust of each thruster (N) → body wrench (Fx Fy Fz Mx My Mz) in FRD."""
    a = np.zeros((6, len(THRUSTERS_FRD)))
    for i, (p, d) in enumerate(THRUSTERS_FRD):
        a[:3, i] = d
        a[3:, i] = np.cross(p, d)
    return a


def mixer_matrix() -> np.ndarray:
    """8×6 motor factors: the pseudo-inverse of the allocation, each axis scaled so a full command saturates
    its strongest motor (as ArduSub's 6-DOF mixer does)."""
    m = np.linalg.pinv(allocation_matrix())
    return m / np.abs(m).max(axis=0, keepdims=True)


MIXER = mixer_matrix()
# Command axes (forward, lateral, vertical-down, roll, pitch, yaw) are the FRD wrench axes in order.


def mix(command6: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Normalised 6-axis command in [-1, 1] → eight motor outputs in [-1, 1], scaled down together on saturation."""
    c = np.clip(np.asarray(command6, dtype=float), -1.0, 1.0)
    u = MIXER @ c
    peak = np.abs(u).max()
    return u / peak if peak > 1.0 else u


def camera_xyaxes(tilt_deg: float) -> str:
    """MJCF `xyaxes` of the camera in the body (FLU): image right is the body's right (-y); image up is the
    body's up turned forward by the tilt, so the view axis (-z of the camera) is forward and `tilt_deg` down."""
    t = math.radians(tilt_deg)
    return f"0 -1 0 {math.sin(t):.9g} 0 {math.cos(t):.9g}"


def vehicle_mjcf(pos_ned: tuple[float, float, float], yaw: float, fovy_deg: float = 50.0,
                 camera_tilt_deg: float = 0.0) -> tuple[str, str]:
    """(worldbody XML of the vehicle, actuator XML). The camera `rov_cam` looks forward, pitched down by
    `camera_tilt_deg` (the profile's `[camera].tilt_deg`; bus/frames.py camera_to_body is the same mount)."""
    p = ned_to_mj(pos_ned)
    q = quat_ned_to_mj((0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))
    sites, acts = [], []
    for i, (tp, td) in enumerate(THRUSTERS_FRD):
        sp, sd = ned_to_mj(tp), ned_to_mj(td)
        sites.append(f'<site name="rov_thr{i + 1}" pos="{sp[0]:g} {sp[1]:g} {sp[2]:g}" '
                     f'zaxis="{sd[0]:g} {sd[1]:g} {sd[2]:g}" size="0.02"/>')
        acts.append(f'<general name="thruster{i + 1}" site="rov_thr{i + 1}" gear="0 0 {THRUST_MAX_N:g} 0 0 0" '
                    f'dyntype="filter" dynprm="{THRUSTER_TAU_S:g}" ctrllimited="true" ctrlrange="-1 1"/>')
    cam, son = ned_to_mj(CAMERA_POS_FRD), ned_to_mj(SONAR_POS_FRD)
    body = f"""
    <body name="rov" pos="{p[0]:.4f} {p[1]:.4f} {p[2]:.4f}" quat="{q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}">
      <freejoint name="rov_free"/>
      <inertial pos="0 0 0" mass="{MASS_KG}" diaginertia="{INERTIA[0]} {INERTIA[1]} {INERTIA[2]}"/>
      <geom name="rov_hull" type="box" size="{HULL_HALF[0]} {HULL_HALF[1]} {HULL_HALF[2]}" mass="0"
            rgba="0.1 0.1 0.12 1" group="3" contype="1" conaffinity="1"/>
      <camera name="rov_cam" pos="{cam[0]:g} {cam[1]:g} {cam[2]:g}" xyaxes="{camera_xyaxes(camera_tilt_deg)}"
              fovy="{fovy_deg:.6f}"/>
      <site name="rov_sonar" pos="{son[0]:g} {son[1]:g} {son[2]:g}" size="0.02"/>
      {"".join(sites)}
    </body>"""
    return body, "".join(acts)


class MuJoCoVehicle:
    """The dynamic VehicleModel: owns the world's MjModel/MjData (built from the world's MJCF)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self.body = model.body("rov").id
        jnt = model.joint("rov_free")
        self.qadr, self.vadr = int(jnt.qposadr[0]), int(jnt.dofadr[0])
        self.act = np.array([model.actuator(f"thruster{i + 1}").id for i in range(len(THRUSTERS_FRD))])
        self.dt = float(model.opt.timestep)
        self.motors = np.zeros(len(THRUSTERS_FRD))
        self._thr_pos_flu = np.array([ned_to_mj(tp) for tp, _ in THRUSTERS_FRD])  # body FLU (the same flip)
        self._alloc_flu = THRUST_MAX_N * allocation_matrix() * np.array([1, -1, -1, 1, -1, -1])[:, None]  # FRD→FLU
        self.act_state = np.array([int(model.actuator_actadr[a]) for a in self.act])  # the filtered thrust
        model.dof_armature[self.vadr:self.vadr + 6] = (ADDED_MASS_XY, ADDED_MASS_XY, ADDED_MASS_Z, *[ADDED_INERTIA] * 3)
        # views into MjData's own buffers, made once: each physics step reads and writes through them instead of
        # looking the arrays up again (the same memory, so the same numbers)
        self._rot = data.xmat[self.body].reshape(3, 3)  # body FLU → world NWU
        self._xpos = data.xpos[self.body]
        self._v = data.qvel[self.vadr:self.vadr + 3]
        self._w = data.qvel[self.vadr + 3:self.vadr + 6]
        self._frc = data.xfrc_applied[self.body, :3]
        self._trq = data.xfrc_applied[self.body, 3:]

    # --- the VehicleModel interface ------------------------------------------------------------
    def reset(self, position_ned: tuple[float, float, float], yaw: float) -> None:
        self.set_pose(position_ned, (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))
        self.data.qvel[self.vadr:self.vadr + 6] = 0.0
        self.data.act[:] = 0.0
        self.data.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def step(self, dt_s: float, command6: tuple[float, ...] | np.ndarray) -> None:
        """Advance the physics by dt_s (whole physics steps, at least one) with the command held."""
        self.motors = mix(command6)
        self.data.ctrl[self.act] = self.motors
        for _ in range(max(1, round(dt_s / self.dt))):
            self._apply_hydrodynamics()
            mujoco.mj_step(self.model, self.data)

    def state(self) -> ModelState:
        d = self.data
        pos = mj_to_ned(d.qpos[self.qadr:self.qadr + 3])
        q = quat_mj_to_ned(d.qpos[self.qadr + 3:self.qadr + 7])
        vel = mj_to_ned(d.qvel[self.vadr:self.vadr + 3])
        rates = mj_to_ned(d.qvel[self.vadr + 3:self.vadr + 6])  # body FLU → FRD
        return ModelState(position_ned=_f3(pos), orientation=q, velocity_ned=_f3(vel), body_rates=_f3(rates))

    # --- helpers -------------------------------------------------------------------------------
    def set_pose(self, position_ned: tuple[float, float, float], q_xyzw: tuple[float, float, float, float]) -> None:
        self.data.qpos[self.qadr:self.qadr + 3] = ned_to_mj(position_ned)
        self.data.qpos[self.qadr + 3:self.qadr + 7] = quat_ned_to_mj(q_xyzw)

    def _apply_hydrodynamics(self) -> None:
        """Damping in the body frame and buoyancy at the centre of buoyancy, as forces on the body. Written out
        (no np.cross/concatenate) because it runs every physics step: the same arithmetic, a third of the time."""
        rot = self._rot  # body FLU → world NWU (a view of d.xmat)
        v_body = rot.T @ self._v
        w_body = self._w
        tau_v = -(_LIN_V + _QUAD_V * np.abs(v_body)) * v_body  # diagonal: the same in FLU and FRD
        tau_w = -(_LIN_W + _QUAD_W * np.abs(w_body)) * w_body
        f = rot @ tau_v
        m = rot @ tau_w
        buoy = _F_BUOY
        z = self._xpos[2]  # NWU: up; the surface is z = 0
        if z > -SURFACE_BAND_M:
            buoy *= self._surface(rot, z, f, m)
        f[2] += buoy  # buoyancy up (NWU z)
        m[0] += rot[1, 2] * COB_ABOVE_COM_M * buoy  # r_cob × (0, 0, F), r_cob = rot · (0, 0, COB)
        m[1] -= rot[0, 2] * COB_ABOVE_COM_M * buoy
        self._frc[:] = f
        self._trq[:] = m

    def _surface(self, rot: np.ndarray, z: float, f: np.ndarray, m: np.ndarray) -> float:
        """Near the surface: takes from the wrench (f, m; world, in place) the thrust of each thruster's dry part
        and returns the submerged fraction of the hull (the part of the buoyancy left). The hull is the box; its
        vertical half extent in the world grows with roll and pitch, and its submerged fraction is linear in the
        draft (exact for an upright box). The lost thrust is taken after the thrusters' lag, at once, as a
        propeller breaking the surface loses it. While the hull pierces the surface, heave is damped more."""
        h = abs(rot[2, 0]) * HULL_HALF[0] + abs(rot[2, 1]) * HULL_HALF[1] + abs(rot[2, 2]) * HULL_HALF[2]
        submerged = min(1.0, max(0.0, (h - z) / (2.0 * h)))
        if 0.0 < submerged < 1.0:  # the hull pierces the surface: heaving makes waves, which take the energy
            f[2] -= SURFACE_HEAVE_DAMP * self.data.qvel[self.vadr + 2]
        dry = (0.5 + (z + self._thr_pos_flu @ rot[2]) / THRUSTER_IMMERSION_M).clip(0.0, 1.0)  # NWU z of each
        if dry.max() > 0.0:
            lost = self._alloc_flu @ (self.data.act[self.act_state] * dry)  # body FLU wrench, N and N·m
            f -= rot @ lost[:3]
            m -= rot @ lost[3:]
        return submerged


_LIN_V, _LIN_W, _QUAD_V, _QUAD_W = LIN_DAMP[:3], LIN_DAMP[3:], QUAD_DAMP[:3], QUAD_DAMP[3:]
_F_BUOY = MASS_KG * GRAVITY * (1 + BUOYANCY_EXCESS)
