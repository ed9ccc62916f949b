"""Mission reports from a recording: the executed trajectory over the true world and the final maps.

Reads only the MCAP (sim/truth, map/*, mission/status), so a report can be made again later from the
recording alone: `aquabev report RECORDING.mcap --out DIR`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bus import codec
from bus.mcap_read import iter_messages


def grid_to_array(g: Any) -> tuple[dict[str, np.ndarray], tuple[float, float, float, float]]:
    """A world-frame foxglove.Grid → {field: (rows=y, cols=x) array}, extent (x0, x1, y0, y1)."""
    n_f = len(g.fields)
    cols = g.column_count
    rows = len(g.data) // max(g.row_stride, 1)
    arr = np.frombuffer(g.data, dtype=np.float32).reshape(rows, cols, n_f)
    out = {f.name: arr[:, :, f.offset // 4] for f in g.fields}
    x0, y0 = g.pose.position.x, g.pose.position.y
    return out, (x0, x0 + cols * g.cell_size.x, y0, y0 + rows * g.cell_size.y)


def summarize(path: str | Path) -> dict[str, Any]:
    traj: list[tuple[float, float]] = []
    targets: dict[int, dict[str, Any]] = {}
    last_maps: dict[str, Any] = {}
    status = None
    collisions = 0
    world = ""
    for m in iter_messages(path):
        if m.topic == "sim/truth":
            t = codec.decode("sim/truth", m.data)
            traj.append((t.position[0], t.position[1]))
            collisions = max(collisions, t.collisions)
            world = t.world_id
            for tg in t.targets:
                targets[tg.id] = {"position": tg.position, "radius_m": tg.radius_m, "covered": tg.covered}
        elif m.topic.startswith("map/"):
            last_maps[m.topic] = m.data
        elif m.topic == "mission/status":
            status = codec.decode("mission/status", m.data)
    return {
        "trajectory": traj,
        "targets": targets,
        "maps": last_maps,
        "status": status,
        "collisions": collisions,
        "world": world,
    }


def write_report(recording: str | Path, out_dir: str | Path, title: str = "") -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = summarize(recording)
    written: list[Path] = []

    fig, ax = plt.subplots(figsize=(7, 7))
    if "map/structure" in s["maps"]:
        g = codec.decode("map/structure", s["maps"]["map/structure"])
        fields, (x0, x1, y0, y1) = grid_to_array(g)
        f = next(iter(fields.values()))
        # Grid x (columns) is north, y (rows) is east: draw north up, east to the right.
        ax.imshow(f.T, origin="lower", extent=(y0, y1, x0, x1), cmap="Greys", alpha=0.6, vmin=0, vmax=1)
    if s["trajectory"]:
        tr = np.array(s["trajectory"])
        ax.plot(tr[:, 1], tr[:, 0], "-", color="tab:blue", lw=1.5, label="trajectory")
        ax.plot(tr[0, 1], tr[0, 0], "o", color="tab:green", label="start")
        ax.plot(tr[-1, 1], tr[-1, 0], "s", color="tab:red", label="end")
    for tid, t in s["targets"].items():
        n, e = t["position"]
        c = "tab:orange" if t["covered"] else "tab:purple"
        ax.add_patch(plt.Circle((e, n), t["radius_m"], color=c, alpha=0.35))
        ax.annotate(str(tid), (e, n), fontsize=7, ha="center", va="center")
    covered = sum(t["covered"] for t in s["targets"].values())
    st = s["status"]
    if st is not None and st.targets_total:  # the mission's own count is the metric the run reports
        covered_text = f"{st.targets_covered}/{st.targets_total} clusters covered (mission; orange: sim truth)"
    else:
        covered_text = f"{covered}/{len(s['targets'])} targets covered"
    ax.set_title(title or f"{s['world']}: {covered_text}, {s['collisions']} collisions", fontsize=10)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    p = out / "trajectory.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    written.append(p)

    for topic, data in s["maps"].items():
        g = codec.decode(topic, data)
        fields, (x0, x1, y0, y1) = grid_to_array(g)
        for name, arr in fields.items():
            fig, ax = plt.subplots(figsize=(6, 6))
            im = ax.imshow(arr.T, origin="lower", extent=(y0, y1, x0, x1), cmap="viridis", vmin=0, vmax=1)
            ax.set_title(f"final {topic} ({name})")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            fig.colorbar(im, ax=ax, shrink=0.8)
            p = out / f"{topic.replace('/', '_')}_{name}.png"
            fig.savefig(p, dpi=100, bbox_inches="tight")
            plt.close(fig)
            written.append(p)
    summary = {
        "world": s["world"],
        "collisions": s["collisions"],
        "targets": s["targets"],
        "trajectory_points": len(s["trajectory"]),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=list))
    return written
