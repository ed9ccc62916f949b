"""The truth front end (`[sim].truth_bev`): the simulator publishes `perception/bev` of every camera frame, with
its stamp, in perception's grid layout, and its fields are the world-geometry labels the dataset stores for the
same view (`geom_*`), bit for bit; ViewLabeler's per-view culling leaves the areas identical."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.sim.simproc import Collector, run_sim_until, sim_profile


def decoded(g):  # type: ignore[no-untyped-def]
    """perception/bev → fields, checking the layout perception publishes (perception/bev.py BevCore.process)."""
    from bus import bev_grid
    from perception.bev import BUS_FIELDS

    assert g.frame_id == "bev" and [f.name for f in g.fields] == list(BUS_FIELDS)
    assert g.column_count == bev_grid.DEFAULT_GRID.rows and g.cell_stride == 4 * len(BUS_FIELDS)
    assert (g.pose.position.x, g.pose.position.y) == (0.0, -bev_grid.DEFAULT_GRID.y_half_m)
    fields = bev_grid.from_foxglove(g)
    for v in fields.values():
        assert v.dtype == np.float32 and set(np.unique(v)) <= {0.0, 1.0}
    return fields


def dataset_labels(sim, fx: float, fy: float):  # type: ignore[no-untyped-def]
    """GeometryLabeler exactly as sim_shim/dataset.py calls it, on a fresh labeler (no culling)."""
    from sim_shim import truth

    pos, r = sim.camera_pose()
    return truth.GeometryLabeler(sim.world, sim.model).labels(sim.data, pos, r, fx, fy, 320, 180)


def test_published_grid_equals_the_dataset_geometry_labels(tmp_path: Path) -> None:
    """A small dataset of L-1, then the truth front end's grid at each frame's pose: equal to its geom_* labels."""
    from sim_shim import dataset, truth
    from sim_shim.config import SimConfig
    from sim_shim.simulator import Simulator
    from sim_shim.truth_messages import truth_bev_grid

    man = dataset.generate(tmp_path / "ds", ["L-1"], 6, seed=0, progress=False)
    sim = Simulator(SimConfig(world="L-1"), render=False)
    view = truth.ViewLabeler(sim.world, sim.model)
    fx, fy, _, _ = sim.config.intrinsics()
    totals = dict.fromkeys(truth.FIELDS, 0)
    try:
        for f in man["frames"]:
            sim.set_pose(tuple(f["pose"]["position"]), f["pose"]["yaw"])
            g = truth_bev_grid(f["stamp_ns"], truth.view_labels(view, sim))
            assert g.timestamp.ToNanoseconds() == f["stamp_ns"]
            got = decoded(g)
            with np.load(tmp_path / "ds" / f["labels"]) as z:
                want = {k: z[f"geom_{k}"] for k in truth.FIELDS}
            again = dataset_labels(sim, fx, fy)
            for k in truth.FIELDS:
                assert np.array_equal(got[k], want[k].astype(np.float32)), (f["index"], k)
                assert np.array_equal(again[k], want[k]), (f["index"], k)
                totals[k] += int(want[k].sum())
    finally:
        sim.close()
    assert len(man["frames"]) == 6
    assert totals["structure"] > 0 and totals["target"] > 0 and totals["observability"] > 1000, totals


@pytest.mark.parametrize("world", ["O-1", "pool"])
def test_view_labeler_areas_are_identical(world: str) -> None:
    """Culling the parts and clusters out of reach changes no area, on every trajectory kind."""
    from sim_shim import trajectories, truth
    from sim_shim.config import SimConfig
    from sim_shim.simulator import Simulator

    sim = Simulator(SimConfig(world=world), render=False)
    full, view = truth.GeometryLabeler(sim.world, sim.model), truth.ViewLabeler(sim.world, sim.model)
    fx, fy, _, _ = sim.config.intrinsics()
    rng = np.random.default_rng(3)
    seen = dict.fromkeys(truth.FIELDS, 0.0)
    poses = [sim.world.start] + [p for kind in trajectories.KINDS for p in kind(sim.world, 4, rng)]
    for n, e, d, yaw in poses:
        sim.set_pose((n, e, d), yaw)
        pos, r = sim.camera_pose()
        a = full.areas(sim.data, pos, r, fx, fy, 320, 180)
        b = view.areas(sim.data, pos, r, fx, fy, 320, 180)
        for k in truth.FIELDS:
            assert np.array_equal(a[k], b[k]), (world, k)
            seen[k] += float(a[k].sum())
    assert view.world is sim.world and len(view.all_parts) == len(full.all_parts)  # restored after each call
    assert all(v > 0 for v in seen.values()), seen
    sim.close()


def test_service_publishes_the_frame_labels_with_its_stamp(profile, bus_client) -> None:  # type: ignore[no-untyped-def]
    """In process: every camera frame's perception/bev equals the geometry labels of the state it was rendered
    in, with camera/image's stamp; off (the default) nothing is published on perception/bev."""
    import msgspec

    from perception.bev import stamp_of
    from sim_shim.config import SimConfig
    from sim_shim.service import SimService

    for on in (True, False):
        cfg = SimConfig(world="L-1", speed=0.0, camera_rate_hz=5.0, sonar_rate_hz=0.0, truth_bev=on)
        svc = SimService(bus=bus_client(), config=msgspec.structs.replace(profile, sim=cfg), start_ns=10**18)
        sent: list[tuple[str, object, dict | None]] = []

        def record(topic: str, msg: object, svc: SimService = svc, sent: list = sent) -> None:
            want = None
            if topic == "perception/bev":  # nothing has stepped since the frame's render
                fx, fy, _, _ = svc.cfg.intrinsics()
                want = dataset_labels(svc.sim, fx, fy)
            sent.append((topic, msg, want))

        svc.publish = record  # type: ignore[method-assign]
        try:
            svc.on_start()
            for _ in range(61):
                svc.tick()
        finally:
            svc.on_stop()
            svc.close()
        images = [stamp_of(m) for t, m, _ in sent if t == "camera/image"]
        bevs = [(m, w) for t, m, w in sent if t == "perception/bev"]
        lat = [m for t, m, _ in sent if t == "perception/latency"]
        assert len(images) == 4
        if not on:
            assert not bevs and not lat and svc.labeler is None
            continue
        assert [stamp_of(m) for m, _ in bevs] == images and [m.stamp_ns for m in lat] == images
        assert all(m.service == "sim_shim" and m.latency_ms > 0 for m in lat)
        assert svc.counters["truth_bev_frames"] == 4
        for m, want in bevs:
            got = decoded(m)
            assert want is not None and got["structure"].sum() > 0 and got["target"].sum() > 0
            for k, v in want.items():
                assert np.array_equal(got[k], v.astype(np.float32)), k


