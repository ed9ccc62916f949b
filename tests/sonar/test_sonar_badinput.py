"""Bad input: random bytes and mutated real packets never raise and are counted; damaged streams resync."""

from __future__ import annotations

import struct
import zlib

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sonar_driver.decode import ERROR_KINDS, decode_datagram, iter_stream  # noqa: E402
from sonar_driver.range_messages import SonarCore  # noqa: E402
from tests.sonar.sonar_helpers import capture_packets  # noqa: E402

PACKETS = capture_packets()
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _is_counted_bad(core: SonarCore, before: int, data: bytes) -> bool:
    return core.counters["bad_packets"] == before + 1


@FAST
@given(st.binary(max_size=3000))
def test_random_bytes_never_raise_and_are_counted(data: bytes) -> None:
    core = SonarCore()
    out = core.feed(data, 1)
    assert out == [] and core.counters["bad_packets"] == 1
    assert decode_datagram(data).kind in ERROR_KINDS
    assert all(not r.packet.ok for r in iter_stream(data))


@FAST
@given(st.binary(min_size=0, max_size=2000))
def test_random_bytes_behind_a_valid_header_are_counted(body: bytes) -> None:
    # magic + a length that agrees with the datagram: gets past framing to the CRC check
    n = 12 + len(body)
    data = b"RIP2" + struct.pack("<I", n) + body + b"\0\0\0\0"
    core = SonarCore()
    core.feed(data, 1)
    assert core.counters["bad_packets"] == 1
    assert core.counters["crc"] + core.counters["decompress"] + core.counters["protobuf"] == 1


