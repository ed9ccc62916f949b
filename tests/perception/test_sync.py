"""StampMatcher: sets complete by exact stamp in any arrival order; a missing partner is a bounded, counted
skip decided by the stamps (no clock); frames are served newest-complete, never out of order."""

from __future__ import annotations

import pytest

from perception.sync import StampMatcher

MS = 1_000_000


def test_a_set_completes_on_its_last_message_in_any_order() -> None:
    m = StampMatcher(("image", "segmentation"), window_ns=500 * MS)
    assert m.add("segmentation", 100 * MS, "s1") is None
    assert m.add("image", 200 * MS, "i2") is None  # another stamp: no cross-stamp match
    assert m.add("image", 100 * MS, "i1") == {"segmentation": "s1", "image": "i1"}
    assert m.add("segmentation", 200 * MS, "s2") == {"image": "i2", "segmentation": "s2"}
    assert m.dropped == 0 and m.late == 0 and not m.pending


def test_a_partner_that_never_comes_is_dropped_once_the_stamps_move_past_the_window() -> None:
    m = StampMatcher(("depth", "segmentation"), window_ns=300 * MS)
    for k in range(10):  # depth only, 10 Hz: segmentation never arrives
        assert m.add("depth", k * 100 * MS, k) is None
    assert m.dropped == 6  # stamps 0..500 ms are more than 300 ms behind 900 ms
    assert sorted(m.pending) == [k * 100 * MS for k in range(6, 10)]
    assert m.add("segmentation", 900 * MS, "s") == {"depth": 9, "segmentation": "s"}
    assert m.dropped == 9 and not m.pending  # 600..800 can no longer be served in order


def test_pending_stamps_are_bounded() -> None:
    m = StampMatcher(("a", "b"), window_ns=10**12, max_pending=3)
    for k in range(8):
        m.add("a", k, k)
    assert len(m.pending) == 3 and m.dropped == 5 and sorted(m.pending) == [5, 6, 7]


def test_late_messages_are_counted_not_matched() -> None:
    m = StampMatcher(("a", "b"), window_ns=200 * MS)
    m.add("a", 1000 * MS, 1)
    assert m.add("b", 500 * MS, 0) is None and m.late == 1  # older than the window on arrival
    assert m.add("b", 1000 * MS, 2) == {"a": 1, "b": 2}
    assert m.add("a", 900 * MS, 3) is None and m.late == 2  # older than a served frame


def test_unknown_stream_is_refused() -> None:
    m = StampMatcher(("a",), window_ns=0)
    with pytest.raises(KeyError, match="unknown stream"):
        m.add("b", 0, None)
    assert m.add("a", 5, "x") == {"a": "x"}
