"""The fuzz targets: every decoder and core that reads outside input, each with its real seed inputs and its rule.

A target's `run(data)` feeds one (mutated) input to the real code path and returns True for a counted
rejection (the decoder's error type, a skip counter, exit 2 with one line), False for an accepted input, and
raises for anything else: an exception of another type escaping, or a broken property (AssertionError). The
hypothesis tests (tests/fuzz/test_*.py) and the long run (bench/fuzz.py) share these, and `guarded` checks
the two bounds around each call: a wall-clock bound (generous: a hang, not a slow input) and a tracemalloc
peak bound per input (`Target.mem_bound`).

Seeds are the repository's real inputs: the Sonar 3D-15 capture and the ArduSub tlog in /work/shared/data,
the perception test frame and its reference BEV grid in tests/data/perception, the regression recording
tests/data/regression/sim_l1.mcap (its first messages, re-chunked small so a mutation meets chunk and
record boundaries), the profiles in config/.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import signal
import struct
import tempfile
import time
import tracemalloc
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from tests.fuzz import mutate

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"
SONAR_CAPTURE = SHARED / "data" / "sonar3d15" / "ship_short.sonar"
TLOG = SHARED / "data" / "ardusub" / "small.tlog"
PERCEPTION = REPO / "tests" / "data" / "perception"
MCAP_REGRESSION = REPO / "tests" / "data" / "regression" / "sim_l1.mcap"
MODEL = REPO / "perception" / "models" / "aquabev_nav.onnx"

MB = 1 << 20
HANG_S = 2.0  # an input taking longer than this is reported as a hang (bench/fuzz.py's table)
HARD_WALL_S = 30.0  # the alarm that ends a runaway Python loop (a hang the run can survive)


class Hang(Exception):
    pass


@dataclass
class Outcome:
    rejected: bool = False
    elapsed_s: float = 0.0
    peak_bytes: int = 0
    error: BaseException | None = None  # an escaped exception or a broken property


@dataclass
class Target:
    name: str
    what: str  # the code path, for the results table
    seeds: Callable[[], list[bytes]]
    run: Callable[[bytes], bool]
    mem_bound: int = 64 * MB
    mutator: Callable[[bytes, list[mutate.Edit]], bytes] = field(default=mutate.apply)

    def mutated(self, seed_index: int, edits: list[mutate.Edit]) -> bytes:
        seeds = self.seeds()
        return self.mutator(seeds[seed_index % len(seeds)], edits)


def _alarm(*_: object) -> None:
    raise Hang(f"still running after {HARD_WALL_S:.0f} s")


def guarded(target: Target, data: bytes, hard_wall_s: float = HARD_WALL_S, trace: bool = True) -> Outcome:
    """Run one input under tracemalloc (unless `trace` is off: the long run traces one input in N) and a wall
    alarm; the Outcome says what happened (never raises)."""
    started_here = trace and not tracemalloc.is_tracing()
    if started_here:
        tracemalloc.start()
    if trace:
        tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0] if trace else 0
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, hard_wall_s)
    out = Outcome()
    t0 = time.perf_counter()
    try:
        out.rejected = bool(target.run(data))
    except Exception as e:  # noqa: BLE001 - what escaped is the finding
        out.error = e
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        out.elapsed_s = time.perf_counter() - t0
        if trace:
            out.peak_bytes = max(0, tracemalloc.get_traced_memory()[1] - base)
        if started_here:
            tracemalloc.stop()
    return out


_warm: set[tuple[int, str]] = set()


def warm_up(target: Target) -> None:
    """Run the seeds once untraced: first-call costs (imports, the model's session) are not an input's."""
    key = (os.getpid(), target.name)
    if key not in _warm:
        _warm.add(key)
        for s in target.seeds():
            target.run(s)


def check(target: Target, data: bytes, wall_s: float = 20.0) -> bool:
    """The rule as a test assertion: no escaped exception, within the wall and memory bounds."""
    warm_up(target)
    out = guarded(target, data)
    if out.error is not None:
        raise out.error
    assert out.elapsed_s < wall_s, f"{target.name}: {out.elapsed_s:.1f} s for one input of {len(data)} bytes"
    assert out.peak_bytes < target.mem_bound, (
        f"{target.name}: {out.peak_bytes / MB:.1f} MB allocated for an input of {len(data)} bytes "
        f"(bound {target.mem_bound / MB:.0f} MB)"
    )
    return out.rejected


_workdirs: dict[int, Path] = {}


def workdir() -> Path:
    """A private scratch folder for targets that read files (one per process, forked workers included)."""
    pid = os.getpid()
    if pid not in _workdirs:
        _workdirs[pid] = Path(tempfile.mkdtemp(prefix=f"aquabev-fuzz-{pid}-"))
    return _workdirs[pid]


@contextlib.contextmanager
def _quiet() -> Any:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        yield out, err


@cache
def _fast_cli() -> Any:
    """aquabev.cli with its argument parser built once (argparse's set-up of ~35 sub-commands costs more
    than most inputs take to reject); main() itself, its dispatch and its error handling, is unchanged."""
    from aquabev import cli

    if not hasattr(cli.build_parser, "cache_info"):
        cli.build_parser = cache(cli.build_parser)  # type: ignore[method-assign]
    return cli


def _cli(argv: list[str]) -> tuple[int, str, str]:
    cli = _fast_cli()
    with _quiet() as (out, err):
        rc = cli.main(argv)
    return rc, out.getvalue(), err.getvalue()


def _cli_rule(argv: list[str]) -> tuple[bool, str]:
    """`aquabev ARGV`: exit 0, or exit 2 with one line on stderr and no traceback. True when rejected."""
    rc, out, err = _cli(argv)
    assert "Traceback" not in err, err[-2000:]
    assert rc in (0, 2), f"exit {rc}: {err.strip()[-500:]}"
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1, f"exit 2 with {len(lines)} lines on stderr: {err[-1000:]}"
    return rc == 2, out


def _strict_json(text: str) -> Any:
    def refuse(c: str) -> Any:
        raise AssertionError(f"non-finite number {c} in the JSON output")

    return json.loads(text, parse_constant=refuse)


# --- sonar ------------------------------------------------------------------------------------------
@cache
def sonar_packets() -> list[bytes]:
    data, out, p = SONAR_CAPTURE.read_bytes(), [], 0
    while p < len(data):
        (n,) = struct.unpack_from("<I", data, p + 4)
        out.append(data[p : p + n])
        p += n
    return out


@cache
def _sonar_core() -> Any:
    from sonar_driver.range_messages import SonarCore

    return SonarCore()


_recv = [0]


def _fix_crcs(data: bytes) -> bytes:
    """Each RIP record's trailing CRC-32 recomputed where its length field frames it (a mutation that kept
    its CRC reaches the decompressor, the protobuf parser and the image checks, not only the CRC check)."""
    b, p = bytearray(data), 0
    while p + 12 <= len(b) and bytes(b[p : p + 4]) in (b"RIP1", b"RIP2"):
        (n,) = struct.unpack_from("<I", b, p + 4)
        if n < 12 or p + n > len(b):
            break
        struct.pack_into("<I", b, p + n - 4, zlib.crc32(b[p : p + n - 4]) & 0xFFFFFFFF)
        p += n
    return bytes(b)


def mutate_sonar(seed: bytes, edits: list[mutate.Edit]) -> bytes:
    """Byte edits; for an odd first edit value, then the CRCs made valid again."""
    data = mutate.apply(seed, edits)
    return _fix_crcs(data) if edits and edits[0][2] % 2 else data


def run_sonar_datagram(data: bytes) -> bool:
    """One datagram into the driver's core (decode, sequence, points): a Packet error kind is the rejection."""
    from sonar_driver.decode import ERROR_KINDS, MESSAGE_KINDS, decode_datagram

    pk = decode_datagram(data)
    assert pk.kind in ERROR_KINDS + MESSAGE_KINDS, pk.kind
    assert (pk.kind in ERROR_KINDS) == bool(pk.error) or pk.kind == "unknown_type"
    if pk.image is not None:
        assert pk.image.pixels.shape == (pk.image.height, pk.image.width)
    _recv[0] += 50_000_000
    core = _sonar_core()
    before = core.counters["bad_packets"]
    core.feed_packet(pk, _recv[0])
    return core.counters["bad_packets"] > before


