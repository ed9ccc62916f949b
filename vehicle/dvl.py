"""Water Linked DVL A50 client: TCP port 16171, newline-delimited JSON (protocol json_v3.x).

`parse_report` is pure (a line → a `DvlVelocity` or None); `DvlClient` runs the socket on its own
thread, reconnects, and queues valid velocity reports for the service (which stamps them on its clock).
"""

from __future__ import annotations

import json
import math
import queue
import socket
import threading
from dataclasses import dataclass

from vehicle.config import DvlConfig


@dataclass
class DvlVelocity:
    velocity: tuple[float, float, float]  # body frame: x forward, y right, z down (m/s)
    fom: float  # figure of merit (m/s): the report's own error estimate
    altitude_m: float | None
    time_of_validity_us: int | None


class DvlReportError(ValueError):
    pass


def parse_report(line: bytes | str) -> DvlVelocity | None:
    """A velocity report with bottom lock → DvlVelocity; other reports (position_local, responses) → None.

    Raises DvlReportError for a line that is not JSON or a velocity report missing its fields.
    """
    try:
        obj = json.loads(line)
    except (ValueError, UnicodeDecodeError) as e:
        raise DvlReportError(f"DVL line is not JSON: {e}") from None
    if not isinstance(obj, dict) or obj.get("type") not in ("velocity", "velocity_water"):
        return None
    if not obj.get("velocity_valid", False):
        return None
    try:
        v = (float(obj["vx"]), float(obj["vy"]), float(obj["vz"]))
        fom = float(obj.get("fom", 0.0))
    except (KeyError, TypeError, ValueError) as e:
        raise DvlReportError(f"DVL velocity report without valid vx/vy/vz: {e}") from None
    if not all(math.isfinite(x) for x in v):
        return None
    alt = obj.get("altitude")
    tov = obj.get("time_of_validity")
    return DvlVelocity(
        v,
        fom,
        float(alt) if isinstance(alt, (int, float)) else None,
        int(tov) if isinstance(tov, int) else None,
    )


class DvlClient:
    def __init__(self, cfg: DvlConfig):
        self.cfg = cfg
        self.reports: queue.Queue[DvlVelocity] = queue.Queue(maxsize=1000)
        self.connected = False
        self.errors = 0
        self.last_error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dvl", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(self.cfg.connect_timeout_s + 1.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with socket.create_connection(
                    (self.cfg.host, self.cfg.port), timeout=self.cfg.connect_timeout_s
                ) as s:
                    s.settimeout(0.5)
                    self.connected = True
                    self._read(s)
            except OSError as e:
                self.last_error = f"DVL {self.cfg.host}:{self.cfg.port}: {e.strerror or e}"
            self.connected = False
            self._stop.wait(self.cfg.reconnect_s)

    def _read(self, s: socket.socket) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                chunk = s.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                return
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                if not line.strip():
                    continue
                try:
                    rep = parse_report(line)
                except DvlReportError as e:
                    self.errors += 1
                    self.last_error = str(e)
                    continue
                if rep is not None:
                    try:
                        self.reports.put_nowait(rep)
                    except queue.Full:
                        pass
