"""The high-level planner, called at decision points: one interface, two backends.

`offline` (the default) is deterministic and is not a VLM: the next uncovered centroid along the
chain, else the frontier piece of the explored map with the best information gain per metre of path.
`openai` asks any OpenAI-compatible
chat-completions endpoint, sending the rendered map image as a data URL plus the task text, and reads
a JSON waypoint; an unparseable or invalid answer, or an endpoint that fails after its retries, is
counted and answered by `offline` instead. Every call is counted (`PlannerStats.calls`).
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
import urllib.error
import urllib.request
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from mission.config import OpenAIConfig, PlannerConfig
from mission.grid import GridSpec, wavefront_distance
from mission.maps import Pose2D
from mission.targets import Track


@dataclass
class Waypoint:
    x: float
    y: float
    source: str  # "chain", "frontier", "vlm"
    note: str = ""


@dataclass
class DecisionContext:
    """What the planner sees at one decision point."""

    pose: Pose2D
    reason: str  # start | arrival | stuck | local_failure | rejected
    chain: list[Track]
    spec: GridSpec
    free: np.ndarray  # traversable cells (obstacles inflated by the hull)
    reach: np.ndarray  # free cells connected to the vehicle
    explored: np.ndarray  # explored cells (bool)
    geofence: tuple[float, float, float, float]
    feedback: list[str] = field(default_factory=list)  # verifier feedback, newest last
    rejected: list[tuple[float, float]] = field(default_factory=list)
    visited: list[tuple[float, float]] = field(default_factory=list)  # waypoints already reached
    approach_m: float = 0.8  # a target counts as approachable when a reachable cell lies this close to it
    image_png: bytes | None = None  # filled by the caller for backends that look at the map

    def inside(self, x: float, y: float) -> bool:
        x0, y0, x1, y1 = self.geofence
        return x0 <= x <= x1 and y0 <= y <= y1

    def task_text(self) -> str:
        p = self.pose
        lines = [
            "You are the high-level planner of an underwater vehicle exploring a reef to find and visit"
            " targets. The image is a top-down map in the world frame: north (x) up, east (y) right. Dark"
            " cells are obstacles, light cells explored space, grey unexplored, numbered dots the target"
            " chain (green covered, red not), the arrow the vehicle.",
            f"Map extent: x {self.spec.x_min:.1f}..{self.spec.x_min + self.spec.nx * self.spec.cell:.1f} m,"
            f" y {self.spec.y_min:.1f}..{self.spec.y_min + self.spec.ny * self.spec.cell:.1f} m.",
            f"Vehicle at x={p.x:.2f} y={p.y:.2f}, heading {math.degrees(p.yaw):.0f} deg (0 = north, 90 = east).",
            f"Geofence: x {self.geofence[0]}..{self.geofence[2]}, y {self.geofence[1]}..{self.geofence[3]}.",
            f"Decision point: {self.reason}.",
            "Target chain (in order): "
            + (
                "; ".join(
                    f"#{i + 1} at ({t.x:.2f}, {t.y:.2f}) {'covered' if t.covered else 'not covered'}"
                    for i, t in enumerate(self.chain)
                )
                or "none found yet"
            ),
        ]
        if self.feedback:
            lines.append("Your previous waypoints were rejected: " + " ".join(self.feedback))
        lines.append(
            'Think step by step, then answer with one JSON object only: {"x": <m>, "y": <m>, "reason": "..."}'
            " giving the next waypoint: the next uncovered target along the chain, or unexplored space."
        )
        return "\n".join(lines)


@dataclass
class PlannerStats:
    calls: int = 0  # every high-level planner invocation (CORAL's "VLM calls")
    requests: int = 0  # HTTP requests sent (retries included)
    invalid_answers: int = 0
    endpoint_failures: int = 0
    fallbacks: int = 0


class Planner(ABC):
    name = "planner"

    def __init__(self) -> None:
        self.stats = PlannerStats()

    def propose(self, ctx: DecisionContext) -> Waypoint | None:
        self.stats.calls += 1
        return self._propose(ctx)

    @abstractmethod
    def _propose(self, ctx: DecisionContext) -> Waypoint | None: ...


class OfflinePlanner(Planner):
    """Deterministic rule planner. Not a VLM: it stands in for one where none is configured."""

    name = "offline"

    def __init__(self, cfg: PlannerConfig):
        super().__init__()
        self.cfg = cfg

    def _propose(self, ctx: DecisionContext) -> Waypoint | None:
        for i, t in enumerate(ctx.chain):
            if t.covered or not ctx.inside(t.x, t.y):
                continue  # a track outside the search area (a false detection, or beyond it) is not offered
            xy = approach(ctx, t.x, t.y, ctx.approach_m)
            if xy is not None and not _near_any(*xy, ctx.rejected + ctx.visited, 1.0):
                return Waypoint(*xy, "chain", f"next uncovered target #{i + 1}")
        return best_frontier(ctx, self.cfg)


def approach(ctx: DecisionContext, x: float, y: float, radius_m: float) -> tuple[float, float] | None:
    """The centroid itself when reachable, else the reachable cell nearest to it within radius_m."""
    c = ctx.spec.cell_of(x, y)
    if c is None:
        return None
    if ctx.reach[c]:
        return x, y
    r = int(np.ceil(radius_m / ctx.spec.cell))
    i0, j0 = max(c[0] - r, 0), max(c[1] - r, 0)
    sub = ctx.reach[i0 : c[0] + r + 1, j0 : c[1] + r + 1]
    ii, jj = np.nonzero(sub)
    if ii.size == 0:
        return None
    cx, cy = ctx.spec.center(ii + i0, jj + j0)
    d = np.hypot(cx - x, cy - y)
    k = int(np.argmin(d))
    return (float(cx[k]), float(cy[k])) if d[k] <= radius_m else None


def frontier_mask(ctx: DecisionContext) -> np.ndarray:
    """Explored, reachable cells with an unexplored 4-neighbour, inside the geofence."""
    unk = (~ctx.explored).astype(np.uint8)
    near_unknown = cv2.dilate(unk, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)).astype(bool)
    m = ctx.explored & near_unknown & ctx.reach
    ix, iy = np.nonzero(m)
    x, y = ctx.spec.center(ix, iy)
    x0, y0, x1, y1 = ctx.geofence
    inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    out = np.zeros_like(m)
    out[ix[inside], iy[inside]] = True
    return out


FRONTIER_PIECE_M = 2.0
MIN_PIECE_CELLS = 3


@dataclass
class FrontierCluster:
    x: float  # the waypoint: the cluster's cell nearest its centroid
    y: float
    cells: int
    gain_cells: int  # unexplored cells inside the geofence within gain_radius_m of the waypoint
    path_m: float  # along free space from the vehicle
    score: float


def frontier_clusters(ctx: DecisionContext, cfg: PlannerConfig) -> list[FrontierCluster]:
    """Connected frontier clusters, each scored by information gain per metre of path (CORAL's choice):
    gain = unexplored cells inside the geofence within `gain_radius_m` of the cluster's waypoint; cost =
    the path length through free space plus `frontier_cost_offset_m` (so that a pocket next to the vehicle
    does not beat open reef a few metres on), times a mild preference for the current heading. Clusters
    with less gain than `min_gain_fraction` of that disc are pockets the camera has simply not looked into
    from close by; they are left out, and do not keep the exploration from completing."""
    fm = frontier_mask(ctx)
    n, labels = cv2.connectedComponents(fm.astype(np.uint8), connectivity=8)
    if n <= 1:
        return []
    tile = max(1, int(round(FRONTIER_PIECE_M / ctx.spec.cell)))
    spec = ctx.spec
    start = spec.cell_of(ctx.pose.x, ctx.pose.y)
    if start is None:
        return []
    reach = ctx.reach.copy()
    reach[start] = True
    dist = wavefront_distance(reach, start, fm)
    # unexplored cells inside the geofence, summed over a disc around each cell (box filter of the count)
    ix, iy = np.meshgrid(np.arange(spec.nx), np.arange(spec.ny), indexing="ij")
    cx, cy = spec.center(ix, iy)
    x0, y0, x1, y1 = ctx.geofence
    unknown = (~ctx.explored & (cx >= x0) & (cx <= x1) & (cy >= y0) & (cy <= y1)).astype(np.float32)
    r = max(1, int(round(cfg.gain_radius_m / spec.cell)))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)).astype(np.float32)
    gain_map = cv2.filter2D(unknown, -1, disc, borderType=cv2.BORDER_CONSTANT)
    min_gain = cfg.min_gain_fraction * float(disc.sum())
    out: list[FrontierCluster] = []
    fx, fy = np.nonzero(labels)
    # a connected frontier is cut into pieces of about FRONTIER_PIECE_M, each a candidate of its own: the
    # first fan's frontier is one long arc, and one waypoint for all of it would retire it all at once
    nt = spec.ny // tile + 1
    key = (labels[fx, fy].astype(np.int64) * (spec.nx // tile + 1) + fx // tile) * nt + fy // tile
    keys, inverse = np.unique(key, return_inverse=True)
    for k in range(len(keys)):
        sel = inverse == k
        if int(sel.sum()) < MIN_PIECE_CELLS:
            continue
        ci, cj = fx[sel], fy[sel]
        d = dist[ci, cj]
        ok = d >= 0
        if not ok.any():
            continue
        wx, wy = spec.center(ci, cj)
        mx, my = float(wx.mean()), float(wy.mean())
        j = int(np.argmin(np.hypot(wx - mx, wy - my)))
        gain = float(gain_map[ci[j], cj[j]])
        if gain < min_gain:
            continue
        path = float(d[ok].min()) * spec.cell if d[j] < 0 else float(d[j]) * spec.cell
        bearing = math.atan2(float(wy[j]) - ctx.pose.y, float(wx[j]) - ctx.pose.x)
        heading = 0.75 + 0.25 * math.cos(bearing - ctx.pose.yaw)
        score = gain / (path + cfg.frontier_cost_offset_m) * heading
        out.append(FrontierCluster(float(wx[j]), float(wy[j]), int(sel.sum()), int(gain), path, score))
    return sorted(out, key=lambda c: (-c.score, c.x, c.y))


def best_frontier(ctx: DecisionContext, cfg: PlannerConfig) -> Waypoint | None:
    """The best-scoring frontier cluster at least min_frontier_m away, not one already visited or rejected."""
    for c in frontier_clusters(ctx, cfg):
        far = math.hypot(c.x - ctx.pose.x, c.y - ctx.pose.y) >= cfg.min_frontier_m
        if far and not _near_any(c.x, c.y, ctx.rejected + ctx.visited, 1.0):
            return Waypoint(c.x, c.y, "frontier", f"frontier: gain {c.gain_cells} cells over {c.path_m:.1f} m")
    return None


def _near_any(x: float, y: float, pts: list[tuple[float, float]], r: float) -> bool:
    return any(math.hypot(x - a, y - b) < r for a, b in pts)


class AnswerError(ValueError):
    """The model's answer is not a usable waypoint."""


def parse_answer(content: str, spec: GridSpec) -> Waypoint:
    """Read {"x", "y"} (or {"waypoint": [x, y] | {x, y}}) from a model answer, fences and prose allowed."""
    m = re.search(r"\{.*\}", content, re.S)
    if not m:
        raise AnswerError(f"no JSON object in the answer: {content[:80]!r}")
    try:
        obj = json.loads(m.group(0))
    except json.JSONDecodeError as e:
        raise AnswerError(f"answer is not valid JSON: {e}") from None
    if not isinstance(obj, dict):
        raise AnswerError("answer is not a JSON object")
    wp = obj.get("waypoint", obj)
    if isinstance(wp, list | tuple) and len(wp) == 2:
        x, y = wp
    elif isinstance(wp, dict) and "x" in wp and "y" in wp:
        x, y = wp["x"], wp["y"]
    else:
        raise AnswerError('answer has no "x" and "y"')
    if isinstance(x, bool) or isinstance(y, bool) or not isinstance(x, int | float) or not isinstance(y, int | float):
        raise AnswerError(f"waypoint coordinates are not numbers: {x!r}, {y!r}")
    x, y = float(x), float(y)
    if not (math.isfinite(x) and math.isfinite(y)) or spec.cell_of(x, y) is None:
        raise AnswerError(f"waypoint ({x}, {y}) is outside the map")
    note = obj.get("reason", "") if isinstance(obj.get("reason", ""), str) else ""
    return Waypoint(x, y, "vlm", note[:200])


class OpenAIPlanner(Planner):
    """Any OpenAI-compatible chat-completions endpoint, with the map image as a data URL."""

    name = "openai"

    def __init__(
        self,
        cfg: PlannerConfig,
        fallback: Planner | None = None,
        env: dict[str, str] | None = None,
        log: Callable[[str], None] | None = None,
    ):
        super().__init__()
        self.cfg = cfg
        oc: OpenAIConfig = cfg.openai
        env = dict(os.environ) if env is None else env
        self.base_url = (oc.base_url or env.get("OPENAI_BASE_URL") or "https://api.openai.com/v1").rstrip("/")
        self.model = oc.model or env.get("OPENAI_MODEL") or "gpt-4o-mini"
        self.api_key = env.get(oc.api_key_env, "")
        self.oc = oc
        self.fallback = fallback or OfflinePlanner(cfg)
        self.log = log or (lambda _m: None)
        self.last_error = ""

    def request_body(self, ctx: DecisionContext) -> dict:
        content: list[dict] = [{"type": "text", "text": ctx.task_text()}]
        if ctx.image_png is not None:
            url = "data:image/png;base64," + base64.b64encode(ctx.image_png).decode()
            content.append({"type": "image_url", "image_url": {"url": url}})
        return {
            "model": self.model,
            "messages": [
                {"role": "system", "content": "You plan waypoints for an underwater exploration robot."},
                {"role": "user", "content": content},
            ],
            "response_format": {"type": "json_object"},
            "temperature": self.oc.temperature,
            "max_tokens": self.oc.max_tokens,
        }

    def _post(self, body: dict) -> dict:
        headers = {"Content-Type": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        req = urllib.request.Request(self.base_url + "/chat/completions", json.dumps(body).encode(), headers)
        with urllib.request.urlopen(req, timeout=self.oc.timeout_s) as resp:  # noqa: S310 - configured endpoint
            return json.loads(resp.read())

    def _propose(self, ctx: DecisionContext) -> Waypoint | None:
        body = self.request_body(ctx)
        reply = None
        for attempt in range(self.oc.retries + 1):
            self.stats.requests += 1
            try:
                reply = self._post(body)
                break
            except (urllib.error.URLError, TimeoutError, ConnectionError, json.JSONDecodeError, OSError) as e:
                self.last_error = f"{self.base_url}: attempt {attempt + 1}: {type(e).__name__}: {e}"
                self.log(self.last_error)
        if reply is None:
            self.stats.endpoint_failures += 1
            return self._fall_back(ctx)
        try:
            content = reply["choices"][0]["message"]["content"]
            if not isinstance(content, str):
                raise AnswerError("message content is not text")
            return parse_answer(content, ctx.spec)
        except (KeyError, IndexError, TypeError) as e:
            self.last_error = f"reply is not a chat completion: {type(e).__name__}: {e}"
        except AnswerError as e:
            self.last_error = str(e)
        self.stats.invalid_answers += 1
        self.log(f"invalid planner answer: {self.last_error}")
        return self._fall_back(ctx)

    def _fall_back(self, ctx: DecisionContext) -> Waypoint | None:
        self.stats.fallbacks += 1
        return self.fallback._propose(ctx)


def make_planner(cfg: PlannerConfig, log: Callable[[str], None] | None = None) -> Planner:
    return OpenAIPlanner(cfg, log=log) if cfg.backend == "openai" else OfflinePlanner(cfg)
