"""MDDP, the local planner: sampled (v, ω) in a dynamic window, unicycle rollouts, MPPI weighting.

After DDP's `DDPMPPIPlanner` (CORAL's low-level planner): each command pair is rolled out for `steps`
steps with time steps growing linearly from `dt_first_s` to `dt_last_s` (about 2 s), the vehicle's
speed approaching the command under acceleration limits. Costs (each normalised over the admissible
rollouts): obstacle (clearance), goal distance, path distance, orientation to the goal and speed.
Rollouts that come within the hull radius of an obstacle (or leave the map) are dropped; a vehicle
already within it (it drifted, or the obstacle was mapped late) may only take rollouts that get no
closer (turning away on the spot, or moving off), scored by the clearance where they end. The command
is the mean of the admissible commands weighted by exp(−(J − J_min)/λ). If that mean itself collides
(an average of "left" and "right" around an obstacle), the best rollout's command is used instead. No
admissible rollout is a failure. Pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mission.config import MddpConfig
from mission.grid import GridSpec

ESCAPE_SLACK_M = 0.02  # an escaping rollout may come this much closer on its way (cell quantisation)
ESCAPE_BAND_M = 0.05  # the escape rule also holds this far above the hull radius


@dataclass(frozen=True)
class UnicycleState:
    x: float
    y: float
    yaw: float
    v: float = 0.0
    w: float = 0.0


@dataclass
class MddpResult:
    ok: bool
    v: float = 0.0
    w: float = 0.0
    admissible: int = 0
    sampled: int = 0
    reason: str = ""
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


class Mddp:
    def __init__(self, cfg: MddpConfig):
        self.cfg = cfg
        self.dts = np.linspace(cfg.dt_first_s, cfg.dt_last_s, cfg.steps)

    @property
    def horizon_s(self) -> float:
        return float(self.dts.sum())

    def window(self, s: UnicycleState) -> tuple[np.ndarray, np.ndarray]:
        c = self.cfg
        dv, dw = c.a_max * c.window_s, c.alpha_max * c.window_s
        v = np.linspace(max(c.v_min, s.v - dv), min(c.v_max, s.v + dv), c.n_v)
        w = np.linspace(max(-c.w_max, s.w - dw), min(c.w_max, s.w + dw), c.n_w)
        grid_v, grid_w = np.meshgrid(v, w, indexing="ij")
        vv, ww = grid_v.ravel(), grid_w.ravel()
        if c.v_min <= 0.0 <= c.v_max and s.v - dv <= 0.0:
            vv, ww = np.append(vv, 0.0), np.append(ww, 0.0)  # stopping is always a candidate if reachable
        return vv, ww

    def rollout(self, s: UnicycleState, vc: np.ndarray, wc: np.ndarray) -> np.ndarray:
        """Positions and headings (K, steps, 3) of the rollouts of commands (vc, wc)."""
        c = self.cfg
        k = vc.size
        x, y, th = np.full(k, s.x), np.full(k, s.y), np.full(k, s.yaw)
        v, w = np.full(k, s.v), np.full(k, s.w)
        out = np.empty((k, c.steps, 3))
        for i, dt in enumerate(self.dts):
            v = v + np.clip(vc - v, -c.a_max * dt, c.a_max * dt)
            w = w + np.clip(wc - w, -c.alpha_max * dt, c.alpha_max * dt)
            th = th + w * dt
            x = x + v * np.cos(th) * dt
            y = y + v * np.sin(th) * dt
            out[:, i, 0], out[:, i, 1], out[:, i, 2] = x, y, th
        return out

    def plan(
        self,
        s: UnicycleState,
        goal: tuple[float, float],
        clearance: np.ndarray,
        spec: GridSpec,
        path: np.ndarray | None = None,
    ) -> MddpResult:
        """One planning cycle. `clearance` is metres to the nearest obstacle per cell (grid.clearance)."""
        c = self.cfg
        vc, wc = self.window(s)
        traj = self.rollout(s, vc, wc)
        clr = self._clearance_along(traj, clearance, spec)
        min_clr = clr.min(axis=1)
        here = self._clearance_along(np.array([[[s.x, s.y, s.yaw]]]), clearance, spec)[0, 0]
        # within the hull radius, or so close above it that every arc towards the goal dips under it (a vehicle
        # parked at 0.36 m next to a 0.35 m limit stopped for good): take what gets no closer
        escaping = here <= c.hull_radius_m + ESCAPE_BAND_M
        # Already closer to an obstacle than the hull allows (a drift, or an obstacle mapped late): only
        # rollouts that get no closer on the way may be taken (turning away, moving off), never one into it.
        ok = min_clr >= here - ESCAPE_SLACK_M if escaping else min_clr > c.hull_radius_m
        if not ok.any():
            return MddpResult(False, sampled=vc.size, reason="no admissible rollout: every rollout collides")
        idx = np.nonzero(ok)[0]
        t = traj[idx]
        end = t[:, -1, :]
        gx, gy = goal
        goal_d = np.hypot(end[:, 0] - gx, end[:, 1] - gy)
        # escaping, every admissible rollout's minimum is where it starts: score where it ends instead
        obst = np.clip(c.clearance_m - (clr[idx, -1] if escaping else min_clr[idx]), 0.0, None)
        bearing = np.arctan2(gy - end[:, 1], gx - end[:, 0])
        orient = np.abs((end[:, 2] - bearing + np.pi) % (2 * np.pi) - np.pi)
        orient = np.where(goal_d < 0.3, 0.0, orient)
        speed = (c.v_max - vc[idx]) / max(c.v_max, 1e-9)
        if path is not None and len(path) >= 2:
            pathd = _dist_to_polyline(t[:, :, :2].reshape(-1, 2), path).reshape(len(idx), -1).mean(axis=1)
        else:
            pathd = np.zeros(len(idx))
        terms = [
            (c.w_obstacle, obst),
            (c.w_goal, goal_d),
            (c.w_path, pathd),
            (c.w_orientation, orient),
            (c.w_speed, speed),
        ]
        cost = np.zeros(len(idx))
        for wgt, term in terms:
            span = float(term.max() - term.min())
            if wgt and span > 1e-12:
                cost += wgt * (term - term.min()) / span
        wts = np.exp(-(cost - cost.min()) / c.lambda_)
        wts /= wts.sum()
        v, w = float(wts @ vc[idx]), float(wts @ wc[idx])
        best = int(np.argmin(cost))
        mean_traj = self.rollout(s, np.array([v]), np.array([w]))
        mean_clr = self._clearance_along(mean_traj, clearance, spec)
        limit = here - ESCAPE_SLACK_M if escaping else c.hull_radius_m + 1e-12
        if mean_clr.min() < limit:
            v, w = float(vc[idx][best]), float(wc[idx][best])
            mean_traj = t[best : best + 1]
        return MddpResult(True, v, w, admissible=len(idx), sampled=vc.size, trajectory=mean_traj[0, :, :2])

    @staticmethod
    def _clearance_along(traj: np.ndarray, clearance: np.ndarray, spec: GridSpec) -> np.ndarray:
        ix, iy, inside = spec.index(traj[..., 0], traj[..., 1])
        out = np.zeros(traj.shape[:2])
        out[inside] = clearance[ix[inside], iy[inside]]
        return out  # outside the map reads 0: inadmissible


def _dist_to_polyline(p: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    ap = p[:, None, :] - a[None, :, :]
    den = np.maximum((ab * ab).sum(axis=1), 1e-12)
    u = np.clip((ap * ab[None]).sum(axis=2) / den[None], 0.0, 1.0)
    proj = a[None] + u[..., None] * ab[None]
    return np.sqrt(((p[:, None, :] - proj) ** 2).sum(axis=2)).min(axis=1)


def step_unicycle(s: UnicycleState, vc: float, wc: float, dt: float, cfg: MddpConfig) -> UnicycleState:
    """Advance the same unicycle model by dt under the command (for simulation and tests)."""
    v = s.v + max(-cfg.a_max * dt, min(cfg.a_max * dt, vc - s.v))
    w = s.w + max(-cfg.alpha_max * dt, min(cfg.alpha_max * dt, wc - s.w))
    yaw = s.yaw + w * dt
    return UnicycleState(s.x + v * math.cos(yaw) * dt, s.y + v * math.sin(yaw) * dt, yaw, v, w)
