"""Pose EKF: position and velocity in the world frame (NED) and yaw → `NavState`.

State x = [n, e, d, vn, ve, vd, yaw], constant-velocity process with white-acceleration noise. Inputs:
attitude yaw, depth, DVL velocity (body FRD, rotated by the estimated yaw), LOCAL_POSITION_NED when
ArduSub has a position, and the commanded velocity as a weak prior. Every measurement is gated by its
Mahalanobis distance (chi-square quantile of its size) and rejections are counted; when one input is
rejected N times in its last 2N (divergence), that part of the state is re-initialised from it. The pose
is marked invalid, with a reason, when depth or yaw is missing for longer than their timeouts, the
horizontal uncertainty is too large, or the state is not finite. Pure: each call carries its own time.

The filter is numpy alone: the prediction is filterpy's KalmanFilter.predict (the same dot products in the
same order, so the same bits) and the chi-square gates come from `chi2_quantile`, so starting the vehicle
imports neither filterpy nor scipy (about 1.5 s of CPU at every start, issue #13).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from bus.frames import quat_from_euler, wrap_angle
from bus.messages import NavState
from vehicle.config import EkfConfig

N, E, D, VN, VE, VD, YAW = range(7)
# The first measurement of an input (and the first after a re-initialisation) has no state to be gated
# against, so it must lie in a physical range: above the rated depth and near the surface, within 10 km of
# the origin, angles within a turn. Later ones also pass the Mahalanobis gate.
FIRST_DEPTH_RANGE_M = (-5.0, 350.0)
FIRST_POSITION_BOUND_M = 1e4
ANGLE_BOUND_RAD = 2 * math.pi  # ATTITUDE gives -π..π; anything past a full turn is not an angle
# Velocities and rates past these are not measurements of a BlueROV2 (top speed ~1.5 m/s; the autopilot's gyro
# saturates at 2000 °/s = 35 rad/s). Checked before any arithmetic: the commanded velocity is not gated, so a
# finite 1e300 would otherwise carry the published pose 1e300 m away with valid=True (found by tests/fuzz/).
VELOCITY_BOUND_M_S = 20.0
YAW_RATE_BOUND_RAD_S = 50.0


def _chi2_sf(x: float, k: int) -> float:
    """P(X > x) for a chi-square X of k = 1, 2 or 3 degrees of freedom (closed forms)."""
    h = x / 2
    if k == 2:
        return math.exp(-h)
    tail = math.erfc(math.sqrt(h))
    return tail if k == 1 else tail + math.sqrt(4 * h / math.pi) * math.exp(-h)


def _chi2_pdf(x: float, k: int) -> float:
    return x ** (k / 2 - 1) * math.exp(-x / 2) / (2 ** (k / 2) * math.gamma(k / 2))


def chi2_quantile(p: float, k: int) -> float:
    """The p-quantile of a chi-square of k = 1, 2 or 3 degrees of freedom (scipy.stats.chi2.ppf to a few
    ulps, tests/vehicle/test_vehicle_ekf.py): Newton on the upper tail, kept inside a shrinking bracket."""
    if k not in (1, 2, 3) or not 0.0 < p < 1.0:
        raise ValueError(f"chi2_quantile: p in (0, 1) and k in 1..3, got p={p}, k={k}")
    q = 1.0 - p
    if k == 2:
        return -2.0 * math.log(q)
    lo, hi = 0.0, -2.0 * math.log(q) + 2.0 * k  # sf(lo) = 1 > q > sf(hi)
    x = 0.5 * (lo + hi)
    for _ in range(200):
        f = _chi2_sf(x, k) - q
        if f > 0:
            lo = x
        else:
            hi = x
        nx = x + f / _chi2_pdf(x, k)
        if not lo < nx < hi:
            nx = 0.5 * (lo + hi)
        if abs(nx - x) <= 2e-16 * x:
            return nx
        x = nx
    return x


class _Filter:
    """The state and covariance, and filterpy's KalmanFilter.predict without the copies nobody reads."""

    def __init__(self, dim_x: int):
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        self.x = np.dot(F, self.x)
        self.P = np.dot(np.dot(F, self.P), F.T) + Q  # filterpy scales by alpha² = 1.0: exact, left out


