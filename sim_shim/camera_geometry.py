"""Which BEV cells the camera can see: the camera's field of view, its downward tilt and the vehicle's altitude
above a flat seabed, against the BEV grid (bus/bev_grid.py). Pure geometry, no rendering.

The BEV is about the seabed and what stands on it, so a cell the image cannot contain is one the model can only
guess and the mission never fuses (its observability is zero). At 1.0 m depth over a 3.3–5.1 m seabed (the old
mission), a horizontal camera saw the seabed only beyond the BEV's 6.4 m; at 1.4 m altitude it sees 3.0–6.4 m.

`python -m sim_shim.camera_geometry --out docs/figures/camera_geometry.png` draws the side view and the visible
cells for a few altitudes and tilts and prints the share of the grid in view (docs/mission.md).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

import numpy as np

from bus.bev_grid import DEFAULT_GRID, BevGrid
from sim_shim.config import SimConfig


@dataclass(frozen=True)
class CameraView:
    hfov_deg: float
    vfov_deg: float
    tilt_deg: float = 0.0  # downward pitch of the optical axis below the horizontal

    def visible(self, altitude_m: float, grid: BevGrid = DEFAULT_GRID) -> np.ndarray:
        """(rows, cols) bool: the cell centres on a flat seabed altitude_m below the camera that project inside
        the image. Rows run forward (x), columns left to right as bus/bev_grid.py lays them out."""
        x, y = np.meshgrid(*grid_centres(grid), indexing="ij")
        z = np.full_like(x, altitude_m)  # down
        t = math.radians(self.tilt_deg)
        # camera frame: forward along the tilted axis, right, down
        fwd = x * math.cos(t) + z * math.sin(t)
        down = -x * math.sin(t) + z * math.cos(t)
        right = y
        tan_h, tan_v = math.tan(math.radians(self.hfov_deg) / 2), math.tan(math.radians(self.vfov_deg) / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            return (fwd > 0) & (np.abs(right) <= tan_h * fwd) & (np.abs(down) <= tan_v * fwd)

    def seabed_range(self, altitude_m: float) -> tuple[float, float]:
        """(nearest, farthest) forward distance of the seabed in the image's vertical centre line (inf: the
        upper edge looks above the horizon)."""
        half = math.radians(self.vfov_deg) / 2
        t = math.radians(self.tilt_deg)
        lo = t + half  # steepest ray, below the horizontal
        hi = t - half
        near = altitude_m / math.tan(lo) if lo < math.pi / 2 else 0.0
        far = altitude_m / math.tan(hi) if hi > 0 else math.inf
        return near, far


def grid_centres(grid: BevGrid) -> tuple[np.ndarray, np.ndarray]:
    x = (np.arange(grid.rows) + 0.5) * grid.cell_m
    y = -grid.y_half_m + (np.arange(grid.cols) + 0.5) * grid.cell_m
    return x, y


def coverage_table(view_fovs: tuple[float, float], altitudes: list[float], tilts: list[float],
                   grid: BevGrid = DEFAULT_GRID) -> list[tuple[float, float, float, float, float]]:
    """(altitude, tilt, share of the grid in view, nearest, farthest seabed range) for each pair."""
    rows = []
    for a in altitudes:
        for t in tilts:
            v = CameraView(*view_fovs, t)
            near, far = v.seabed_range(a)
            rows.append((a, t, float(v.visible(a, grid).mean()), near, far))
    return rows


def figure(view_fovs: tuple[float, float], altitude_m: float, tilts: list[float], out: str,
           grid: BevGrid = DEFAULT_GRID) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(tilts), figsize=(3.6 * len(tilts), 6.4), squeeze=False)
    for k, t in enumerate(tilts):
        v = CameraView(*view_fovs, t)
        ax = axes[0][k]
        half = math.radians(v.vfov_deg) / 2
        for ang in (math.radians(t) - half, math.radians(t) + half):
            d = altitude_m / math.tan(ang) if ang > 0 else grid.x_max_m * 2
            ax.plot([0, d], [0, -altitude_m if ang > 0 else -d * math.tan(ang)], color="tab:orange")
        ax.axhline(-altitude_m, color="tab:brown")
        ax.plot([0, grid.x_max_m], [-altitude_m - 0.08] * 2, color="tab:blue", lw=4, label="BEV range")
        near, far = v.seabed_range(altitude_m)
        ax.set_xlim(-0.3, grid.x_max_m + 1.0)
        ax.set_ylim(-altitude_m - 0.5, 1.0)
        ax.set_title(f"tilt {t:g}°: seabed {near:.1f}–{'∞' if math.isinf(far) else f'{far:.1f}'} m", fontsize=9)
        ax.set_xlabel("forward (m)")
        if k == 0:
            ax.set_ylabel(f"height above seabed − {altitude_m:g} m")
            ax.legend(fontsize=7, loc="upper right")
        vis = v.visible(altitude_m, grid)
        ax2 = axes[1][k]
        ax2.imshow(vis, origin="lower", extent=(-grid.y_half_m, grid.y_half_m, 0, grid.x_max_m), cmap="Greens",
                   vmin=0, vmax=1.3, aspect="equal")
        ax2.set_title(f"cells in view: {100 * vis.mean():.0f} %", fontsize=9)
        ax2.set_xlabel("lateral (m)")
        if k == 0:
            ax2.set_ylabel("forward (m)")
    fig.suptitle(f"camera {view_fovs[0]:.0f}°×{view_fovs[1]:.0f}° at {altitude_m:g} m above a flat seabed", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim_shim.camera_geometry", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--altitude", type=float, default=1.4, metavar="M", help="altitude for the figure (default 1.4)")
    p.add_argument("--tilts", type=float, nargs="+", default=[0.0, 15.0, 30.0, 45.0], metavar="DEG")
    p.add_argument("--altitudes", type=float, nargs="+", default=[0.9, 1.4, 1.9], metavar="M",
                   help="altitudes for the table (default: the datasets' band 0.9–1.9 m)")
    p.add_argument("--out", metavar="PNG", help="write the figure here")
    a = p.parse_args(argv)
    if not (0 < a.altitude < 50) or any(not (0 < x < 50) for x in a.altitudes):
        print("camera_geometry: altitudes must lie between 0 and 50 m", file=sys.stderr)
        return 2
    if any(not (-10 <= t <= 80) for t in a.tilts):
        print("camera_geometry: tilts must lie between −10° and 80°", file=sys.stderr)
        return 2
    cfg = SimConfig()
    fovs = (cfg.hfov_deg(), cfg.vfov_deg())
    print(f"camera {fovs[0]:.1f}° × {fovs[1]:.1f}°, BEV 0–{DEFAULT_GRID.x_max_m:g} m × ±{DEFAULT_GRID.y_half_m:g} m")
    print("| altitude m | tilt ° | BEV cells in view | seabed from m | to m |")
    print("| --- | --- | --- | --- | --- |")
    for alt, t, share, near, far in coverage_table(fovs, a.altitudes, a.tilts):
        print(f"| {alt:g} | {t:g} | {100 * share:.0f} % | {near:.1f} | {'∞' if math.isinf(far) else f'{far:.1f}'} |")
    if a.out:
        figure(fovs, a.altitude, a.tilts, a.out)
        print(f"figure: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