def test_truth_bev_over_a_real_router(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The real service process: perception/bev arrives with exactly camera/image's stamps, decodable as
    perception's grid, structure and target ahead at L-1's start."""
    topics = ("camera/image", "perception/bev", "perception/latency")
    c = Collector(bus_client(), topics)
    prof = sim_profile(tmp_path, world="L-1", truth_bev=True, sonar_rate_hz=0.0)
    ok, rc, out = run_sim_until(router, prof, lambda: c.count("perception/bev") >= 6, 120)
    assert ok, {k: len(v) for k, v in c.got.items()}
    assert rc == 0, out
    with c.lock:
        img = {m.timestamp.ToNanoseconds() for m in c.got["camera/image"]}
        bev = {m.timestamp.ToNanoseconds(): m for m in c.got["perception/bev"]}
        lat = list(c.got["perception/latency"])
    assert set(bev) <= img and len(bev) >= 6
    assert {m.stamp_ns for m in lat} <= img and all(m.service == "sim_shim" for m in lat)
    for s in sorted(bev)[-3:]:
        f = decoded(bev[s])
        assert f["structure"].sum() > 0 and f["target"].sum() > 0 and f["observability"].sum() > 1000
    assert "truth BEV on" in out


def test_the_target_zone_is_every_cell_centre_within_reach_of_a_cluster() -> None:
    # the zone's bounding-square prefilter against the test as written: every sample whose (world-aligned) cell
    # centre lies within radius + 2 cells of a cluster, samples on and just beyond the rim included
    from sim_shim.config import SimConfig
    from sim_shim.simulator import Simulator
    from sim_shim.truth import GeometryLabeler

    sim = Simulator(SimConfig(world="K-1"), render=False)
    lab = GeometryLabeler(sim.world, sim.model)
    cell = lab.grid.cell_m
    rng = np.random.default_rng(4)
    n, e = [], []
    for t in sim.world.targets:  # around each cluster, and on circles at the reach itself
        reach = t.radius_m + 2 * cell
        n.append(t.position[0] + rng.uniform(-1.5 * reach, 1.5 * reach, 4000))
        e.append(t.position[1] + rng.uniform(-1.5 * reach, 1.5 * reach, 4000))
        a = rng.uniform(0, 2 * np.pi, 500)
        n.append(t.position[0] + reach * np.cos(a))
        e.append(t.position[1] + reach * np.sin(a))
    nn, ee = np.concatenate(n), np.concatenate(e)
    cn, ce = (np.floor(nn / cell) + 0.5) * cell, (np.floor(ee / cell) + 0.5) * cell
    want = np.zeros(nn.shape, bool)
    for t in sim.world.targets:
        want |= np.hypot(cn - t.position[0], ce - t.position[1]) <= t.radius_m + 2 * cell
    got = lab.target_zone(nn, ee)
    assert 0.2 < want.mean() < 0.8 and np.array_equal(got, want)
