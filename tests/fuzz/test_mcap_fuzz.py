"""Truncated, bit-flipped and size-edited MCAP (the regression recording's first messages) into `recover` and
into the replayer: McapReadError or the readable messages, within the memory bound, never another exception."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fuzz.mutate import edits_strategy
from tests.fuzz.targets import TARGETS, check, replay_bus


@settings(max_examples=200)
@given(seed=st.integers(0, 1), edits=edits_strategy())
def test_mcap_recover(seed: int, edits: list) -> None:
    t = TARGETS["mcap_recover"]
    check(t, t.mutated(seed, edits))


@pytest.fixture(scope="module")
def replay_session() -> Iterator[None]:
    """A real Zenoh session on a real router for the replayer to publish on."""
    import os
    import subprocess
    import sys

    from aquabev import stack as profile_mod
    from bus.session import Bus
    from tests.conftest import REPO, child_env, free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    old = os.environ.get("AQUABEV_ROUTER")
    os.environ["AQUABEV_ROUTER"] = ep
    proc = subprocess.Popen(
        [sys.executable, "-m", "bus.router"], cwd=REPO, env=child_env(ep), stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and "listening" in proc.stdout.readline()
        bus = Bus.open(profile_mod.load("sim").bus, retry_s=10)
        replay_bus(bus)
        yield
        bus.close()
    finally:
        proc.terminate()
        proc.wait(10)
        if old is None:
            os.environ.pop("AQUABEV_ROUTER", None)
        else:
            os.environ["AQUABEV_ROUTER"] = old


@settings(max_examples=60)
@given(seed=st.integers(0, 1), edits=edits_strategy())
def test_mcap_replay(replay_session: None, seed: int, edits: list) -> None:
    t = TARGETS["mcap_replay"]
    check(t, t.mutated(seed, edits))


def test_seeds_are_accepted() -> None:
    assert not any(check(TARGETS["mcap_recover"], s) for s in TARGETS["mcap_recover"].seeds())
