"""The sonar's HTTP integration API through wlsonar's `Sonar3D`, with retries, backoff and clear errors.

`SonarHttp.call(what, fn)` runs one wlsonar call; connection errors, timeouts, 408, 409, 429 and 5xx
are retried with exponential backoff (`http_backoff_s` doubling up to `http_backoff_max_s`,
`http_retries` times), other 4xx are not. What finally fails raises `SonarHttpError` with a one-line
message naming the call, the sonar's address and the cause. `bring_up()` is the start sequence.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import requests
import wlsonar

from sonar_driver.config import SonarConfig

T = TypeVar("T")
RETRY_STATUS = {408, 409, 429, 500, 502, 503, 504}


class SonarHttpError(RuntimeError):
    def __init__(self, message: str, status: int | None = None, retryable: bool = True):
        super().__init__(message)
        self.status = status
        self.retryable = retryable


def _semver(v: str) -> tuple[int, ...]:
    out = []
    for part in v.split(".")[:3]:
        digits = "".join(c for c in part if c.isdigit())
        out.append(int(digits) if digits else 0)
    return tuple(out)


@dataclass
class SonarInfo:
    product_name: str
    version: str
    version_short: str
    chipid: str
    status: dict[str, str]  # entry -> "ok"/"warning"/"error: message"


class SonarHttp:
    def __init__(
        self,
        cfg: SonarConfig,
        stop: threading.Event | None = None,
        on_retry: Callable[[str], None] | None = None,
    ):
        self.cfg = cfg
        self.stop = stop or threading.Event()
        self.on_retry = on_retry or (lambda _m: None)
        self.where = f"{cfg.host}:{cfg.http_port}"
        self.client: wlsonar.Sonar3D | None = None
        self.failures = 0  # HTTP calls that failed (each attempt)

    def _explain(self, what: str, e: BaseException) -> SonarHttpError:
        if isinstance(e, RuntimeError) and isinstance(e.__cause__, requests.RequestException):
            e = e.__cause__  # Sonar3D() wraps the failures of its first `about`
        if isinstance(e, requests.HTTPError) and e.response is not None:
            code = e.response.status_code
            body = (e.response.text or "").strip().replace("\n", " ")[:120]
            reason = f"HTTP {code} {e.response.reason or ''}".strip() + (f" ({body})" if body else "")
            return SonarHttpError(f"sonar {what} at {self.where}: {reason}", code, code in RETRY_STATUS)
        if isinstance(e, requests.Timeout):
            return SonarHttpError(
                f"sonar {what} at {self.where}: no answer within {self.cfg.http_timeout_s:g} s"
            )
        if isinstance(e, requests.ConnectionError):
            return SonarHttpError(f"sonar {what} at {self.where}: unreachable (connection failed)")
        if isinstance(e, wlsonar.VersionException):
            return SonarHttpError(f"sonar {what} at {self.where}: {e}", retryable=False)
        if isinstance(e, requests.RequestException | ValueError | KeyError | TypeError | RuntimeError):
            return SonarHttpError(f"sonar {what} at {self.where}: unexpected answer: {e}")
        return SonarHttpError(f"sonar {what} at {self.where}: {type(e).__name__}: {e}")

    def call(self, what: str, fn: Callable[[], T]) -> T:
        delay = self.cfg.http_backoff_s
        for attempt in range(self.cfg.http_retries + 1):
            try:
                return fn()
            except Exception as e:
                self.failures += 1
                err = self._explain(what, e)
                if not err.retryable or attempt == self.cfg.http_retries or self.stop.is_set():
                    raise err from None
                self.on_retry(f"{err} (retry {attempt + 1}/{self.cfg.http_retries} in {delay:g} s)")
                if self.stop.wait(delay):
                    raise err from None
                delay = min(delay * 2, self.cfg.http_backoff_max_s)
        raise AssertionError("unreachable")

    def connect(self) -> wlsonar.Sonar3D:
        if self.client is None:
            cfg = self.cfg
            self.client = self.call(
                "GET about", lambda: wlsonar.Sonar3D(cfg.host, cfg.http_port, cfg.http_timeout_s)
            )
        return self.client

    def bring_up(self) -> SonarInfo:
        """about, status, then (if configure) speed of sound, range, salinity, mode, UDP output, acoustics."""
        c = self.connect()
        about = self.call("GET about", c.about)
        status: dict[str, str] = {}
        if _semver(about.version_short) >= (1, 7, 0):
            st = self.call("GET status", c.get_status)
            for name in ("api", "systems_check", "temperature", "time"):
                e = getattr(st, name, None)
                if e is not None:
                    status[name] = e.status if e.status == "ok" else f"{e.status}: {e.message}"
        cfg = self.cfg
        if cfg.configure:
            self.call("POST acoustics/speed_of_sound", lambda: c.set_speed_of_sound(cfg.speed_of_sound))
            self.call("POST acoustics/range", lambda: c.set_range(cfg.range_min_m, cfg.range_max_m))
            if _semver(about.version_short) >= (1, 7, 0):
                self.call("POST acoustics/salinity", lambda: c.set_salinity(cfg.salinity))
                self.call("POST acoustics/mode", lambda: c.set_mode(cfg.mode))
            if cfg.udp_mode == "multicast":
                self.call("POST udp", c.set_udp_multicast)
            else:
                self.call("POST udp", lambda: c.set_udp_unicast(cfg.destination_ip, cfg.udp_port))
            if cfg.acoustics:
                self.call("POST acoustics/enabled", lambda: c.set_acoustics_enabled(True))
        return SonarInfo(about.product_name, about.version, about.version_short, about.chipid, status)

    def disable_acoustics(self) -> None:
        c = self.connect()
        self.call("POST acoustics/enabled false", lambda: c.set_acoustics_enabled(False))

    def get(self, what: str, fn_name: str) -> Any:
        c = self.connect()
        return self.call(f"GET {what}", getattr(c, fn_name))
