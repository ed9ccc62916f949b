"""The emulated HTTP integration API (`/api/v1/integration/...`), with the documented bodies and codes.

GETs answer 200 with a JSON body; POSTs answer 204 (fact sheet §6). Bad bodies get 400 with a one-line
reason, unknown paths 404, a method not offered 405. HTTP faults for tests: `refuse_acoustics`
(409 on enabling acoustics, as a hot sonar would; status reports the temperature error),
`fail_next` (the next N requests answer `fail_status`), `path_status` (a path always answers a code).
"""

from __future__ import annotations

import ipaddress
import json
import threading
from dataclasses import dataclass, field
from datetime import UTC, datetime
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from sim_shim.sonar3d15.provider import AcousticSettings

PREFIX = "/api/v1/integration/"
VERSION_SHORT = "1.7.1"


@dataclass
class HttpFaults:
    refuse_acoustics: bool = False
    fail_next: int = 0
    fail_status: int = 503
    path_status: dict[str, int] = field(default_factory=dict)  # e.g. {"acoustics/range": 500}


@dataclass
class SonarState:
    """Everything the HTTP API reads and writes; the UDP sender reads it too."""

    acoustics_enabled: bool = False  # off at every boot
    settings: AcousticSettings = field(default_factory=AcousticSettings)
    udp_mode: str = "multicast"
    unicast_ip: str = ""
    unicast_port: int = 0
    temperature_c: float = 31.5
    faults: HttpFaults = field(default_factory=HttpFaults)
    requests: list[str] = field(default_factory=list)  # "POST acoustics/enabled" log, for tests
    lock: threading.Lock = field(default_factory=threading.Lock)

    def replace_settings(self, **kw: Any) -> None:
        from dataclasses import replace

        self.settings = replace(self.settings, **kw)


def _entry(id_: str, message: str, ok: bool = True, status: str = "ok") -> dict[str, Any]:
    return {"id": id_, "message": message, "operational": ok, "status": status}


class BadRequest(Exception):
    pass


def _number(body: Any, what: str) -> float:
    if isinstance(body, bool) or not isinstance(body, int | float):
        raise BadRequest(f"{what}: expected a number, found {json.dumps(body)}")
    return float(body)


def get(state: SonarState, path: str) -> Any:
    s = state
    if path == "about":
        return {
            "chipid": "0x5eb00f15",
            "hardware_revision": 6,
            "is_ready": True,
            "product_id": 21045,
            "product_name": "Sonar 3D-15",
            "variant": "emulator",
            "version": f"{VERSION_SHORT} (aquabev emulator)",
            "version_short": VERSION_SHORT,
        }
    if path == "status":
        hot = s.faults.refuse_acoustics
        return {
            "api": _entry("api-normal", "Integration API is operational."),
            "systems_check": _entry("systems-check-ok", "Systems check passed."),
            "temperature": _entry(
                "temperature-high", "Temperature too high: acoustics stopped.", False, "error"
            )
            if hot
            else _entry("temperature-normal", "Temperature is normal."),
            "time": _entry("time-not-synced", "System time is not synchronized.", True, "warning"),
        }
    if path == "temperature":
        return 61.0 if s.faults.refuse_acoustics else float(s.temperature_c)
    if path == "acoustics/enabled":
        return s.acoustics_enabled
    if path == "acoustics/range":
        return {"min": s.settings.range_min_m, "max": s.settings.range_max_m}
    if path == "acoustics/speed_of_sound":
        return s.settings.speed_of_sound
    if path == "acoustics/mode":
        return s.settings.mode
    if path == "acoustics/salinity":
        return s.settings.salinity
    if path == "udp":
        return {
            "mode": s.udp_mode,
            "unicast_destination_ip": s.unicast_ip,
            "unicast_destination_port": s.unicast_port,
        }
    if path == "time/status":
        now = datetime.now(UTC).isoformat().replace("+00:00", "Z")
        return {
            "system_time": now,
            "ntp_synced": False,
            "ntp_synced_to": "",
            "ntp_seconds_since_last_sync": None,
        }
    raise KeyError(path)


POSTABLE = {
    "acoustics/enabled",
    "acoustics/range",
    "acoustics/speed_of_sound",
    "acoustics/mode",
    "acoustics/salinity",
    "udp",
}


