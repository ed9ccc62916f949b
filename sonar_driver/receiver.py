"""The UDP side: a socket for the sonar's multicast group or a unicast port, and a receive thread.

Unicast uses wlsonar's `open_sonar_udp_unicast_socket`. For multicast we bind to the group address
rather than wlsonar's INADDR_ANY (on Linux this admits only that group's datagrams and listens on no
other address), then join on `iface_ip`. The thread only receives and hands each datagram, with its
receive time, to a callback; decoding happens on the service loop.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Callable

import wlsonar

from sonar_driver.config import SonarConfig

RCVBUF = 4 << 20  # ~250 sonar packets: rides out a stalled loop without kernel drops
RECV_SIZE = 65536  # one more than the largest UDP payload, so nothing is ever cut by the kernel


def open_socket(cfg: SonarConfig) -> socket.socket:
    if cfg.udp_mode == "unicast":
        sock = wlsonar.open_sonar_udp_unicast_socket(udp_port=cfg.udp_port, iface_ip=cfg.iface_ip)
    else:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((cfg.multicast_group, cfg.udp_port))
            mreq = struct.pack("=4s4s", socket.inet_aton(cfg.multicast_group), socket.inet_aton(cfg.iface_ip))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        except BaseException:
            sock.close()
            raise
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
    except OSError:
        pass  # the kernel caps it; the default still works
    sock.settimeout(0.2)
    return sock


def describe(cfg: SonarConfig) -> str:
    if cfg.udp_mode == "unicast":
        return f"unicast {cfg.iface_ip}:{cfg.udp_port}"
    return f"multicast {cfg.multicast_group}:{cfg.udp_port} on {cfg.iface_ip}"


class Receiver:
    """Receives datagrams on its own thread and calls on_datagram(data, now_ns()) (the service clock)."""

    def __init__(
        self,
        cfg: SonarConfig,
        on_datagram: Callable[[bytes, int], None],
        on_error: Callable[[str], None] | None = None,
        now_ns: Callable[[], int] = time.time_ns,
    ):
        self.cfg = cfg
        self.now_ns = now_ns
        self.on_datagram = on_datagram
        self.on_error = on_error or (lambda _m: None)
        self.sock = open_socket(cfg)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sonar-udp", daemon=True)

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(RECV_SIZE)
            except TimeoutError:
                continue
            except OSError as e:
                if self._stop.is_set():
                    return
                self.on_error(f"UDP receive on {describe(self.cfg)}: {e}")
                time.sleep(0.2)
                continue
            self.on_datagram(data, self.now_ns())

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self.sock.close()
