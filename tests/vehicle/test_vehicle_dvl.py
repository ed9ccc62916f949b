"""Water Linked DVL A50 JSON: report parsing, and the client over a real TCP socket."""

from __future__ import annotations

import json
import socket
import threading

import pytest

from tests.ardusub_helpers import wait_until
from vehicle.config import DvlConfig
from vehicle.dvl import DvlClient, DvlReportError, parse_report

VELOCITY = {
    "time": 106.3,
    "vx": 0.12,
    "vy": -0.03,
    "vz": 0.01,
    "fom": 0.002,
    "covariance": [[1e-5, 0, 0], [0, 1e-5, 0], [0, 0, 1e-5]],
    "altitude": 1.2,
    "transducers": [
        {"id": i, "velocity": 0.1, "distance": 1.2, "rssi": -30, "nsd": -90, "beam_valid": True}
        for i in range(4)
    ],
    "velocity_valid": True,
    "status": 0,
    "time_of_validity": 1700000000000000,
    "time_of_transmission": 1700000000010000,
    "format": "json_v3.3",
    "type": "velocity",
}


def test_parse_velocity_and_ignore_others():
    rep = parse_report(json.dumps(VELOCITY))
    assert rep is not None and rep.velocity == (0.12, -0.03, 0.01) and rep.altitude_m == 1.2
    assert parse_report(json.dumps({**VELOCITY, "velocity_valid": False})) is None  # no bottom lock
    assert parse_report(json.dumps({"type": "position_local", "x": 1, "y": 2, "z": 3, "ts": 1.0})) is None
    with pytest.raises(DvlReportError):
        parse_report("{not json")
    with pytest.raises(DvlReportError):
        parse_report(json.dumps({"type": "velocity", "velocity_valid": True, "vx": 1}))


def test_client_reads_reports_over_tcp():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]

    def serve() -> None:
        c, _ = srv.accept()
        with c:
            lines = [json.dumps(VELOCITY), "garbage", json.dumps({**VELOCITY, "vx": 0.5})]
            payload = ("\n".join(lines) + "\n").encode()
            c.sendall(payload[:50])  # a report split across TCP segments
            c.sendall(payload[50:])
            threading.Event().wait(1.0)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    client = DvlClient(DvlConfig(host="127.0.0.1", port=port, reconnect_s=0.2))
    client.start()
    try:
        assert wait_until(lambda: client.reports.qsize() >= 2, 10)
        assert client.reports.get().velocity[0] == 0.12
        assert client.reports.get().velocity[0] == 0.5
        assert client.errors == 1
    finally:
        client.close()
        srv.close()
