"""Ground truth on the bus from the simulator service over a real Zenoh router: sim/depth and sim/segmentation
with camera/image's stamps, and the latched sim/world_maps where the world's structures and targets are."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.sim.simproc import Collector, run_sim_until, sim_profile


def test_truth_images_and_world_maps(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from sim_shim.truth_messages import grid_fields
    from sim_shim.worlds import make_world

    topics = ("camera/image", "sim/depth", "sim/segmentation", "sim/world_maps")
    c = Collector(bus_client(), topics)
    got = c.got
    prof = sim_profile(tmp_path, world="L-2", truth_images=True)
    ok, rc, out = run_sim_until(router, prof, lambda: c.count("sim/segmentation") >= 6 and c.count("sim/world_maps"),
                                120)
    assert ok, {k: len(v) for k, v in got.items()}
    assert rc == 0, out
    with c.lock:
        stamp = {t: {m.timestamp.ToNanoseconds(): m for m in got[t]} for t in topics[:3]}
        wm = got["sim/world_maps"][0]
    common = set(stamp["camera/image"]) & set(stamp["sim/depth"]) & set(stamp["sim/segmentation"])
    assert len(common) >= 5 and set(stamp["sim/segmentation"]) <= set(stamp["sim/depth"])
    for s in sorted(common)[-3:]:
        d, g = stamp["sim/depth"][s], stamp["sim/segmentation"][s]
        assert (d.encoding, d.width, d.height, d.step, d.frame_id) == ("32FC1", 320, 180, 1280, "camera")
        assert (g.encoding, g.width, g.height, g.step) == ("mono8", 320, 180, 320)
        depth = np.frombuffer(d.data, "<f4").reshape(180, 320)
        seg = np.frombuffer(g.data, np.uint8).reshape(180, 320)
        assert set(np.unique(seg)) <= {0, 1, 2, 3}
        assert (seg == 1).mean() > 0.2  # 1.5 m above the seabed, looking ahead: the seabed fills the lower image
        assert (seg[-20:] > 0).mean() > 0.95  # looking down there: seabed or a structure on it, no open water
        assert np.all(depth[seg > 0] > 0.05) and np.all(depth[seg == 0] == 0)
        assert 0.5 < float(np.median(depth[seg == 1])) < 30
        # the bottom row looks down at the seabed ~1.5 m below: depth along the optical axis a few metres
        assert 0.5 < float(np.median(depth[-1][seg[-1] > 0])) < 6.0

    world = make_world("L-2")
    assert wm.frame_id == "world" and [f.name for f in wm.fields] == ["structure", "target"]
    assert (wm.pose.position.x, wm.pose.position.y) == (world.seabed.n0, world.seabed.e0)
    maps = grid_fields(wm)
    cell = wm.cell_size.x

    def at(layer: str, n: float, e: float) -> float:
        return float(maps[layer][int((n - wm.pose.position.x) / cell), int((e - wm.pose.position.y) / cell)])

    for s in world.structures:
        for p in s.parts:
            assert at("structure", p.center[0], p.center[1]) == 1.0, (s.id, p)
    for t in world.targets:
        assert at("target", t.position[0], t.position[1]) == 1.0 and at("structure", t.position[0], t.position[1]) == 0
    assert at("structure", *world.start[:2]) == 0 and at("target", *world.start[:2]) == 0
    assert 0 < maps["structure"].mean() < 0.2 and 0 < maps["target"].mean() < 0.2


def test_truth_images_off_by_default(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    c = Collector(bus_client(), ("camera/image", "sim/depth"))
    prof = sim_profile(tmp_path, world="pool", truth_images=False)
    ok, _rc, _out = run_sim_until(router, prof, lambda: c.count("camera/image") >= 5, 90)
    assert ok, {k: len(v) for k, v in c.got.items()}
    assert c.count("sim/depth") == 0
