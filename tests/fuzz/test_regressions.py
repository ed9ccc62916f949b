"""What the fuzzing found, each as the failing input (rebuilt by structure, so it reads as what it is) and the
behaviour now required."""

from __future__ import annotations

import struct
import tracemalloc
from pathlib import Path

import pytest

from tests.fuzz.targets import MB, TARGETS, mcap_seeds

CHUNK = 0x06


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset of the record, content length) of each top-level MCAP record."""
    out, p = [], 8
    while p + 9 <= len(data):
        op, n = data[p], struct.unpack_from("<Q", data, p + 1)[0]
        out.append((op, p, n))
        p += 9 + n
    return out


def _first_chunk(data: bytes) -> int:
    return next(p for op, p, _ in _records(data) if op == CHUNK)


def _recover(tmp_path: Path, data: bytes) -> tuple[int, str]:
    from bus.mcap_read import McapReadError, recover

    src = tmp_path / "in.mcap"
    src.write_bytes(data)
    tracemalloc.start()
    try:
        n, res = recover(src, tmp_path / "out.mcap")
        return n, res.error
    except McapReadError as e:
        return -1, str(e)
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak < 64 * MB, f"{peak / MB:.0f} MB allocated"


@pytest.mark.parametrize("declared", [1 << 40, (1 << 63) + 5, 3 << 30])
def test_mcap_chunk_declaring_a_huge_decompressed_size(tmp_path: Path, declared: int) -> None:
    """Found: uncompressed_size 2^63 raised OverflowError out of recover; 3 GiB made zstd allocate 3 GiB."""
    data = bytearray(mcap_seeds()[0])
    p = _first_chunk(data)
    struct.pack_into("<Q", data, p + 9 + 16, declared)
    n, err = _recover(tmp_path, bytes(data))
    assert n == -1 and "nothing to recover" in err and f"chunk declares {declared} bytes" in err


@pytest.mark.parametrize("length", [3 << 30, 65 << 20])
def test_mcap_record_length_under_4_gib_allocates_nothing(tmp_path: Path, length: int) -> None:
    """Found: a record length field of 3 GiB (under mcap's own 4 GiB limit) made the buffered file read
    allocate 3 GiB for a 10 KB file (MemoryError where memory is short)."""
    data = bytearray(mcap_seeds()[0])
    p = _first_chunk(data)
    struct.pack_into("<Q", data, p + 1, length)
    n, err = _recover(tmp_path, bytes(data))
    assert n == -1 and "RecordLengthLimitExceeded" in err


def test_mcap_corrupt_zstd_block_is_damage(tmp_path: Path) -> None:
    """Found: a flipped byte in a chunk's zstd data escaped as zstandard.ZstdError."""
    data = bytearray(mcap_seeds()[0])
    p = _first_chunk(data)
    comp_len = struct.unpack_from("<I", data, p + 9 + 28)[0]
    start = p + 9 + 32 + comp_len + 8
    for i in range(start + 4, start + 40):
        data[i] ^= 0x55
    n, err = _recover(tmp_path, bytes(data))
    assert n == -1 and err


def test_mcap_chunk_size_contradicting_its_zstd_frame(tmp_path: Path) -> None:
    data = bytearray(mcap_seeds()[0])
    p = _first_chunk(data)
    declared = struct.unpack_from("<Q", data, p + 9 + 16)[0]
    struct.pack_into("<Q", data, p + 9 + 16, declared + 1000)
    n, err = _recover(tmp_path, bytes(data))
    assert n == -1 and "its zstd frame" in err


def test_good_mcap_seed_recovers_whole(tmp_path: Path) -> None:
    n, err = _recover(tmp_path, mcap_seeds()[0])
    assert n == 30 and err == ""
    assert TARGETS["mcap_recover"].run(mcap_seeds()[1]) is False


# --- the pose EKF ---------------------------------------------------------------------------------------------
def _fixed_ekf():  # type: ignore[no-untyped-def]
    from vehicle.config import EkfConfig
    from vehicle.ekf import PoseEkf

    ekf = PoseEkf(EkfConfig())
    assert ekf.update_attitude(1, 0.0, 0.0, 0.0) and ekf.update_depth(2, 1.0) and ekf.update_position(3, 0.0, 0.0)
    return ekf


def test_ekf_commanded_velocity_of_1e300_does_not_move_a_valid_pose() -> None:
    """Found: the commanded velocity is not gated, so (1e300, 0, 0) five times published a pose 9.5e299 m
    away with valid=True (and overflowed the gate's arithmetic)."""
    ekf = _fixed_ekf()
    for i in range(5):
        assert not ekf.update_command_velocity(4 + i * 100_000_000, (1e300, 0.0, 0.0))
    st = ekf.state(600_000_000)
    assert abs(st.position[0]) < 1.0 and ekf.rejected["command"] == 5


def test_ekf_dvl_and_yaw_rate_out_of_any_physical_range_are_counted() -> None:
    import warnings

    ekf = _fixed_ekf()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the 1e300 DVL velocity overflowed numpy's matmul in the gate
        assert not ekf.update_dvl(4, (1e300, 0.0, 0.0))
        ekf.update_attitude(100_000_000, 0.0, 0.0, 0.0, yaw_rate=1e308)
    assert ekf.rejected["dvl"] == 1 and ekf.rejected["yaw_rate"] == 1 and ekf.yaw_rate == 0.0
    assert abs(ekf.state(200_000_000).yaw) < 0.01


# --- the mission maps -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("pose", [(1e300, 0.0, 0.0), (0.0, -1e300, 0.0), (0.0, 0.0, 1e300), (2e6, 0.0, 0.0)])
def test_maps_reject_a_pose_of_no_place(pose: tuple[float, float, float]) -> None:
    """Found: a finite pose 1e300 m away reached the grid's index cast (numpy: invalid value in cast)."""
    import warnings

    import numpy as np

    from bus.bev_grid import DEFAULT_GRID
    from mission.config import MapConfig
    from mission.maps import Pose2D, WorldMaps

    m = WorldMaps(MapConfig())
    frame = {k: np.ones(DEFAULT_GRID.shape, np.float32) for k in ("structure", "target", "observability")}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not m.add_frame(frame, Pose2D(*pose))
    assert m.frames_rejected == 1 and m.frames_skipped == 1 and not m.structure.any()
    assert m.add_frame(frame, Pose2D(0.0, 0.0, 0.0)) and m.frames_fused == 1


@pytest.mark.parametrize("offset", [12, 17, 129, 4 * 536870913])
def test_bev_grid_field_offset_outside_the_cell_is_a_value_error(offset: int) -> None:
    """bench/fuzz.py's 10^5 bev_maps run (2026-12-20): a field's byte offset mutated past the cell escaped as
    an IndexError from from_foxglove; it is a damaged grid (ValueError, counted by the mission)."""
    import numpy as np

    from bus.bev_grid import DEFAULT_GRID, from_foxglove, to_foxglove

    fields = {f: np.zeros(DEFAULT_GRID.shape, np.float32) for f in ("structure", "target", "observability")}
    g = to_foxglove(fields, 1)
    assert set(from_foxglove(g)) == set(fields)
    g.fields[1].offset = offset
    with pytest.raises(ValueError, match="offset"):
        from_foxglove(g)
