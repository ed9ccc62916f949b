"""Fast access to a RangeImage's pixels: its packed-varint field decoded with numpy.

Converting protobuf's repeated-uint32 container to numpy element by element costs ~1.8 ms per image
(16,384 Python ints); re-serialising the message (C) and decoding the packed field vectorised costs
a fraction of that. `pixels_u32(msg)` returns None when the bytes do not look as expected, and the
caller falls back to the slow, obvious conversion.
"""

from __future__ import annotations

import numpy as np

PIXEL_FIELD = 10  # RangeImage.image_pixel_data


def _varint(buf: bytes, p: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        if p >= len(buf) or shift > 63:
            raise ValueError("truncated varint")
        b = buf[p]
        value |= (b & 0x7F) << shift
        p += 1
        if b < 0x80:
            return value, p
        shift += 7


def packed_field(buf: bytes, field: int) -> bytes | None:
    """The payload of the last LEN occurrence of `field` in a serialized message (top level)."""
    p, found = 0, None
    while p < len(buf):
        key, p = _varint(buf, p)
        num, wt = key >> 3, key & 7
        if wt == 0:
            _, p = _varint(buf, p)
        elif wt == 1:
            p += 8
        elif wt == 5:
            p += 4
        elif wt == 2:
            n, p = _varint(buf, p)
            if num == field:
                found = buf[p : p + n]
            p += n
        else:
            return None
    return found if p == len(buf) else None


def decode_packed(payload: bytes) -> np.ndarray | None:
    """Packed varints → uint64 array; None if malformed (or a value longer than 5 bytes).

    From each varint's last byte (its most significant 7 bits) backwards: one gather and one masked
    shift-or per byte position, over all varints at once; in uint32 while the values fit 28 bits (range
    pixels take 2 or 3 bytes), which halves the memory traffic (0.46 ms instead of 0.59 for a 256 x 64 image)."""
    b = np.frombuffer(payload, dtype=np.uint8)
    if b.size == 0:
        return np.zeros(0, np.uint64)
    if b[-1] >= 0x80:
        return None
    ends = np.flatnonzero(b < 0x80)
    lengths = np.diff(ends, prepend=-1)
    longest = int(lengths.max())
    if longest > 5:
        return None
    kind = np.uint32 if longest <= 4 else np.uint64
    low = (b & 0x7F).astype(kind)
    out = low[ends]
    seven = kind(7)
    for k in range(1, longest):  # byte k before the last, for the varints longer than k bytes
        prev = low[np.maximum(ends - k, 0)]
        np.copyto(out, np.bitwise_or(np.left_shift(out, seven), prev), where=lengths > k)
    return out.astype(np.uint64, copy=False)


def pixels_u32(msg: object) -> np.ndarray | None:
    try:
        payload = packed_field(msg.SerializeToString(), PIXEL_FIELD)  # type: ignore[attr-defined]
    except ValueError:
        return None
    if payload is None:
        return None
    return decode_packed(payload)