@FAST
@given(st.sampled_from(range(12)), st.data())
def test_bit_flips_of_real_packets_are_counted(idx: int, data: st.DataObject) -> None:
    raw = bytearray(PACKETS[idx])
    flips = data.draw(st.lists(st.integers(0, len(raw) * 8 - 1), min_size=1, max_size=8, unique=True))
    for b in flips:
        raw[b // 8] ^= 1 << (b % 8)
    core = SonarCore()
    out = core.feed(bytes(raw), 1)
    assert core.counters["bad_packets"] == 1 and out == []  # CRC-32 catches up to 8 flipped bits


@FAST
@given(st.sampled_from(range(12)), st.data())
def test_truncated_real_packets_are_counted_as_truncated(idx: int, data: st.DataObject) -> None:
    raw = PACKETS[idx]
    cut = data.draw(st.integers(0, len(raw) - 1))
    core = SonarCore()
    core.feed(raw[:cut], 1)
    assert core.counters["bad_packets"] == 1 and core.counters["truncated"] == 1


@FAST
@given(st.lists(st.sampled_from(range(12)), min_size=2, max_size=3), st.binary(max_size=50))
def test_concatenated_packets_in_one_datagram_are_counted(idxs: list[int], tail: bytes) -> None:
    data = b"".join(PACKETS[i] for i in idxs) + tail
    core = SonarCore()
    core.feed(data, 1)
    assert core.counters["bad_packets"] == 1 and core.counters["length_mismatch"] == 1
    # ...while the stream reader splits them
    got = [r.packet.image.sequence_id for r in iter_stream(data) if r.packet.image is not None]
    assert got == [decode_datagram(PACKETS[i]).image.sequence_id for i in idxs]  # type: ignore[union-attr]


def test_oversized_datagram_and_length_field() -> None:
    core = SonarCore()
    core.feed(PACKETS[0] + bytes(65507 - len(PACKETS[0]) + 1), 1)
    huge = b"RIP2" + struct.pack("<I", 70000) + bytes(100)
    core.feed(huge, 1)
    assert core.counters["oversized"] == 2


def test_valid_crc_over_a_corrupt_payload_is_counted() -> None:
    # A packet whose CRC is right but whose Snappy block is not: framing passes, decompression fails.
    body = b"\xff\xff\xff\xff\x0f" + bytes(40)
    head = b"RIP2" + struct.pack("<I", 12 + len(body))
    pk = head + body
    pk += struct.pack("<I", zlib.crc32(pk) & 0xFFFFFFFF)
    p = decode_datagram(pk)
    assert p.kind in ("decompress", "protobuf") and p.error


def test_unknown_message_types_are_counted_not_published() -> None:
    from google.protobuf.timestamp_pb2 import Timestamp
    from wlsonar import range_image_protocol as rip

    pk = rip.packb(Timestamp(seconds=5))  # a valid packet carrying a type the sonar protocol does not define
    core = SonarCore()
    assert core.feed(pk, 1) == []
    assert core.counters["unknown_type"] == 1 and core.counters["bad_packets"] == 0


def test_sequence_gaps_duplicates_and_reordering_are_counted() -> None:
    core = SonarCore(publish_points=False)
    order = [0, 2, 2, 6, 4, 10]  # range images of shots 4448, 4449, dup 4449, 4451 (gap 1), 4450 late, 4453
    for k, i in enumerate(order):
        core.feed(PACKETS[i], 10**18 + k * 10**8)
    c = core.counters
    assert c["seq_duplicate"] == 1 and c["seq_reordered"] == 1 and c["seq_gap"] == 2 and c["seq_missing"] == 2
    assert c["range_image"] == 6


def test_stream_with_damage_in_the_middle_is_read_past_it() -> None:
    p = PACKETS
    bad_crc = p[2][:-4] + bytes(b ^ 0xFF for b in p[2][-4:])
    truncated = p[5][: len(p[5]) // 2]
    garbage = b"\x00RIP garbage \xde\xad\xbe\xef RIP2\x01\x02" * 7
    stream = b"".join([p[0], p[1], bad_crc, p[3], p[4], truncated, p[6], garbage, p[7], p[8], p[9], p[10], p[11]])
    recs = list(iter_stream(stream))
    kinds = [r.packet.kind for r in recs]
    assert kinds.count("range_image") + kinds.count("bitmap") == 10
    bad = [r for r in recs if not r.packet.ok]
    assert [r.packet.kind for r in bad] == ["crc", "truncated", "bad_magic"]
    assert [r.length for r in bad] == [len(bad_crc), len(truncated), len(garbage)]
    seqs = sorted({r.packet.image.sequence_id for r in recs if r.packet.image is not None})
    assert seqs == list(range(4448, 4454))
    # and the CLI says so
    import json
    import tempfile

    from tests.conftest import run_cli

    with tempfile.NamedTemporaryFile(suffix=".sonar") as f:
        f.write(stream)
        f.flush()
        r = run_cli("sonar", "inspect", f.name, "--json")
    s = json.loads(r.stdout)
    assert r.returncode == 0 and s["bad_records"] == 3 and s["packets"] == 10 and s["range_images"] == 5


@FAST
@given(st.binary(max_size=300), st.integers(0, 11), st.binary(max_size=300))
def test_stream_resyncs_after_any_garbage(pre: bytes, idx: int, post: bytes) -> None:
    stream = pre + PACKETS[idx] + post + PACKETS[(idx + 1) % 12]
    recs = list(iter_stream(stream))
    assert sum(r.length for r in recs) == len(stream)  # every byte accounted for, once
    good = [r for r in recs if r.packet.ok]
    assert [r.length for r in good][-1] == len(PACKETS[(idx + 1) % 12])
    assert any(r.length == len(PACKETS[idx]) and r.packet.ok for r in good)


def test_packed_varint_decoder_matches_protobuf_and_rejects_malformed() -> None:
    from wlsonar import range_image_protocol as rip

    from sonar_driver.varint import decode_packed, packed_field, pixels_u32

    ri = rip.RangeImage(width=4, height=1)
    ri.image_pixel_data.extend([0, 127, 128, 65535])
    assert pixels_u32(ri).tolist() == [0, 127, 128, 65535]  # type: ignore[union-attr]
    assert packed_field(ri.SerializeToString(), 10) == bytes([0, 127, 0x80, 1, 0xFF, 0xFF, 3])
    assert decode_packed(bytes([0x80])) is None  # ends inside a varint
    assert decode_packed(bytes([0xFF] * 6 + [1])) is None  # longer than 5 bytes
    rng = np.random.default_rng(5)  # every width of value, 1 to 5 bytes, mixed in one field
    for bits in (7, 14, 16, 21, 28, 32):
        vals = [int(v) for v in rng.integers(0, 2**bits, 500, dtype=np.uint64)] + [2**bits - 1, 0]
        ri = rip.RangeImage(width=len(vals), height=1)
        ri.image_pixel_data.extend(vals)
        got = decode_packed(packed_field(ri.SerializeToString(), 10))  # type: ignore[arg-type]
        assert got is not None and got.dtype == np.uint64 and got.tolist() == vals
