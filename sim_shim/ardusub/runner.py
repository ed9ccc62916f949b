"""Standalone real-time loop for the emulator: wall clock, KinematicModel, select() on the endpoints.

`EmulatorThread` runs the same loop on a thread, for tests and tools that embed the emulator in one
process. The simulator instead calls `ArduSubEmulator.step(now_ns)` from its own loop.
"""

from __future__ import annotations

import select
import threading
import time

from sim_shim.ardusub.autopilot import ArduSubEmulator


def run(emu: ArduSubEmulator, stop: threading.Event, loop_hz: float = 50.0) -> None:
    period = 1.0 / loop_hz
    fds = [ep.fileno() for ep in emu.endpoints]
    next_t = time.monotonic()
    while not stop.is_set():
        emu.step(time.time_ns())
        next_t += period
        wait = next_t - time.monotonic()
        if wait < -1.0:
            next_t = time.monotonic()  # fell far behind (a loaded machine): do not burst
        if wait > 0:
            try:
                select.select(fds, [], [], wait)  # wake early for input: ACKs go out promptly
            except (OSError, ValueError):
                time.sleep(wait)


class EmulatorThread:
    def __init__(self, emu: ArduSubEmulator, loop_hz: float = 50.0):
        self.emu = emu
        self.stop_event = threading.Event()
        self.thread = threading.Thread(
            target=run, args=(emu, self.stop_event, loop_hz), daemon=True, name="ardusub-emulator"
        )

    def __enter__(self) -> ArduSubEmulator:
        self.thread.start()
        return self.emu

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self.stop_event.set()
        self.thread.join(5.0)
        self.emu.close()
