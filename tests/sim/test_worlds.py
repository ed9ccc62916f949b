"""Worlds: deterministic by id, different by seed, bad ids refused, the MJCF seabed matches the description."""

from __future__ import annotations

import numpy as np
import pytest

from sim_shim.worlds import WorldIdError, make_world


def test_same_id_same_world() -> None:
    a, b = make_world("S-3"), make_world("S-3")
    assert a.fingerprint() == b.fingerprint()
    assert a.describe() == b.describe()


@pytest.mark.parametrize("topo", ["L", "S", "O", "K", "E"])
def test_different_seeds_different_worlds(topo: str) -> None:
    a, b = make_world(f"{topo}-1"), make_world(f"{topo}-2")
    assert a.fingerprint() != b.fingerprint()
    pa = sorted(p.center for s in a.structures for p in s.parts)
    pb = sorted(p.center for s in b.structures for p in s.parts)
    assert pa != pb
    assert len(a.structures) >= 5 and len(a.targets) >= 4


def test_pool_dimensions() -> None:
    w = make_world("pool")
    assert w.kind == "pool"
    assert np.isclose(w.seabed.depth.max(), 5 * 0.3048)
    walls = [s for s in w.structures if s.kind == "wall"]
    radius = np.mean([np.hypot(*s.parts[0].center[:2]) for s in walls])
    assert abs(radius - 6 * 0.3048) < 0.1
    assert {t.kind for t in w.targets} == {"cup"} and any(s.kind == "balloon" for s in w.structures)


@pytest.mark.parametrize("bad", ["X-1", "L", "L-", "pool-x", "", "L-1-2"])
def test_bad_world_id(bad: str) -> None:
    with pytest.raises(WorldIdError, match="world id"):
        make_world(bad)


def test_mjcf_seabed_matches_description() -> None:
    from sim_shim.mujoco_gl import mujoco
    from sim_shim.worlds.mjcf import world_mjcf

    w = make_world("E-1")
    m = mujoco.MjModel.from_xml_string(world_mjcf(w))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(1)
    errs = []
    for _ in range(200):
        n = rng.uniform(w.seabed.n0 + 0.5, w.seabed.n1 - 0.5)
        e = rng.uniform(w.seabed.e0 + 0.5, w.seabed.e1 - 0.5)
        gid = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(m, d, np.array([n, -e, 0.0]), np.array([0, 0, -1.0]), None, 1, m.body("rov").id, gid)
        if m.geom(gid[0]).name.startswith("seabed"):
            errs.append(dist - float(w.seabed.depth_at(n, e)))
    assert len(errs) > 100
    assert np.abs(errs).max() < 0.03