class PoseEkf:
    def __init__(self, cfg: EkfConfig):
        self.cfg = cfg
        self.kf = _Filter(7)
        self._gates = {k: chi2_quantile(cfg.gate_probability, k) for k in (1, 2, 3)}
        self.accepted: dict[str, int] = {}
        self.yaw_rate = 0.0  # rad/s, from the last attitude: the yaw's process input
        self.rejected: dict[str, int] = {}
        self._recent: dict[str, deque[bool]] = {}  # per input: rejected? for its last 2N measurements
        self.roll = 0.0
        self.pitch = 0.0
        self.reset()

    def reset(self) -> None:
        self.kf.x = np.zeros((7, 1))
        self.kf.P = np.diag([100.0, 100.0, 100.0, 1.0, 1.0, 1.0, 10.0])
        self.t_ns: int | None = None
        self.last_depth_ns: int | None = None
        self.last_yaw_ns: int | None = None
        self.have_xy = False
        self.have_yaw = False
        self.have_depth = False
        self.resets = getattr(self, "resets", -1) + 1

    # --- prediction ---------------------------------------------------------------------------------
    def predict(self, t_ns: int) -> None:
        if self.t_ns is None:
            self.t_ns = t_ns
            return
        dt = (t_ns - self.t_ns) / 1e9
        if dt <= 0:
            return  # out-of-order measurements are applied at the filter's time
        dt = min(dt, 1.0)
        F = np.eye(7)
        F[N, VN] = F[E, VE] = F[D, VD] = dt
        q = self.cfg.accel_noise_m_s2**2
        Q = np.zeros((7, 7))
        for p, v in ((N, VN), (E, VE), (D, VD)):
            Q[p, p] = q * dt**4 / 4
            Q[p, v] = Q[v, p] = q * dt**3 / 2
            Q[v, v] = q * dt**2
        Q[YAW, YAW] = (self.cfg.yaw_rate_noise_rad_s * dt) ** 2
        self.kf.predict(F=F, Q=Q)
        # the gyro's yaw rate (ATTITUDE.yawspeed) drives the yaw between attitude fixes: without it a turning
        # vehicle's yaw innovations (0.06 rad in 0.1 s at 0.6 rad/s) fail the gate and the yaw lags behind
        self.kf.x[YAW, 0] = wrap_angle(float(self.kf.x[YAW, 0]) + self.yaw_rate * dt)
        self.t_ns = t_ns

    # --- updates --------------------------------------------------------------------------------------
    def _update(
        self,
        name: str,
        z: np.ndarray,
        H: np.ndarray,
        R: np.ndarray,
        angle_row: int | None = None,
        gate: bool = True,
    ) -> bool:
        x, P = self.kf.x, self.kf.P
        y = z - H @ x
        if angle_row is not None:
            y[angle_row, 0] = wrap_angle(float(y[angle_row, 0]))
        S = H @ P @ H.T + R
        try:
            d2 = (y.T @ np.linalg.solve(S, y)).item()
        except np.linalg.LinAlgError:
            d2 = math.inf
        if gate and not (d2 <= self._gates[len(z)]):
            self.rejected[name] = self.rejected.get(name, 0) + 1
            recent = self._note(name, True)
            if sum(recent) >= self.cfg.divergence_rejects:
                self._reinit(name)  # diverged from this input: take the next one as it is
            return False
        K = P @ H.T @ np.linalg.inv(S)
        self.kf.x = x + K @ y
        I_KH = np.eye(7) - K @ H
        self.kf.P = I_KH @ P @ I_KH.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
        self.kf.x[YAW, 0] = wrap_angle(float(self.kf.x[YAW, 0]))
        self.accepted[name] = self.accepted.get(name, 0) + 1
        self._note(name, False)
        return True

    def _note(self, name: str, rejected: bool) -> deque[bool]:
        d = self._recent.setdefault(name, deque(maxlen=2 * self.cfg.divergence_rejects))
        d.append(rejected)
        return d

    def _reinit(self, name: str) -> None:
        self._recent.pop(name, None)
        self.resets += 1
        rows = {"depth": [D, VD], "yaw": [YAW], "position": [N, E], "dvl": [VN, VE, VD]}.get(name, list(range(7)))
        for r in rows:
            self.kf.P[r, :] = 0.0
            self.kf.P[:, r] = 0.0
            self.kf.P[r, r] = 100.0
        if name == "depth":
            self.have_depth = False
        elif name == "yaw":
            self.have_yaw = False
        elif name == "position":
            self.have_xy = False

    def _reject(self, name: str) -> bool:
        self.rejected[name] = self.rejected.get(name, 0) + 1
        return False

    def update_depth(self, t_ns: int, depth_m: float) -> bool:
        if not math.isfinite(depth_m):
            return self._reject("nonfinite")
        first = not self.have_depth
        if first and not FIRST_DEPTH_RANGE_M[0] <= depth_m <= FIRST_DEPTH_RANGE_M[1]:
            return self._reject("depth")
        self.predict(t_ns)
        H = np.zeros((1, 7))
        H[0, D] = 1.0
        if first:
            self.kf.x[D, 0] = depth_m
        ok = self._update("depth", np.array([[depth_m]]), H, np.array([[self.cfg.depth_std_m**2]]), gate=not first)
        if ok:
            self.have_depth, self.last_depth_ns = True, t_ns
        return ok

    def update_attitude(self, t_ns: int, roll: float, pitch: float, yaw: float, yaw_rate: float | None = None) -> bool:
        """Roll, pitch and yaw from the autopilot's attitude; its yaw rate (when given, and finite) becomes the
        rate the yaw is predicted with until the next attitude."""
        if not all(math.isfinite(v) for v in (roll, pitch, yaw)):
            return self._reject("nonfinite")
        if not all(abs(v) <= ANGLE_BOUND_RAD for v in (roll, pitch, yaw)):
            return self._reject("yaw")
        self.predict(t_ns)
        if yaw_rate is not None and math.isfinite(yaw_rate):
            if abs(yaw_rate) <= YAW_RATE_BOUND_RAD_S:
                self.yaw_rate = float(yaw_rate)
            else:
                self._reject("yaw_rate")
        self.roll, self.pitch = roll, pitch
        H = np.zeros((1, 7))
        H[0, YAW] = 1.0
        first = not self.have_yaw
        if first:
            self.kf.x[YAW, 0] = yaw
            self.kf.P[YAW, YAW] = self.cfg.yaw_std_rad**2
        ok = self._update(
            "yaw", np.array([[yaw]]), H, np.array([[self.cfg.yaw_std_rad**2]]), angle_row=0, gate=not first
        )
        if ok:
            self.have_yaw, self.last_yaw_ns = True, t_ns
        return ok

    def update_dvl(self, t_ns: int, v_body: tuple[float, float, float], std: float | None = None) -> bool:
        """DVL velocity in the body frame (x forward, y right, z down), rotated by the estimated yaw."""
        if not all(math.isfinite(v) for v in v_body):
            return self._reject("nonfinite")
        if not all(abs(v) <= VELOCITY_BOUND_M_S for v in v_body):
            return self._reject("dvl")
        if not self.have_yaw:
            return False
        self.predict(t_ns)
        yaw = float(self.kf.x[YAW, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        v_world = np.array([[c * v_body[0] - s * v_body[1]], [s * v_body[0] + c * v_body[1]], [v_body[2]]])
        H = np.zeros((3, 7))
        H[0, VN] = H[1, VE] = H[2, VD] = 1.0
        r = (std or self.cfg.dvl_std_m_s) ** 2
        return self._update("dvl", v_world, H, np.eye(3) * r)

    def update_position(self, t_ns: int, n: float, e: float) -> bool:
        """Horizontal position from ArduSub's LOCAL_POSITION_NED (only when it has a position)."""
        if not (math.isfinite(n) and math.isfinite(e)):
            return self._reject("nonfinite")
        first = not self.have_xy
        if first and not (abs(n) <= FIRST_POSITION_BOUND_M and abs(e) <= FIRST_POSITION_BOUND_M):
            return self._reject("position")
        self.predict(t_ns)
        H = np.zeros((2, 7))
        H[0, N] = H[1, E] = 1.0
        if first:
            self.kf.x[N, 0], self.kf.x[E, 0] = n, e
        ok = self._update("position", np.array([[n], [e]]), H, np.eye(2) * self.cfg.position_std_m**2, gate=not first)
        if ok:
            self.have_xy = True
        return ok

    def update_command_velocity(self, t_ns: int, v_world: tuple[float, float, float]) -> bool:
        """The commanded velocity as a weak prior (not gated: it is a hint, with a large variance)."""
        if not all(math.isfinite(v) and abs(v) <= VELOCITY_BOUND_M_S for v in v_world):
            return self._reject("command")
        self.predict(t_ns)
        H = np.zeros((3, 7))
        H[0, VN] = H[1, VE] = H[2, VD] = 1.0
        return self._update(
            "command",
            np.array(v_world, dtype=float).reshape(3, 1),
            H,
            np.eye(3) * self.cfg.command_velocity_std_m_s**2,
            gate=False,
        )

    # --- output ---------------------------------------------------------------------------------------
    def validity(self, now_ns: int) -> tuple[bool, str]:
        x, P = self.kf.x, self.kf.P
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            self.reset()
            return False, "diverged (non-finite state)"
        if self.last_depth_ns is None or (now_ns - self.last_depth_ns) / 1e9 > self.cfg.depth_timeout_s:
            return False, "no depth"
        if self.last_yaw_ns is None or (now_ns - self.last_yaw_ns) / 1e9 > self.cfg.yaw_timeout_s:
            return False, "no attitude"
        if not self.have_xy:
            return False, "no horizontal position"
        std = math.sqrt(max(P[N, N], P[E, E]))
        if std > self.cfg.max_position_std_m:
            return False, f"horizontal uncertainty {std:.1f} m"
        return True, ""

    def state(self, now_ns: int) -> NavState:
        """The pose at now_ns (predicted forward from the last measurement, without changing the filter)."""
        x = self.kf.x[:, 0].copy()
        if self.t_ns is not None and now_ns > self.t_ns:
            dt = min((now_ns - self.t_ns) / 1e9, 1.0)
            x[N : D + 1] += x[VN : VD + 1] * dt
        valid, reason = self.validity(now_ns)
        yaw = wrap_angle(float(x[YAW]))
        return NavState(
            stamp_ns=now_ns,
            position=(float(x[N]), float(x[E]), float(x[D])),
            orientation=quat_from_euler(self.roll, self.pitch, yaw),
            velocity=(float(x[VN]), float(x[VE]), float(x[VD])),
            yaw=yaw,
            covariance=[float(v) for v in self.kf.P.reshape(-1)],
            valid=valid,
            reason=reason,
        )
