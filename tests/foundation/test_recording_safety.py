"""Recordings you cannot lose (issue #14 item 5, issue #18's MCAP reproducers): `aquabev record` writes a
chunked, indexed MCAP on a clean stop and a recoverable one after SIGKILL; `aquabev recover` never
overwrites its input, writes through a temporary file, never exits 0 on a failure and never prints a
traceback; `recover` and `replay` take truncated and tiny files without crashing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import SeekingReader
from mcap.records import Chunk, Footer

from aquabev import stack as profile_mod
from bus import messages
from bus.codec import decode, encode
from bus.mcap_read import DAMAGE, iter_messages
from bus.record_service import output_path
from bus.recorder import McapRecorder
from tests.conftest import REPO, child_env, run_cli, wait_for


def _recording(path: Path, n: int = 60, flush_every: int = 10) -> Path:
    rec = McapRecorder(path, {"name": "t"})
    for i in range(n):
        rec.write("nav/pose", "aquabev.NavState", encode("nav/pose", messages.NavState(stamp_ns=i))[0], i * 1_000_000)
        if (i + 1) % flush_every == 0:
            rec.flush()
    rec.close()
    return path


def _summary(path: Path) -> Any:
    with open(path, "rb") as f:
        return SeekingReader(f, validate_crcs=True).get_summary()


def _one_line_error(r: subprocess.CompletedProcess[str]) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_recover_refuses_its_own_input(tmp_path: Path) -> None:
    x = _recording(tmp_path / "x.mcap")
    before = x.read_bytes()
    os.symlink(x, tmp_path / "link.mcap")
    os.link(x, tmp_path / "hard.mcap")
    (tmp_path / "sub").mkdir()
    aliases = [x, tmp_path / "sub" / ".." / "x.mcap", tmp_path / "link.mcap", tmp_path / "hard.mcap"]
    for dst in map(str, aliases):
        r = run_cli("recover", str(x), dst)
        _one_line_error(r)
        assert "is the input itself" in r.stderr
        assert x.read_bytes() == before
    assert not list(tmp_path.glob(".*.tmp"))


def test_recover_writes_an_indexed_file_through_a_temporary_one(tmp_path: Path) -> None:
    src = _recording(tmp_path / "src.mcap")
    dst = tmp_path / "out.mcap"
    dst.write_bytes(b"an older file that a failed recovery must leave alone")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 3)  # the magic, then nothing complete
    r = run_cli("recover", str(junk), str(dst))
    _one_line_error(r)
    assert "nothing to recover" in r.stderr
    assert dst.read_bytes() == b"an older file that a failed recovery must leave alone"
    r = run_cli("recover", str(src), str(tmp_path / "no" / "such" / "dir.mcap"))
    _one_line_error(r)
    assert "cannot write" in r.stderr
    r = run_cli("recover", str(src), str(dst))
    assert r.returncode == 0, r.stderr
    s = _summary(dst)
    assert s.statistics.message_count == 60 and s.chunk_indexes
    assert not list(tmp_path.glob(".*.tmp"))


def test_truncated_and_tiny_files_give_their_messages_or_one_line(router: str, tmp_path: Path) -> None:
    data = _recording(tmp_path / "full.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-1])  # only the trailing magic's last byte is gone: every message is intact
    fixed = tmp_path / "fixed.mcap"
    r = run_cli("recover", str(cut), str(fixed))
    assert r.returncode == 0, r.stderr
    assert "kept 60 messages" in r.stdout and "damaged at the end" in r.stdout
    assert [decode("nav/pose", m.data).stamp_ns for m in iter_messages(fixed)] == list(range(60))
    r = run_cli("replay", str(cut), "--speed", "100", endpoint=router)
    assert r.returncode == 0, r.stderr
    assert "replayed 60 messages" in r.stderr and "Traceback" not in r.stderr
    for n in (0, 1, 4, 7):  # nothing, and prefixes of the 8-byte magic
        tiny = tmp_path / f"tiny{n}.mcap"
        tiny.write_bytes(data[:n])
        for args in (("recover", str(tiny), str(tmp_path / "o.mcap")), ("replay", str(tiny))):
            r = run_cli(*args, endpoint=router)
            _one_line_error(r)
            assert "not an MCAP file" in r.stderr
    assert not (tmp_path / "o.mcap").exists()
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:40])  # the magic and part of the header: no message
    r = run_cli("replay", str(head), endpoint=router)
    _one_line_error(r)
    assert "nothing to replay" in r.stderr


def _start_recorder(router: str, out: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "aquabev", "record", str(out), "--topics", "nav/pose"],
        cwd=REPO, env=child_env(router), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )


def _publish(pub: Any, first: int, n: int) -> list[messages.NavState]:
    sent = []
    for i in range(first, first + n):
        msg = messages.NavState(stamp_ns=1_000_000_000 + i * 10_000_000, position=(float(i), 0.0, 0.0))
        pub.publish("nav/pose", msg)
        sent.append(msg)
        time.sleep(0.004)
    return sent


def test_clean_stop_writes_a_chunked_indexed_file(router: str, bus_client: Any, tmp_path: Path) -> None:
    out = tmp_path / "clean.mcap"
    rec = _start_recorder(router, out)
    pub = bus_client()
    assert wait_for(lambda: "recorder" in pub.alive_services(0.5), 30)
    time.sleep(0.3)
    sent = _publish(pub, 0, 150)
    time.sleep(0.5)
    rec.send_signal(signal.SIGINT)
    assert rec.wait(20) == 0
    s = _summary(out)
    assert s.statistics.message_count == len(sent)
    assert len(s.chunk_indexes) >= 2  # chunks closed at every flush, all of them in the index
    assert all(ci.message_index_offsets for ci in s.chunk_indexes)
    with open(out, "rb") as f:
        got = [decode("nav/pose", m.data) for _s, _c, m in SeekingReader(f).iter_messages(topics=["nav/pose"])]
    assert got == sent


def test_sigkill_leaves_a_file_that_recover_indexes(router: str, bus_client: Any, tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    rec = _start_recorder(router, out)
    pub = bus_client()
    assert wait_for(lambda: "recorder" in pub.alive_services(0.5), 30)
    time.sleep(0.3)
    flushed = _publish(pub, 0, 200)
    time.sleep(1.0)  # four flush periods: all of these are in closed chunks on disk
    _publish(pub, 200, 5)  # the last flush: may be lost
    os.kill(rec.pid, signal.SIGKILL)
    rec.wait(10)
    from mcap.stream_reader import StreamReader

    raw = out.read_bytes()
    assert not raw.endswith(b"\x89MCAP0\r\n")  # killed: no summary, no footer
    with open(out, "rb") as f:
        kinds = set()
        try:
            for rec_ in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                kinds.add(type(rec_))
        except DAMAGE:  # the cut tail
            pass
    assert Chunk in kinds and Footer not in kinds  # chunked on disk while recording
    fixed = tmp_path / "fixed.mcap"
    r = run_cli("recover", str(out), str(fixed))
    assert r.returncode == 0, r.stderr
    s = _summary(fixed)
    assert s.chunk_indexes and s.statistics.message_count >= len(flushed)
    with open(fixed, "rb") as f:
        got = [decode("nav/pose", m.data) for _s, _c, m in SeekingReader(f).iter_messages(topics=["nav/pose"])]
    assert got[: len(flushed)] == flushed and len(got) <= len(flushed) + 5


def test_recorder_names_a_new_file_at_each_start(tmp_path: Path) -> None:
    pattern = str(tmp_path / "%Y%m%d-%H%M%S.mcap")
    t = time.mktime((2027, 3, 4, 5, 6, 7, 0, 0, -1))
    first = output_path(pattern, t)
    assert first == tmp_path / "20270304-050607.mcap"
    first.write_bytes(b"a dive")
    second = output_path(pattern, t)  # a restart within the same second
    assert second == tmp_path / "20270304-050607-1.mcap" and not second.exists()
    assert output_path(str(tmp_path / "plain.mcap")) == tmp_path / "plain.mcap"
    pool = profile_mod.load("pool").process("recorder")
    assert pool is not None and pool.enabled and pool.module == "bus.record_service"
    assert "%" in pool.args[0]


@pytest.mark.parametrize("n", [0, 5])
def test_reader_rejects_short_files_as_not_mcap(tmp_path: Path, n: int) -> None:
    from bus.mcap_read import McapReadError

    p = tmp_path / "s.mcap"
    p.write_bytes(b"\x89MCAP0\r\n"[:n])
    with pytest.raises(McapReadError, match="not an MCAP file"):
        list(iter_messages(p))