@cache
def sonar_streams() -> list[bytes]:
    """Slices of the capture of 2 to 4 packets (a stream of all 12 is 181 KB: slow for 10^5 inputs)."""
    pk = sonar_packets()
    return [b"".join(pk[0:3]), b"".join(pk[4:6]), b"".join(pk[7:11])]


def run_sonar_stream(data: bytes) -> bool:
    """A `.sonar` stream into iter_stream: records tile the data exactly; damage records are the rejection."""
    from sonar_driver.decode import ERROR_KINDS, MESSAGE_KINDS, iter_stream

    p, damaged = 0, False
    for rec in iter_stream(data):
        assert rec.offset == p and rec.length > 0, (rec.offset, rec.length, p)
        assert rec.packet.kind in ERROR_KINDS + MESSAGE_KINDS
        damaged |= rec.packet.kind in ERROR_KINDS
        p += rec.length
    assert p == len(data), (p, len(data))
    return damaged


def run_sonar_inspect(data: bytes) -> bool:
    """`aquabev sonar inspect FILE --json` on the stream."""
    path = workdir() / "in.sonar"
    path.write_bytes(data)
    rejected, out = _cli_rule(["sonar", "inspect", str(path), "--json"])
    if not rejected:
        _strict_json(out)
    return rejected