def post(state: SonarState, path: str, body: Any) -> int:
    """Apply a POST; returns the status code (204), raises BadRequest (400)."""
    s = state
    if path == "acoustics/enabled":
        if not isinstance(body, bool):
            raise BadRequest(f"acoustics/enabled: expected true or false, found {json.dumps(body)}")
        if body and s.faults.refuse_acoustics:
            return 409
        s.acoustics_enabled = body
    elif path == "acoustics/range":
        if not isinstance(body, dict) or set(body) != {"min", "max"}:
            raise BadRequest('acoustics/range: expected {"min": number, "max": number}')
        lo, hi = _number(body["min"], "min"), _number(body["max"], "max")
        if not 0 <= lo < hi <= 15.0:
            raise BadRequest(f"acoustics/range: expected 0 <= min < max <= 15, found {lo}..{hi}")
        s.replace_settings(range_min_m=lo, range_max_m=hi)
    elif path == "acoustics/speed_of_sound":
        v = _number(body, "speed_of_sound")
        if v != 0 and not 1000 <= v <= 2000:
            raise BadRequest(f"speed_of_sound: expected 0 or 1000..2000 m/s, found {v}")
        s.replace_settings(speed_of_sound=v)
    elif path == "acoustics/mode":
        if body not in ("low-frequency", "high-frequency"):
            raise BadRequest(f'mode: expected "low-frequency" or "high-frequency", found {json.dumps(body)}')
        s.replace_settings(mode=body)
    elif path == "acoustics/salinity":
        if body not in ("fresh", "salt"):
            raise BadRequest(f'salinity: expected "fresh" or "salt", found {json.dumps(body)}')
        s.replace_settings(salinity=body)
    elif path == "udp":
        _post_udp(s, body)
    else:
        raise KeyError(path)
    return 204


def _post_udp(s: SonarState, body: Any) -> None:
    if not isinstance(body, dict) or body.get("mode") not in ("multicast", "unicast", "disabled"):
        raise BadRequest('udp: expected {"mode": "multicast"|"unicast"|"disabled", ...}')
    ip, port = body.get("unicast_destination_ip", ""), body.get("unicast_destination_port", 0)
    if not isinstance(ip, str) or isinstance(port, bool) or not isinstance(port, int):
        raise BadRequest(
            "udp: unicast_destination_ip must be a string and unicast_destination_port an integer"
        )
    try:
        if ip or body["mode"] == "unicast":
            ipaddress.IPv4Address(ip)
    except ValueError:
        raise BadRequest(f"udp: invalid unicast_destination_ip {ip!r}") from None
    if (port or body["mode"] == "unicast") and not 0 < port < 65536:
        raise BadRequest(f"udp: invalid unicast_destination_port {port}")
    s.udp_mode, s.unicast_ip, s.unicast_port = body["mode"], ip, port


def make_handler(state: SonarState) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "Sonar3D15Emulator/1.0"
        protocol_version = "HTTP/1.1"

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - quiet; requests are in state
            pass

        def _send(self, code: int, body: Any = None, text: str | None = None) -> None:
            data = b""
            if text is not None:
                data = (text + "\n").encode()
            elif body is not None or code == 200:
                data = json.dumps(body).encode()
            self.send_response(code)
            if data:
                self.send_header("Content-Type", "text/plain" if text is not None else "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            if data:
                self.wfile.write(data)

        def _route(self, method: str) -> None:
            path = self.path.split("?", 1)[0]
            length = int(self.headers.get("Content-Length") or 0)
            raw = self.rfile.read(length) if length else b""
            if not path.startswith(PREFIX):
                return self._send(404, text=f"no such endpoint {path}")
            sub = path[len(PREFIX) :]
            with state.lock:
                state.requests.append(f"{method} {sub}")
                f = state.faults
                if f.fail_next > 0:
                    f.fail_next -= 1
                    return self._send(f.fail_status, text=f"emulated failure {f.fail_status}")
                if sub in f.path_status:
                    return self._send(f.path_status[sub], text=f"emulated failure {f.path_status[sub]}")
                try:
                    if method == "GET":
                        return self._send(200, get(state, sub))
                    if sub not in POSTABLE:
                        get(state, sub)  # raises KeyError for unknown paths
                        return self._send(405, text=f"{sub} does not accept POST")
                    try:
                        body = json.loads(raw) if raw else None
                    except ValueError:
                        return self._send(400, text=f"{sub}: body is not JSON")
                    code = post(state, sub, body)
                    if code == 409:
                        return self._send(409, text="acoustics cannot be enabled: temperature too high")
                    return self._send(code)
                except BadRequest as e:
                    return self._send(400, text=str(e))
                except KeyError:
                    return self._send(404, text=f"no such endpoint {path}")

        def do_GET(self) -> None:  # noqa: N802 - http.server's naming
            self._route("GET")

        def do_POST(self) -> None:  # noqa: N802
            self._route("POST")

    return Handler


def serve(state: SonarState, host: str, port: int) -> ThreadingHTTPServer:
    """A bound server (port 0 picks one); call serve_forever() on a thread."""
    srv = ThreadingHTTPServer((host, port), make_handler(state))
    srv.daemon_threads = True
    return srv
