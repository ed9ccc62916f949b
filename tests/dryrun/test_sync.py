"""Synchronous mode over the real processes: with perception slowed down (an injected delay per frame, as on
a slow or loaded machine), the simulator still waits for it, so every camera frame yields exactly one
perception/bev and every frame is answered by perception and mission. (Free-running, how many frames such a
perception drops depends on how fast the machine runs the simulator, so no test asserts it.)"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from aquabev.dryrun import DryRun, DryRunOptions
from bus.mcap_read import iter_messages

SLOW = {"perception": {"inject_delay_s": 0.06},  # a perception slower than the simulator makes frames
        # at most 5 s of the way home (RETURNING's timeout, then SURFACING: a normal end): the frames are the test
        "mission": {"executor": {"returning_timeout_s": 5.0}}}


def _run(out: Path) -> tuple[dict, Counter, list[str], list[str]]:
    # 8 s of exploring: ~180 frames in all (start at 3 s, the way home, surfacing), well over the 100 the test needs
    res = DryRun(DryRunOptions(world="L-1", time_limit_s=8.0, out_dir=out, quiet=True, isolated=True, sync=True,
                               extra=SLOW)).run()
    counts: Counter = Counter()
    cams, bevs = [], []
    from bus import codec

    for m in iter_messages(out / "recording.mcap"):
        counts[m.topic] += 1
        if m.topic in ("camera/image", "perception/bev"):
            stamp = codec.decode(m.topic, m.data).timestamp.ToNanoseconds()
            (cams if m.topic == "camera/image" else bevs).append(stamp)
    return res, counts, cams, bevs


def test_a_slow_perception_drops_no_frame_in_synchronous_mode(tmp_path: Path) -> None:
    res, counts, cams, bevs = _run(tmp_path / "sync")
    assert res["state"] != "FAILED", res
    # one BEV per frame, in order, none missing, none twice (but the last, in flight when the stack stopped)
    assert len(cams) > 100 and len(bevs) >= len(cams) - 1 and bevs == cams[: len(bevs)]
    assert counts["sim/sync"] >= 2 * (len(cams) - 1)  # perception and mission answered every frame
    assert "no answer" not in (tmp_path / "sync" / "logs" / "sim_shim.log").read_text()