# --- MAVLink ----------------------------------------------------------------------------------------
@cache
def tlog_packets() -> list[bytes]:
    """The first 400 MAVLink packets of the ArduSub tlog (its 8-byte timestamps stripped), by pymavlink."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    raw = TLOG.read_bytes()[:200_000]
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    out, p = [], 0
    while p + 8 < len(raw) and len(out) < 400:
        mav.buf, mav.buf_index = bytearray(), 0
        mav.expected_length, mav.have_prefix_error = mavlink.HEADER_LEN_V1 + 2, False
        msgs = mav.parse_buffer(raw[p + 8 : p + 8 + 280]) or []
        if not msgs or msgs[0].get_type() == "BAD_DATA":
            break
        n = len(msgs[0].get_msgbuf())
        out.append(raw[p + 8 : p + 8 + n])
        p += 8 + n
    return out


@cache
def mavlink_datagrams() -> list[bytes]:
    pk = tlog_packets()
    return [b"".join(pk[i : i + 1 + i % 3]) for i in range(0, len(pk), 7)]


@cache
def _parsers() -> tuple[Any, Any, bytes]:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    import vehicle.connection  # noqa: F401  (MAVLINK20)

    robust = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    robust.robust_parsing = True
    strict = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    hb = mavlink.MAVLink_heartbeat_message(12, 3, 81, 19, 3, 3).pack(mavlink.MAVLink(None, 1, 1))
    return robust, strict, hb


def run_mavlink_datagram(data: bytes) -> bool:
    """One UDP datagram into the link's parse_datagram (both parser modes): never raises, and leaves no
    state behind (the next datagram, a heartbeat, parses whole). BAD_DATA is the counted rejection."""
    from vehicle.link import parse_datagram

    robust, strict, hb = _parsers()
    bad = False
    for mav in (robust, strict):
        msgs = parse_datagram(mav, data)
        assert isinstance(msgs, list)
        bad |= any(m.get_type() == "BAD_DATA" for m in msgs)
        after = parse_datagram(mav, hb)
        assert [m.get_type() for m in after] == ["HEARTBEAT"], [m.get_type() for m in after]
    return bad


@cache
def tlog_seeds() -> list[bytes]:
    """The tlog's first 6 KB and a 6 KB slice from its middle, each cut on a record boundary."""
    raw = TLOG.read_bytes()
    pk = tlog_packets()
    ends, p = [], 0
    for b in pk:
        p += 8 + len(b)
        ends.append(p)
    head = raw[: max(e for e in ends if e <= 6000)]
    mid = len(raw) // 2
    return [head, raw[mid : mid + 6000]]


