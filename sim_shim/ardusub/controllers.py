"""The emulator's mode controllers: pilot sticks, depth hold, position hold, GUIDED targets, SURFACE.

Each produces the normalised 6-axis command (forward, lateral, vertical down+, roll, pitch, yaw) that
ArduSub's motor mixer takes. Gains are plain P(+velocity feedback) loops, good enough to move a model. The
automatic yaw (GUIDED's yaw rate or yaw target, position hold's heading) is closed on the measured body yaw
rate with a PI loop, as ArduSub's attitude controller closes it on the gyro: the command-to-rate relation of a
real hull is neither linear nor known (the MuJoCo BlueROV2 Heavy turns at 1.4 rad/s on a 10 % yaw command),
and an open-loop command made a 0.5 rad/s request spin the vehicle at 3 rad/s.

The controllers read a snapshot of the autopilot (snapshot.py: the model's state, mode, sticks, parameters),
never the emulator itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bus.frames import euler_from_quat, wrap_angle
from sim_shim.ardusub import modes as M
from sim_shim.ardusub.snapshot import Snapshot
from sim_shim.vehicle_model import Command6

GUIDED_VEL_TIMEOUT_S = 3.0  # GUIDED_VEL_TIMEOUT_MS in mode_guided.cpp
FULL_SPEED = (1.0, 0.8, 0.8)  # m/s at command 1.0 (forward, lateral, vertical), as assumed by the gains
KP_POS, KP_VEL, KP_YAW = 0.8, 0.5, 1.5
MAX_AUTO_YAW_RATE = 0.6  # rad/s, the heading controller's rate limit
KP_RATE, KI_RATE = 0.05, 0.4  # the yaw-rate loop: command per rad/s of error, and per rad of error
# The horizontal loops of GUIDED and POSHOLD, as ArduSub's position controller (AC_PosControl): a position P
# loop (PSC_POSXY_P) gives a desired velocity, a velocity PI loop (PSC_VELXY_P/I) closed on the measured
# velocity gives the thrust. The integrator finds the thrust that balances the hull's drag: an open-loop
# "command = v / FULL_SPEED" guess flew the MuJoCo hull at twice a 0.5 m/s target (it makes 1 m/s on 0.2).
KP_POS_XY = 3.0  # 1/s: desired m/s per m of position error
KP_VEL_XY, KI_VEL_XY = 0.6, 0.6  # command per m/s of velocity error, and per m of it (integrated)
VEL_I_MAX = 0.3  # the integrator's share of the command


@dataclass
class GuidedTarget:
    position: tuple[float, float, float] | None
    velocity: tuple[float, float, float] | None
    yaw: float | None
    yaw_rate: float | None
    stamp_s: float


def _clip(v: float) -> float:
    return max(-1.0, min(1.0, v)) if math.isfinite(v) else 0.0


class Controller:
    def __init__(self) -> None:
        self.guided: GuidedTarget | None = None
        self.hold_pos: tuple[float, float, float] | None = None
        self.hold_depth: float | None = None
        self.hold_yaw: float | None = None
        self._rate_i = 0.0  # the yaw-rate loop's integrator (a yaw command)
        self._rate_t: float | None = None
        self._vel_i = (0.0, 0.0)  # the horizontal velocity loop's integrator (NED command)
        self._vel_t: float | None = None

    def yaw_rate_command(self, target: float, measured: float, t: float) -> float:
        """The PI yaw-rate loop: the yaw command that holds `target` rad/s given the measured rate."""
        dt = 0.0 if self._rate_t is None else max(0.0, min(t - self._rate_t, 0.2))
        self._rate_t = t
        err = target - measured
        self._rate_i = max(-1.0, min(1.0, self._rate_i + KI_RATE * err * dt))
        return _clip(KP_RATE * err + self._rate_i)

    def on_mode(self, snap: Snapshot, mode: int) -> None:
        st = snap.model
        yaw = euler_from_quat(st.orientation)[2]
        self.hold_pos, self.hold_depth, self.hold_yaw = st.position_ned, st.position_ned[2], yaw
        self._vel_i, self._vel_t = (0.0, 0.0), None
        if mode == M.GUIDED:  # GUIDED starts by holding where it is
            self.guided = GuidedTarget(st.position_ned, None, yaw, None, snap.t_s)

    def expire(self, t: float) -> None:
        g = self.guided
        if g is not None and g.velocity is not None and t - g.stamp_s > GUIDED_VEL_TIMEOUT_S:
            g.velocity = (0.0, 0.0, 0.0)
            g.yaw_rate = 0.0 if g.yaw_rate is not None else None

    def command(self, snap: Snapshot) -> Command6:
        st = snap.model
        t = snap.t_s
        yaw = euler_from_quat(st.orientation)[2]
        pf, pl, pv, pyaw = snap.pilot
        mode = snap.mode
        if mode in (M.MANUAL, M.STABILIZE, M.ACRO):
            return (pf, pl, pv, 0.0, 0.0, pyaw)
        if mode in (M.ALT_HOLD, M.SURFTRAK):
            if abs(pv) > 0.02 or self.hold_depth is None:
                self.hold_depth = st.position_ned[2]
                vert = pv
            else:
                vert = self._vertical(self.hold_depth, st.position_ned[2], st.velocity_ned[2], None)
            return (pf, pl, vert, 0.0, 0.0, pyaw)
        if mode == M.SURFACE:
            vert = -0.6 if st.position_ned[2] > -snap.param("SURFACE_DEPTH") / 100.0 else 0.0
            return (pf, pl, vert, 0.0, 0.0, pyaw)
        if mode == M.GUIDED and self.guided is not None:
            g = self.guided
            return self._track(
                st.position_ned,
                st.velocity_ned,
                (yaw, st.body_rates[2], t),
                g.position,
                g.velocity,
                g.yaw,
                g.yaw_rate,
                snap.param("WPNAV_SPEED") / 100.0,
                pyaw,
            )
        if mode in (M.POSHOLD, M.AUTO, M.CIRCLE, M.GUIDED):
            if any(abs(v) > 0.02 for v in (pf, pl)):
                self.hold_pos = st.position_ned
            return self._track(
                st.position_ned,
                st.velocity_ned,
                (yaw, st.body_rates[2], t),
                self.hold_pos,
                None,
                self.hold_yaw,
                None,
                snap.param("WPNAV_SPEED") / 100.0,
                pyaw,
            )
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    @staticmethod
    def _vertical(target: float, z: float, vz: float, v_ff: float | None) -> float:
        vd = KP_POS * (target - z) + (v_ff or 0.0)
        vd = max(-0.5, min(0.5, vd))
        return _clip((vd + KP_VEL * (vd - vz)) / FULL_SPEED[2])

    def _track(
        self,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        attitude: tuple[float, float, float],  # yaw, measured yaw rate, time (s)
        p_t: tuple[float, float, float] | None,
        v_t: tuple[float, float, float] | None,
        yaw_t: float | None,
        yaw_rate_t: float | None,
        speed: float,
        pilot_yaw: float,
    ) -> Command6:
        vn, ve, vd = v_t if v_t is not None else (0.0, 0.0, 0.0)
        if p_t is not None:
            vn += KP_POS_XY * (p_t[0] - pos[0])
            ve += KP_POS_XY * (p_t[1] - pos[1])
            vd += KP_POS * (p_t[2] - pos[2])
        h = math.hypot(vn, ve)
        if h > speed and p_t is not None:
            vn, ve = vn * speed / h, ve * speed / h
        yaw, rate, t = attitude
        dt = 0.0 if self._vel_t is None else max(0.0, min(t - self._vel_t, 0.2))
        self._vel_t = t
        en, ee = vn - vel[0], ve - vel[1]
        i_n, i_e = (
            max(-VEL_I_MAX, min(VEL_I_MAX, i + KI_VEL_XY * e * dt)) for i, e in zip(self._vel_i, (en, ee), strict=True)
        )
        self._vel_i = (i_n, i_e)
        an, ae = KP_VEL_XY * en + i_n, KP_VEL_XY * ee + i_e  # normalised thrust, NED
        vd = vd + KP_VEL * (vd - vel[2])
        c, s = math.cos(yaw), math.sin(yaw)
        fwd, lat = c * an + s * ae, -s * an + c * ae
        if abs(pilot_yaw) > 0.02:  # pilot yaw overrides the auto yaw (mode_guided.cpp)
            r, self._rate_i = pilot_yaw, 0.0
        elif yaw_rate_t is not None:
            r = self.yaw_rate_command(yaw_rate_t, rate, t)
        elif yaw_t is not None:
            want = max(-MAX_AUTO_YAW_RATE, min(MAX_AUTO_YAW_RATE, KP_YAW * wrap_angle(yaw_t - yaw)))
            r = self.yaw_rate_command(want, rate, t)
        else:
            r = 0.0
        return (
            _clip(fwd),
            _clip(lat),
            _clip(vd / FULL_SPEED[2]),
            0.0,
            0.0,
            _clip(r),
        )