def run_tlog_inspect(data: bytes) -> bool:
    """`aquabev vehicle inspect FILE.tlog --json`: exit 0 with finite JSON, or exit 2 with one line."""
    path = workdir() / "in.tlog"
    path.write_bytes(data)
    rejected, out = _cli_rule(["vehicle", "inspect", str(path), "--json"])
    if not rejected:
        s = _strict_json(out)
        assert s["duration_s"] >= 0, s["duration_s"]
    return rejected


# --- perception -------------------------------------------------------------------------------------
@cache
def _bev_core() -> Any:
    import tomllib

    from perception.bev import BevCore, BevModel

    # at the simulator's camera tilt, as perception serves the model (rotated onto a level-contract model's camera)
    tilt = tomllib.loads((REPO / "config" / "sim.toml").read_text()).get("camera", {}).get("tilt_deg", 0.0)
    return BevCore(BevModel(MODEL, threads=1), camera_tilt_deg=float(tilt))


@cache
def jpeg_seeds() -> list[bytes]:
    import cv2
    import numpy as np

    frame = (PERCEPTION / "E-2_000154.jpg").read_bytes()
    rgb = cv2.imdecode(np.frombuffer(frame, np.uint8), cv2.IMREAD_COLOR)
    ok, prog = cv2.imencode(".jpg", rgb, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert ok
    ok, small = cv2.imencode(".jpg", cv2.resize(rgb, (64, 36)))
    assert ok
    return [frame, prog.tobytes(), small.tobytes()]


def run_jpeg_bev(data: bytes) -> bool:
    """JPEG bytes as a foxglove.CompressedImage into BevCore.process (decode, camera fit, inference):
    a Grid of finite probabilities, or FrameError."""
    import numpy as np
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from perception.bev import FrameError
    from perception.camera_fit import described_camera

    core = _bev_core()
    cam = described_camera(core.model.info.camera, core.camera_tilt_deg, core.model.info.tilt_deg)  # the sim's
    try:
        grid = core.process(CompressedImage(format="jpeg", data=data), (cam,))
    except FrameError as e:
        assert e.reason and str(e)
        return True
    vals = np.frombuffer(grid.data, np.float32)
    assert vals.size and np.isfinite(vals).all() and vals.min() >= 0 and vals.max() <= 1
    return False


@cache
def calibration_seeds() -> list[bytes]:
    """foxglove.CameraCalibration of the model's camera and of the pool profile's (its [perception.camera])."""
    import tomllib

    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration

    pool = tomllib.loads((REPO / "config" / "pool.toml").read_text())
    pc = pool.get("perception", {}).get("camera", {})
    cams = [(320, 180, 190.6805748150736, 190.6805748150736, 160.0, 90.0)]
    if {"width", "height", "fx", "fy", "cx", "cy"} <= pc.keys():
        cams.append((pc["width"], pc["height"], pc["fx"], pc["fy"], pc["cx"], pc["cy"]))
    cams.append((1920, 1080, 1144.0, 1144.0, 960.0, 540.0))
    out = []
    for w, h, fx, fy, cx, cy in cams:
        c = CameraCalibration(width=w, height=h, distortion_model="plumb_bob")
        c.K.extend([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0])
        c.D.extend([0.0] * 5)
        out.append(c.SerializeToString())
    return out


def run_calibration(data: bytes) -> bool:
    """camera/calibration bytes → from_calibration → BevCore.fit of a frame of that size (when a JPEG could
    be that size): Intrinsics and a frame of the model's input, or a counted refusal."""
    import numpy as np
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from google.protobuf.message import DecodeError

    from perception import jpeg_header
    from perception.bev import FrameError
    from perception.camera_fit import CameraFitError, from_calibration

    try:
        msg = CameraCalibration.FromString(data)
    except DecodeError:
        return True
    try:
        cam = from_calibration(msg)
    except CameraFitError as e:
        assert str(e)
        return True
    if jpeg_header.too_large((cam.width, cam.height)):
        return True  # perception refuses such a frame before decoding it (perception/jpeg_header.py)
    core = _bev_core()
    rgb = np.zeros((cam.height, cam.width, 3), np.uint8)
    try:
        out = core.fit(rgb, (cam,))
    except FrameError as e:
        assert e.reason in ("narrow_fov", "wrong_size"), e.reason
        return True
    assert out.shape == (*core.model.info.input_hw, 3), out.shape
    return False


# --- mission maps and the EKF ------------------------------------------------------------------------
POSE = struct.Struct("<ddd")


@cache
def bev_seeds() -> list[bytes]:
    """A pose (x, y, yaw doubles) then the reference BEV frame as a serialized foxglove.Grid."""
    import numpy as np

    from bus import bev_grid

    z = np.load(PERCEPTION / "E-2_000154_reference.npz")
    fields = {k: z[k] for k in bev_grid.FIELDS}
    g = bev_grid.to_foxglove(fields, 1_000_000_000).SerializeToString()
    return [POSE.pack(2.0, -1.5, 0.7) + g, POSE.pack(-10.0, 4.0, -3.0) + g]


@cache
def _maps() -> tuple[Any, Any]:
    from mission.config import MapConfig
    from mission.maps import WorldMaps

    return WorldMaps(MapConfig(fusion="max")), WorldMaps(MapConfig(fusion="mean"))


def run_bev_maps(data: bytes) -> bool:
    """A BEV grid (foxglove.Grid bytes, as mission's on_bev decodes it) and a pose into WorldMaps.add_frame:
    fused, or skipped and counted, or ValueError (on_bev's bev_bad); the layers stay finite in [0, 1]."""
    import numpy as np
    from foxglove_schemas_protobuf.Grid_pb2 import Grid
    from google.protobuf.message import DecodeError

    from bus import bev_grid
    from mission.maps import Pose2D

    if len(data) < POSE.size:
        return True
    x, y, yaw = POSE.unpack_from(data)
    try:
        g = Grid.FromString(data[POSE.size :])
        fields = bev_grid.from_foxglove(g)
    except (DecodeError, ValueError):
        return True
    rejected = False
    for m in _maps():
        try:
            ok = m.add_frame(fields, Pose2D(x, y, yaw))
        except ValueError:
            return True
        rejected |= not ok
        for layer in (m.structure, m.target, m.explored):
            assert np.isfinite(layer).all() and layer.min() >= 0 and layer.max() <= 1
    return rejected


EKF_REC = struct.Struct("<Bqddd")  # kind, t_ns, three values


@cache
def ekf_seeds() -> list[bytes]:
    """Plausible measurement sequences at 10 Hz: attitude, depth, DVL, position, commanded velocity."""
    out = []
    for turn in (0.0, 0.3):
        b = bytearray()
        for i in range(12):
            t = 1_000_000_000 + i * 100_000_000
            b += EKF_REC.pack(0, t, 0.01, -0.02, turn * i * 0.1)
            b += EKF_REC.pack(1, t + 1, 1.5 + 0.01 * i, 0.0, 0.0)
            b += EKF_REC.pack(2, t + 2, 0.3, 0.0, 0.0)
            if i % 4 == 0:
                b += EKF_REC.pack(3, t + 3, 0.03 * i, 0.0, 0.0)
            b += EKF_REC.pack(4, t + 4, 0.3, 0.0, 0.0)
        out.append(bytes(b))
    return out


def run_ekf(data: bytes) -> bool:
    """A measurement sequence into PoseEkf (whole records only): the published NavState is finite whatever
    came in; a rejected measurement is the counted rejection."""
    from bus import codec
    from vehicle.config import EkfConfig
    from vehicle.ekf import PoseEkf

    ekf = PoseEkf(EkfConfig())
    rejected, t_last = False, 0
    for off in range(0, len(data) - EKF_REC.size + 1, EKF_REC.size):
        kind, t, a, b, c = EKF_REC.unpack_from(data, off)
        kind %= 5
        if kind == 0:
            ok = ekf.update_attitude(t, a, b, c, yaw_rate=a)
        elif kind == 1:
            ok = ekf.update_depth(t, a)
        elif kind == 2:
            ok = ekf.update_dvl(t, (a, b, c))
        elif kind == 3:
            ok = ekf.update_position(t, a, b)
        else:
            ok = ekf.update_command_velocity(t, (a, b, c))
        rejected |= not ok
        t_last = t
    st = ekf.state(t_last + 50_000_000)
    vals = (*st.position, *st.velocity, *st.orientation, st.yaw, *st.covariance)
    assert all(math.isfinite(v) for v in vals), st
    if st.valid:  # a valid pose is a place the vehicle can be: first fixes lie within 10 km, speeds under 20 m/s
        assert all(abs(v) <= 1e5 for v in st.position), st.position
    codec.decode("nav/pose", codec.encode("nav/pose", st)[0])  # what goes on the bus decodes back
    return rejected or sum(ekf.rejected.values()) > 0


# --- profiles ---------------------------------------------------------------------------------------
@cache
def toml_seeds() -> list[bytes]:
    return [(REPO / "config" / f"{n}.toml").read_bytes() for n in ("sim", "pool", "replay")]


HOSTILE_VALUES = (
    b"nan", b"inf", b"-inf", b"1e400", b"-1e400", b"1e-400", b"9223372036854775807", b"-9223372036854775808",
    b"0", b"-1", b"0.0", b'"x"', b"[]", b"{}", b"true", b"1979-05-27T07:32:00Z", b"[[1, 2], [3]]", b'""',
    b"1e200", b"99999999999999999999",
)
_VALUE = re.compile(rb"^([A-Za-z0-9_.\"-]+\s*=\s*)(.+)$", re.M)


def mutate_toml(seed: bytes, edits: list[mutate.Edit]) -> bytes:
    """Half the edits replace one `key = value` line's value with a hostile one (nan, 1e400, a string, a
    table, ...): valid TOML whose values test the loader's checks; the others are byte edits."""
    data = seed
    for op_i, pos, val in edits:
        if op_i % 2 == 0:
            lines = list(_VALUE.finditer(data))
            if lines:
                m = lines[pos % len(lines)]
                data = data[: m.start(2)] + HOSTILE_VALUES[val % len(HOSTILE_VALUES)] + data[m.end(2) :]
        else:
            data = mutate.apply(data, [(op_i, pos, val)])
    return data


def run_config_check(data: bytes) -> bool:
    """`aquabev config check FILE.toml`: exit 0, or exit 2 with one line."""
    path = workdir() / "profile.toml"
    path.write_bytes(data)
    return _cli_rule(["config", "check", str(path)])[0]


# --- MCAP -------------------------------------------------------------------------------------------
@cache
def mcap_seeds() -> list[bytes]:
    """The regression recording's first 30 messages, rewritten zstd-chunked and uncompressed, small chunks."""
    from mcap.writer import CompressionType, Writer

    from bus.mcap_read import iter_messages

    msgs = []
    for m in iter_messages(MCAP_REGRESSION):
        if len(m.data) <= 4096:
            msgs.append(m)
        if len(msgs) >= 30:
            break
    out = []
    for comp in (CompressionType.ZSTD, CompressionType.NONE):
        buf = io.BytesIO()
        w = Writer(buf, chunk_size=1024, compression=comp)
        w.start(profile="aquabev", library="fuzz-seed")
        w.add_attachment(0, 0, "profile.json", "application/json", b'{"name": "sim"}')
        schemas: dict[str, int] = {}
        chans: dict[str, int] = {}
        for m in msgs:
            if m.topic not in chans:
                sid = schemas.setdefault(
                    m.schema, w.register_schema(m.schema, m.schema_encoding, m.schema_data) if m.schema else 0
                )
                chans[m.topic] = w.register_channel(m.topic, m.message_encoding, sid)
            w.add_message(chans[m.topic], m.log_time_ns, m.data, m.publish_time_ns)
        w.finish()
        out.append(buf.getvalue())
    return out


def run_mcap_recover(data: bytes) -> bool:
    """`recover` (bus/mcap_read.py) on the file: McapReadError, or a finished file holding what it counted."""
    from bus.mcap_read import McapReadError, iter_messages, recover

    src, dst = workdir() / "in.mcap", workdir() / "out.mcap"
    src.write_bytes(data)
    dst.unlink(missing_ok=True)
    try:
        n, res = recover(src, dst)
    except McapReadError as e:
        assert str(e)
        assert not dst.exists()
        return True
    assert sum(1 for _ in iter_messages(dst)) == n
    return res.truncated


_bus: list[Any] = []


def replay_bus(bus: Any) -> None:
    """The Bus the replay target publishes on (a real Zenoh session, opened by the caller)."""
    _bus[:] = [bus]


def run_mcap_replay(data: bytes) -> bool:
    """sim_shim's Replayer.run_once (what `aquabev replay` runs) at 10^6× speed on a real bus: McapReadError,
    or the readable messages replayed."""
    from bus.mcap_read import McapReadError
    from sim_shim.replay import Replayer

    src = workdir() / "replay.mcap"
    src.write_bytes(data)
    rep = Replayer(_bus[0], str(src), speed=1e6)
    try:
        with _quiet():
            res = rep.run_once()
    except McapReadError as e:
        assert str(e)
        return True
    return res.truncated


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("sonar_datagram", "decode_datagram → SonarCore", sonar_packets, run_sonar_datagram,
               mutator=mutate_sonar),
        Target("sonar_stream", "iter_stream (.sonar)", sonar_streams, run_sonar_stream, mutator=mutate_sonar),
        Target("mavlink_datagram", "vehicle.link.parse_datagram", mavlink_datagrams, run_mavlink_datagram),
        Target("tlog_inspect", "aquabev vehicle inspect", tlog_seeds, run_tlog_inspect),
        Target("jpeg_bev", "decode_jpeg → BevCore.process", jpeg_seeds, run_jpeg_bev, mem_bound=128 * MB),
        Target("calibration", "from_calibration → BevCore.fit", calibration_seeds, run_calibration, 128 * MB),
        Target("bev_maps", "Grid → from_foxglove → WorldMaps.add_frame", bev_seeds, run_bev_maps),
        Target("ekf", "PoseEkf updates → NavState", ekf_seeds, run_ekf),
        Target("config_check", "aquabev config check", toml_seeds, run_config_check, mutator=mutate_toml),
        Target("mcap_recover", "bus.mcap_read.recover", mcap_seeds, run_mcap_recover),
        Target("mcap_replay", "Replayer.run_once (aquabev replay)", mcap_seeds, run_mcap_replay),
    )
}
